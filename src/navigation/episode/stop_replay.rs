//! Replaying a Stop rule on episodes run with Stop disabled.

use serde::{Deserialize, Serialize};

use super::record::{EpisodeResult, SuccessCriterion};
use super::stats::{median, quantile};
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
/// ran with Stop disabled and no turn in place (`navigate --stop-distance=-1e9`, the other
/// Stop options at their defaults). With the paper's rule (`goal-node`) the estimates are
/// recorded once the navigator has reached the goal's node, so the replay is that rule's
/// with each threshold; with `--stop-rule every-decision` they are recorded at every
/// decision, so it is the every-decision rule's. The path up to a Stop does not depend on the rule, so the first decision at which
/// the rule fires is exactly where it would have stopped: one run measures every threshold.
/// The replay scores the pose at that decision, without the turn before Stop that the
/// default adds (`StopConfig::align_before_stop`): it is the paper's rule's replay.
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

/// The distance head's estimates of the goal image in a run, grouped by where the robot
/// stood when it made them ([`goal_estimate_bins`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EstimateBin {
    /// `"within"` the success distance, `"to 3 m"`, or `"beyond 3 m"`.
    pub distance: &'static str,
    /// Whether the heading error was within the success heading.
    pub facing: bool,
    /// Estimates in the bin.
    pub count: usize,
    /// Their median, strides.
    pub median: f64,
    /// Their 10th percentile (nearest rank), strides.
    pub p10: f64,
    /// Their 90th percentile (nearest rank), strides.
    pub p90: f64,
    /// Share of them below `below` strides.
    pub share_below: f64,
}

/// Groups every recorded goal estimate of `results` by distance (within the criterion's,
/// to 3 m, beyond) and heading (within the criterion's or not), with each group's spread
/// and its share below `below` strides; empty groups are left out. Also returns how many
/// episodes have an estimate made where a Stop would have succeeded: with estimates at
/// every decision, what a perfect Stop decision could win at the decisions' rate.
pub fn goal_estimate_bins(
    results: &[EpisodeResult],
    criterion: &SuccessCriterion,
    below: f32,
) -> (Vec<EstimateBin>, usize) {
    let bin = |distance_m: f32| {
        if distance_m <= criterion.distance_m {
            0
        } else if distance_m <= 3.0 {
            1
        } else {
            2
        }
    };
    let mut groups: [[Vec<f64>; 2]; 3] = Default::default();
    let mut stoppable = 0;
    for r in results {
        let mut here = false;
        for g in &r.goal_estimates {
            let facing = g.heading_error_deg <= criterion.heading_deg;
            groups[bin(g.distance_m)][usize::from(facing)].push(f64::from(g.strides));
            here |= facing && g.distance_m <= criterion.distance_m;
        }
        stoppable += usize::from(here);
    }
    let names = ["within", "to 3 m", "beyond 3 m"];
    let mut bins = Vec::new();
    for (name, pair) in names.iter().zip(&mut groups) {
        for (facing, values) in [true, false].into_iter().zip([1, 0]) {
            let v = &mut pair[values];
            if v.is_empty() {
                continue;
            }
            let middle = median(v).expect("not empty");
            bins.push(EstimateBin {
                distance: name,
                facing,
                count: v.len(),
                median: middle,
                p10: quantile(v, 0.1),
                p90: quantile(v, 0.9),
                share_below: v.iter().filter(|&&x| x < f64::from(below)).count() as f64
                    / v.len() as f64,
            });
        }
    }
    (bins, stoppable)
}
