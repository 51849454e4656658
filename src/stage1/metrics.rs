//! Offline metrics of a policy on held-out demonstrations (no closed loop).
//!
//! For each sample the policy proposes `N` candidates and chooses one. Reported:
//! - the average displacement error (ADE, mean waypoint distance to the expert's, metres)
//!   of the chosen candidate and of the best of the `N` (an oracle choice), and the final
//!   displacement error of the chosen one;
//! - the evaluator's ranking quality: Spearman's correlation between its scores and the
//!   target scores of the same candidates (the paper's Eq. 5), averaged over samples;
//! - the share of chosen trajectories whose path (the polyline from the robot through the
//!   waypoints, checked every 5 cm) comes closer than the robot radius to an obstacle;
//! - the distance head's mean absolute error in strides;
//! - whether the policy uses its goal: the first candidate's ADE when every sample gets
//!   the goal image of a sample of another trajectory (the first one from half a batch
//!   away on; equal to the normal first-candidate ADE for a policy that ignores the goal),
//!   over all samples and over those whose goal lies within the action horizon (the
//!   subgoals a graph hands out, where the goal must steer);
//! - with a goal pose head, its bearing and heading errors (and the bearing error of the
//!   guess "straight ahead").

use rand::Rng;
use roamflow_evaluator::{ClearanceField, TargetConfig, select_consensus, spearman, target_scores};
use roamflow_world::{DistanceField, Pose2, wrap_angle};
use serde::{Deserialize, Serialize};

use super::samples::{Sample, batch_images};
use crate::actions::to_world_frame;
use crate::dataset::Dataset;
use crate::error::Result;
use crate::policy::RoamFlowPolicy;

/// The offline metrics of one evaluation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct OfflineMetrics {
    /// Samples evaluated.
    pub samples: usize,
    /// Candidates per sample.
    pub candidates: usize,
    /// ADE of the chosen candidate, metres.
    pub chosen_ade_m: f64,
    /// FDE of the chosen candidate, metres.
    pub chosen_fde_m: f64,
    /// ADE of the best candidate (oracle), metres.
    pub best_ade_m: f64,
    /// ADE of a uniformly random candidate (the first drawn), metres.
    pub random_ade_m: f64,
    /// Mean Spearman correlation of the evaluator's scores with the target scores.
    #[serde(deserialize_with = "nan_if_null")]
    pub spearman: f64,
    /// Share of chosen trajectories closer than the robot radius to an obstacle.
    pub chosen_close_share: f64,
    /// The same share for the first candidate (no selection), for comparison.
    pub random_close_share: f64,
    /// Mean absolute error of the distance head, strides.
    pub distance_mae: f64,
    /// ADE of the first candidate with the goal image of another trajectory's sample (the
    /// first from half a batch away on), metres; NaN where no batch holds two trajectories.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub shuffled_goal_ade_m: f64,
    /// Mean distance-head estimate with the true goals, strides.
    #[serde(default)]
    pub distance_mean: f64,
    /// First-candidate ADE with the sample's own goal, over the samples whose goal lies
    /// within the action horizon (at most `T` strides ahead along the demonstration,
    /// [`Sample::strides_ahead`]) and that have a
    /// sample of another trajectory in their batch, metres.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub near_goal_ade_m: f64,
    /// The same samples with the goal of another trajectory: a policy that uses its goal
    /// does worse here than in [`OfflineMetrics::near_goal_ade_m`].
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub near_shuffled_goal_ade_m: f64,
    /// Samples of the two near-goal figures.
    #[serde(default)]
    pub near_samples: usize,
    /// Mean distance-head estimate with the shifted goals, strides (a head that uses the
    /// goal puts other trajectories' goals far away, near the cap).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub shuffled_goal_distance_mean: f64,
    /// Mean angle between the goal pose head's bearing to the goal and the true one,
    /// degrees, over goals at least a tenth of the head's range away; NaN without the
    /// head.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub goal_bearing_error_deg: f64,
    /// The same for the guess "straight ahead" (the baseline the head must beat), for
    /// every policy (the goals of the same scene, at least a tenth of the head's range
    /// away, as the figures below).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub goal_bearing_error_ahead_deg: f64,
    /// The bearing to the goal read from other estimates, on the same goals as
    /// [`OfflineMetrics::goal_bearing_error_deg`]: the goal pose head's relative heading of
    /// the goal view taken as the bearing (views along a route face the way on); NaN
    /// without the head. The figures below need no head.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub goal_bearing_from_heading_deg: f64,
    /// The same with the true relative heading (how good that proxy could be).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub goal_bearing_from_true_heading_deg: f64,
    /// The same with the generator's candidates: each one's last waypoint, the mean over
    /// the candidates.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub goal_bearing_from_plans_deg: f64,
    /// The same with the candidates' mean last waypoint.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub goal_bearing_from_mean_plan_deg: f64,
    /// The same with the expert's last target waypoint (what plans that imitate it
    /// perfectly would give).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub goal_bearing_from_expert_deg: f64,
    /// Mean error of the goal pose head's relative heading of the goal view, degrees; NaN
    /// without the head.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub goal_heading_error_deg: f64,
    /// For a policy that predicts waypoint headings ([`ActionSpace::heading`](crate::actions::ActionSpace::heading)):
    /// the mean angle between the chosen candidate's heading at each waypoint and the
    /// expert's, degrees; NaN without headings.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub waypoint_heading_error_deg: f64,
    /// The same for the guess "the heading does not change" (the baseline headings must
    /// beat); NaN without headings.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub waypoint_heading_error_still_deg: f64,
    /// [`OfflineMetrics::waypoint_heading_error_deg`] over the waypoints where the expert
    /// has turned more than 30°, where the "still" guess is worst.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub turned_heading_error_deg: f64,
    /// The "still" guess on those waypoints.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub turned_heading_error_still_deg: f64,
    /// Waypoints of the two figures above.
    #[serde(default)]
    pub turned_waypoints: usize,
    /// ADE of the candidate the others agree with most (the medoid,
    /// [`roamflow_evaluator::select_consensus`] keeping all; not in the paper), metres;
    /// over the samples whose scores are finite (the evaluator's, or a baseline's own).
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub medoid_ade_m: f64,
    /// ADE of the medoid of the better-scored half (rounded up), metres.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub consensus_ade_m: f64,
    /// [`OfflineMetrics::chosen_close_share`] for the medoid.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub medoid_close_share: f64,
    /// [`OfflineMetrics::chosen_close_share`] for the medoid of the better-scored half.
    #[serde(default = "nan", deserialize_with = "nan_if_null")]
    pub consensus_close_share: f64,
}

fn nan() -> f64 {
    f64::NAN
}

/// JSON has no NaN: serde_json writes it as `null`, read back here as NaN.
fn nan_if_null<'de, D: serde::Deserializer<'de>>(d: D) -> std::result::Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// A clearance field seen from the robot: robot-frame points through the pose.
pub(crate) struct RobotFrameClearance<'a> {
    pub field: &'a DistanceField,
    pub pose: Pose2,
}

impl ClearanceField for RobotFrameClearance<'_> {
    fn clearance(&self, p: [f32; 2]) -> f32 {
        let w = to_world_frame(self.pose, p);
        self.field.distance(roamflow_world::Vec2::new(w[0], w[1]))
    }
}

/// Smallest clearance along the polyline origin → waypoints, sampled every `step` metres.
pub(crate) fn path_clearance(c: &impl ClearanceField, waypoints: &[[f32; 2]], step: f32) -> f32 {
    let mut min = c.clearance([0.0, 0.0]);
    let mut a = [0.0f32, 0.0];
    for &b in waypoints {
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let n = (len / step).ceil().max(1.0) as usize;
        for k in 1..=n {
            let s = k as f32 / n as f32;
            min = min.min(c.clearance([a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])]));
        }
        a = b;
    }
    min
}

fn ade(a: &[[f32; 2]], b: &[[f32; 2]]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(p, q)| (((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)) as f64).sqrt())
        .sum::<f64>()
        / a.len().max(1) as f64
}

/// Goal use where only the goal can tell the actions apart: at each branch point of a
/// dataset ([`branch_points`](super::samples::branch_points): one view, several
/// demonstrations to different goals, as `collect --nearby-goals-from` writes them), the
/// plans from the shared first frame toward each demonstration's final frame, against the
/// same plans (the same noise) toward a sibling demonstration's final frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BranchGoalUse {
    /// Demonstrations scored (each with the next sibling of its branch point).
    pub demonstrations: usize,
    /// Branch points they come from.
    pub branch_points: usize,
    /// Mean ADE (over the candidates) of the plans toward the demonstration's own goal to
    /// its waypoints, metres.
    pub own_goal_ade_m: f64,
    /// The same plans made toward the sibling's goal, still scored against the
    /// demonstration's waypoints: a goal-blind policy scores as with its own goal.
    pub sibling_goal_ade_m: f64,
    /// ADE between the two demonstrations' own waypoints: what a policy that follows each
    /// goal perfectly would score with the sibling's goal.
    pub expert_spread_m: f64,
    /// Mean ADE between the plans toward the two goals (candidate by candidate, the same
    /// noise): how far the goal moves the plans.
    pub plan_spread_m: f64,
}

/// [`BranchGoalUse`] of `policy` on `dataset`, with `candidates` plans per goal and the
/// noise seeded by `seed`; `None` if the dataset has no branch point.
pub fn branch_goal_use(
    policy: &RoamFlowPolicy,
    dataset: &Dataset,
    candidates: usize,
    seed: u64,
) -> Result<Option<BranchGoalUse>> {
    use rand::SeedableRng;
    let groups = super::samples::branch_points(dataset);
    if groups.is_empty() {
        return Ok(None);
    }
    let actions = &policy.config.actions;
    let mut m = BranchGoalUse {
        branch_points: groups.len(),
        ..BranchGoalUse::default()
    };
    for group in &groups {
        for (k, &i) in group.iter().enumerate() {
            let j = group[(k + 1) % group.len()];
            let (own, sibling) = (&dataset.trajectories[i], &dataset.trajectories[j]);
            let (Some(first), Some(own_goal), Some(sibling_goal)) =
                (own.frames.first(), own.frames.last(), sibling.frames.last())
            else {
                continue;
            };
            let expert = actions.future_waypoints(&own.poses, 0)?;
            let sibling_expert = actions.future_waypoints(&sibling.poses, 0)?;
            let depth = first.depth_m();
            let observation = crate::policy::Observation {
                rgb: &first.rgb,
                depth: &depth,
            };
            // The same noise toward both goals, so that only the goal differs.
            let stream = seed ^ (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(stream);
            let toward_own = policy.act(&observation, &own_goal.rgb, candidates, &mut rng)?;
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(stream);
            let toward_sibling =
                policy.act(&observation, &sibling_goal.rgb, candidates, &mut rng)?;
            let n = toward_own.candidates.len().max(1) as f64;
            let mean = |plans: &[Vec<[f32; 2]>], to: &[[f32; 2]]| {
                plans.iter().map(|p| ade(p, to)).sum::<f64>() / n
            };
            m.own_goal_ade_m += mean(&toward_own.candidates, &expert);
            m.sibling_goal_ade_m += mean(&toward_sibling.candidates, &expert);
            m.expert_spread_m += ade(&expert, &sibling_expert);
            m.plan_spread_m += toward_own
                .candidates
                .iter()
                .zip(&toward_sibling.candidates)
                .map(|(a, b)| ade(a, b))
                .sum::<f64>()
                / n;
            m.demonstrations += 1;
        }
    }
    let n = m.demonstrations.max(1) as f64;
    m.own_goal_ade_m /= n;
    m.sibling_goal_ade_m /= n;
    m.expert_spread_m /= n;
    m.plan_spread_m /= n;
    Ok(Some(m))
}

/// Evaluates `policy` (on a plain device) on `samples` of `dataset`, whose scenes have the
/// distance fields `fields` (one per `dataset.scenes` entry).
#[allow(clippy::too_many_arguments)]
pub fn evaluate(
    policy: &RoamFlowPolicy,
    dataset: &Dataset,
    fields: &[DistanceField],
    samples: &[Sample],
    candidates: usize,
    target: &TargetConfig,
    robot_radius: f32,
    batch_size: usize,
    rng: &mut impl Rng,
) -> Result<OfflineMetrics> {
    let mut m = OfflineMetrics {
        candidates,
        ..OfflineMetrics::default()
    };
    let mut spearman_sum = 0.0;
    let mut spearman_n = 0usize;
    let (mut shuffled_sum, mut shuffled_distance, mut shuffled_n) = (0.0f64, 0.0f64, 0usize);
    let (mut near_own, mut near_other) = (0.0f64, 0.0f64);
    let has_pose_head = policy.config.encoder.goal_pose_head;
    let (mut bearing, mut bearing_ahead, mut bearing_n) = (0.0f64, 0.0f64, 0usize);
    let (mut heading, mut heading_n) = (0.0f64, 0usize);
    let (mut from_heading, mut from_true_heading) = (0.0f64, 0.0f64);
    let (mut from_plans, mut from_mean_plan, mut from_expert) = (0.0f64, 0.0f64, 0.0f64);
    let (mut waypoint_heading, mut still_heading, mut waypoint_heading_n) = (0.0f64, 0.0f64, 0);
    let (mut turned_heading, mut turned_still) = (0.0f64, 0.0f64);
    let (mut medoid_ade, mut medoid_close) = (0.0f64, 0.0f64);
    let (mut consensus_ade, mut consensus_close) = (0.0f64, 0.0f64);
    let mut consensus_n = 0usize;
    let space = &policy.config.actions;
    for chunk in samples.chunks(batch_size.max(1)) {
        let images = batch_images(dataset, chunk, None, rng);
        let (observations, goals) = images.views();
        let actions = policy.act_batch(&observations, &goals, candidates, rng)?;
        // The head's estimates where it exists; the plans', the expert's and the true
        // heading's bearings for every policy.
        let predicted = if has_pose_head {
            Some(policy.goal_poses(&observations, &goals)?)
        } else {
            None
        };
        for (k, (s, a)) in chunk.iter().zip(&actions).enumerate() {
            let Some(t) = s.goal_pose else { continue };
            let p = predicted.as_ref().map(|p| p[k]);
            let angle = |v: [f32; 2]| v[1].atan2(v[0]) as f64;
            let gap = |a: f64, b: f64| wrap_angle((a - b) as f32).abs().to_degrees() as f64;
            if t[0].hypot(t[1]) >= 0.1 {
                let truth = angle([t[0], t[1]]);
                if let Some(p) = p {
                    bearing += gap(angle([p[0], p[1]]), truth);
                    from_heading += gap(angle([p[2], p[3]]), truth);
                }
                bearing_ahead += gap(0.0, truth);
                from_true_heading += gap(angle([t[2], t[3]]), truth);
                let ends: Vec<[f32; 2]> = a
                    .candidates
                    .iter()
                    .filter_map(|c| c.last().copied())
                    .collect();
                let n = ends.len().max(1) as f32;
                let mean = ends
                    .iter()
                    .fold([0.0f32; 2], |m, e| [m[0] + e[0] / n, m[1] + e[1] / n]);
                from_mean_plan += gap(angle(mean), truth);
                from_plans += ends.iter().map(|&e| gap(angle(e), truth)).sum::<f64>() / n as f64;
                let expert = s.waypoints.last().map_or([1.0, 0.0], |w| [w[0], w[1]]);
                from_expert += gap(angle(expert), truth);
                bearing_n += 1;
            }
            if let Some(p) = p {
                heading += gap(angle([p[2], p[3]]), angle([t[2], t[3]]));
                heading_n += 1;
            }
        }
        // The goal of another trajectory's sample: neighbouring samples share a trajectory
        // (and its goal), so start half a batch away.
        let partners = other_trajectory_partners(chunk);
        let kept: Vec<usize> = (0..chunk.len())
            .filter(|&i| partners[i].is_some())
            .collect();
        if !kept.is_empty() {
            let kept_observations: Vec<_> = kept.iter().map(|&i| observations[i]).collect();
            let other_goals: Vec<&[u8]> = kept
                .iter()
                .map(|&i| goals[partners[i].expect("kept")])
                .collect();
            let other = policy.act_batch(&kept_observations, &other_goals, 1, rng)?;
            let horizon = chunk[0].waypoints.len() as f32;
            for (&i, a) in kept.iter().zip(&other) {
                let s = &chunk[i];
                let shuffled = ade(&a.candidates[0], &s.waypoints);
                shuffled_sum += shuffled;
                shuffled_distance += a.distance as f64;
                shuffled_n += 1;
                if s.strides_ahead.is_some_and(|k| k <= horizon) {
                    near_own += ade(&actions[i].candidates[0], &s.waypoints);
                    near_other += shuffled;
                    m.near_samples += 1;
                }
            }
        }
        for (s, a) in chunk.iter().zip(&actions) {
            let scene = dataset.trajectories[s.index.trajectory].scene;
            let clearance = RobotFrameClearance {
                field: &fields[scene],
                pose: s.pose,
            };
            let errors: Vec<f64> = a.candidates.iter().map(|c| ade(c, &s.waypoints)).collect();
            m.chosen_ade_m += errors[a.chosen];
            m.best_ade_m += errors.iter().cloned().fold(f64::INFINITY, f64::min);
            m.random_ade_m += errors[0];
            let chosen = a.waypoints();
            let (cl, sl) = (chosen[chosen.len() - 1], s.waypoints[s.waypoints.len() - 1]);
            m.chosen_fde_m += (((cl[0] - sl[0]).powi(2) + (cl[1] - sl[1]).powi(2)) as f64).sqrt();
            if path_clearance(&clearance, chosen, 0.05) < robot_radius {
                m.chosen_close_share += 1.0;
            }
            if path_clearance(&clearance, &a.candidates[0], 0.05) < robot_radius {
                m.random_close_share += 1.0;
            }
            let flat: Vec<f32> = a.candidates.iter().flatten().flatten().copied().collect();
            // Scores that are not finite (a baseline's own costs can be) leave the sample
            // out of the consensus figures, as of the rank correlation.
            let horizon = a.candidates[0].len();
            let all = a.candidates.len();
            let medoid = select_consensus(&a.scores, &flat, horizon, all, None);
            let consensus = select_consensus(&a.scores, &flat, horizon, all.div_ceil(2), None);
            if let (Ok(medoid), Ok(consensus)) = (medoid, consensus) {
                for (k, ade_sum, close) in [
                    (medoid.index, &mut medoid_ade, &mut medoid_close),
                    (consensus.index, &mut consensus_ade, &mut consensus_close),
                ] {
                    *ade_sum += errors[k];
                    if path_clearance(&clearance, &a.candidates[k], 0.05) < robot_radius {
                        *close += 1.0;
                    }
                }
                consensus_n += 1;
            }
            let targets = target_scores(&flat, s.waypoints.len(), &clearance, target)?;
            if let Ok(rho) = spearman(&a.scores, &targets)
                && rho.is_finite()
            {
                spearman_sum += rho as f64;
                spearman_n += 1;
            }
            if let Some(predicted) = a.chosen_headings() {
                let poses = &dataset.trajectories[s.index.trajectory].poses;
                for (p, e) in predicted
                    .iter()
                    .zip(space.future_headings(poses, s.index.frame)?)
                {
                    let (error, still) = (
                        wrap_angle(p - e).abs().to_degrees() as f64,
                        e.abs().to_degrees() as f64,
                    );
                    waypoint_heading += error;
                    still_heading += still;
                    waypoint_heading_n += 1;
                    if still > 30.0 {
                        turned_heading += error;
                        turned_still += still;
                        m.turned_waypoints += 1;
                    }
                }
            }
            m.distance_mae += (a.distance - s.distance).abs() as f64;
            m.distance_mean += a.distance as f64;
            m.samples += 1;
        }
    }
    let n = m.samples.max(1) as f64;
    m.chosen_ade_m /= n;
    m.chosen_fde_m /= n;
    m.best_ade_m /= n;
    m.random_ade_m /= n;
    m.chosen_close_share /= n;
    m.random_close_share /= n;
    m.distance_mae /= n;
    m.distance_mean /= n;
    let per_shuffled = |v: f64| {
        if shuffled_n > 0 {
            v / shuffled_n as f64
        } else {
            f64::NAN
        }
    };
    m.shuffled_goal_ade_m = per_shuffled(shuffled_sum);
    m.shuffled_goal_distance_mean = per_shuffled(shuffled_distance);
    let per = |v: f64, n: usize| if n > 0 { v / n as f64 } else { f64::NAN };
    m.near_goal_ade_m = per(near_own, m.near_samples);
    m.near_shuffled_goal_ade_m = per(near_other, m.near_samples);
    let with_head = |v: f64| {
        if has_pose_head {
            per(v, bearing_n)
        } else {
            f64::NAN
        }
    };
    m.goal_bearing_error_deg = with_head(bearing);
    m.goal_bearing_error_ahead_deg = per(bearing_ahead, bearing_n);
    m.goal_bearing_from_heading_deg = with_head(from_heading);
    m.goal_bearing_from_true_heading_deg = per(from_true_heading, bearing_n);
    m.goal_bearing_from_plans_deg = per(from_plans, bearing_n);
    m.goal_bearing_from_mean_plan_deg = per(from_mean_plan, bearing_n);
    m.goal_bearing_from_expert_deg = per(from_expert, bearing_n);
    m.goal_heading_error_deg = per(heading, heading_n);
    m.waypoint_heading_error_deg = per(waypoint_heading, waypoint_heading_n);
    m.waypoint_heading_error_still_deg = per(still_heading, waypoint_heading_n);
    m.turned_heading_error_deg = per(turned_heading, m.turned_waypoints);
    m.turned_heading_error_still_deg = per(turned_still, m.turned_waypoints);
    let per_sample = |v: f64| per(v, consensus_n);
    m.medoid_ade_m = per_sample(medoid_ade);
    m.medoid_close_share = per_sample(medoid_close);
    m.consensus_ade_m = per_sample(consensus_ade);
    m.consensus_close_share = per_sample(consensus_close);
    m.spearman = if spearman_n > 0 {
        spearman_sum / spearman_n as f64
    } else {
        f64::NAN
    };
    Ok(m)
}

/// For each sample of a batch, the first sample of another trajectory from half a batch
/// away on (cyclically), if any.
fn other_trajectory_partners(chunk: &[Sample]) -> Vec<Option<usize>> {
    let n = chunk.len();
    (0..n)
        .map(|i| {
            (0..n)
                .map(|k| (i + n / 2 + k) % n)
                .find(|&j| chunk[j].index.trajectory != chunk[i].index.trajectory)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shuffled_goals_come_from_another_trajectory() {
        use super::super::samples::{GoalKind, SampleIndex};
        let sample = |trajectory: usize| Sample {
            index: SampleIndex {
                trajectory,
                frame: 0,
            },
            goal_trajectory: trajectory,
            goal_frame: 1,
            kind: GoalKind::Ahead,
            pose: Pose2::default(),
            waypoints: Vec::new(),
            normalized: Vec::new(),
            distance: 1.0,
            strides_ahead: Some(1.0),
            goal_pose: None,
        };
        // Half a batch away is sample 2 (trajectory 0 again for sample 0): the next one of
        // another trajectory is taken instead.
        let chunk: Vec<Sample> = [0, 0, 0, 1].into_iter().map(sample).collect();
        assert_eq!(
            other_trajectory_partners(&chunk),
            vec![Some(3), Some(3), Some(3), Some(1)]
        );
        // One trajectory only: no partner at all.
        let same: Vec<Sample> = [4, 4].into_iter().map(sample).collect();
        assert_eq!(other_trajectory_partners(&same), vec![None, None]);
    }

    #[test]
    fn metrics_with_nan_survive_json() {
        let m = OfflineMetrics {
            samples: 3,
            spearman: f64::NAN,
            goal_bearing_error_deg: f64::NAN,
            goal_heading_error_deg: 12.5,
            ..OfflineMetrics::default()
        };
        let text = serde_json::to_string(&m).unwrap();
        assert!(text.contains("\"spearman\":null"), "{text}");
        let back: OfflineMetrics = serde_json::from_str(&text).unwrap();
        assert!(back.spearman.is_nan() && back.goal_bearing_error_deg.is_nan());
        assert_eq!((back.samples, back.goal_heading_error_deg), (3, 12.5));
        // Records written before a field existed read it as NaN (never measured).
        let old: OfflineMetrics = serde_json::from_str(
            r#"{"samples":1,"candidates":8,"chosen_ade_m":0.4,"chosen_fde_m":0.8,
                "best_ade_m":0.2,"random_ade_m":0.4,"spearman":0.1,"chosen_close_share":0.3,
                "random_close_share":0.4,"distance_mae":4.0}"#,
        )
        .unwrap();
        assert!(old.shuffled_goal_ade_m.is_nan() && old.goal_bearing_error_deg.is_nan());
        assert!(old.waypoint_heading_error_deg.is_nan());
    }
}
