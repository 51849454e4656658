//! The learned RoamFlow agent: the paper's decision step on a topological graph.
//!
//! At every decision (2 Hz by default) the agent renders its frame, localizes itself among
//! the nodes near its last estimate with the policy's temporal-distance head (1 Hz; the
//! NoMaD/ViNT loop of [`roamflow_topomap::Navigator`]), takes the next node's image on the
//! path to the goal as the subgoal (the goal image itself once the goal's node is
//! reached), calls `act` for candidate trajectories, lets the evaluator choose one, and
//! tracks it with the proportional controller until the next decision. When to Stop is
//! the [`StopConfig`](super::StopConfig)'s.
//!
//! The agent sees only the [`Task`](super::Task) and its [`Sensors`](super::Sensors); the
//! oracle-localization variant ([`LearnedAgent<OracleLocalization>`], a diagnostic that
//! separates localization errors from control errors) is a
//! [`PrivilegedAgent`](super::PrivilegedAgent) and the only one that reads the truth.

mod config;
mod decide;
mod distance;
mod localize;
mod propose;
mod state;
mod step;

pub use config::{GoalPoseTruth, LearnedConfig, Selection};
pub(crate) use distance::{PoseDistance, topo};
pub use localize::{HeadLocalization, OracleLocalization};
pub use propose::{ProposalRequest, Propose};
pub use state::{LearnedAgent, TruthForSelection};
