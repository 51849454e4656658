//! Tests of scenes: JSON round trips, validation errors, the solids.

use super::*;
use crate::error::WorldError;
use crate::math::Vec2;

pub(crate) fn box_room() -> Scene {
    Scene {
        format_version: SCENE_FORMAT_VERSION,
        name: "box".into(),
        family: None,
        seed: None,
        bounds: Bounds {
            min: Vec2::ZERO,
            max: Vec2::new(4.0, 3.0),
        },
        wall_height: 2.5,
        materials: vec![Material {
            name: "plaster".into(),
            color: [200, 200, 190],
            accent: [180, 180, 170],
            pattern: Pattern::Plain,
        }],
        ceiling_material: 0,
        default_floor_material: 0,
        walls: vec![Wall {
            a: Vec2::new(2.0, 0.0),
            b: Vec2::new(2.0, 1.5),
            thickness: 0.1,
            material: 0,
            cap_material: None,
        }],
        obstacles: vec![Obstacle {
            kind: "table".into(),
            footprint: Footprint::Box {
                center: Vec2::new(1.0, 2.0),
                half_extents: Vec2::new(0.4, 0.3),
                yaw: 0.3,
            },
            height: 0.75,
            material: 0,
        }],
        rooms: vec![Room {
            name: "room".into(),
            polygon: vec![
                Vec2::ZERO,
                Vec2::new(4.0, 0.0),
                Vec2::new(4.0, 3.0),
                Vec2::new(0.0, 3.0),
            ],
            floor_material: 0,
        }],
        doors: vec![],
        posters: vec![],
    }
}

#[test]
fn json_round_trip_is_lossless() {
    let scene = box_room();
    let back = Scene::from_json(&scene.to_json()).unwrap();
    assert_eq!(scene, back);
}

#[test]
fn invalid_scenes_say_where() {
    let mut s = box_room();
    s.walls[0].b = s.walls[0].a;
    let err = s.validate().unwrap_err().to_string();
    assert!(
        err.contains("walls[0]") && err.contains("degenerate"),
        "{err}"
    );

    let mut s = box_room();
    s.obstacles[0].footprint = Footprint::Cylinder {
        center: Vec2::new(f32::NAN, 1.0),
        radius: 0.2,
    };
    let err = s.validate().unwrap_err().to_string();
    assert!(err.contains("obstacles[0].footprint.center"), "{err}");

    let mut s = box_room();
    s.rooms[0].polygon.truncate(2);
    assert!(
        s.validate()
            .unwrap_err()
            .to_string()
            .contains("rooms[0].polygon")
    );

    let mut s = box_room();
    s.walls[0].material = 9;
    assert!(
        s.validate()
            .unwrap_err()
            .to_string()
            .contains("walls[0].material")
    );
}

#[test]
fn malformed_json_is_a_parse_error() {
    assert!(matches!(
        Scene::from_json("{ not json"),
        Err(WorldError::Parse { .. })
    ));
    let text = box_room().to_json().replace("\"walls\"", "\"wallz\"");
    assert!(matches!(
        Scene::from_json(&text),
        Err(WorldError::Parse { .. })
    ));
    let text = box_room()
        .to_json()
        .replace("\"format_version\": 1", "\"format_version\": 99");
    assert!(matches!(
        Scene::from_json(&text),
        Err(WorldError::UnsupportedVersion { found: 99, .. })
    ));
}

#[test]
fn solids_include_walls_obstacles_and_the_closed_boundary() {
    let s = box_room();
    let solids = s.solids();
    assert_eq!(solids.len(), 1 + 1 + 4);
    match solids[0].shape {
        SolidShape::Rect { center, half, .. } => {
            assert!((center - Vec2::new(2.0, 0.75)).length() < 1e-6);
            assert!((half.x - 0.8).abs() < 1e-6 && (half.y - 0.05).abs() < 1e-6);
        }
        _ => panic!("a wall is a rectangle"),
    }
    assert!((polygon_area(&s.rooms[0].polygon) - 12.0).abs() < 1e-5);
    // Rectangle distance: 0.5 m in front of the wall's long face, 0.02 m inside it.
    let wall = solids[0].shape;
    assert!((wall.distance_to_point(Vec2::new(2.55, 0.75)) - 0.5).abs() < 1e-5);
    assert!((wall.distance_to_point(Vec2::new(2.03, 0.75)) + 0.02).abs() < 1e-5);
    let disc = SolidShape::Disc {
        center: Vec2::ZERO,
        radius: 0.5,
    };
    assert!((disc.distance_to_point(Vec2::new(0.0, 2.0)) - 1.5).abs() < 1e-6);
    assert!(point_in_polygon(Vec2::new(1.0, 1.0), &s.rooms[0].polygon));
    assert!(!point_in_polygon(Vec2::new(5.0, 1.0), &s.rooms[0].polygon));
}
