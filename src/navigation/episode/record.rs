//! One episode's record (a line of `episodes.jsonl`), the success criterion and SPL, and
//! reading the records back.

use std::path::Path;

use roamflow_world::{Pose2, wrap_angle};
use serde::{Deserialize, Serialize};

use super::plans::PlanError;
use crate::error::{Error, Result};

/// When an episode counts as a success.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SuccessCriterion {
    /// Largest distance to the goal position at Stop, metres. Default 1.0.
    pub distance_m: f32,
    /// Largest heading error at Stop, degrees. Default 30.
    pub heading_deg: f32,
}

impl Default for SuccessCriterion {
    fn default() -> Self {
        Self {
            distance_m: 1.0,
            heading_deg: 30.0,
        }
    }
}

impl SuccessCriterion {
    /// Whether stopping at `pose` succeeds for `goal`.
    pub fn is_success(&self, stopped: bool, pose: Pose2, goal: Pose2) -> bool {
        stopped
            && pose.distance(&goal) <= self.distance_m
            && wrap_angle(pose.yaw - goal.yaw).abs().to_degrees() <= self.heading_deg
    }
}

/// Anderson et al.'s success weighted by path length.
pub fn spl(success: bool, geodesic_m: f32, path_m: f32) -> f64 {
    if !success {
        return 0.0;
    }
    let l = geodesic_m as f64;
    let p = path_m as f64;
    if l <= 0.0 {
        return 1.0;
    }
    l / p.max(l)
}

/// One episode's record (a line of `episodes.jsonl`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeResult {
    /// Episode index.
    pub episode: usize,
    /// Scene name.
    pub scene: String,
    /// Generator seed of the scene.
    #[serde(default)]
    pub scene_seed: u64,
    /// Which agent ran it.
    pub method: String,
    /// Start pose.
    pub start: Pose2,
    /// Goal pose.
    pub goal: Pose2,
    /// Final pose.
    pub end: Pose2,
    /// Whether the agent issued Stop (rather than running out of steps).
    pub stopped: bool,
    /// Success by the criterion.
    pub success: bool,
    /// SPL.
    pub spl: f64,
    /// Geodesic start–goal distance, metres.
    pub geodesic_m: f32,
    /// Path travelled, metres.
    pub path_m: f32,
    /// Distance to the goal at the end, metres.
    pub final_distance_m: f32,
    /// Closest the agent came to the goal position during the episode, metres.
    #[serde(default)]
    pub closest_distance_m: f32,
    /// Whether the robot stood where a Stop would have succeeded (within the success
    /// criterion's distance **and** heading of the goal pose) at some control step: an
    /// upper bound on the episodes a perfect Stop decision could win (an agent decides only
    /// every few steps). `false` in files written before 2026-12-22, which did not record
    /// it.
    #[serde(default)]
    pub reached_pose: bool,
    /// Heading error at the end, degrees.
    pub final_heading_error_deg: f32,
    /// Steps taken.
    pub steps: usize,
    /// Steps whose motion the world shortened.
    pub collisions: usize,
    /// Milliseconds of each `act` call.
    pub inference_ms: Vec<f64>,
    /// Localizations done and how many picked the node nearest the true position.
    pub localizations: usize,
    /// Of those, correct ones (the true nearest node, or a node within 1 m of the robot).
    pub localizations_correct: usize,
    /// Each localization with where the robot stood when it made it: how far from the
    /// graph's edges, how far its heading from the nearest node's (empty in files written
    /// before this field existed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub localization_log: Vec<LocalizationRecord>,
    /// Nodes of the graph the episode ran on.
    #[serde(default)]
    pub graph_nodes: usize,
    /// The pose every
    /// [`BenchmarkConfig::visit_every`](crate::navigation::BenchmarkConfig::visit_every)
    /// steps, from the start (empty unless asked for).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub visited: Vec<Pose2>,
    /// The route graph's node poses in route order, written beside [`Self::visited`] on
    /// route graphs (empty otherwise): what relabelling toward the route
    /// ([`RelabelGoal::Route`](super::RelabelGoal::Route)) aims at.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub route: Vec<Pose2>,
    /// The learned agent's estimate of its distance to the goal image at each decision
    /// that made one, with the truth beside it: what a Stop rule sees, and what it should
    /// have seen (empty for the reference agents).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub goal_estimates: Vec<GoalEstimate>,
    /// Turns in place looking for the goal (a heuristic, not in the paper:
    /// [`StopConfig`](crate::navigation::StopConfig)).
    #[serde(default)]
    pub look_arounds: usize,
    /// Control steps turned in place toward a predicted waypoint heading (policies that
    /// predict headings; 0 for the others and in files written before this field).
    #[serde(default)]
    pub heading_turn_steps: usize,
    /// Each followed plan against the path driven after it (empty for agents that plan no
    /// waypoints, and in files written before this field existed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub plan_errors: Vec<PlanError>,
}

/// One localization of an episode, with the robot's place relative to the graph at that
/// step: what splits the closed-loop accuracy into "the head is wrong on the route" and
/// "the robot had left the route".
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LocalizationRecord {
    /// Control step of the localization.
    pub step: usize,
    /// The node the agent picked.
    pub node: usize,
    /// Whether it counts as right (the node nearest along the navmesh, or within 1 m).
    pub correct: bool,
    /// Distance from the robot to the nearest edge of the graph (a node where a node has
    /// no edge), metres: 0 on a route graph's recorded path (`None` for a graph without
    /// recorded poses).
    pub off_route_m: Option<f32>,
    /// Heading difference between the robot and the recorded heading of the node nearest
    /// in a straight line, degrees (0 to 180; `None` without recorded poses).
    pub heading_off_deg: Option<f32>,
}

/// One decision's estimate of the distance to the goal image, and the truth at that step.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GoalEstimate {
    /// Step of the decision.
    pub step: usize,
    /// The distance head's estimate, in strides.
    pub strides: f32,
    /// True straight-line distance to the goal position, metres.
    pub distance_m: f32,
    /// True heading error to the goal pose, degrees.
    pub heading_error_deg: f32,
}

/// The episodes of a `navigate` run's `episodes.jsonl`, in order.
pub fn read_episodes(path: &Path) -> Result<Vec<EpisodeResult>> {
    Ok(read_episode_lines(path, "episodes")?
        .into_iter()
        .map(|(_, r)| r)
        .collect())
}

/// The episodes of a JSONL file with their line numbers (blank lines skipped); an error
/// names the line.
pub(super) fn read_episode_lines(
    path: &Path,
    what: &'static str,
) -> Result<Vec<(usize, EpisodeResult)>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let result = serde_json::from_str(line).map_err(|e| Error::Input {
            what,
            reason: format!("{} line {}: {e}", path.display(), i + 1),
        })?;
        out.push((i + 1, result));
    }
    Ok(out)
}
