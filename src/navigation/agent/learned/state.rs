//! [`LearnedAgent`]: its state within an episode, its constructors, and the agent traits
//! it implements (the paper's agent as an [`Agent`], the oracle-localization one as a
//! [`PrivilegedAgent`]).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_topomap::{Navigator, Subgoal};
use roamflow_world::Pose2;
use roamflow_world::tracker::WaypointTracker;

use super::config::{LearnedConfig, Selection};
use super::distance::topo;
use super::localize::{HeadLocalization, Localize, OracleLocalization};
use super::propose::Propose;
use crate::error::Result;
use crate::navigation::agent::stop::InPlaceLook;
use crate::navigation::agent::{Agent, AgentLog, Command, PrivilegedAgent, Sensors, Task, Truth};
use crate::policy::InferencePolicy;

/// The learned agent, generic over how it localizes.
pub struct LearnedAgent<'p, L = HeadLocalization> {
    pub(super) policy: &'p InferencePolicy<'p>,
    pub(super) config: LearnedConfig,
    pub(super) tracker: WaypointTracker,
    pub(super) localization: L,
    pub(super) proposer: Option<Box<dyn Propose + 'p>>,
    pub(super) label: Option<String>,
    pub(super) state: Option<EpisodeState>,
}

/// The trajectory the agent follows: waypoints in metres in the robot frame it was planned
/// in, and their headings where the policy predicts them.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Plan {
    pub(super) waypoints: Vec<[f32; 2]>,
    pub(super) headings: Option<Vec<f32>>,
}

/// What the agent remembers within an episode.
pub(super) struct EpisodeState {
    pub(super) navigator: Navigator,
    pub(super) subgoal: Option<Subgoal>,
    pub(super) approaching: bool,
    /// The chosen trajectory and the odometry pose it was planned from.
    pub(super) plan: Option<(Pose2, Plan)>,
    /// Decide at the next step instead of waiting for the schedule (after a look around).
    pub(super) decide_now: bool,
    /// A turn in place in progress, and whether it ends in Stop whatever it sees.
    pub(super) look: Option<(InPlaceLook, bool)>,
    pub(super) stop_streak: usize,
    pub(super) last_look_around: Option<usize>,
    pub(super) rng: ChaCha8Rng,
    pub(super) log: AgentLog,
    /// With [`LearnedConfig::consensus_memory`]: the depth frames' obstacle points of the
    /// last decisions (robot frame) with the odometry pose each was seen from, newest last.
    pub(super) obstacle_memory: std::collections::VecDeque<(Pose2, Vec<[f32; 2]>)>,
}

/// A target of the decision step.
#[derive(Clone, Copy, Debug)]
pub(super) enum Target {
    /// Index `i` of the path to the goal node, with `hops` from the localized node.
    Node { i: usize, hops: usize },
    /// The goal image itself.
    Goal,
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
            Selection::OracleProgress => "_oracle_progress_selection",
            Selection::GoalPose => "_goal_pose_selection",
            Selection::OracleGoalPose => "_oracle_goal_pose_selection",
            Selection::Consensus => "_consensus_selection",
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
            log: AgentLog {
                plan_stride: self.policy.policy().config.actions.waypoint_stride,
                ..AgentLog::default()
            },
            obstacle_memory: Default::default(),
        });
        Ok(())
    }

    fn take_log(&mut self) -> AgentLog {
        self.state.take().map(|s| s.log).unwrap_or_default()
    }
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

/// The paper's agent (localization by the distance head) handed the truth for a
/// privileged selection only ([`Selection::OracleProgress`], [`Selection::OracleGoalPose`]),
/// a diagnostic: `navigate --methods roamflow --selection oracle-progress`. The head's
/// localization and everything else ignore it.
pub struct TruthForSelection<'p>(pub LearnedAgent<'p, HeadLocalization>);

impl PrivilegedAgent for TruthForSelection<'_> {
    fn label(&self) -> String {
        self.0.label_of()
    }

    fn begin_episode(&mut self, task: &Task<'_>, _truth: &Truth<'_>) -> Result<()> {
        self.0.begin_with(task)
    }

    fn control(
        &mut self,
        task: &Task<'_>,
        sensors: &Sensors<'_>,
        truth: &Truth<'_>,
    ) -> Result<Command> {
        self.0.step_with(task, sensors, Some(truth))
    }

    fn end_episode(&mut self) -> AgentLog {
        self.0.take_log()
    }
}
