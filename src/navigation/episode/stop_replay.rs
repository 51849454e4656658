//! Replaying a Stop rule on episodes run with Stop disabled.

use serde::{Deserialize, Serialize};

use super::record::{EpisodeResult, SuccessCriterion};
use crate::error::{Error, Result};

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
