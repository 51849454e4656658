//! Agents: what drives the robot through an episode.
//!
//! An [`Agent`] sees what a deployed robot has and nothing more: the [`Task`] (the goal
//! image and the topological graph's images, no pose of anything) and, at each 10 Hz
//! control step, its [`Sensors`] (the camera and odometry). It answers with a
//! [`Command`]. The benchmark scores it from the outside; what it reports back for
//! scoring ([`AgentLog`]) carries no ground truth either.
//!
//! The reference rows are [`PrivilegedAgent`]s, which also get the [`Truth`] (the true
//! pose, the goal pose, the simulator): the Hybrid A* [`ExpertAgent`], the
//! [`StraightAgent`] that localizes by position and drives straight at the subgoal node,
//! and the learned agent with oracle localization (a diagnostic). Every [`Agent`] is a
//! [`PrivilegedAgent`] that ignores the truth, so the benchmark runs both kinds alike.
//!
//! - [`learned`]: the RoamFlow agent (the paper's decision step: localize, subgoal image,
//!   `act`, track), with its Stop decision in [`stop`];
//! - [`reference`](mod@reference): the expert and straight-line references;
//! - [`shadow`]: the expert drives while a learned agent proposes (a diagnostic).

pub mod learned;
pub mod reference;
pub mod shadow;
pub mod stop;

pub use learned::{
    GoalPoseTruth, HeadLocalization, LearnedAgent, LearnedConfig, OracleLocalization,
    ProposalRequest, Propose, Selection,
};
pub use reference::{ExpertAgent, StraightAgent};
pub use shadow::ShadowAgent;
pub use stop::{LOOK_AROUND_EVERY_STEPS, LOOK_DEG, StopConfig, StopRule};

use roamflow_world::RobotConfig;

use super::graph::NavGraph;
pub use super::sensors::{Sensors, Truth};
use crate::error::Result;

/// What an agent is given for an episode: what a robot deployed with a pre-built
/// topological map has. There is no pose here, of the robot, the goal or the nodes: an
/// agent reads the goal image,
///
/// ```
/// fn goal_of<'a>(task: &roamflow::navigation::Task<'a>) -> &'a [u8] {
///     task.goal_rgb
/// }
/// ```
///
/// and cannot read the goal pose:
///
/// ```compile_fail
/// fn goal_of(task: &roamflow::navigation::Task<'_>) -> roamflow_world::Pose2 {
///     task.goal // no such field: the goal is an image
/// }
/// ```
pub struct Task<'a> {
    /// The goal image (RGB, HWC, the policy's size).
    pub goal_rgb: &'a [u8],
    /// The topological graph (images and edges; no poses).
    pub graph: &'a NavGraph,
    /// The robot's limits and control period.
    pub robot: RobotConfig,
    /// The episode's index (agents seed their per-episode noise with it, so an episode's
    /// result does not depend on which episodes ran before it).
    pub episode: usize,
}

/// An agent's answer at one control step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Command {
    /// Drive at `v` m/s, turning at `omega` rad/s, for one step.
    Drive {
        /// Forward speed.
        v: f32,
        /// Turn rate.
        omega: f32,
    },
    /// Stop: the agent says it has arrived, and the episode ends.
    Stop,
}

/// One decision: at which step, the candidates (robot frame, metres) and the index of the
/// chosen one.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapshot {
    /// Control step of the decision.
    pub step: usize,
    /// Candidate trajectories, waypoints in metres in the robot frame.
    pub candidates: Vec<Vec<[f32; 2]>>,
    /// The chosen candidate.
    pub chosen: usize,
}

/// What an agent reports after an episode, for the benchmark to score against the truth.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AgentLog {
    /// Milliseconds of each decision: its network calls and, for a followed plan, the
    /// selection (since session 28; before, the time stopped after the proposal).
    pub inference_ms: Vec<f64>,
    /// Each localization: the control step and the node the agent placed itself at.
    pub localizations: Vec<(usize, usize)>,
    /// The agent's estimate of its distance to the goal image (strides) at each decision
    /// that made one: `(step, strides)`.
    pub goal_estimates: Vec<(usize, f32)>,
    /// Turns in place looking for the goal (a heuristic, not in the paper).
    pub look_arounds: usize,
    /// Control steps turned in place toward a predicted waypoint heading (policies with
    /// [`ActionSpace::heading`](crate::actions::ActionSpace::heading) only).
    pub heading_turn_steps: usize,
    /// Every decision that ended in a trajectory to follow, with its candidates and the
    /// followed one: the benchmark scores them against the path the robot then drove
    /// ([`PlanError`](crate::navigation::PlanError)), and the figures draw some of them.
    pub plans: Vec<Snapshot>,
    /// Control steps between consecutive waypoints of [`Self::plans`] (the policy's
    /// [`ActionSpace::waypoint_stride`](crate::actions::ActionSpace::waypoint_stride); 0
    /// for agents that plan no waypoints).
    pub plan_stride: usize,
}

/// An agent that sees what a robot sees.
pub trait Agent {
    /// The name used in the results.
    fn name(&self) -> String;
    /// Prepares for a new episode (forgets the last one).
    fn begin(&mut self, task: &Task<'_>) -> Result<()>;
    /// One 10 Hz control step.
    fn step(&mut self, task: &Task<'_>, sensors: &Sensors<'_>) -> Result<Command>;
    /// The record of the episode that just ended.
    fn finish(&mut self) -> AgentLog;
}

/// An agent the benchmark can run: every [`Agent`], and the privileged references, which
/// also read the [`Truth`].
pub trait PrivilegedAgent {
    /// The name used in the results.
    fn label(&self) -> String;
    /// Prepares for a new episode.
    fn begin_episode(&mut self, task: &Task<'_>, truth: &Truth<'_>) -> Result<()>;
    /// One 10 Hz control step.
    fn control(
        &mut self,
        task: &Task<'_>,
        sensors: &Sensors<'_>,
        truth: &Truth<'_>,
    ) -> Result<Command>;
    /// The record of the episode that just ended.
    fn end_episode(&mut self) -> AgentLog;
}

impl<A: Agent> PrivilegedAgent for A {
    fn label(&self) -> String {
        self.name()
    }

    fn begin_episode(&mut self, task: &Task<'_>, _truth: &Truth<'_>) -> Result<()> {
        self.begin(task)
    }

    fn control(
        &mut self,
        task: &Task<'_>,
        sensors: &Sensors<'_>,
        _truth: &Truth<'_>,
    ) -> Result<Command> {
        self.step(task, sensors)
    }

    fn end_episode(&mut self) -> AgentLog {
        self.finish()
    }
}
