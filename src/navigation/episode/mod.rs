//! Episode outcomes and the paper's metrics (Section IV-A).
//!
//! Success: the agent issues Stop within [`SuccessCriterion::distance_m`] (1.0 m) of the
//! goal position and [`SuccessCriterion::heading_deg`] (30°) of the goal heading. SPL is
//! Anderson et al.'s `S · l / max(p, l)` with `l` the geodesic start–goal distance and `p`
//! the length of the path travelled. A collision is a step whose motion the world
//! shortened; CR is the share of episodes with at least one.

mod plans;
mod pool;
mod record;
mod relabel;
mod stats;
mod stop_replay;
mod summary;
#[cfg(test)]
mod tests;

pub use plans::{MIN_DIRECTION_M, PlanError, PlanSummary, TURN_BIN_EDGES_DEG, plan_errors};
pub use pool::{mismatched_episodes, pool_runs, pool_stride};
pub use record::{
    EpisodeResult, GoalEstimate, LocalizationRecord, SuccessCriterion, read_episodes, spl,
};
pub use relabel::{
    ROUTE_NODES_AHEAD, Relabel, RelabelGoal, read_visited_starts, route_nodes_ahead,
};
pub use stats::{PairedDifference, paired_difference, wilson95};
pub use stop_replay::{EstimateBin, StopReplay, goal_estimate_bins, replay_stop_rule};
pub use summary::{
    DEPARTURE_M, LossBreakdown, OFFSET_BIN_EDGES_M, OffsetBin, RouteDepartures, Summary, left_route,
};
