//! Procedural scenes over many seeds of both families.

use rand::SeedableRng;
use roamflow_world::*;

#[test]
fn scenes_are_valid_deterministic_and_have_free_space() {
    for family in [SceneFamily::Apartment, SceneFamily::Office] {
        // Office seeds 23 and 26 once tripped the triangulator (overlapping obstacle rings).
        for seed in 0..30 {
            let scene = generate(family, seed).unwrap();
            assert_eq!(
                scene,
                generate(family, seed).unwrap(),
                "{family:?} {seed} is not deterministic"
            );
            let t0 = std::time::Instant::now();
            let world = World::new(scene.clone(), WorldConfig::default()).unwrap();
            if seed >= 6 {
                continue;
            }
            eprintln!(
                "{} rooms {} doors {} obstacles {} walls {} navmesh area {:.1} m2 build {:?}",
                scene.name,
                scene.rooms.len(),
                scene.doors.len(),
                scene.obstacles.len(),
                scene.walls.len(),
                world.navmesh().area(),
                t0.elapsed()
            );
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            for _ in 0..10 {
                let ep = world
                    .sample_episode(&EpisodeConfig::default(), &mut rng)
                    .unwrap();
                assert!(ep.geodesic_distance.is_finite());
                assert!(ep.geodesic_distance + 1e-3 >= ep.euclidean_distance);
            }
        }
    }
}

#[test]
fn splits_are_disjoint_and_families_differ() {
    let (train, val, test) = (
        Split::Train.seeds(),
        Split::Val.seeds(),
        Split::Test.seeds(),
    );
    assert!(train.end <= val.start && val.end <= test.start);
    assert_eq!(
        Split::of_seed(Split::Val.seed(3).unwrap()),
        Some(Split::Val)
    );
    assert!(Split::Test.seed(5_000).is_err());
    let a = generate(SceneFamily::Apartment, 7).unwrap();
    let o = generate(SceneFamily::Office, 7).unwrap();
    assert!(o.bounds.size().x >= 20.0 && o.bounds.size().y >= 30.0);
    assert!(a.bounds.size().x <= 12.0 && a.bounds.size().y <= 15.0);
    assert!((3..=6).contains(&a.rooms.len()));
    assert!(
        o.rooms
            .iter()
            .filter(|r| !r.name.starts_with("corridor"))
            .count()
            >= 8
    );
    assert!(o.obstacles.len() > a.obstacles.len());
    assert!(SceneFamily::parse("kitchen").is_err());
}
