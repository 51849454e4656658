//! Scene files: lossless round trips, and clear errors for files that are broken.

use roamflow_world::*;

fn temp_path(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("roamflow-world-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

#[test]
fn generated_scenes_round_trip_through_json_files() {
    for family in [SceneFamily::Apartment, SceneFamily::Office] {
        let scene = generate(family, 11).unwrap();
        let path = temp_path(&format!("{}.json", family.name()));
        scene.save(&path).unwrap();
        assert_eq!(Scene::load(&path).unwrap(), scene);
    }
}

#[test]
fn broken_files_are_errors_naming_the_file() {
    let path = temp_path("broken.json");
    std::fs::write(&path, "{\"format_version\": 1, \"name\": ").unwrap();
    let err = Scene::load(&path).unwrap_err();
    assert!(matches!(err, WorldError::Parse { .. }), "{err}");
    assert!(err.to_string().contains("broken.json"), "{err}");

    let missing = temp_path("does-not-exist.json");
    assert!(matches!(Scene::load(&missing), Err(WorldError::Io { .. })));

    // A NaN is not JSON; a number too large for f32 parses to infinity and is rejected.
    let mut text = generate(SceneFamily::Apartment, 1).unwrap().to_json();
    let first_wall = text.find("\"walls\"").unwrap();
    let a = text[first_wall..].find("\"a\": [").unwrap() + first_wall + "\"a\": [".len();
    let end = text[a..].find(',').unwrap() + a;
    text.replace_range(a..end, "1e60");
    let path = temp_path("huge.json");
    std::fs::write(&path, &text).unwrap();
    let err = Scene::load(&path).unwrap_err().to_string();
    assert!(
        err.contains("walls[0]") || err.contains("huge.json"),
        "{err}"
    );
}

#[test]
fn a_scene_without_free_space_is_an_error() {
    let mut scene = generate(SceneFamily::Apartment, 2).unwrap();
    let size = scene.bounds.size();
    scene.obstacles.push(Obstacle {
        kind: "block".into(),
        footprint: Footprint::Box {
            center: (scene.bounds.min + scene.bounds.max) * 0.5,
            half_extents: size * 0.5,
            yaw: 0.0,
        },
        height: 1.0,
        material: 0,
    });
    let err = World::new(scene, WorldConfig::default()).unwrap_err();
    assert!(matches!(err, WorldError::NoFreeSpace { .. }), "{err}");
}
