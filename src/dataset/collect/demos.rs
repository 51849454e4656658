//! One demonstration: an episode drawn (its start perhaps moved next to an obstacle) or a
//! given state (moved out of contact), the expert's plan and its replay.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use roamflow_world::{Episode, ExpertPlan, HybridAStar, Pose2, World, expert};

use super::config::{CollectConfig, StartState};

/// A demonstration that planned and replayed without collision.
pub(super) struct Demo {
    pub(super) episode: Episode,
    pub(super) plan: ExpertPlan,
    pub(super) poses: Vec<Pose2>,
}

/// One episode draw; `None` when sampling or planning failed or the replay collided.
pub(super) fn demonstrate(
    world: &World,
    planner: &HybridAStar,
    config: &CollectConfig,
    rng: &mut ChaCha8Rng,
) -> Option<Demo> {
    let mut episode = world.sample_episode(&config.episode, rng).ok()?;
    // Only draw when asked, so that the default keeps the datasets it always gave. A start
    // that cannot be moved (no room, or cut off from the goal) stays where it was.
    if config.recovery_starts > 0.0 && rng.random::<f32>() < config.recovery_starts {
        let goal = episode.goal.position();
        if let Some(start) = recovery_start(world, episode.start, rng)
            && let Some(geodesic) = world.geodesic_distance(start.position(), goal)
        {
            episode.start = start;
            episode.geodesic_distance = geodesic;
            episode.euclidean_distance = start.position().distance(goal);
        }
    }
    plan_and_replay(world, planner, episode)
}

/// The expert's plan for `episode` and its replay; `None` when planning fails or the
/// replay collides.
fn plan_and_replay(world: &World, planner: &HybridAStar, episode: Episode) -> Option<Demo> {
    let plan = planner.plan(world, episode.start, episode.goal).ok()?;
    let (poses, collisions) = expert::replay(world, episode.start, &plan.commands).ok()?;
    (collisions == 0 && poses.iter().all(Pose2::is_finite)).then_some(Demo {
        episode,
        plan,
        poses,
    })
}

/// Closest clearance beyond the robot's radius of a recovery start, and the farthest (m).
const RECOVERY_GAP: std::ops::Range<f32> = 0.01..0.25;

/// Largest angle between a recovery start's heading and the direction of the nearest
/// obstacle (radians, 75°).
const RECOVERY_HEADING: f32 = 1.309;

/// `start` moved along the distance field's gradient to `radius + gap` from the nearest
/// obstacle (`gap` uniform in 1–25 cm) and turned to face that obstacle, within 75°;
/// `None` when the moved pose does not fit.
pub fn recovery_start(world: &World, start: Pose2, rng: &mut impl Rng) -> Option<Pose2> {
    let radius = world.robot().radius;
    let p = start.position();
    let away = world.distance_field().gradient(p).try_normalize()?;
    let gap = rng.random_range(RECOVERY_GAP);
    let moved = p - away * (world.clearance(p) - radius - gap).max(0.0);
    let toward = (-away).to_angle();
    let yaw = toward + rng.random_range(-RECOVERY_HEADING..=RECOVERY_HEADING);
    let pose = Pose2::new(moved.x, moved.y, roamflow_world::wrap_angle(yaw));
    (pose.is_finite() && world.clearance(moved) >= radius + RECOVERY_GAP.start / 2.0)
        .then_some(pose)
}

/// The expert's demonstration from a given state; `None` when it cannot plan or its
/// replay collides.
pub(super) fn demonstrate_from(
    world: &World,
    planner: &HybridAStar,
    state: &StartState,
) -> Option<Demo> {
    let start = unstuck(world, state.start)?;
    let goal = state.goal;
    let geodesic = world.geodesic_distance(start.position(), goal.position())?;
    let episode = Episode {
        start,
        goal,
        geodesic_distance: geodesic,
        euclidean_distance: start.position().distance(goal.position()),
    };
    plan_and_replay(world, planner, episode)
}

/// `pose`, moved straight away from the nearest obstacle to 2 cm beyond the robot's
/// radius when it is nearer (a robot pinned against a wall touches it, and the
/// planner does not start in contact); the heading is kept. `None` when it does not fit.
pub fn unstuck(world: &World, pose: Pose2) -> Option<Pose2> {
    let radius = world.robot().radius;
    let p = pose.position();
    let clearance = world.clearance(p);
    if clearance >= radius + UNSTUCK_GAP {
        return Some(pose);
    }
    let away = world.distance_field().gradient(p).try_normalize()?;
    let moved = p + away * (radius + UNSTUCK_GAP - clearance);
    (world.clearance(moved) >= radius + UNSTUCK_GAP / 2.0)
        .then(|| Pose2::new(moved.x, moved.y, pose.yaw))
}

/// How far beyond the robot's radius [`unstuck`] moves a pose (m).
const UNSTUCK_GAP: f32 = 0.02;
