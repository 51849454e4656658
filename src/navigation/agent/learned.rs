//! The learned RoamFlow agent: the paper's decision step on a topological graph.
//!
//! At every decision (2 Hz by default) the agent renders its frame, localizes itself among
//! the nodes near its last estimate with the policy's temporal-distance head (1 Hz; the
//! NoMaD/ViNT loop of [`roamflow_topomap::Navigator`]), takes the next node's image on the
//! path to the goal as the subgoal (the goal image itself once the goal's node is
//! reached), calls `act` for candidate trajectories, lets the evaluator choose one, and
//! tracks it with the proportional controller until the next decision. When to Stop is
//! the [`StopConfig`]'s.
//!
//! The agent sees only the [`Task`] and its [`Sensors`]; the oracle-localization variant
//! ([`LearnedAgent<OracleLocalization>`], a diagnostic that separates localization errors
//! from control errors) is a [`PrivilegedAgent`] and the only one that reads the truth.

use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_topomap::{BoxError, DistanceModel, Navigator, NavigatorConfig, Subgoal};
use roamflow_world::tracker::{TrackerConfig, WaypointTracker};
use roamflow_world::{Pose2, RgbdFrame, Vec2};
use serde::{Deserialize, Serialize};

use super::stop::{InPlaceLook, LOOK_AROUND_EVERY_STEPS, LookStep, StopConfig, StopRule};
use super::{Agent, AgentLog, Command, PrivilegedAgent, Sensors, Snapshot, Task, Truth};
use crate::actions::{to_robot_frame, to_world_frame};
use crate::error::{Error, Result};
use crate::navigation::graph::{NavGraph, NodeViews};
use crate::policy::{Action, InferencePolicy, Observation};

/// How a candidate is chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The policy's own choice ([`Action::chosen`]): the evaluator's best (the paper's
    /// method), or for NaviDiffusor the candidate of lowest guidance cost.
    #[default]
    Evaluator,
    /// A uniformly random candidate (the paper's ablation).
    Random,
}

impl Selection {
    /// The names [`FromStr`](std::str::FromStr) takes.
    pub const NAMES: &'static [&'static str] = &["evaluator", "random"];
}

impl std::str::FromStr for Selection {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "evaluator" => Ok(Self::Evaluator),
            "random" => Ok(Self::Random),
            other => Err(Error::config(
                "selection",
                format!("unknown selection `{other}`: expected evaluator or random"),
            )),
        }
    }
}

/// Settings of the learned agent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LearnedConfig {
    /// Candidate trajectories per decision. Default 8.
    pub candidates: usize,
    /// How one is chosen. Default [`Selection::Evaluator`].
    pub selection: Selection,
    /// Decide every this many control steps. Default 5 (2 Hz, one waypoint stride).
    pub replan_every: usize,
    /// Localize every this many control steps (a multiple of `replan_every`). Default 10
    /// (1 Hz).
    pub localize_every: usize,
    /// Which waypoint of the chosen trajectory the controller tracks. Default 1.
    pub track_index: usize,
    /// Localization window and close threshold. Default NoMaD's (radius 4 nodes, close
    /// threshold 3 strides).
    pub navigator: NavigatorConfig,
    /// The waypoint controller.
    pub tracker: TrackerConfig,
    /// When to Stop (the paper's rule by default).
    pub stop: StopConfig,
    /// Seed of the sampling noise (with the episode index).
    pub seed: u64,
}

impl Default for LearnedConfig {
    fn default() -> Self {
        Self {
            candidates: 8,
            selection: Selection::Evaluator,
            replan_every: 5,
            localize_every: 10,
            track_index: 1,
            navigator: NavigatorConfig::default(),
            tracker: TrackerConfig::default(),
            stop: StopConfig::default(),
            seed: 0,
        }
    }
}

impl LearnedConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.candidates == 0 || self.replan_every == 0 || self.localize_every == 0 {
            return Err(Error::config(
                "agent",
                "candidates, replan_every and localize_every must be >= 1",
            ));
        }
        self.navigator.validate().map_err(topo)?;
        self.tracker.validate()?;
        self.stop.validate()
    }
}

/// What a decision asks its [`Propose`]r for.
#[derive(Clone, Copy, Debug)]
pub struct ProposalRequest<'a> {
    /// The current frame.
    pub observation: Observation<'a>,
    /// The image the policy is steered to (the subgoal node's, or the goal itself).
    pub goal: &'a [u8],
    /// Candidates wanted ([`LearnedConfig::candidates`]).
    pub candidates: usize,
    /// The control step of the decision.
    pub step: usize,
}

/// Where a decision's candidate trajectories come from. Without one the agent calls the
/// policy's `act` (the paper's deployment: `N` deterministic one-step samples scored by
/// the evaluator); Stage II's rollouts sample the stochastic transport instead and record
/// what PPO needs ([`crate::stage2`]). The agent follows [`Action::chosen`] (unless its
/// selection is [`Selection::Random`]) and reads [`Action::distance`] for its Stop rule.
pub trait Propose {
    /// The candidates for one decision; `rng` is the agent's per-episode stream.
    fn propose(
        &mut self,
        policy: &InferencePolicy<'_>,
        request: ProposalRequest<'_>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Action>;
}

/// Localization by the policy's distance head (the paper's; what a robot can do).
#[derive(Clone, Copy, Debug, Default)]
pub struct HeadLocalization;

/// Localization by the true position: geodesic distance to the nodes' recording poses in
/// strides (privileged; a diagnostic row).
#[derive(Clone, Copy, Debug, Default)]
pub struct OracleLocalization;

/// The learned agent, generic over how it localizes.
pub struct LearnedAgent<'p, L = HeadLocalization> {
    policy: &'p InferencePolicy<'p>,
    config: LearnedConfig,
    tracker: WaypointTracker,
    localization: L,
    proposer: Option<Box<dyn Propose + 'p>>,
    label: Option<String>,
    state: Option<EpisodeState>,
}

/// What the agent remembers within an episode.
struct EpisodeState {
    navigator: Navigator,
    subgoal: Option<Subgoal>,
    approaching: bool,
    /// The chosen trajectory and the odometry pose it was planned from.
    plan: Option<(Pose2, Vec<[f32; 2]>)>,
    /// Decide at the next step instead of waiting for the schedule (after a look around).
    decide_now: bool,
    /// A turn in place in progress, and whether it ends in Stop whatever it sees.
    look: Option<(InPlaceLook, bool)>,
    stop_streak: usize,
    last_look_around: Option<usize>,
    rng: ChaCha8Rng,
    log: AgentLog,
}

/// A target of the decision step.
#[derive(Clone, Copy, Debug)]
enum Target {
    /// Index `i` of the path to the goal node, with `hops` from the localized node.
    Node { i: usize, hops: usize },
    /// The goal image itself.
    Goal,
}

/// How the learned agent localizes; the truth is given only to privileged variants.
trait Localize {
    /// The name suffix in the results.
    const SUFFIX: &'static str;

    fn goal_node(
        &self,
        policy: &InferencePolicy<'_>,
        nav: &Navigator,
        task: &Task<'_>,
        truth: Option<&Truth<'_>>,
    ) -> Result<usize>;

    fn locate(
        &self,
        policy: &InferencePolicy<'_>,
        nav: &mut Navigator,
        task: &Task<'_>,
        frame: &RgbdFrame,
        start: Option<usize>,
        truth: Option<&Truth<'_>>,
    ) -> Result<Subgoal>;

    /// The view of `node` that faces the way the robot comes in.
    fn way_in_view(
        &self,
        policy: &InferencePolicy<'_>,
        graph: &NavGraph,
        node: usize,
        frame: &RgbdFrame,
        truth: Option<&Truth<'_>>,
    ) -> Result<usize>;
}

impl Localize for HeadLocalization {
    const SUFFIX: &'static str = "";

    fn goal_node(
        &self,
        policy: &InferencePolicy<'_>,
        nav: &Navigator,
        task: &Task<'_>,
        _truth: Option<&Truth<'_>>,
    ) -> Result<usize> {
        if let Some(node) = task.graph.goal_node {
            return Ok(node);
        }
        let mut model = HeadDistance { policy };
        Ok(nav
            .localize_goal(
                &task.graph.map,
                &mut model,
                &Query::GoalImage(task.goal_rgb),
            )
            .map_err(topo)?
            .node)
    }

    fn locate(
        &self,
        policy: &InferencePolicy<'_>,
        nav: &mut Navigator,
        task: &Task<'_>,
        frame: &RgbdFrame,
        start: Option<usize>,
        _truth: Option<&Truth<'_>>,
    ) -> Result<Subgoal> {
        let mut model = HeadDistance { policy };
        let query = Query::Frame(frame);
        match start {
            Some(goal) => nav.start(&task.graph.map, &mut model, &query, goal),
            None => nav.update(&task.graph.map, &mut model, &query),
        }
        .map_err(topo)
    }

    fn way_in_view(
        &self,
        policy: &InferencePolicy<'_>,
        graph: &NavGraph,
        node: usize,
        frame: &RgbdFrame,
        _truth: Option<&Truth<'_>>,
    ) -> Result<usize> {
        if graph.views <= 1 {
            return Ok(0);
        }
        // The view the current frame is nearest to: the node seen from the robot's side.
        let views = &graph
            .map
            .node(node)
            .ok_or_else(|| Error::config("graph", format!("no node {node}")))?
            .image
            .views;
        let goals: Vec<&[u8]> = views.iter().map(Vec::as_slice).collect();
        let d = policy.distances_to_many(&Observation::from(frame), &goals)?;
        Ok(d.iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(k, _)| k))
    }
}

impl Localize for OracleLocalization {
    const SUFFIX: &'static str = "_oracle_localization";

    fn goal_node(
        &self,
        _policy: &InferencePolicy<'_>,
        _nav: &Navigator,
        task: &Task<'_>,
        truth: Option<&Truth<'_>>,
    ) -> Result<usize> {
        let truth = truth.ok_or_else(no_truth)?;
        if let Some(node) = task.graph.goal_node {
            return Ok(node);
        }
        truth
            .graph
            .nearest_node(truth.world, truth.goal.position())
            .ok_or_else(|| Error::config("graph", "no node is reachable from the goal"))
    }

    fn locate(
        &self,
        policy: &InferencePolicy<'_>,
        nav: &mut Navigator,
        task: &Task<'_>,
        _frame: &RgbdFrame,
        start: Option<usize>,
        truth: Option<&Truth<'_>>,
    ) -> Result<Subgoal> {
        let truth = truth.ok_or_else(no_truth)?;
        let mut model = PoseDistance {
            truth,
            stride_m: policy.policy().config.actions.spacing_m,
        };
        match start {
            Some(goal) => nav.start(&task.graph.map, &mut model, &truth.pose, goal),
            None => nav.update(&task.graph.map, &mut model, &truth.pose),
        }
        .map_err(topo)
    }

    fn way_in_view(
        &self,
        _policy: &InferencePolicy<'_>,
        _graph: &NavGraph,
        node: usize,
        _frame: &RgbdFrame,
        truth: Option<&Truth<'_>>,
    ) -> Result<usize> {
        let truth = truth.ok_or_else(no_truth)?;
        Ok(truth.graph.view_facing_from(node, truth.pose.position()))
    }
}

fn no_truth() -> Error {
    Error::config("agent", "oracle localization needs the truth")
}

impl<'p> LearnedAgent<'p, HeadLocalization> {
    /// The paper's agent: localization by the distance head.
    pub fn new(policy: &'p InferencePolicy<'p>, config: LearnedConfig) -> Result<Self> {
        Self::with_localization(policy, config, HeadLocalization)
    }
}

impl<'p> LearnedAgent<'p, OracleLocalization> {
    /// The diagnostic agent: localization by the true position.
    pub fn oracle(policy: &'p InferencePolicy<'p>, config: LearnedConfig) -> Result<Self> {
        Self::with_localization(policy, config, OracleLocalization)
    }
}

#[allow(private_bounds)]
impl<'p, L: Localize> LearnedAgent<'p, L> {
    fn with_localization(
        policy: &'p InferencePolicy<'p>,
        config: LearnedConfig,
        localization: L,
    ) -> Result<Self> {
        config.validate()?;
        Ok(Self {
            policy,
            tracker: WaypointTracker::new(config.tracker)?,
            config,
            localization,
            proposer: None,
            label: None,
            state: None,
        })
    }

    /// The same agent with its candidates drawn by `proposer` instead of the policy's
    /// `act`.
    pub fn with_proposer(mut self, proposer: Box<dyn Propose + 'p>) -> Self {
        self.proposer = Some(proposer);
        self
    }

    /// The same agent under another name in the results (the selection and localization
    /// suffixes are still added): `roamflow_rl` for a Stage II checkpoint, for example.
    pub fn with_label(mut self, base: impl Into<String>) -> Self {
        self.label = Some(base.into());
        self
    }

    /// The settings.
    pub fn config(&self) -> &LearnedConfig {
        &self.config
    }

    fn label_of(&self) -> String {
        let base = self.label.as_deref().unwrap_or("roamflow_il");
        let selection = match self.config.selection {
            Selection::Evaluator => "",
            Selection::Random => "_random_selection",
        };
        format!("{base}{selection}{}", L::SUFFIX)
    }

    fn begin_with(&mut self, task: &Task<'_>) -> Result<()> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed ^ 0x5eed);
        rng.set_stream(task.episode as u64);
        self.state = Some(EpisodeState {
            navigator: Navigator::new(self.config.navigator).map_err(topo)?,
            subgoal: None,
            approaching: false,
            plan: None,
            decide_now: false,
            look: None,
            stop_streak: 0,
            last_look_around: None,
            rng,
            log: AgentLog::default(),
        });
        Ok(())
    }

    fn step_with(
        &mut self,
        task: &Task<'_>,
        sensors: &Sensors<'_>,
        truth: Option<&Truth<'_>>,
    ) -> Result<Command> {
        let (replan_every, localize_every, track_index) = (
            self.config.replan_every,
            self.config.localize_every,
            self.config.track_index,
        );
        let stop_distance = self.config.stop.stop_distance;
        let robot = task.robot;
        let state = self
            .state
            .as_mut()
            .ok_or_else(|| Error::config("agent", "step before begin"))?;
        let step = sensors.step();
        let odometry = sensors.odometry();
        // A turn in place in progress.
        if let Some((look, then_stop)) = &mut state.look {
            let mut looked = None;
            loop {
                match look.next(odometry.yaw, robot.omega_max, robot.dt, looked) {
                    LookStep::Look => {
                        let frame = sensors.frame()?;
                        looked = Some(
                            self.policy
                                .distances(&[Observation::from(&frame)], &[task.goal_rgb])?[0],
                        );
                    }
                    LookStep::Turn(omega) => return Ok(Command::Drive { v: 0.0, omega }),
                    LookStep::Done(best) => {
                        let stop = *then_stop || best < stop_distance;
                        state.look = None;
                        if stop {
                            return Ok(Command::Stop);
                        }
                        state.plan = None;
                        state.decide_now = true;
                        break;
                    }
                }
            }
        }
        if state.decide_now || step.is_multiple_of(replan_every) {
            state.decide_now = false;
            let frame = sensors.frame()?;
            let localize = step.is_multiple_of(localize_every);
            let first = state.subgoal.is_none();
            if first {
                let goal =
                    self.localization
                        .goal_node(self.policy, &state.navigator, task, truth)?;
                state.subgoal = Some(self.localization.locate(
                    self.policy,
                    &mut state.navigator,
                    task,
                    &frame,
                    Some(goal),
                    truth,
                )?);
            } else if localize {
                state.subgoal = Some(self.localization.locate(
                    self.policy,
                    &mut state.navigator,
                    task,
                    &frame,
                    None,
                    truth,
                )?);
            }
            let subgoal = state.subgoal.as_ref().expect("localized above");
            if localize || first {
                state.log.localizations.push((step, subgoal.current));
            }
            state.approaching |= subgoal.reached_goal;
            let target = if state.approaching {
                Target::Goal
            } else {
                let i = subgoal
                    .path
                    .iter()
                    .position(|&n| n == subgoal.node)
                    .ok_or_else(|| Error::config("navigator", "subgoal off its path"))?;
                Target::Node {
                    i,
                    hops: subgoal.path.len().saturating_sub(1),
                }
            };
            match self.decide(task, &frame, step, target, truth)? {
                Decision::Stop => {
                    return self.begin_look_or_stop(task, sensors, truth, true);
                }
                Decision::LookAround => {
                    let state = self.state.as_mut().expect("begun");
                    state.log.look_arounds += 1;
                    state.last_look_around = Some(step);
                    state.stop_streak = 0;
                    return self.begin_look_or_stop(task, sensors, truth, false);
                }
                Decision::Follow(waypoints) => {
                    self.state.as_mut().expect("begun").plan = Some((odometry, waypoints));
                }
            }
        }
        let state = self.state.as_ref().expect("begun");
        let (v, omega) = match &state.plan {
            Some((origin, waypoints)) => {
                let w = waypoints[track_index.min(waypoints.len() - 1)];
                let target = to_world_frame(*origin, w);
                let local = to_robot_frame(odometry, Pose2::new(target[0], target[1], 0.0));
                self.tracker
                    .command(Vec2::new(local[0], local[1]), &robot)?
            }
            None => (0.0, 0.0),
        };
        Ok(Command::Drive { v, omega })
    }

    /// Starts a turn in place (and takes its first step), or stops at once when a Stop
    /// needs no turn (or the robot cannot turn).
    fn begin_look_or_stop(
        &mut self,
        task: &Task<'_>,
        sensors: &Sensors<'_>,
        truth: Option<&Truth<'_>>,
        stopping: bool,
    ) -> Result<Command> {
        let turn = task.robot.omega_max * task.robot.dt;
        let wanted = !stopping || self.config.stop.align_before_stop;
        let look = InPlaceLook::new(turn).filter(|_| wanted);
        let state = self.state.as_mut().expect("begun");
        match look {
            Some(look) => {
                state.look = Some((look, stopping));
                state.plan = None;
                self.step_with(task, sensors, truth)
            }
            None if stopping => Ok(Command::Stop),
            // A robot that cannot turn cannot look around: it goes on.
            None => Ok(Command::Drive { v: 0.0, omega: 0.0 }),
        }
    }

    fn decide(
        &mut self,
        task: &Task<'_>,
        frame: &RgbdFrame,
        step: usize,
        target: Target,
        truth: Option<&Truth<'_>>,
    ) -> Result<Decision> {
        let c = &self.config;
        let s = &c.stop;
        let policy = self.policy;
        let started = Instant::now();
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
            state
                .log
                .inference_ms
                .push(started.elapsed().as_secs_f64() * 1e3);
            if let Some(d) = goal_estimate {
                state.log.goal_estimates.push((step, d));
            }
            return Ok(Decision::Stop);
        }
        let to_goal = matches!(target, Target::Goal)
            || (s.approach_distance > 0.0
                && goal_estimate.is_some_and(|d| d < s.approach_distance));
        let image = match target {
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
                task.graph.image(subgoal.path[i], k)?
            }
            _ => task.goal_rgb,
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
        state
            .log
            .inference_ms
            .push(started.elapsed().as_secs_f64() * 1e3);
        if goal_distance.is_finite() {
            state.log.goal_estimates.push((step, goal_distance));
        }
        if goal_distance < s.stop_distance {
            state.stop_streak += 1;
            if state.stop_streak >= s.confirmations {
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
        };
        if state.log.snapshots.len() < 64 && (step / c.replan_every).is_multiple_of(8) {
            state.log.snapshots.push(Snapshot {
                step,
                candidates: action.candidates.clone(),
                chosen,
            });
        }
        Ok(Decision::Follow(action.candidates[chosen].clone()))
    }

    fn take_log(&mut self) -> AgentLog {
        self.state.take().map(|s| s.log).unwrap_or_default()
    }
}

enum Decision {
    Stop,
    /// Turn once in place looking for the goal image; stop facing it if near enough.
    LookAround,
    Follow(Vec<[f32; 2]>),
}

impl Agent for LearnedAgent<'_, HeadLocalization> {
    fn name(&self) -> String {
        self.label_of()
    }

    fn begin(&mut self, task: &Task<'_>) -> Result<()> {
        self.begin_with(task)
    }

    fn step(&mut self, task: &Task<'_>, sensors: &Sensors<'_>) -> Result<Command> {
        self.step_with(task, sensors, None)
    }

    fn finish(&mut self) -> AgentLog {
        self.take_log()
    }
}

impl PrivilegedAgent for LearnedAgent<'_, OracleLocalization> {
    fn label(&self) -> String {
        self.label_of()
    }

    fn begin_episode(&mut self, task: &Task<'_>, _truth: &Truth<'_>) -> Result<()> {
        self.begin_with(task)
    }

    fn control(
        &mut self,
        task: &Task<'_>,
        sensors: &Sensors<'_>,
        truth: &Truth<'_>,
    ) -> Result<Command> {
        self.step_with(task, sensors, Some(truth))
    }

    fn end_episode(&mut self) -> AgentLog {
        self.take_log()
    }
}

/// The policy's distance head as the graph's distance model: a node's distance is the
/// smallest over its localization views.
struct HeadDistance<'a> {
    policy: &'a InferencePolicy<'a>,
}

/// What a distance is measured from: the current frame, or (for goal localization) the
/// node's own view against the goal image.
enum Query<'a> {
    Frame(&'a RgbdFrame),
    GoalImage(&'a [u8]),
}

impl DistanceModel<NodeViews, Query<'_>> for HeadDistance<'_> {
    fn distances(
        &mut self,
        query: &Query<'_>,
        images: &[&NodeViews],
    ) -> std::result::Result<Vec<f32>, BoxError> {
        let mut owners = Vec::new();
        let mut observations = Vec::new();
        let mut goals: Vec<&[u8]> = Vec::new();
        for (i, node) in images.iter().enumerate() {
            for (j, &k) in node.localization_views.iter().enumerate() {
                owners.push(i);
                match query {
                    Query::Frame(f) => {
                        observations.push(Observation::from(*f));
                        goals.push(&node.views[k]);
                    }
                    Query::GoalImage(g) => {
                        observations.push(Observation {
                            rgb: &node.views[k],
                            depth: &node.localization_depths[j],
                        });
                        goals.push(g);
                    }
                }
            }
        }
        let mut best = vec![f32::INFINITY; images.len()];
        for (chunk_o, (chunk_g, chunk_i)) in observations
            .chunks(64)
            .zip(goals.chunks(64).zip(owners.chunks(64)))
        {
            let d = match query {
                Query::Frame(f) => self
                    .policy
                    .distances_to_many(&Observation::from(*f), chunk_g)?,
                Query::GoalImage(_) => self.policy.distances(chunk_o, chunk_g)?,
            };
            for (&i, v) in chunk_i.iter().zip(d) {
                best[i] = best[i].min(v);
            }
        }
        Ok(best)
    }
}

/// The truth as a distance model: geodesic distance from the robot to each node's
/// recording pose (straight-line where the robot is off the navmesh), in strides of
/// `stride_m` (the action space's waypoint spacing, the distance head's unit).
pub(crate) struct PoseDistance<'a, 't> {
    pub(crate) truth: &'a Truth<'t>,
    pub(crate) stride_m: f32,
}

impl DistanceModel<NodeViews, Pose2> for PoseDistance<'_, '_> {
    fn distances(
        &mut self,
        pose: &Pose2,
        images: &[&NodeViews],
    ) -> std::result::Result<Vec<f32>, BoxError> {
        Ok(images
            .iter()
            .map(|n| {
                self.truth
                    .graph
                    .poses
                    .get(n.node)
                    .map(|q| {
                        // Off the (radius-eroded) navmesh, e.g. brushing a wall, there is
                        // no geodesic: the straight line is the best guess.
                        self.truth
                            .world
                            .geodesic_distance(pose.position(), q.position())
                            .unwrap_or_else(|| pose.position().distance(q.position()))
                    })
                    .map_or(f32::INFINITY, |d| d / self.stride_m)
            })
            .collect())
    }
}

pub(crate) fn topo(e: roamflow_topomap::TopoMapError) -> Error {
    Error::Input {
        what: "topological navigation",
        reason: e.to_string(),
    }
}
