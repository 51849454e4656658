//! Test scenes shared by the camera's unit tests (and the raster's): an empty hall and a
//! furnished apartment.

use super::{Camera, CameraConfig, RgbdFrame};
use crate::math::Vec2;
use crate::scene::{
    Bounds, Footprint, Material, Obstacle, Pattern, Poster, Room, SCENE_FORMAT_VERSION, Scene, Wall,
};

pub(super) fn material(name: &str, color: [u8; 3], accent: [u8; 3], pattern: Pattern) -> Material {
    Material {
        name: name.into(),
        color,
        accent,
        pattern,
    }
}

pub(super) fn wall(a: (f32, f32), b: (f32, f32), material: usize) -> Wall {
    Wall {
        a: Vec2::new(a.0, a.1),
        b: Vec2::new(b.0, b.1),
        thickness: 0.1,
        material,
        cap_material: None,
    }
}

/// An empty 20 x 20 m hall; materials 0 plaster, 1 red bricks, 2 oak, 3 ceiling,
/// 4 blue box, 5 painting.
pub(super) fn hall() -> Scene {
    Scene {
        format_version: SCENE_FORMAT_VERSION,
        name: "hall".into(),
        family: None,
        seed: None,
        bounds: Bounds {
            min: Vec2::new(-10.0, -10.0),
            max: Vec2::new(10.0, 10.0),
        },
        wall_height: 2.5,
        materials: vec![
            material(
                "plaster",
                [200, 200, 190],
                [185, 185, 175],
                Pattern::Speckle { size: 0.05 },
            ),
            material(
                "brick",
                [160, 60, 40],
                [200, 190, 180],
                Pattern::Bricks {
                    width: 0.25,
                    height: 0.08,
                },
            ),
            material(
                "oak",
                [150, 110, 70],
                [100, 70, 40],
                Pattern::Planks { width: 0.15 },
            ),
            material("ceiling", [235, 235, 235], [220, 220, 220], Pattern::Plain),
            material(
                "blue",
                [40, 70, 170],
                [30, 50, 120],
                Pattern::Stripes {
                    period: 0.2,
                    vertical: true,
                },
            ),
            material(
                "painting",
                [220, 200, 60],
                [60, 40, 20],
                Pattern::Painting { seed: 7 },
            ),
            material(
                "tiles",
                [210, 210, 200],
                [90, 90, 100],
                Pattern::Checker { size: 0.4 },
            ),
        ],
        ceiling_material: 3,
        default_floor_material: 2,
        walls: vec![],
        obstacles: vec![],
        rooms: vec![],
        doors: vec![],
        posters: vec![],
    }
}

/// A wall whose centre line is at x = `x`, perpendicular to +x, 16 m long.
pub(super) fn wall_ahead(x: f32, material: usize) -> Wall {
    wall((x, -8.0), (x, 8.0), material)
}

pub(super) fn camera(scene: &Scene) -> Camera {
    Camera::new(scene, CameraConfig::default()).unwrap()
}

pub(super) fn mean_color(
    frame: &RgbdFrame,
    x0: usize,
    x1: usize,
    y0: usize,
    y1: usize,
) -> [f32; 3] {
    let mut sum = [0.0f32; 3];
    let mut n = 0.0;
    for y in y0..y1 {
        for x in x0..x1 {
            let p = frame.pixel(x, y);
            for c in 0..3 {
                sum[c] += p[c] as f32;
            }
            n += 1.0;
        }
    }
    sum.map(|s| s / n)
}

pub(super) fn hall_with_wall() -> Camera {
    let mut scene = hall();
    scene.walls.push(wall_ahead(3.0, 0));
    camera(&scene)
}

/// A furnished apartment of about 10 x 8 m: four rooms, doorways, furniture, posters.
pub(crate) fn apartment() -> Scene {
    let mut s = hall();
    s.bounds = Bounds {
        min: Vec2::new(0.0, 0.0),
        max: Vec2::new(10.0, 8.0),
    };
    s.materials.push(material(
        "green",
        [70, 140, 80],
        [50, 100, 60],
        Pattern::Speckle { size: 0.1 },
    ));
    s.materials.push(material(
        "wood",
        [120, 80, 50],
        [90, 60, 35],
        Pattern::Planks { width: 0.1 },
    ));
    s.materials.push(material(
        "stripes",
        [180, 170, 140],
        [150, 140, 110],
        Pattern::Stripes {
            period: 0.3,
            vertical: true,
        },
    ));
    s.materials.push(material(
        "poster2",
        [60, 150, 200],
        [20, 20, 20],
        Pattern::Painting { seed: 99 },
    ));
    let w = |a: (f32, f32), b: (f32, f32), m: usize| wall(a, b, m);
    s.walls = vec![
        // Outer walls.
        w((0.0, 0.0), (10.0, 0.0), 0),
        w((10.0, 0.0), (10.0, 8.0), 0),
        w((10.0, 8.0), (0.0, 8.0), 1),
        w((0.0, 8.0), (0.0, 0.0), 9),
        // Interior wall at x = 5 with a door at y in (3, 4).
        w((5.0, 0.0), (5.0, 3.0), 9),
        w((5.0, 4.0), (5.0, 8.0), 9),
        // Interior wall at y = 4 on the left with a door at x in (2, 3).
        w((0.0, 4.0), (2.0, 4.0), 0),
        w((3.0, 4.0), (5.0, 4.0), 0),
        // Interior wall at y = 5 on the right with a door at x in (7, 8).
        w((5.0, 5.0), (7.0, 5.0), 1),
        w((8.0, 5.0), (10.0, 5.0), 1),
    ];
    for wall in &mut s.walls[4..] {
        wall.cap_material = Some(8);
    }
    let boxed = |c: (f32, f32), h: (f32, f32), yaw: f32, height: f32, m: usize| Obstacle {
        kind: "box".into(),
        footprint: Footprint::Box {
            center: Vec2::new(c.0, c.1),
            half_extents: Vec2::new(h.0, h.1),
            yaw,
        },
        height,
        material: m,
    };
    let disc = |c: (f32, f32), r: f32, height: f32, m: usize| Obstacle {
        kind: "plant".into(),
        footprint: Footprint::Cylinder {
            center: Vec2::new(c.0, c.1),
            radius: r,
        },
        height,
        material: m,
    };
    s.obstacles = vec![
        boxed((1.5, 1.5), (0.6, 0.4), 0.2, 0.75, 8),
        boxed((4.3, 0.5), (0.5, 0.25), 0.0, 1.9, 4),
        boxed((0.4, 3.0), (0.3, 0.8), 0.0, 0.9, 8),
        disc((3.5, 2.5), 0.25, 1.1, 7),
        boxed((7.5, 2.0), (1.0, 0.45), 0.0, 0.45, 4),
        boxed((9.5, 3.5), (0.3, 0.6), 0.0, 2.5, 8),
        disc((6.0, 1.0), 0.3, 0.5, 7),
        boxed((2.0, 6.5), (0.8, 0.5), -0.3, 0.75, 8),
        disc((4.5, 7.5), 0.2, 1.4, 7),
        boxed((0.5, 7.0), (0.35, 0.35), 0.0, 0.5, 4),
        boxed((7.0, 7.0), (1.0, 0.5), 0.0, 0.6, 9),
        disc((9.5, 7.5), 0.25, 1.6, 7),
        boxed((6.0, 6.0), (0.3, 0.3), 0.6, 1.0, 4),
        boxed((8.5, 6.2), (0.4, 0.4), 0.0, 0.75, 8),
    ];
    let rect = |x0: f32, y0: f32, x1: f32, y1: f32| {
        vec![
            Vec2::new(x0, y0),
            Vec2::new(x1, y0),
            Vec2::new(x1, y1),
            Vec2::new(x0, y1),
        ]
    };
    s.rooms = vec![
        Room {
            name: "living".into(),
            polygon: rect(0.0, 0.0, 5.0, 4.0),
            floor_material: 2,
        },
        Room {
            name: "kitchen".into(),
            polygon: rect(5.0, 0.0, 10.0, 5.0),
            floor_material: 6,
        },
        Room {
            name: "bedroom".into(),
            polygon: rect(0.0, 4.0, 5.0, 8.0),
            floor_material: 8,
        },
        Room {
            name: "study".into(),
            polygon: rect(5.0, 5.0, 10.0, 8.0),
            floor_material: 2,
        },
    ];
    s.posters = vec![
        Poster {
            wall: 0,
            center: Vec2::new(2.5, 0.0),
            normal: Vec2::new(0.0, 1.0),
            width: 1.2,
            bottom: 1.0,
            top: 1.8,
            material: 5,
        },
        Poster {
            wall: 1,
            center: Vec2::new(10.0, 2.5),
            normal: Vec2::new(-1.0, 0.0),
            width: 0.8,
            bottom: 1.1,
            top: 1.9,
            material: 10,
        },
        Poster {
            wall: 5,
            center: Vec2::new(5.0, 6.0),
            normal: Vec2::new(-1.0, 0.0),
            width: 1.0,
            bottom: 0.9,
            top: 1.7,
            material: 10,
        },
    ];
    s
}
