//! Relabelling visited states (DAgger-style, not in the paper): toward which goals, the
//! route nodes ahead of a state, and the visited states of a `navigate` run.

use std::path::Path;

use roamflow_world::{Pose2, SceneFamily, wrap_angle};
use serde::{Deserialize, Serialize};

use super::record::{EpisodeResult, read_episode_lines};
use crate::dataset::StartState;
use crate::error::{Error, Result};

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
            (i + 1, crate::navigation::graph::segment_distance(p, a, b))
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
/// with
/// [`BenchmarkConfig::visit_every`](crate::navigation::BenchmarkConfig::visit_every)),
/// with the goals `relabel` names, as [`EpisodeResult::visited_starts_toward`] gives
/// them. A state carries only its scene's seed, so the run must be of `family`: an
/// episode from another family's scene is an error, and so is a file without any visited
/// state.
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
