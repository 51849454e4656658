//! The expert over many procedurally generated scenes of both families: every sampled
//! episode has a finite geodesic distance no shorter than the straight line, and every
//! expert plan keeps clearance, replays through the robot model without a collision and
//! ends on the goal pose.

use rand::SeedableRng;
use roamflow_world::expert::replay;
use roamflow_world::*;

const EPISODES_PER_SCENE: usize = 5;

fn check_family(family: SceneFamily, seeds: std::ops::Range<u64>) -> (usize, Vec<String>) {
    let expert = HybridAStar::new(ExpertConfig::default()).unwrap();
    let mut planned = 0;
    let mut unreachable = Vec::new();
    for seed in seeds {
        let world = World::new(generate(family, seed).unwrap(), WorldConfig::default()).unwrap();
        let radius = world.robot().radius;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1000 + seed);
        for k in 0..EPISODES_PER_SCENE {
            let ep = world
                .sample_episode(&EpisodeConfig::default(), &mut rng)
                .unwrap();
            assert!(ep.geodesic_distance.is_finite());
            assert!(
                ep.geodesic_distance + 1e-3 >= ep.euclidean_distance,
                "{family:?} {seed}/{k}: geodesic shorter than the straight line"
            );

            let plan = match expert.plan(&world, ep.start, ep.goal) {
                Ok(plan) => plan,
                Err(WorldError::Unreachable { reason, .. }) => {
                    unreachable.push(format!("{} episode {k}: {reason}", world.scene().name));
                    continue;
                }
                Err(e) => panic!("{family:?} {seed}/{k}: {e}"),
            };
            planned += 1;
            let tag = format!("{} episode {k}", world.scene().name);
            for pose in &plan.poses {
                let c = world.clearance(pose.position());
                assert!(
                    c >= radius - 1e-4,
                    "{tag}: clearance {c} < radius at {pose:?}"
                );
            }
            let (replayed, collisions) = replay(&world, ep.start, &plan.commands).unwrap();
            assert_eq!(collisions, 0, "{tag}: the replay collided");
            assert_eq!(replayed.len(), plan.poses.len());
            for (a, b) in replayed.iter().zip(&plan.poses) {
                assert!(
                    a.distance(b) < 1e-4 && a.heading_error(b) < 1e-4,
                    "{tag}: replay drifted: {a:?} vs {b:?}"
                );
            }
            let end = replayed.last().unwrap();
            assert!(
                end.distance(&ep.goal) <= 0.2,
                "{tag}: ends {} m from the goal",
                end.distance(&ep.goal)
            );
            assert!(
                end.heading_error(&ep.goal) <= 10f32.to_radians(),
                "{tag}: ends {} deg off the goal heading",
                end.heading_error(&ep.goal).to_degrees()
            );
            assert!(
                plan.length + 1e-3 >= ep.geodesic_distance * 0.98,
                "{tag}: shorter than the geodesic"
            );
        }
    }
    (planned, unreachable)
}

#[test]
fn apartment_episodes_are_planned_safely() {
    let (planned, unreachable) = check_family(SceneFamily::Apartment, 0..40);
    eprintln!(
        "apartment: {planned} planned, {} unreachable: {unreachable:?}",
        unreachable.len()
    );
    assert!(unreachable.is_empty(), "{unreachable:?}");
}

#[test]
fn office_episodes_are_planned_safely() {
    let (planned, unreachable) = check_family(SceneFamily::Office, 0..8);
    eprintln!(
        "office: {planned} planned, {} unreachable: {unreachable:?}",
        unreachable.len()
    );
    assert!(unreachable.is_empty(), "{unreachable:?}");
}
