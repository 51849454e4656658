//! Tests of the top-down raster: the map, the overlays, PNG round trips, a snapshot.

use image::RgbImage;

use super::palette::{BACKGROUND, DOOR, WALL, lighten};
use super::*;
use crate::math::{Pose2, Vec2};
use crate::navmesh::NavMesh;
use crate::scene::{
    Bounds, Door, Footprint, Material, Obstacle, Pattern, Poster, Room, SCENE_FORMAT_VERSION,
    Scene, Wall,
};

fn scene() -> Scene {
    let m = |name: &str, color: [u8; 3]| Material {
        name: name.into(),
        color,
        accent: color,
        pattern: Pattern::Plain,
    };
    let wall = |a: (f32, f32), b: (f32, f32)| Wall {
        a: Vec2::new(a.0, a.1),
        b: Vec2::new(b.0, b.1),
        thickness: 0.1,
        material: 0,
        cap_material: None,
    };
    let rect = |x0: f32, y0: f32, x1: f32, y1: f32| {
        vec![
            Vec2::new(x0, y0),
            Vec2::new(x1, y0),
            Vec2::new(x1, y1),
            Vec2::new(x0, y1),
        ]
    };
    Scene {
        format_version: SCENE_FORMAT_VERSION,
        name: "two rooms".into(),
        family: None,
        seed: None,
        bounds: Bounds {
            min: Vec2::ZERO,
            max: Vec2::new(6.0, 4.0),
        },
        wall_height: 2.5,
        materials: vec![
            m("plaster", [200, 200, 190]),
            m("oak", [150, 100, 60]),
            m("tiles", [60, 120, 200]),
            m("sofa", [180, 40, 40]),
            m("painting", [20, 160, 40]),
        ],
        ceiling_material: 0,
        default_floor_material: 0,
        walls: vec![
            wall((0.0, 0.0), (6.0, 0.0)),
            wall((6.0, 0.0), (6.0, 4.0)),
            wall((6.0, 4.0), (0.0, 4.0)),
            wall((0.0, 4.0), (0.0, 0.0)),
            wall((3.0, 0.0), (3.0, 1.5)),
            wall((3.0, 2.5), (3.0, 4.0)),
        ],
        obstacles: vec![Obstacle {
            kind: "sofa".into(),
            footprint: Footprint::Box {
                center: Vec2::new(1.5, 3.2),
                half_extents: Vec2::new(0.8, 0.35),
                yaw: 0.0,
            },
            height: 0.8,
            material: 3,
        }],
        rooms: vec![
            Room {
                name: "west".into(),
                polygon: rect(0.0, 0.0, 3.0, 4.0),
                floor_material: 1,
            },
            Room {
                name: "east".into(),
                polygon: rect(3.0, 0.0, 6.0, 4.0),
                floor_material: 2,
            },
        ],
        doors: vec![Door {
            center: Vec2::new(3.0, 2.0),
            width: 1.0,
            rooms: [0, 1],
        }],
        posters: vec![Poster {
            wall: 1,
            center: Vec2::new(6.0, 2.0),
            normal: Vec2::new(-1.0, 0.0),
            width: 1.0,
            bottom: 1.0,
            top: 1.6,
            material: 4,
        }],
    }
}

#[test]
fn map_shows_walls_floors_obstacles_doors_and_posters() {
    let s = scene();
    let top = TopDown::new(&s, 40.0);
    assert_eq!(top.image().width(), (6.6f32 * 40.0).ceil() as u32);
    assert_eq!(top.image().height(), (4.6f32 * 40.0).ceil() as u32);
    // On a wall: dark.
    assert_eq!(top.color_at(Vec2::new(3.0, 0.7)), Some(WALL));
    assert_eq!(top.color_at(Vec2::new(1.0, 0.0)), Some(WALL));
    // In the rooms: the light floor colour of each room.
    assert_eq!(
        top.color_at(Vec2::new(1.0, 1.0)),
        Some(lighten([150, 100, 60], 0.55))
    );
    assert_eq!(
        top.color_at(Vec2::new(4.5, 1.0)),
        Some(lighten([60, 120, 200], 0.55))
    );
    // The obstacle in its colour, the door threshold, the poster mark.
    assert_eq!(top.color_at(Vec2::new(1.5, 3.2)), Some([180, 40, 40]));
    assert_eq!(top.color_at(Vec2::new(3.0, 2.0)), Some(DOOR));
    assert_eq!(top.color_at(Vec2::new(5.9, 2.0)), Some([20, 160, 40]));
    // Outside the bounds: background. y is up: the top row is the north side.
    assert_eq!(top.image().get_pixel(1, 1).0, BACKGROUND);
    let q = top.world_to_pixel(Vec2::new(1.0, 3.5));
    let r = top.world_to_pixel(Vec2::new(1.0, 0.5));
    assert!(q.y < r.y);
    assert!((top.pixel_to_world(q) - Vec2::new(1.0, 3.5)).length() < 1e-4);
}

#[test]
fn overlays_change_pixels_along_them() {
    let s = scene();
    let mut top = TopDown::new(&s, 40.0);
    let before = top.image().clone();
    let path = [
        Vec2::new(0.5, 0.5),
        Vec2::new(2.5, 1.0),
        Vec2::new(4.5, 1.5),
    ];
    top.draw_path(&path, [255, 0, 255], 3.0);
    for k in 0..=10 {
        let p = path[0].lerp(path[1], k as f32 / 10.0);
        assert_eq!(top.color_at(p), Some([255, 0, 255]), "at {p}");
    }
    assert_eq!(
        top.color_at(Vec2::new(2.0, 2.0)),
        before_at(&before, &top, Vec2::new(2.0, 2.0))
    );

    let pose = Pose2::new(1.0, 2.0, 0.0);
    top.draw_robot(pose, 0.2, [0, 200, 255]);
    top.draw_trajectory(
        pose,
        &[Vec2::new(0.5, 0.0), Vec2::new(1.0, 0.3)],
        [255, 255, 0],
    );
    top.draw_marker(Vec2::new(5.0, 3.0), [0, 255, 0]);
    top.draw_poses(&[pose, Pose2::new(1.0, 1.5, 0.0)], [255, 128, 0]);
    assert_eq!(top.color_at(Vec2::new(5.0, 3.0)), Some([0, 255, 0]));
    // The heading tick runs forward of the robot centre.
    assert_ne!(top.color_at(Vec2::new(1.12, 2.0)), Some([0, 200, 255]));
    assert_eq!(top.color_at(Vec2::new(2.0, 2.3)), Some([255, 255, 0]));
    assert_eq!(top.color_at(Vec2::new(1.0, 1.6)), Some([255, 128, 0]));
}

fn before_at(img: &RgbImage, top: &TopDown, p: Vec2) -> Option<[u8; 3]> {
    let q = top.world_to_pixel(p);
    Some(img.get_pixel(q.x as u32, q.y as u32).0)
}

#[test]
fn navmesh_overlay_tints_free_space_only() {
    let s = scene();
    let navmesh = NavMesh::build(s.bounds, &s.solids(), 0.18).unwrap();
    let mut top = TopDown::new(&s, 30.0);
    let before = top.clone();
    top.draw_navmesh(&navmesh, [0, 255, 0]);
    let free = Vec2::new(4.5, 2.0);
    assert_ne!(top.color_at(free), before.color_at(free));
    let c = top.color_at(free).unwrap();
    assert!(c[1] > c[0] && c[1] > c[2], "{c:?}");
    let wall = Vec2::new(3.0, 0.7);
    assert_eq!(top.color_at(wall), before.color_at(wall));
}

#[test]
fn png_round_trips() {
    let s = scene();
    let mut top = TopDown::new(&s, 25.0);
    top.draw_marker(Vec2::new(1.0, 1.0), [255, 0, 0]);
    let path = std::env::temp_dir().join(format!("roamflow_topdown_{}.png", std::process::id()));
    top.save_png(&path).unwrap();
    let back = image::open(&path).unwrap().to_rgb8();
    assert_eq!(&back, top.image());
    let _ = std::fs::remove_file(&path);
    assert!(top.save_png("/nonexistent-dir/map.png").is_err());
}

/// Writes `topdown_check.png` in the temp folder for a person to look at.
#[test]
#[ignore = "writes topdown_check.png to the temp folder"]
fn topdown_snapshot() {
    let s = crate::camera::fixtures::apartment();
    let navmesh = NavMesh::build(s.bounds, &s.solids(), 0.18).unwrap();
    let mut top = TopDown::new(&s, 60.0);
    top.draw_navmesh(&navmesh, [80, 200, 255]);
    let (a, b) = (Vec2::new(0.8, 0.8), Vec2::new(8.8, 7.2));
    let path = navmesh.path(a, b).unwrap();
    top.draw_path(&path, [230, 40, 160], 3.0);
    let poses: Vec<Pose2> = (0..40)
        .map(|k| Pose2::new(0.8 + 0.05 * k as f32, 0.8 + 0.03 * k as f32, 0.6))
        .collect();
    top.draw_poses(&poses, [255, 140, 0]);
    let robot = Pose2::new(2.8, 2.0, 0.6);
    top.draw_robot(robot, 0.18, [40, 120, 255]);
    let plan: Vec<Vec2> = (1..=8)
        .map(|k| Vec2::new(0.25 * k as f32, 0.02 * (k * k) as f32))
        .collect();
    top.draw_trajectory(robot, &plan, [255, 220, 0]);
    top.draw_marker(a, [0, 200, 0]);
    top.draw_marker(b, [220, 0, 0]);
    top.save_png(std::env::temp_dir().join("topdown_check.png"))
        .unwrap();
}

#[test]
fn degenerate_scale_is_clamped() {
    let s = scene();
    assert_eq!(TopDown::new(&s, f32::NAN).pixels_per_metre(), 1.0);
    assert_eq!(TopDown::new(&s, -3.0).pixels_per_metre(), 1.0);
    // A huge scene at a high scale gets fewer pixels per metre.
    let mut huge = s.clone();
    huge.bounds.max = Vec2::new(5000.0, 4.0);
    let top = TopDown::new(&huge, 100.0);
    assert!(top.image().width() <= 8192);
    assert!(top.pixels_per_metre() < 2.0);
}
