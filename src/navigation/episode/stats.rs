//! Intervals for rates: Wilson's for one proportion, Newcombe's for the difference of two
//! paired ones; and the order statistics the summaries quote.

use serde::{Deserialize, Serialize};

use super::record::EpisodeResult;

/// The median of `values` (sorted in place; the mean of the middle two for an even count),
/// `None` when empty.
pub(super) fn median(values: &mut [f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let n = values.len();
    Some(if n % 2 == 1 {
        values[n / 2]
    } else {
        0.5 * (values[n / 2 - 1] + values[n / 2])
    })
}

/// The nearest-rank `q` quantile of the ascending `sorted` (0 when empty): the smallest
/// value with at least a share `q` of the values at or below it.
pub(super) fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    sorted[((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1]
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
