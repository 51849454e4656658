//! Test worlds shared by the expert's unit tests, and the check every plan must pass.

use super::{ExpertPlan, HybridAStar, replay};
use crate::math::Pose2;
use crate::scene::Scene;
use crate::world::{World, WorldConfig};

/// A wall's centre line, end to end.
pub(super) type WallLine = ((f32, f32), (f32, f32));
/// A box: centre, half extents, yaw.
pub(super) type BoxSpec = ((f32, f32), (f32, f32), f32);

/// A scene of walls and boxes through the public builder.
pub(super) fn scene(
    name: &str,
    size: (f32, f32),
    walls: Vec<WallLine>,
    boxes: Vec<BoxSpec>,
) -> Scene {
    let with_walls = walls
        .into_iter()
        .fold(Scene::builder(name, size), |b, (p, q)| b.wall(p, q));
    boxes
        .into_iter()
        .fold(with_walls, |b, (c, h, yaw)| b.boxed(c, h, yaw))
        .build()
        .expect("a valid fixture")
}

/// The L-shaped corridor of `tests/navmesh.rs`; the square above the L is closed off.
pub(super) fn l_corridor() -> World {
    let walls = vec![
        ((0.0, 0.0), (6.0, 0.0)),
        ((6.0, 0.0), (6.0, 6.0)),
        ((6.0, 6.0), (4.8, 6.0)),
        ((4.8, 6.0), (4.8, 1.2)),
        ((4.8, 1.2), (0.0, 1.2)),
        ((0.0, 1.2), (0.0, 0.0)),
    ];
    World::new(
        scene("l", (6.0, 6.0), walls, vec![]),
        WorldConfig::default(),
    )
    .unwrap()
}

/// Two 4 x 4 m rooms side by side, joined by a 0.8 m doorway, with furniture.
pub(super) fn two_rooms() -> World {
    let walls = vec![
        ((0.0, 0.0), (8.0, 0.0)),
        ((8.0, 0.0), (8.0, 4.0)),
        ((8.0, 4.0), (0.0, 4.0)),
        ((0.0, 4.0), (0.0, 0.0)),
        // The dividing wall with a door at y in [1.0, 1.8].
        ((4.0, 0.0), (4.0, 0.95)),
        ((4.0, 1.85), (4.0, 4.0)),
    ];
    let obstacles = vec![
        ((2.0, 2.0), (0.5, 0.3), 0.3),
        ((1.0, 3.3), (0.6, 0.3), 0.0),
        ((6.0, 1.0), (0.4, 0.4), 0.0),
        ((6.2, 3.0), (0.8, 0.25), -0.2),
    ];
    World::new(
        scene("two rooms", (8.0, 4.0), walls, obstacles),
        WorldConfig::default(),
    )
    .unwrap()
}

/// A 10 x 12 m flat: six rooms on a 3 x 2 grid of walls with doorways, plus furniture.
pub(super) fn apartment() -> World {
    let mut walls = vec![
        ((0.0, 0.0), (10.0, 0.0)),
        ((10.0, 0.0), (10.0, 12.0)),
        ((10.0, 12.0), (0.0, 12.0)),
        ((0.0, 12.0), (0.0, 0.0)),
    ];
    // Horizontal walls at y = 4 and y = 8 with doors; vertical wall at x = 5.
    for (y, doors) in [(4.0, [1.5, 7.5]), (8.0, [3.0, 8.5])] {
        let mut x = 0.0;
        for d in doors {
            walls.push(((x, y), (d - 0.45, y)));
            x = d + 0.45;
        }
        walls.push(((x, y), (10.0, y)));
    }
    for (y0, door) in [(0.0, 2.0), (4.0, 6.0), (8.0, 10.5)] {
        walls.push(((5.0, y0), (5.0, door - 0.45)));
        walls.push(((5.0, door + 0.45), (5.0, y0 + 4.0)));
    }
    let obstacles = vec![
        ((2.5, 1.5), (0.8, 0.4), 0.0),
        ((0.6, 3.2), (0.3, 0.6), 0.0),
        ((7.5, 2.0), (0.5, 0.5), 0.6),
        ((9.3, 0.8), (0.4, 0.6), 0.0),
        ((2.0, 6.0), (1.0, 0.5), 0.0),
        ((4.3, 7.2), (0.4, 0.4), 0.0),
        ((7.0, 5.5), (0.6, 0.3), 1.2),
        ((9.2, 7.0), (0.5, 0.8), 0.0),
        ((1.5, 10.0), (0.7, 0.7), 0.4),
        ((4.0, 11.3), (0.8, 0.4), 0.0),
        ((7.5, 10.0), (1.2, 0.4), 0.0),
        ((6.0, 9.0), (0.3, 0.3), 0.0),
    ];
    World::new(
        scene("flat", (10.0, 12.0), walls, obstacles),
        WorldConfig::default(),
    )
    .unwrap()
}

/// Checks everything the dataset relies on; returns the plan time.
pub(super) fn check_plan(
    world: &World,
    expert: &HybridAStar,
    start: Pose2,
    goal: Pose2,
) -> ExpertPlan {
    let plan = expert
        .plan(world, start, goal)
        .unwrap_or_else(|e| panic!("{start:?} -> {goal:?}: {e}"));
    let robot = world.robot();
    assert_eq!(plan.poses.len(), plan.commands.len() + 1);
    assert_eq!(plan.poses[0], start);
    for (k, &(v, w)) in plan.commands.iter().enumerate() {
        assert!(
            v >= robot.v_min && v <= robot.v_max && w.abs() <= robot.omega_max,
            "command {k} ({v}, {w}) out of limits"
        );
        assert_eq!(robot.clamp(v, w), (v, w));
    }
    for (k, p) in plan.poses.iter().enumerate() {
        let c = world.clearance(p.position());
        assert!(c >= robot.radius, "pose {k} {p:?} has clearance {c}");
    }
    let (replayed, collisions) = replay(world, start, &plan.commands).unwrap();
    assert_eq!(collisions, 0, "{start:?} -> {goal:?}");
    for (a, b) in replayed.iter().zip(&plan.poses) {
        assert!(
            a.distance(b) < 1e-5 && a.heading_error(b) < 1e-5,
            "{a:?} vs {b:?}"
        );
    }
    let end = plan.final_pose();
    assert!(end.distance(&goal) <= 0.2, "ends at {end:?}, goal {goal:?}");
    assert!(
        end.heading_error(&goal) <= 10f32.to_radians(),
        "ends at {end:?}, goal {goal:?}"
    );
    let travelled: f32 = plan.poses.windows(2).map(|w| w[0].distance(&w[1])).sum();
    assert!((travelled - plan.length).abs() < 0.01 * plan.length.max(1.0));
    plan
}
