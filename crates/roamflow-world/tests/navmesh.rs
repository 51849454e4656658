//! Navmesh geodesics against shortest paths known in closed form.

use roamflow_world::*;

/// An L-shaped corridor inside a 6 x 6 m box: walls 0.1 m thick on the centre lines of
/// [0, 6] x [0, 1.2] and [4.8, 6] x [0, 6]. The square left over above the L (x < 4.75,
/// y > 1.25) is a separate, closed-off island.
pub fn l_corridor() -> Scene {
    Scene::builder("l-corridor", (6.0, 6.0))
        .wall((0.0, 0.0), (6.0, 0.0))
        .wall((6.0, 0.0), (6.0, 6.0))
        .wall((6.0, 6.0), (4.8, 6.0))
        .wall((4.8, 6.0), (4.8, 1.2))
        .wall((4.8, 1.2), (0.0, 1.2))
        .wall((0.0, 1.2), (0.0, 0.0))
        .build()
        .unwrap()
}

#[test]
fn l_corridor_geodesic_matches_the_analytic_shortest_path() {
    let radius = 0.18;
    let world = World::new(l_corridor(), WorldConfig::default()).unwrap();
    // The L's inner corner is the corner (4.85, 1.15) of the wall rectangles (walls
    // extend half a thickness past their end points). The shortest path for a disc of
    // radius r keeps r from it: two tangent lines and the arc of radius r between them.
    let corner = Vec2::new(4.85, 1.15);
    let a = Vec2::new(0.6, 0.4);
    let b = Vec2::new(5.6, 5.4);
    assert!(world.navmesh().contains(a) && world.navmesh().contains(b));
    let exact = path_around_circle(a, b, corner, radius);
    let geodesic = world.geodesic_distance(a, b).unwrap();
    assert!(
        (geodesic - exact).abs() < 0.02,
        "geodesic {geodesic} vs exact {exact}"
    );
    assert!(geodesic >= a.distance(b));
    // A point inside a wall is not navigable; a point behind closed walls is unreachable.
    assert!(world.geodesic_distance(a, Vec2::new(2.0, 3.0)).is_none());
}

/// Length of the shortest path from `a` to `b` that goes around the disc of radius `r`
/// at `c` on the side away from the straight line a-b (which the walls block): two
/// tangents and the arc between their touch points.
fn path_around_circle(a: Vec2, b: Vec2, c: Vec2, r: f32) -> f32 {
    let (da, db) = (a.distance(c), b.distance(c));
    let (ta, tb) = ((da * da - r * r).sqrt(), (db * db - r * r).sqrt());
    let far_side = std::f32::consts::TAU - (a - c).angle_to(b - c).abs();
    let arc_angle = far_side - (r / da).acos() - (r / db).acos();
    ta + tb + r * arc_angle.max(0.0)
}

#[test]
fn sampled_points_are_navigable_and_free() {
    use rand::SeedableRng;
    let world = World::new(l_corridor(), WorldConfig::default()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    for _ in 0..200 {
        let p = world.navmesh().sample_point(&mut rng).unwrap();
        assert!(world.navmesh().contains(p));
        assert!(
            world.clearance(p) >= 0.18 - 0.01,
            "{p}: clearance {}",
            world.clearance(p)
        );
    }
    // Eroded by 0.18 m: the L is 5.54 x 0.74 + 0.74 x 4.80 plus the corner square minus
    // a quarter disc (7.659 m²); the island above it is 4.39 x 4.39 (19.272 m²).
    let area = world.navmesh().area();
    let expected = 5.54 * 0.74
        + 0.74 * 4.80
        + (0.18f32 * 0.18) * (1.0 - std::f32::consts::FRAC_PI_4)
        + 4.39 * 4.39;
    assert!((area - expected).abs() < 0.05, "area {area} vs {expected}");
}

#[test]
fn larger_robots_still_get_a_navmesh() {
    // Apartment seed 27 with a 0.25 m robot once panicked inside the triangulator.
    let scene = generate(SceneFamily::Apartment, 27).unwrap();
    let config = WorldConfig {
        robot: RobotConfig {
            radius: 0.25,
            ..RobotConfig::default()
        },
        ..WorldConfig::default()
    };
    let world = World::new(scene, config).unwrap();
    assert!(world.navmesh().area() > 10.0);
}
