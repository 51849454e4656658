//! Episode outcomes and the paper's metrics (Section IV-A).
//!
//! Success: the agent issues Stop within [`SuccessCriterion::distance_m`] (1.0 m) of the
//! goal position and [`SuccessCriterion::heading_deg`] (30°) of the goal heading. SPL is
//! Anderson et al.'s `S · l / max(p, l)` with `l` the geodesic start–goal distance and `p`
//! the length of the path travelled. A collision is a step whose motion the world
//! shortened; CR is the share of episodes with at least one.

use std::path::Path;

use roamflow_world::{Pose2, SceneFamily, wrap_angle};
use serde::{Deserialize, Serialize};

use crate::dataset::StartState;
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
    /// The pose every [`BenchmarkConfig::visit_every`](super::BenchmarkConfig::visit_every)
    /// steps, from the start (empty unless asked for).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub visited: Vec<Pose2>,
    /// The route graph's node poses in route order, written beside [`Self::visited`] on
    /// route graphs (empty otherwise): what relabelling toward the route
    /// ([`RelabelGoal::Route`]) aims at.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub route: Vec<Pose2>,
    /// The learned agent's estimate of its distance to the goal image at each decision
    /// that made one, with the truth beside it: what a Stop rule sees, and what it should
    /// have seen (empty for the reference agents).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub goal_estimates: Vec<GoalEstimate>,
    /// Turns in place looking for the goal (a heuristic, not in the paper:
    /// [`StopConfig`](super::StopConfig)).
    #[serde(default)]
    pub look_arounds: usize,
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

/// Which goal the expert demonstrates toward from a visited state (`collect --starts
/// --toward`; DAgger-style relabelling, not in the paper).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RelabelGoal {
    /// The episode's goal: the expert plans its own way there, which need not be the
    /// recorded route (the relabelling of session 6).
    #[default]
    Episode,
    /// The next [`ROUTE_NODES_AHEAD`] nodes of the episode's route graph ahead of the
    /// state: the subgoals a route-graph agent is handed there, so that the
    /// demonstrations lead back onto the route from where the policy left it, with the
    /// goal image the agent would see.
    Route,
}

/// How visited states are relabelled: toward which goals, and how far at most.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Relabel {
    /// The goals.
    pub toward: RelabelGoal,
    /// Leave out a state whose goal is farther than this in a straight line, metres
    /// (`None`: keep all). A state far off the route is lost to the agent anyway (its
    /// localization fails there), and its long way back costs memory in training.
    pub max_target_m: Option<f32>,
}

impl From<RelabelGoal> for Relabel {
    fn from(toward: RelabelGoal) -> Self {
        Self {
            toward,
            max_target_m: None,
        }
    }
}

/// How many route nodes ahead of a visited state [`RelabelGoal::Route`] demonstrates
/// toward, one demonstration each: the agent's subgoal is the node it localizes at or the
/// next one once that is close (nodes are 1 m apart, 4 strides, within the action
/// horizon of 8).
pub const ROUTE_NODES_AHEAD: usize = 2;

impl RelabelGoal {
    /// The names [`FromStr`](std::str::FromStr) takes.
    pub const NAMES: &'static [&'static str] = &["episode", "route"];

    /// The name (one of [`Self::NAMES`]).
    pub fn name(self) -> &'static str {
        match self {
            Self::Episode => "episode",
            Self::Route => "route",
        }
    }
}

impl std::str::FromStr for RelabelGoal {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "episode" => Ok(Self::Episode),
            "route" => Ok(Self::Route),
            other => Err(Error::Input {
                what: "relabel goal",
                reason: format!("unknown `{other}`: expected episode or route"),
            }),
        }
    }
}

/// The route nodes ahead of `p`: the end node of the route segment nearest to `p` in a
/// straight line and the `count - 1` after it, clamped to the last node (deduplicated, in
/// route order). A one-node route gives that node; an empty one, nothing.
pub fn route_nodes_ahead(route: &[Pose2], p: roamflow_world::Vec2, count: usize) -> Vec<usize> {
    let Some(last) = route.len().checked_sub(1) else {
        return Vec::new();
    };
    let next = (0..last)
        .map(|i| {
            let (a, b) = (route[i].position(), route[i + 1].position());
            (i + 1, super::graph::segment_distance(p, a, b))
        })
        .min_by(|x, y| x.1.total_cmp(&y.1))
        .map_or(0, |(end, _)| end);
    let mut nodes: Vec<usize> = (0..count).map(|k| (next + k).min(last)).collect();
    nodes.dedup();
    nodes
}

impl EpisodeResult {
    /// The visited states after the start ([`EpisodeResult::visited`] without its first
    /// pose, the episode's own start), each with the episode's goal: what
    /// [`CollectConfig::starts`](crate::dataset::CollectConfig::starts) relabels with the
    /// expert.
    pub fn visited_starts(&self) -> Vec<StartState> {
        self.visited
            .iter()
            .skip(1)
            .map(|&start| StartState {
                scene_seed: self.scene_seed,
                start,
                goal: self.goal,
            })
            .collect()
    }

    /// The visited states after the start, each with the goals `relabel` names: the
    /// episode's goal ([`Self::visited_starts`]), or the route nodes ahead of it
    /// ([`route_nodes_ahead`] with [`ROUTE_NODES_AHEAD`], one state per node), without
    /// those farther than [`Relabel::max_target_m`]. A route target within 0.1 m and 10°
    /// of the state is left out (nothing to demonstrate). Relabelling toward the route
    /// needs [`Self::route`]: an episode with visited states but no route (not run on a
    /// route graph) is an error; one without visited states gives none.
    pub fn visited_starts_toward(&self, relabel: impl Into<Relabel>) -> Result<Vec<StartState>> {
        let relabel = relabel.into();
        let near = |s: &StartState| {
            relabel
                .max_target_m
                .is_none_or(|m| s.start.distance(&s.goal) <= m)
        };
        if relabel.toward == RelabelGoal::Episode {
            return Ok(self.visited_starts().into_iter().filter(near).collect());
        }
        if self.route.is_empty() && !self.visited.is_empty() {
            return Err(Error::Input {
                what: "visited states",
                reason: format!(
                    "episode {} has no route poses (relabelling toward the route needs a \
                     navigate run on route graphs)",
                    self.episode
                ),
            });
        }
        let mut starts = Vec::new();
        for &start in self.visited.iter().skip(1) {
            for node in route_nodes_ahead(&self.route, start.position(), ROUTE_NODES_AHEAD) {
                let goal = self.route[node];
                let turn = wrap_angle(goal.yaw - start.yaw).abs().to_degrees();
                if start.distance(&goal) < 0.1 && turn < 10.0 {
                    continue;
                }
                let state = StartState {
                    scene_seed: self.scene_seed,
                    start,
                    goal,
                };
                if near(&state) {
                    starts.push(state);
                }
            }
        }
        Ok(starts)
    }
}

/// The visited states of every episode in a `navigate` run's `episodes.jsonl` (written
/// with [`BenchmarkConfig::visit_every`](super::BenchmarkConfig::visit_every)), with the
/// goals `relabel` names, as [`EpisodeResult::visited_starts_toward`] gives them. A state
/// carries only its scene's seed, so the run must be of `family`: an episode from another
/// family's scene is an error, and so is a file without any visited state.
pub fn read_visited_starts(
    path: &Path,
    family: SceneFamily,
    relabel: impl Into<Relabel>,
) -> Result<Vec<StartState>> {
    let relabel = relabel.into();
    let mut starts = Vec::new();
    for (line, result) in read_episode_lines(path, "visited states")? {
        // Generated scenes are named `<family>-<split>-<seed>`.
        if !result.scene.starts_with(&format!("{}-", family.name())) {
            return Err(Error::Input {
                what: "visited states",
                reason: format!(
                    "{} line {line}: scene {} is not of the {} family",
                    path.display(),
                    result.scene,
                    family.name()
                ),
            });
        }
        starts.extend(
            result
                .visited_starts_toward(relabel)
                .map_err(|e| Error::Input {
                    what: "visited states",
                    reason: format!("{} line {line}: {e}", path.display()),
                })?,
        );
    }
    if starts.is_empty() {
        return Err(Error::Input {
            what: "visited states",
            reason: format!(
                "{} lists none (run navigate with --visit-every)",
                path.display()
            ),
        });
    }
    Ok(starts)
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
fn read_episode_lines(path: &Path, what: &'static str) -> Result<Vec<(usize, EpisodeResult)>> {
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

/// What a Stop rule would have done on episodes run with Stop disabled
/// ([`replay_stop_rule`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StopReplay {
    /// The rule: stop when the estimate is below this many strides...
    pub stop_distance: f32,
    /// ...at this many decisions in a row.
    pub confirmations: usize,
    /// Episodes replayed.
    pub episodes: usize,
    /// Episodes whose Stop would have succeeded (the criterion at the stopping decision,
    /// as the agent stands, without a turn before Stop).
    pub successes: usize,
    /// Episodes that would have stopped.
    pub stops: usize,
    /// Of those, stops farther from the goal than the criterion's distance.
    pub stops_beyond: usize,
}

impl StopReplay {
    /// Success rate.
    pub fn sr(&self) -> f64 {
        self.successes as f64 / self.episodes.max(1) as f64
    }
}

/// Replays a Stop rule on the recorded [`EpisodeResult::goal_estimates`] of episodes that
/// ran with Stop disabled and no turn in place (`navigate --stop-rule every-decision
/// --stop-distance=-1e9`, the other Stop options at their defaults). The path up to a Stop does not depend on the rule, so the first decision at which
/// the rule fires is exactly where it would have stopped: one run measures every threshold.
/// An episode that stopped or looked around is refused: its path after that point depends
/// on the rule it ran with.
pub fn replay_stop_rule(
    results: &[EpisodeResult],
    stop_distance: f32,
    confirmations: usize,
    criterion: &SuccessCriterion,
) -> Result<StopReplay> {
    if let Some(r) = results.iter().find(|r| r.stopped || r.look_arounds > 0) {
        return Err(Error::Input {
            what: "stop replay",
            reason: format!(
                "episode {} stopped or looked around; replay needs a run with Stop disabled \
                 (navigate --stop-rule every-decision --stop-distance=-1e9, no look around)",
                r.episode
            ),
        });
    }
    let mut replay = StopReplay {
        stop_distance,
        confirmations,
        episodes: results.len(),
        successes: 0,
        stops: 0,
        stops_beyond: 0,
    };
    for r in results {
        let mut streak = 0;
        for g in &r.goal_estimates {
            streak = if g.strides < stop_distance {
                streak + 1
            } else {
                0
            };
            if streak >= confirmations.max(1) {
                replay.stops += 1;
                let near = g.distance_m <= criterion.distance_m;
                replay.stops_beyond += usize::from(!near);
                replay.successes +=
                    usize::from(near && g.heading_error_deg <= criterion.heading_deg);
                break;
            }
        }
    }
    Ok(replay)
}

/// The summary of a set of episodes (`summary.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Which agent.
    pub method: String,
    /// Episodes run.
    pub episodes: usize,
    /// Success rate.
    pub sr: f64,
    /// Wilson 95% interval of the success rate.
    pub sr_ci95: [f64; 2],
    /// Mean SPL.
    pub spl: f64,
    /// Share of episodes with at least one collision.
    pub cr: f64,
    /// Mean milliseconds of `act` (0 for agents that do not infer).
    pub inference_ms_mean: f64,
    /// 95th percentile milliseconds of `act`.
    pub inference_ms_p95: f64,
    /// Share of localizations that were correct (NaN for agents that do not localize).
    pub localization_accuracy: f64,
    /// Mean distance to the goal at the end, metres.
    pub final_distance_m_mean: f64,
    /// Share of episodes where the agent issued Stop.
    pub stop_rate: f64,
    /// Share of episodes where the agent came within the success distance of the goal at
    /// some step, stopping or not (what SR would be with a perfect Stop decision).
    pub reached_rate: f64,
    /// Which part of the loop lost the failed episodes.
    pub losses: LossBreakdown,
    /// Localization accuracy by the robot's distance from the graph's edges (from
    /// [`EpisodeResult::localization_log`]; empty where no episode has one).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub localization_by_offset: Vec<OffsetBin>,
    /// When and how the episodes left their route (from the localization logs; `None`
    /// where no episode has one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub route_departures: Option<RouteDepartures>,
}

/// How far from the route an episode must get to count as having left it, metres.
pub const DEPARTURE_M: f32 = 1.0;

/// Episodes that left their route: the first localization made more than
/// [`DEPARTURE_M`] from the graph's edges marks the departure.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RouteDepartures {
    /// Episodes with a localization log.
    pub episodes: usize,
    /// Of those, the ones that left their route.
    pub left: usize,
    /// Median control step of the departure (of the episodes that left).
    pub median_step: Option<usize>,
    /// Localizations made before the departure (every one, for an episode that stayed).
    pub localizations_before: usize,
    /// Of those, right ones.
    pub correct_before: usize,
    /// Median heading difference to the nearest node at the last localization before the
    /// departure, degrees.
    pub median_heading_off_deg: Option<f32>,
    /// Departures with a wrong pick among the three localizations before them.
    pub with_wrong_pick_before: usize,
}

impl RouteDepartures {
    /// The departures of `results`; `None` when no result has a localization log.
    pub fn of(results: &[EpisodeResult]) -> Option<Self> {
        let logged: Vec<&EpisodeResult> = results
            .iter()
            .filter(|r| !r.localization_log.is_empty())
            .collect();
        if logged.is_empty() {
            return None;
        }
        let mut out = Self {
            episodes: logged.len(),
            left: 0,
            median_step: None,
            localizations_before: 0,
            correct_before: 0,
            median_heading_off_deg: None,
            with_wrong_pick_before: 0,
        };
        let (mut steps, mut headings) = (Vec::new(), Vec::new());
        for r in logged {
            let log = &r.localization_log;
            let first = log
                .iter()
                .position(|l| l.off_route_m.is_some_and(|d| d > DEPARTURE_M));
            let before = &log[..first.unwrap_or(log.len())];
            out.localizations_before += before.len();
            out.correct_before += before.iter().filter(|l| l.correct).count();
            if let Some(i) = first {
                out.left += 1;
                steps.push(log[i].step);
                if let Some(h) = before.last().and_then(|l| l.heading_off_deg) {
                    headings.push(h);
                }
                let window = &before[before.len().saturating_sub(3)..];
                out.with_wrong_pick_before += usize::from(window.iter().any(|l| !l.correct));
            }
        }
        steps.sort_unstable();
        headings.sort_by(f32::total_cmp);
        out.median_step = steps.get(steps.len() / 2).copied();
        out.median_heading_off_deg = headings.get(headings.len() / 2).copied();
        Some(out)
    }
}

/// Localizations made at a distance from the graph in `[from_m, to_m)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct OffsetBin {
    /// Lower edge, metres.
    pub from_m: f32,
    /// Upper edge, metres (`None` for the last bin, which is open).
    pub to_m: Option<f32>,
    /// Localizations made there.
    pub localizations: usize,
    /// Of those, right ones.
    pub correct: usize,
}

/// The edges of [`Summary::localization_by_offset`]'s bins, metres.
pub const OFFSET_BIN_EDGES_M: [f32; 5] = [0.0, 0.25, 0.5, 1.0, 2.0];

impl OffsetBin {
    /// Bins [`OFFSET_BIN_EDGES_M`] (the last one open) of every record of `results`; empty
    /// when no result has a record.
    pub fn of(results: &[EpisodeResult]) -> Vec<OffsetBin> {
        let records = || results.iter().flat_map(|r| r.localization_log.iter());
        if records().next().is_none() {
            return Vec::new();
        }
        let mut bins: Vec<OffsetBin> = OFFSET_BIN_EDGES_M
            .iter()
            .enumerate()
            .map(|(i, &from_m)| OffsetBin {
                from_m,
                to_m: OFFSET_BIN_EDGES_M.get(i + 1).copied(),
                localizations: 0,
                correct: 0,
            })
            .collect();
        for rec in records() {
            // A record without an offset (no graph pose) falls into no bin.
            let Some(off) = rec.off_route_m else {
                continue;
            };
            if let Some(bin) = bins
                .iter_mut()
                .find(|b| off >= b.from_m && b.to_m.is_none_or(|to| off < to))
            {
                bin.localizations += 1;
                bin.correct += usize::from(rec.correct);
            }
        }
        bins
    }

    /// Share of right localizations (NaN for an empty bin).
    pub fn accuracy(&self) -> f64 {
        if self.localizations == 0 {
            f64::NAN
        } else {
            self.correct as f64 / self.localizations as f64
        }
    }
}

/// Which part of the loop lost each failed episode, tested in this order (a rough
/// attribution from the episode's record, see [`LossBreakdown::of`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LossBreakdown {
    /// Failed episodes.
    pub failures: usize,
    /// Came within the success distance but did not succeed: the Stop decision (never
    /// stopped there, stopped elsewhere, or stopped facing away).
    pub stop: usize,
    /// Of the rest: stopped early, beyond the success distance, without ever reaching it.
    pub early_stop: usize,
    /// Of the rest: at least one collision.
    pub collision: usize,
    /// Of the rest: wrong in more than half of its localizations.
    pub localization: usize,
    /// The rest: localized mostly right, no collision, but never got there in time
    /// (reaching the next node).
    pub reaching: usize,
}

impl LossBreakdown {
    /// Attributes each failed episode of `results` to the first of: Stop, early stop,
    /// collision, localization, reaching.
    pub fn of(results: &[EpisodeResult], success_m: f32) -> Self {
        let mut b = Self::default();
        for r in results.iter().filter(|r| !r.success) {
            b.failures += 1;
            if r.closest_distance_m <= success_m {
                b.stop += 1;
            } else if r.stopped {
                b.early_stop += 1;
            } else if r.collisions > 0 {
                b.collision += 1;
            } else if r.localizations > 0 && 2 * r.localizations_correct < r.localizations {
                b.localization += 1;
            } else {
                b.reaching += 1;
            }
        }
        b
    }
}

/// The Wilson score interval (95%) of `successes` out of `n`.
pub fn wilson95(successes: usize, n: usize) -> [f64; 2] {
    if n == 0 {
        return [0.0, 1.0];
    }
    let z = 1.959_964_f64;
    let n = n as f64;
    let p = successes as f64 / n;
    let centre = (p + z * z / (2.0 * n)) / (1.0 + z * z / n);
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / (1.0 + z * z / n);
    [(centre - half).max(0.0), (centre + half).min(1.0)]
}

/// Two methods' binary outcome on the same episodes, and the difference with its 95%
/// interval (Newcombe's hybrid score interval for paired proportions, method 10 of his
/// 1998 paper, built from the two Wilson intervals and the pairs' correlation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PairedDifference {
    /// Episodes both ran.
    pub n: usize,
    /// Rate of the first method.
    pub rate_a: f64,
    /// Rate of the second.
    pub rate_b: f64,
    /// `rate_b - rate_a`.
    pub difference: f64,
    /// Its 95% interval.
    pub ci95: [f64; 2],
    /// Episodes where only the first had the outcome.
    pub only_a: usize,
    /// Episodes where only the second had it.
    pub only_b: usize,
}

/// Compares `outcome` of two runs on the episodes both hold (matched by
/// [`EpisodeResult::episode`]); see [`PairedDifference`].
pub fn paired_difference(
    a: &[EpisodeResult],
    b: &[EpisodeResult],
    outcome: impl Fn(&EpisodeResult) -> bool,
) -> PairedDifference {
    let by_episode: std::collections::HashMap<usize, &EpisodeResult> =
        b.iter().map(|r| (r.episode, r)).collect();
    let (mut both, mut only_a, mut only_b, mut neither) = (0usize, 0usize, 0usize, 0usize);
    for ra in a {
        let Some(rb) = by_episode.get(&ra.episode) else {
            continue;
        };
        match (outcome(ra), outcome(rb)) {
            (true, true) => both += 1,
            (true, false) => only_a += 1,
            (false, true) => only_b += 1,
            (false, false) => neither += 1,
        }
    }
    let n = both + only_a + only_b + neither;
    if n == 0 {
        return PairedDifference {
            n,
            rate_a: 0.0,
            rate_b: 0.0,
            difference: 0.0,
            ci95: [-1.0, 1.0],
            only_a,
            only_b,
        };
    }
    let nf = n as f64;
    let p1 = (both + only_a) as f64 / nf;
    let p2 = (both + only_b) as f64 / nf;
    let [l1, u1] = wilson95(both + only_a, n);
    let [l2, u2] = wilson95(both + only_b, n);
    let (a_, b_, c_, d_) = (both as f64, only_a as f64, only_b as f64, neither as f64);
    let denominator = ((a_ + b_) * (c_ + d_) * (a_ + c_) * (b_ + d_)).sqrt();
    let phi = if denominator > 0.0 {
        (a_ * d_ - b_ * c_) / denominator
    } else {
        0.0
    };
    // θ = p1 - p2 and its interval; the difference reported is p2 - p1.
    let theta = p1 - p2;
    let lower = theta
        - ((p1 - l1).powi(2) - 2.0 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2).powi(2))
            .max(0.0)
            .sqrt();
    let upper = theta
        + ((u1 - p1).powi(2) - 2.0 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2).powi(2))
            .max(0.0)
            .sqrt();
    PairedDifference {
        n,
        rate_a: p1,
        rate_b: p2,
        difference: p2 - p1,
        ci95: [(-upper).max(-1.0), (-lower).min(1.0)],
        only_a,
        only_b,
    }
}

impl Summary {
    /// Summarizes `results` of one method; `success_m` is the success distance (for
    /// [`Summary::reached_rate`]).
    pub fn of(method: &str, results: &[EpisodeResult], success_m: f32) -> Self {
        let n = results.len().max(1) as f64;
        let mut times: Vec<f64> = results
            .iter()
            .flat_map(|r| r.inference_ms.iter().copied())
            .collect();
        times.sort_by(f64::total_cmp);
        let mean = if times.is_empty() {
            0.0
        } else {
            times.iter().sum::<f64>() / times.len() as f64
        };
        let p95 = if times.is_empty() {
            0.0
        } else {
            times[((times.len() as f64 * 0.95).ceil() as usize).clamp(1, times.len()) - 1]
        };
        let locs: usize = results.iter().map(|r| r.localizations).sum();
        let correct: usize = results.iter().map(|r| r.localizations_correct).sum();
        Self {
            method: method.to_string(),
            episodes: results.len(),
            sr: results.iter().filter(|r| r.success).count() as f64 / n,
            sr_ci95: wilson95(results.iter().filter(|r| r.success).count(), results.len()),
            spl: results.iter().map(|r| r.spl).sum::<f64>() / n,
            cr: results.iter().filter(|r| r.collisions > 0).count() as f64 / n,
            inference_ms_mean: mean,
            inference_ms_p95: p95,
            localization_accuracy: if locs == 0 {
                f64::NAN
            } else {
                correct as f64 / locs as f64
            },
            final_distance_m_mean: results
                .iter()
                .map(|r| r.final_distance_m as f64)
                .sum::<f64>()
                / n,
            stop_rate: results.iter().filter(|r| r.stopped).count() as f64 / n,
            reached_rate: results
                .iter()
                .filter(|r| r.closest_distance_m <= success_m)
                .count() as f64
                / n,
            losses: LossBreakdown::of(results, success_m),
            localization_by_offset: OffsetBin::of(results),
            route_departures: RouteDepartures::of(results),
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn route_nodes_ahead_are_the_nearest_segments_end_and_the_next() {
        use roamflow_world::Vec2;
        let route: Vec<Pose2> = (0..4).map(|i| Pose2::new(i as f32, 0.0, 0.0)).collect();
        let ahead = |x: f32, y: f32, n: usize| route_nodes_ahead(&route, Vec2::new(x, y), n);
        assert_eq!(ahead(0.4, 0.3, 2), vec![1, 2]);
        // Off the route to the side of the second segment.
        assert_eq!(ahead(1.5, -0.8, 2), vec![2, 3]);
        // Near the end the last node is the only target, however many are asked for.
        assert_eq!(ahead(2.9, 0.0, 2), vec![3]);
        assert_eq!(ahead(5.0, 1.0, 3), vec![3]);
        assert_eq!(ahead(-1.0, 0.0, 1), vec![1]);
        assert_eq!(
            route_nodes_ahead(&route[..1], Vec2::new(3.0, 0.0), 2),
            vec![0]
        );
        assert!(route_nodes_ahead(&[], Vec2::ZERO, 2).is_empty());
    }

    #[test]
    fn relabelling_toward_the_route_needs_the_route() {
        let route: Vec<Pose2> = (0..3).map(|i| Pose2::new(i as f32, 0.0, 0.0)).collect();
        let mut r = EpisodeResult {
            goal: route[2],
            visited: vec![
                Pose2::new(0.0, 0.0, 0.0),
                Pose2::new(0.5, 0.6, 1.0),
                // On node 2, facing its way: nothing to demonstrate toward it.
                Pose2::new(2.0, 0.0, 0.0),
            ],
            route: route.clone(),
            ..EpisodeResult::default()
        };
        let goals: Vec<Pose2> = r
            .visited_starts_toward(RelabelGoal::Route)
            .unwrap()
            .iter()
            .map(|s| s.goal)
            .collect();
        assert_eq!(goals, vec![route[1], route[2]]);
        // Node 2 is 1.6 m from the visited state: a 1 m limit leaves node 1 only.
        let near = r
            .visited_starts_toward(Relabel {
                toward: RelabelGoal::Route,
                max_target_m: Some(1.0),
            })
            .unwrap();
        assert_eq!(near.len(), 1);
        assert_eq!(near[0].goal, route[1]);
        assert_eq!(
            r.visited_starts_toward(RelabelGoal::Episode).unwrap(),
            r.visited_starts()
        );
        r.route.clear();
        let err = r.visited_starts_toward(RelabelGoal::Route).unwrap_err();
        assert!(err.to_string().contains("route graphs"), "{err}");
        assert_eq!("route".parse::<RelabelGoal>().unwrap(), RelabelGoal::Route);
        assert!("graph".parse::<RelabelGoal>().is_err());
    }
    use super::*;

    #[test]
    fn spl_matches_hand_computation() {
        // Geodesic 4 m, travelled 5 m: 0.8. Shorter than geodesic (cannot happen) caps at 1.
        assert!((spl(true, 4.0, 5.0) - 0.8).abs() < 1e-12);
        assert_eq!(spl(true, 4.0, 3.0), 1.0);
        assert_eq!(spl(false, 4.0, 4.0), 0.0);
    }

    #[test]
    fn success_needs_stop_distance_and_heading() {
        let c = SuccessCriterion::default();
        let goal = Pose2::new(0.0, 0.0, 0.0);
        assert!(c.is_success(true, Pose2::new(0.9, 0.0, 0.4), goal));
        assert!(
            !c.is_success(true, Pose2::new(1.1, 0.0, 0.0), goal),
            "1.1 m away"
        );
        assert!(
            !c.is_success(true, Pose2::new(0.2, 0.0, 40f32.to_radians()), goal),
            "facing 40° away"
        );
        assert!(!c.is_success(true, Pose2::new(0.2, 0.0, -40f32.to_radians()), goal));
        assert!(!c.is_success(false, goal, goal), "no Stop");
        // Heading wraps: 359° is 1° off.
        assert!(c.is_success(true, Pose2::new(0.0, 0.0, 359f32.to_radians()), goal));
    }

    #[test]
    fn stop_rules_replay_at_the_first_decision_they_fire() {
        let at = |strides: f32, distance_m: f32, heading_error_deg: f32| GoalEstimate {
            step: 0,
            strides,
            distance_m,
            heading_error_deg,
        };
        let episode = |estimates: Vec<GoalEstimate>| EpisodeResult {
            goal_estimates: estimates,
            ..EpisodeResult::default()
        };
        let results = [
            // A false dip far out, then the goal, facing it.
            episode(vec![
                at(9.0, 6.0, 0.0),
                at(2.0, 4.0, 10.0),
                at(5.0, 3.0, 0.0),
                at(2.5, 0.5, 5.0),
                at(2.0, 0.4, 5.0),
            ]),
            // The goal's position, facing away.
            episode(vec![at(2.0, 0.3, 90.0)]),
            // Never near.
            episode(vec![at(8.0, 5.0, 0.0)]),
        ];
        let c = SuccessCriterion::default();
        let one = replay_stop_rule(&results, 3.0, 1, &c).unwrap();
        assert_eq!(
            (one.episodes, one.stops, one.stops_beyond, one.successes),
            (3, 2, 1, 0)
        );
        // Two in a row skips the false dip and stops at the goal.
        let two = replay_stop_rule(&results, 3.0, 2, &c).unwrap();
        assert_eq!((two.stops, two.stops_beyond, two.successes), (1, 0, 1));
        assert!((two.sr() - 1.0 / 3.0).abs() < 1e-12);
        // A threshold under every estimate never stops.
        assert_eq!(replay_stop_rule(&results, 1.0, 1, &c).unwrap().stops, 0);
        // A run that stopped cannot be replayed.
        let mut stopped = results.to_vec();
        stopped[2].stopped = true;
        let err = replay_stop_rule(&stopped, 3.0, 1, &c).unwrap_err();
        assert!(err.to_string().contains("Stop disabled"), "{err}");
    }

    #[test]
    fn summary_counts() {
        let r = |success: bool, collisions: usize, ms: Vec<f64>| EpisodeResult {
            episode: 0,
            scene: "s".into(),
            scene_seed: 0,
            method: "m".into(),
            start: Pose2::default(),
            goal: Pose2::default(),
            end: Pose2::default(),
            stopped: success,
            success,
            spl: if success { 0.5 } else { 0.0 },
            geodesic_m: 1.0,
            path_m: 2.0,
            final_distance_m: 0.0,
            closest_distance_m: if success { 0.5 } else { 1.5 },
            final_heading_error_deg: 0.0,
            steps: 1,
            collisions,
            inference_ms: ms,
            localizations: 2,
            localizations_correct: 1,
            localization_log: Vec::new(),
            graph_nodes: 3,
            visited: Vec::new(),
            route: Vec::new(),
            goal_estimates: Vec::new(),
            look_arounds: 0,
        };
        let s = Summary::of(
            "m",
            &[r(true, 0, vec![1.0, 2.0]), r(false, 3, vec![3.0, 10.0])],
            1.0,
        );
        assert_eq!(s.reached_rate, 0.5);
        assert_eq!(s.sr, 0.5);
        assert_eq!(s.spl, 0.25);
        assert_eq!(s.cr, 0.5);
        assert_eq!(s.inference_ms_mean, 4.0);
        assert_eq!(s.inference_ms_p95, 10.0);
        assert_eq!(s.localization_accuracy, 0.5);
        // The failure collided and never came near.
        assert_eq!(
            s.losses,
            LossBreakdown {
                failures: 1,
                collision: 1,
                ..LossBreakdown::default()
            }
        );
        // No episode has a localization log: no bins.
        assert!(s.localization_by_offset.is_empty());

        let record = |off_route_m: f32, correct: bool| LocalizationRecord {
            step: 0,
            node: 0,
            correct,
            off_route_m: Some(off_route_m).filter(|d| d.is_finite()),
            heading_off_deg: Some(0.0),
        };
        let mut logged = r(false, 0, Vec::new());
        logged.localization_log = vec![
            record(0.0, true),
            record(0.2, false),
            record(0.25, true),
            record(1.5, true),
            record(7.0, false),
            record(f32::NAN, true),
        ];
        let summary = Summary::of("m", std::slice::from_ref(&logged), 1.0);
        // It leaves at the record 1.5 m out (the fourth); one of the three before was wrong.
        let d = summary.route_departures.expect("a logged episode");
        assert_eq!(
            (d.episodes, d.left, d.localizations_before, d.correct_before),
            (1, 1, 3, 2)
        );
        assert_eq!(d.with_wrong_pick_before, 1);
        assert_eq!(d.median_heading_off_deg, Some(0.0));
        assert!(
            Summary::of("m", &[r(true, 0, Vec::new())], 1.0)
                .route_departures
                .is_none()
        );
        let bins = summary.localization_by_offset;
        let counts: Vec<(usize, usize)> =
            bins.iter().map(|b| (b.localizations, b.correct)).collect();
        assert_eq!(counts, [(2, 1), (1, 1), (0, 0), (1, 1), (1, 0)]);
        assert_eq!(bins[0].to_m, Some(0.25));
        assert_eq!(bins[4].to_m, None);
        assert_eq!(bins[0].accuracy(), 0.5);
        assert!(bins[2].accuracy().is_nan());
    }

    #[test]
    fn paired_differences_are_signed_and_bounded() {
        let run = |outcomes: &[bool]| -> Vec<EpisodeResult> {
            outcomes
                .iter()
                .enumerate()
                .map(|(i, &s)| EpisodeResult {
                    episode: i,
                    success: s,
                    ..EpisodeResult::default()
                })
                .collect()
        };
        let success = |r: &EpisodeResult| r.success;
        // The same outcomes: no difference, an interval around 0.
        let a = run(&[
            true, false, false, true, false, false, false, false, true, false,
        ]);
        let d = paired_difference(&a, &a, success);
        assert_eq!((d.n, d.difference, d.only_a, d.only_b), (10, 0.0, 0, 0));
        assert!(d.ci95[0] < 0.0 && d.ci95[1] > 0.0, "{:?}", d.ci95);
        // 30 of 100 gained, 5 lost: +25 points, an interval above 0 and below 1.
        let before: Vec<bool> = (0..100).map(|i| i < 10).collect();
        let after: Vec<bool> = (0..100)
            .map(|i| (5..10).contains(&i) || (10..40).contains(&i))
            .collect();
        let d = paired_difference(&run(&before), &run(&after), success);
        assert_eq!((d.only_a, d.only_b), (5, 30));
        assert!((d.difference - 0.25).abs() < 1e-12);
        assert!(
            d.ci95[0] > 0.1 && d.ci95[0] < 0.25 && d.ci95[1] > 0.25 && d.ci95[1] < 0.4,
            "{:?}",
            d.ci95
        );
        // Swapping the runs mirrors the interval.
        let r = paired_difference(&run(&after), &run(&before), success);
        assert!((r.ci95[0] + d.ci95[1]).abs() < 1e-12 && (r.ci95[1] + d.ci95[0]).abs() < 1e-12);
        // Only the episodes both ran count.
        let d = paired_difference(&run(&before)[..50], &run(&after), success);
        assert_eq!(d.n, 50);
    }

    #[test]
    fn wilson_intervals_match_known_values() {
        // 8 of 100: 4.1%–15.0% (Wilson); 0 of 30 still allows up to 11.4%.
        let [lo, hi] = wilson95(8, 100);
        assert!(
            (lo - 0.0411).abs() < 5e-4 && (hi - 0.1500).abs() < 5e-4,
            "{lo} {hi}"
        );
        let [lo, hi] = wilson95(0, 30);
        assert!(lo == 0.0 && (hi - 0.1135).abs() < 5e-4, "{hi}");
        assert_eq!(wilson95(0, 0), [0.0, 1.0]);
    }
}
