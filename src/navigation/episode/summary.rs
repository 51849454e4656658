//! The summary of a set of episodes (`summary.json`) and its breakdowns: where failed
//! episodes were lost, localization by distance from the graph, route departures.

use serde::{Deserialize, Serialize};

use super::plans::PlanSummary;
use super::record::{EpisodeResult, LocalizationRecord};
use super::stats::{quantile, wilson95};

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
    /// Share of episodes where the agent came within the success distance of the goal
    /// position at some step, stopping or not, facing any way.
    pub reached_rate: f64,
    /// Share of episodes where the agent stood within the success distance and heading of
    /// the goal pose at some step ([`EpisodeResult::reached_pose`]): at most what SR would
    /// be with a perfect Stop decision. 0 for files written before 2026-12-22.
    #[serde(default)]
    pub reached_pose_rate: f64,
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
    /// The followed plans against the paths driven after them (from
    /// [`EpisodeResult::plan_errors`]; `None` where no episode has one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plans: Option<PlanSummary>,
}

/// How far from the route an episode must get to count as having left it, metres.
pub const DEPARTURE_M: f32 = 1.0;

/// Whether an episode left its route: a localization made more than [`DEPARTURE_M`] from
/// the graph's edges (never, for an episode without a localization log).
pub fn left_route(result: &EpisodeResult) -> bool {
    result.localization_log.iter().any(departed)
}

/// Whether a localization was made more than [`DEPARTURE_M`] from the graph's edges.
fn departed(l: &LocalizationRecord) -> bool {
    l.off_route_m.is_some_and(|d| d > DEPARTURE_M)
}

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
            let first = log.iter().position(departed);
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
    /// stopped there, stopped elsewhere, or stopped facing away), or the arrival's heading.
    pub stop: usize,
    /// Of `stop`: never stood within the success distance and heading of the goal pose
    /// ([`EpisodeResult::reached_pose`], by the run's own success criterion), so no Stop
    /// decision could have won them. Recomputed from an `episodes.jsonl` written before
    /// 2026-12-22 it is all of `stop`; read from an older `summary.json` it is 0.
    #[serde(default)]
    pub arrival_heading: usize,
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
                b.arrival_heading += usize::from(!r.reached_pose);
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
        let p95 = quantile(&times, 0.95);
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
            reached_pose_rate: results.iter().filter(|r| r.reached_pose).count() as f64 / n,
            losses: LossBreakdown::of(results, success_m),
            localization_by_offset: OffsetBin::of(results),
            route_departures: RouteDepartures::of(results),
            plans: PlanSummary::of(results.iter().flat_map(|r| &r.plan_errors)),
        }
    }
}
