//! The [`HybridAStar`] expert and [`HybridAStar::plan`]: checks on the query, then one
//! search attempt per safety margin (the fallbacks on a finer lattice), each smoothed
//! and certified; and the [`ExpertPlan`] it returns.

use serde::{Deserialize, Serialize};

use super::certify::certify;
use super::checker::Checker;
use super::config::ExpertConfig;
use super::heuristic::Heuristic;
use super::lattice::Lattice;
use crate::collision::CONTACT_TOLERANCE;
use crate::error::{Result, WorldError};
use crate::math::{Pose2, Vec2};
use crate::world::World;

/// An expert demonstration: 10 Hz commands and the poses they drive the robot through.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExpertPlan {
    /// Poses at 10 Hz, starting with the start pose: `poses[k + 1]` is
    /// [`RobotConfig::integrate`](crate::robot::RobotConfig::integrate) of `poses[k]` under
    /// `commands[k]` over one step.
    pub poses: Vec<Pose2>,
    /// One `(v, ω)` command per control step, within the robot's limits.
    pub commands: Vec<(f32, f32)>,
    /// Metres travelled.
    pub length: f32,
    /// States the search expanded.
    pub expansions: usize,
}

impl ExpertPlan {
    /// The last pose.
    pub fn final_pose(&self) -> Pose2 {
        self.poses.last().copied().unwrap_or_default()
    }

    /// Duration in seconds for a control period of `dt` seconds.
    pub fn duration(&self, dt: f32) -> f32 {
        self.commands.len() as f32 * dt
    }
}

/// The Hybrid A* expert (see the [module](super) docs).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HybridAStar {
    pub(super) config: ExpertConfig,
}

impl HybridAStar {
    /// An expert with validated settings.
    pub fn new(config: ExpertConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The settings.
    pub fn config(&self) -> &ExpertConfig {
        &self.config
    }
    /// Plans from `start` to `goal` (position and heading) in `world`.
    ///
    /// Errors: a non-finite pose ([`WorldError::NonFinite`]); a robot that cannot turn in
    /// place or move forward ([`WorldError::InvalidConfig`]); a start or goal in
    /// collision, a goal disconnected from the start, or an exhausted search budget
    /// ([`WorldError::Unreachable`], with the reason).
    pub fn plan(&self, world: &World, start: Pose2, goal: Pose2) -> Result<ExpertPlan> {
        start.check_finite()?;
        goal.check_finite()?;
        let robot = *world.robot();
        if robot.v_min > 0.0 || robot.v_max <= 0.0 || robot.omega_max <= 0.0 {
            return Err(WorldError::InvalidConfig {
                field: "robot",
                reason: format!(
                    "the expert needs v_min <= 0 < v_max and omega_max > 0, got v in [{}, {}], omega_max {}",
                    robot.v_min, robot.v_max, robot.omega_max
                ),
            });
        }
        let unreachable = |reason: String| WorldError::Unreachable {
            from_x: start.x,
            from_y: start.y,
            to_x: goal.x,
            to_y: goal.y,
            reason,
        };
        for (what, pose) in [("start", start), ("goal", goal)] {
            if !world.scene().bounds.contains(pose.position()) {
                return Err(unreachable(format!(
                    "the {what} is outside the scene bounds"
                )));
            }
            let c = world.clearance(pose.position());
            if c < robot.radius - CONTACT_TOLERANCE {
                return Err(unreachable(format!(
                    "the {what} is in collision (clearance {c:.3} m < radius {} m)",
                    robot.radius
                )));
            }
        }
        let config = &self.config;
        let field = world.distance_field();
        let bounds = world.scene().bounds;
        let mut margins = vec![config.safety_margin];
        margins.extend(
            config
                .fallback_margins
                .iter()
                .copied()
                .filter(|&m| m < config.safety_margin),
        );
        let mut failures = Vec::new();
        for (attempt, &margin) in margins.iter().enumerate() {
            let threshold = robot.radius + margin;
            let relax = |p: Vec2| {
                let c = field.distance(p);
                (c < threshold).then_some((p, c - 1e-3))
            };
            let checker = Checker {
                field,
                robot,
                threshold,
                relax: [relax(start.position()), relax(goal.position())],
                spacing: margin,
            };
            let lattice = if attempt == 0 {
                Lattice {
                    xy_resolution: config.xy_resolution,
                    yaw_bins: config.yaw_bins,
                    heuristic_cell: config.heuristic_cell,
                    leniency: config.heuristic_leniency,
                    max_expansions: config.max_expansions,
                }
            } else {
                // Finer, and a heuristic grid that opens every cell that can hold a valid
                // pose (a cell's centre is within cell/√2 of all its points, and the
                // field is within a few millimetres of the exact, 1-Lipschitz clearance).
                Lattice {
                    xy_resolution: config.fallback_xy_resolution,
                    yaw_bins: config.fallback_yaw_bins,
                    heuristic_cell: config.fallback_heuristic_cell,
                    leniency: config.fallback_heuristic_cell,
                    max_expansions: config.fallback_max_expansions,
                }
            };
            let heuristic = Heuristic::build(
                &checker,
                bounds,
                lattice.heuristic_cell,
                lattice.leniency,
                start.position(),
                goal.position(),
            );
            if !heuristic.at(start.position()).is_finite() {
                failures.push(format!(
                    "margin {margin} m: no path on the {} m clearance grid",
                    lattice.heuristic_cell
                ));
                continue;
            }
            let raw = match self.search(&checker, &heuristic, &lattice, bounds, start, goal) {
                Ok(raw) => raw,
                Err(reason) => {
                    failures.push(format!("margin {margin} m: {reason}"));
                    continue;
                }
            };
            let mut candidates = Vec::with_capacity(2);
            if let Some(smoothed) = config
                .smooth
                .then(|| self.smooth(&checker, &raw, start, goal))
                .flatten()
                .filter(|c| self.cost(&robot, c) <= self.cost(&robot, &raw.commands))
            {
                candidates.push(smoothed);
            }
            candidates.push(raw.commands);
            for commands in candidates {
                // Certify on the real robot: exact sweeps, no contact, exact replay.
                if let Some(poses) = certify(world, start, &commands) {
                    let length = commands.iter().map(|&(v, _)| v.abs() * robot.dt).sum();
                    return Ok(ExpertPlan {
                        poses,
                        commands,
                        length,
                        expansions: raw.expansions,
                    });
                }
            }
            failures.push(format!(
                "margin {margin} m: the plan failed certification by World::step"
            ));
        }
        Err(unreachable(format!(
            "{}; {}",
            navmesh_reason(world, start, goal),
            failures.join("; ")
        )))
    }
}

/// Why the navmesh thinks the goal is (un)reachable, for error messages.
fn navmesh_reason(world: &World, start: Pose2, goal: Pose2) -> String {
    let navmesh = world.navmesh();
    let (a, b) = (start.position(), goal.position());
    if !navmesh.contains(a) || !navmesh.contains(b) {
        "start or goal off the navmesh".into()
    } else if world.geodesic_distance(a, b).is_none() {
        "disconnected per navmesh".into()
    } else {
        "connected per navmesh".into()
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{apartment, check_plan, l_corridor, scene, two_rooms};
    use super::super::replay;
    use super::*;
    use crate::navmesh::EpisodeConfig;
    use crate::world::WorldConfig;
    use rand::SeedableRng;

    #[test]
    fn plans_through_the_l_corridor() {
        let world = l_corridor();
        let expert = HybridAStar::default();
        let start = Pose2::new(0.6, 0.6, std::f32::consts::PI);
        let goal = Pose2::new(5.4, 5.4, 0.0);
        let plan = check_plan(&world, &expert, start, goal);
        let geodesic = world
            .geodesic_distance(start.position(), goal.position())
            .unwrap();
        assert!(
            plan.length >= geodesic - 0.05,
            "{} < {geodesic}",
            plan.length
        );
        assert!(
            plan.length <= geodesic * 1.15 + 0.2,
            "{} vs {geodesic}",
            plan.length
        );
        // The raw search alone is valid too.
        let raw = HybridAStar::new(ExpertConfig {
            smooth: false,
            ..ExpertConfig::default()
        })
        .unwrap();
        let raw_plan = check_plan(&world, &raw, start, goal);
        assert!(plan.length <= raw_plan.length + 1e-3);
    }

    #[test]
    fn plans_through_a_doorway_between_two_rooms() {
        let world = two_rooms();
        let expert = HybridAStar::default();
        for (start, goal) in [
            (Pose2::new(0.8, 0.8, 0.0), Pose2::new(7.2, 3.5, 1.5)),
            (Pose2::new(3.0, 3.2, -2.0), Pose2::new(5.0, 2.2, 3.0)),
            (Pose2::new(7.4, 0.5, 1.0), Pose2::new(0.5, 2.0, -1.0)),
        ] {
            let plan = check_plan(&world, &expert, start, goal);
            // The path goes through the doorway.
            assert!(
                plan.poses
                    .iter()
                    .any(|p| (p.x - 4.0).abs() < 0.1 && p.y > 0.95 && p.y < 1.85)
            );
        }
    }

    #[test]
    fn squeezes_through_a_door_narrower_than_the_margin() {
        // A 0.42 m doorway: its centre keeps 0.21 m, under radius + margin (0.23 m), so
        // only a fallback margin gets through.
        let walls = vec![
            ((0.0, 0.0), (6.0, 0.0)),
            ((6.0, 0.0), (6.0, 3.0)),
            ((6.0, 3.0), (0.0, 3.0)),
            ((0.0, 3.0), (0.0, 0.0)),
            ((3.0, 0.0), (3.0, 1.0)),
            ((3.0, 1.52), (3.0, 3.0)),
        ];
        let world = World::new(
            scene("narrow door", (6.0, 3.0), walls, vec![]),
            WorldConfig::default(),
        )
        .unwrap();
        let (start, goal) = (Pose2::new(1.0, 2.0, 0.0), Pose2::new(5.0, 0.8, 0.0));
        let plan = check_plan(&world, &HybridAStar::default(), start, goal);
        assert!(plan.poses.iter().any(|p| (p.x - 3.0).abs() < 0.05));
        let strict = HybridAStar::new(ExpertConfig {
            fallback_margins: vec![],
            ..ExpertConfig::default()
        })
        .unwrap();
        let err = strict.plan(&world, start, goal).unwrap_err();
        assert!(err.to_string().contains("connected per navmesh"), "{err}");
    }

    #[test]
    fn unreachable_goals_are_errors() {
        let world = l_corridor();
        let expert = HybridAStar::default();
        // Inside the closed-off square above the L.
        let err = expert
            .plan(&world, Pose2::new(0.6, 0.6, 0.0), Pose2::new(2.0, 3.0, 0.0))
            .unwrap_err();
        match err {
            WorldError::Unreachable { reason, .. } => {
                assert!(reason.contains("disconnected per navmesh"), "{reason}")
            }
            other => panic!("expected Unreachable, got {other}"),
        }
        // Inside a wall.
        assert!(matches!(
            expert.plan(&world, Pose2::new(0.6, 0.6, 0.0), Pose2::new(3.0, 1.2, 0.0)),
            Err(WorldError::Unreachable { .. })
        ));
        // Outside the scene (beyond the boundary walls, where there is free space).
        assert!(matches!(
            expert.plan(
                &world,
                Pose2::new(-1.0, 0.6, 0.0),
                Pose2::new(0.6, 0.6, 0.0)
            ),
            Err(WorldError::Unreachable { .. })
        ));
        // A tiny budget runs out.
        let starved = HybridAStar::new(ExpertConfig {
            max_expansions: 5,
            fallback_margins: vec![],
            shot_interval: 0,
            ..ExpertConfig::default()
        })
        .unwrap();
        let err = starved
            .plan(&world, Pose2::new(0.6, 0.6, 0.0), Pose2::new(5.4, 5.4, 0.0))
            .unwrap_err();
        assert!(err.to_string().contains("budget"), "{err}");
    }

    #[test]
    fn non_finite_input_and_bad_config_are_errors() {
        let world = l_corridor();
        let expert = HybridAStar::default();
        let good = Pose2::new(0.6, 0.6, 0.0);
        assert!(matches!(
            expert.plan(&world, Pose2::new(f32::NAN, 0.6, 0.0), good),
            Err(WorldError::NonFinite { .. })
        ));
        assert!(matches!(
            expert.plan(&world, good, Pose2::new(1.0, 0.6, f32::INFINITY)),
            Err(WorldError::NonFinite { .. })
        ));
        for config in [
            ExpertConfig {
                yaw_bins: 0,
                ..ExpertConfig::default()
            },
            ExpertConfig {
                safety_margin: 0.0,
                ..ExpertConfig::default()
            },
            ExpertConfig {
                forward_omegas: vec![2.0],
                ..ExpertConfig::default()
            },
            ExpertConfig {
                heuristic_weight: f32::NAN,
                ..ExpertConfig::default()
            },
        ] {
            assert!(matches!(
                HybridAStar::new(config),
                Err(WorldError::InvalidConfig { .. })
            ));
        }
        assert!(replay(&world, Pose2::new(f32::NAN, 0.0, 0.0), &[]).is_err());
    }

    #[test]
    fn trivial_and_tight_episodes() {
        let world = two_rooms();
        let expert = HybridAStar::default();
        // Already there: at most a turn in place.
        let p = Pose2::new(1.0, 1.0, 0.0);
        let plan = check_plan(&world, &expert, p, Pose2::new(1.0, 1.0, 2.0));
        assert!(plan.length < 1e-6);
        assert!(check_plan(&world, &expert, p, p).commands.is_empty());
        // Start and goal closer to a wall than radius + margin (but free).
        let tight_start = Pose2::new(0.05 + 0.19, 2.0, 0.0);
        let tight_goal = Pose2::new(7.95 - 0.19, 0.7, 0.0);
        check_plan(&world, &expert, tight_start, tight_goal);
    }

    #[test]
    fn sampled_episodes_in_a_flat_are_valid() {
        let world = apartment();
        let expert = HybridAStar::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let config = EpisodeConfig {
            min_geodesic: 3.0,
            max_geodesic: 14.0,
            ..EpisodeConfig::default()
        };
        let mut times = Vec::new();
        for _ in 0..30 {
            let ep = world.sample_episode(&config, &mut rng).unwrap();
            let t0 = std::time::Instant::now();
            let plan = check_plan(&world, &expert, ep.start, ep.goal);
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            assert!(plan.length >= ep.geodesic_distance - 0.05);
        }
        times.sort_by(f64::total_cmp);
        eprintln!(
            "flat: median {:.1} ms, max {:.1} ms over {} episodes",
            times[times.len() / 2],
            times[times.len() - 1],
            times.len()
        );
    }

    #[test]
    fn procedural_scenes_give_valid_plans() {
        use crate::procgen::{SceneFamily, generate};
        let expert = HybridAStar::default();
        for (family, seed, episodes) in [
            (SceneFamily::Apartment, 0, 6),
            (SceneFamily::Apartment, 1, 6),
            (SceneFamily::Apartment, 2, 6),
            (SceneFamily::Office, 0, 3),
        ] {
            let world =
                World::new(generate(family, seed).unwrap(), WorldConfig::default()).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 40);
            for _ in 0..episodes {
                let ep = world
                    .sample_episode(&EpisodeConfig::default(), &mut rng)
                    .unwrap();
                check_plan(&world, &expert, ep.start, ep.goal);
            }
        }
    }

    #[test]
    fn random_queries_give_certified_plans_or_errors() {
        use rand::Rng;
        let world = two_rooms();
        let expert = HybridAStar::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut planned = 0;
        for _ in 0..150 {
            let mut pose = || {
                Pose2::new(
                    rng.random_range(-0.2..8.2),
                    rng.random_range(-0.2..4.2),
                    rng.random_range(-4.0..4.0),
                )
            };
            let (start, goal) = (pose(), pose());
            let free = |p: Pose2| world.clearance(p.position()) >= world.robot().radius;
            match expert.plan(&world, start, goal) {
                Ok(_) if free(start) => {
                    check_plan(&world, &expert, start, goal);
                    planned += 1;
                }
                Ok(plan) => panic!("planned from a start in contact: {:?}", plan.poses[0]),
                Err(WorldError::Unreachable { .. }) => {
                    // Only when an end is blocked or the pair is disconnected.
                    assert!(
                        !free(start)
                            || !free(goal)
                            || world
                                .geodesic_distance(start.position(), goal.position())
                                .is_none(),
                        "{start:?} -> {goal:?}"
                    );
                }
                Err(e) => panic!("{e}"),
            }
        }
        assert!(planned > 20, "{planned}");
    }
}
