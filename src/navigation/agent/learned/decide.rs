//! One decision of the learned agent: the Stop rule, the image to steer to, the candidates
//! and the one to follow, or a look around.

use std::time::Instant;

use roamflow_world::{Pose2, RgbdFrame, Vec2, World};

use super::config::{GoalPoseTruth, Selection};
use super::localize::Localize;
use super::propose::ProposalRequest;
use super::state::{LearnedAgent, Plan, Target};
use crate::actions::to_world_frame;
use crate::error::{Error, Result};
use crate::navigation::agent::stop::{LOOK_AROUND_EVERY_STEPS, StopRule};
use crate::navigation::agent::{Snapshot, Task, Truth};
use crate::policy::Observation;
use crate::stage1::metrics::{RobotFrameClearance, path_clearance};

#[allow(private_bounds)]
impl<'p, L: Localize> LearnedAgent<'p, L> {
    pub(super) fn decide(
        &mut self,
        task: &Task<'_>,
        frame: &RgbdFrame,
        step: usize,
        odometry: Pose2,
        target: Target,
        truth: Option<&Truth<'_>>,
    ) -> Result<Decision> {
        let c = &self.config;
        let s = &c.stop;
        let policy = self.policy;
        let started = Instant::now();
        // A decision's time runs to its outcome: the selection (and its extra network call
        // or obstacle memory) counts where a plan is followed.
        let elapsed_ms = || started.elapsed().as_secs_f64() * 1e3;
        let observation = Observation::from(frame);
        // While heading for a node, the every-decision rule first compares the frame with
        // the goal image; a goal recognised near enough becomes the policy's target.
        let goal_estimate = match (target, s.rule) {
            (Target::Node { .. }, StopRule::EveryDecision) => {
                Some(policy.distances(&[observation], &[task.goal_rgb])?[0])
            }
            _ => None,
        };
        let state = self.state.as_mut().expect("begun");
        let near = goal_estimate.is_some_and(|d| d < s.stop_distance);
        if near && state.stop_streak + 1 >= s.confirmations {
            state.log.inference_ms.push(elapsed_ms());
            if let Some(d) = goal_estimate {
                state.log.goal_estimates.push((step, d));
            }
            return Ok(Decision::Stop);
        }
        let to_goal = matches!(target, Target::Goal)
            || (s.approach_distance > 0.0
                && goal_estimate.is_some_and(|d| d < s.approach_distance));
        // The image steered to, and the graph node it was recorded at (none: the goal).
        let (image, image_node) = match target {
            Target::Node { i, .. } if !to_goal => {
                let subgoal = state.subgoal.as_ref().expect("localized");
                let from_robot = match i {
                    0 => self.localization.way_in_view(
                        policy,
                        task.graph,
                        subgoal.path[0],
                        frame,
                        truth,
                    )?,
                    _ => 0,
                };
                let k = task.graph.subgoal_view(&subgoal.path, i, from_robot)?;
                (task.graph.image(subgoal.path[i], k)?, Some(subgoal.path[i]))
            }
            _ => (task.goal_rgb, None),
        };
        let action = match &mut self.proposer {
            Some(proposer) => proposer.propose(
                policy,
                ProposalRequest {
                    observation,
                    goal: image,
                    candidates: c.candidates,
                    step,
                },
                &mut state.rng,
            )?,
            None => policy.act(&observation, image, c.candidates, &mut state.rng)?,
        };
        let goal_distance = if to_goal {
            action.distance
        } else {
            goal_estimate.unwrap_or(f32::INFINITY)
        };
        if goal_distance.is_finite() {
            state.log.goal_estimates.push((step, goal_distance));
        }
        if goal_distance < s.stop_distance {
            state.stop_streak += 1;
            if state.stop_streak >= s.confirmations {
                state.log.inference_ms.push(elapsed_ms());
                return Ok(Decision::Stop);
            }
        } else {
            state.stop_streak = 0;
        }
        let rested = state
            .last_look_around
            .is_none_or(|last| step >= last + LOOK_AROUND_EVERY_STEPS);
        let at_goal_node = matches!(target, Target::Goal) && s.look_around_at_goal_node;
        let near_goal_node = matches!(target, Target::Node { hops, .. }
            if s.look_around_within_hops.is_some_and(|n| hops <= n));
        if rested && (goal_distance < s.look_around_distance || at_goal_node || near_goal_node) {
            state.log.inference_ms.push(elapsed_ms());
            return Ok(Decision::LookAround);
        }
        let chosen = match c.selection {
            Selection::Evaluator => action.chosen,
            Selection::Random => {
                roamflow_evaluator::select_random(&action.scores, &mut state.rng)
                    .map_err(|e| Error::Input {
                        what: "random selection",
                        reason: e.to_string(),
                    })?
                    .index
            }
            Selection::OracleProgress => {
                let truth = needs_truth(truth, c.selection)?;
                oracle_progress_choice(
                    &action.candidates,
                    truth.world,
                    truth.pose,
                    truth.goal,
                    task.robot.radius,
                )
            }
            Selection::GoalPose => {
                let pose = policy.goal_poses(&[observation], &[image])?[0];
                let spacing = policy.policy().config.actions.spacing_m;
                goal_pose_choice(
                    &action.candidates,
                    &action.scores,
                    pose,
                    action.distance * spacing,
                    c.goal_pose_miss_weight,
                )
            }
            Selection::OracleGoalPose => {
                let truth = needs_truth(truth, c.selection)?;
                let at = match image_node {
                    Some(node) => truth
                        .graph
                        .poses
                        .get(node)
                        .ok_or_else(|| {
                            Error::config("graph", format!("node {node} has no recording pose"))
                        })?
                        .position(),
                    None => truth.goal.position(),
                };
                let local = truth.pose.to_local(at);
                let spacing = policy.policy().config.actions.spacing_m;
                // The head's encoding: [x / R, y / R, cos, sin]; only the bearing is read.
                let (pose, range) = match c.oracle_goal_pose_truth {
                    GoalPoseTruth::Position => {
                        ([local.x, local.y, 1.0, 0.0], local.x.hypot(local.y))
                    }
                    GoalPoseTruth::Bearing => {
                        ([local.x, local.y, 1.0, 0.0], action.distance * spacing)
                    }
                    GoalPoseTruth::Range => (
                        policy.goal_poses(&[observation], &[image])?[0],
                        local.x.hypot(local.y),
                    ),
                };
                goal_pose_choice(
                    &action.candidates,
                    &action.scores,
                    pose,
                    range,
                    c.goal_pose_miss_weight,
                )
            }
            Selection::Consensus => {
                let horizon = action.candidates.first().map_or(0, Vec::len);
                let flat: Vec<f32> = action
                    .candidates
                    .iter()
                    .flatten()
                    .flatten()
                    .copied()
                    .collect();
                let config = &policy.policy().config;
                let eligible = match c.consensus_clearance_m {
                    Some(least) => {
                        let [h, w] = config.image_size();
                        let seen = config.depth_scan.obstacle_points(observation.depth, h, w)?;
                        let memory = &mut state.obstacle_memory;
                        memory.push_back((odometry, seen));
                        while memory.len() > c.consensus_memory.saturating_add(1) {
                            memory.pop_front();
                        }
                        let obstacles = remembered_obstacles(memory, odometry);
                        Some(depth_frame_clear(&action.candidates, &obstacles, least))
                    }
                    None => None,
                };
                roamflow_evaluator::select_consensus(
                    &action.scores,
                    &flat,
                    horizon,
                    c.consensus_keep,
                    eligible.as_deref(),
                )
                .map_err(|e| Error::Input {
                    what: "consensus selection",
                    reason: e.to_string(),
                })?
                .index
            }
        };
        state.log.inference_ms.push(elapsed_ms());
        let plan = Plan {
            waypoints: action.candidates[chosen].clone(),
            headings: action.headings.as_ref().map(|h| h[chosen].clone()),
        };
        state.log.plans.push(Snapshot {
            step,
            candidates: action.candidates,
            chosen,
        });
        Ok(Decision::Follow(plan))
    }
}

/// The truth a privileged selection reads, or a clear error where the agent gets none.
fn needs_truth<'t, 'a>(
    truth: Option<&'t Truth<'a>>,
    selection: Selection,
) -> Result<&'t Truth<'a>> {
    truth.ok_or_else(|| {
        Error::config(
            "selection",
            format!(
                "{} selection needs the truth: run it as roamflow, roamflow-oracle or \
                 roamflow-shadow",
                selection.name()
            ),
        )
    })
}

/// [`Selection::GoalPose`]: the candidate of the best `score - weight * miss`, where `miss`
/// is how near its waypoints pass the target's estimated position, `distance_m` along the
/// bearing of the goal pose head's `pose` (`[x / R, y / R, cos, sin]`, robot frame); the
/// evaluator's best where the head gives no bearing. Ties go to the first.
fn goal_pose_choice(
    candidates: &[Vec<[f32; 2]>],
    scores: &[f32],
    pose: [f32; 4],
    distance_m: f32,
    weight: f32,
) -> usize {
    let norm = pose[0].hypot(pose[1]);
    let target = (norm > 1e-6 && distance_m.is_finite())
        .then(|| [pose[0] / norm * distance_m, pose[1] / norm * distance_m]);
    let miss = |c: &[[f32; 2]]| match target {
        Some(t) => c
            .iter()
            .map(|w| (w[0] - t[0]).hypot(w[1] - t[1]))
            .fold(f32::INFINITY, f32::min),
        None => 0.0,
    };
    let mut best = (0, f32::NEG_INFINITY);
    for (k, (c, &score)) in candidates.iter().zip(scores).enumerate() {
        let value = score - weight * miss(c);
        if value > best.1 {
            best = (k, value);
        }
    }
    best.0
}

/// With [`LearnedConfig::consensus_clearance_m`](super::LearnedConfig::consensus_clearance_m):
/// which candidates keep `least` metres from the nearest obstacle point the depth frame
/// shows (`obstacles`, robot frame) all along their polyline, or, where the robot is
/// already nearer than that, come no nearer than it is. Space the frame does not show
/// counts as free.
fn depth_frame_clear(
    candidates: &[Vec<[f32; 2]>],
    obstacles: &[[f32; 2]],
    least: f32,
) -> Vec<bool> {
    let field = |p: [f32; 2]| {
        obstacles
            .iter()
            .map(|o| (o[0] - p[0]).hypot(o[1] - p[1]))
            .fold(f32::INFINITY, f32::min)
    };
    let needed = least.min(field([0.0, 0.0]));
    candidates
        .iter()
        .map(|c| path_clearance(&field, c, CLEARANCE_STEP_M) >= needed)
        .collect()
}

/// The obstacle points of `memory` (each in the robot frame of the odometry pose it was
/// seen from) in the robot frame of `now`.
fn remembered_obstacles(
    memory: &std::collections::VecDeque<(Pose2, Vec<[f32; 2]>)>,
    now: Pose2,
) -> Vec<[f32; 2]> {
    memory
        .iter()
        .flat_map(|(seen_from, points)| {
            points.iter().map(move |&p| {
                let world = to_world_frame(*seen_from, p);
                let local = now.to_local(Vec2::new(world[0], world[1]));
                [local.x, local.y]
            })
        })
        .collect()
}

/// Spacing of the clearance samples along a candidate's polyline (the oracle's and the
/// depth frame's), metres.
const CLEARANCE_STEP_M: f32 = 0.05;

/// [`Selection::OracleProgress`]: of `candidates` (in the frame of the robot at `pose`), the
/// one ending nearest `goal` by geodesic distance among those that keep `radius` clear of
/// obstacles all along (a privileged diagnostic); if none does, the one with the most
/// clearance.
fn oracle_progress_choice(
    candidates: &[Vec<[f32; 2]>],
    world: &World,
    pose: Pose2,
    goal: Pose2,
    radius: f32,
) -> usize {
    let clearance = RobotFrameClearance {
        field: world.distance_field(),
        pose,
    };
    let goal = goal.position();
    // (clear, minus the geodesic distance or the least clearance): larger is better.
    let score = |waypoints: &[[f32; 2]]| -> (bool, f32) {
        let least = path_clearance(&clearance, waypoints, CLEARANCE_STEP_M);
        let end = to_world_frame(pose, *waypoints.last().unwrap_or(&[0.0, 0.0]));
        match world.geodesic_distance(Vec2::new(end[0], end[1]), goal) {
            Some(d) if least >= radius => (true, -d),
            _ => (false, least),
        }
    };
    candidates
        .iter()
        .map(|c| score(c))
        .enumerate()
        .max_by(|(_, a), (_, b)| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)))
        .map_or(0, |(k, _)| k)
}

pub(super) enum Decision {
    Stop,
    /// Turn once in place looking for the goal image; stop facing it if near enough.
    LookAround,
    Follow(Plan),
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use roamflow_world::{
        EpisodeConfig, ExpertConfig, HybridAStar, SceneFamily, WorldConfig, generate,
    };

    use super::*;
    use crate::actions::to_robot_frame;

    #[test]
    fn depth_frame_clearance_keeps_the_plans_away_from_what_the_frame_shows() {
        let line = |dx: f32, dy: f32| (1..=4).map(|k| [dx * k as f32, dy * k as f32]).collect();
        // Ahead, left and right; an obstacle 0.8 m ahead, 0.1 m to the left.
        let candidates: Vec<Vec<[f32; 2]>> =
            vec![line(0.25, 0.0), line(0.0, 0.25), line(0.0, -0.25)];
        let wall = [[0.8, 0.1]];
        assert_eq!(
            depth_frame_clear(&candidates, &wall, 0.25),
            vec![false, true, true]
        );
        // Nothing in view: all clear. Already 0.15 m from an obstacle on the right: the
        // plans that come no nearer pass, the one toward it does not.
        assert_eq!(depth_frame_clear(&candidates, &[], 0.25), vec![true; 3]);
        let beside = [[0.0, -0.15]];
        assert_eq!(
            depth_frame_clear(&candidates, &beside, 0.25),
            vec![true, true, false]
        );
    }

    #[test]
    fn remembered_obstacles_move_with_the_robot() {
        // Seen 1 m ahead from the start; the robot has driven 0.5 m and turned left: the
        // point is now 0.5 m to its right. A point seen from there stays where it is.
        let memory = std::collections::VecDeque::from(vec![
            (Pose2::new(0.0, 0.0, 0.0), vec![[1.0, 0.0]]),
            (
                Pose2::new(0.5, 0.0, std::f32::consts::FRAC_PI_2),
                vec![[0.3, 0.0]],
            ),
        ]);
        let now = Pose2::new(0.5, 0.0, std::f32::consts::FRAC_PI_2);
        let points = remembered_obstacles(&memory, now);
        assert_eq!(points.len(), 2);
        assert!(
            points[0][0].abs() < 1e-5 && (points[0][1] + 0.5).abs() < 1e-5,
            "{points:?}"
        );
        assert!((points[1][0] - 0.3).abs() < 1e-5 && points[1][1].abs() < 1e-5);
    }

    #[test]
    fn goal_pose_selection_trades_the_score_against_the_miss() {
        let line = |dx: f32, dy: f32| (1..=4).map(|k| [dx * k as f32, dy * k as f32]).collect();
        // Left, right and straight: the target 1 m to the left.
        let candidates: Vec<Vec<[f32; 2]>> =
            vec![line(0.0, 0.25), line(0.0, -0.25), line(0.25, 0.0)];
        let left = [0.0, 0.2, 1.0, 0.0];
        // Misses 0, 2 and 1.03 m: at weight 2 the left plan wins by up to 2 points.
        assert_eq!(
            goal_pose_choice(&candidates, &[0.0, 1.0, 1.5], left, 1.0, 2.0),
            0
        );
        assert_eq!(
            goal_pose_choice(&candidates, &[-3.0, 1.0, 1.5], left, 1.0, 2.0),
            2
        );
        // Weight 0, or no bearing: the evaluator's best.
        assert_eq!(
            goal_pose_choice(&candidates, &[0.0, 1.0, 1.5], left, 1.0, 0.0),
            2
        );
        let none = [0.0, 0.0, 1.0, 0.0];
        assert_eq!(
            goal_pose_choice(&candidates, &[0.0, 1.0, 1.5], none, 1.0, 2.0),
            2
        );
    }

    #[test]
    fn oracle_progress_takes_the_clear_candidate_that_ends_nearest_the_goal() {
        let world = World::new(
            generate(SceneFamily::Apartment, 3).unwrap(),
            WorldConfig::default(),
        )
        .unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let e = world
            .sample_episode(&EpisodeConfig::default(), &mut rng)
            .unwrap();
        let radius = world.robot().radius;
        let plan = HybridAStar::new(ExpertConfig::default())
            .unwrap()
            .plan(&world, e.start, e.goal)
            .unwrap();
        // The expert's next 8 strides of 5 control steps.
        let ahead: Vec<[f32; 2]> = (1..=8)
            .map(|k| to_robot_frame(e.start, plan.poses[(5 * k).min(plan.poses.len() - 1)]))
            .collect();
        let stay = vec![[0.0f32, 0.0]; 8];
        // Straight into the nearest obstacle, 2 m.
        let p = e.start.position();
        let toward = -world.distance_field().gradient(p).normalize();
        let wall = Pose2::new(p.x + 2.0 * toward.x, p.y + 2.0 * toward.y, 0.0);
        let into_wall = vec![to_robot_frame(e.start, wall); 8];
        let choose =
            |c: &[Vec<[f32; 2]>]| oracle_progress_choice(c, &world, e.start, e.goal, radius);
        assert_eq!(choose(&[stay.clone(), ahead.clone()]), 1);
        assert_eq!(choose(&[ahead.clone(), stay.clone()]), 0);
        // Clear beats nearer: the wall is not the way either, but it is excluded first.
        assert_eq!(choose(&[into_wall.clone(), stay.clone()]), 1);
        assert_eq!(choose(&[into_wall, ahead]), 1);
    }
}
