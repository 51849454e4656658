//! Choosing one trajectory among N scored candidates.

use rand::Rng;

use crate::error::{EvaluatorError, Result};

/// The outcome of a selection.
#[derive(Clone, Debug, PartialEq)]
pub struct Selection {
    /// Index of the chosen candidate.
    pub index: usize,
    /// Every candidate's score, in candidate order.
    pub scores: Vec<f32>,
}

/// The paper's Eq. 9: the candidate with the highest score. Ties go to the lowest index,
/// so the choice is deterministic. NaN scores are an error.
pub fn select_best(scores: &[f32]) -> Result<Selection> {
    if scores.is_empty() {
        return Err(EvaluatorError::NoCandidates);
    }
    if scores.iter().any(|s| !s.is_finite()) {
        return Err(EvaluatorError::NonFinite { what: "scores" });
    }
    let mut index = 0;
    for (i, &s) in scores.iter().enumerate() {
        if s > scores[index] {
            index = i;
        }
    }
    Ok(Selection {
        index,
        scores: scores.to_vec(),
    })
}

/// The paper's ablation: a uniformly random candidate, from a seeded generator.
pub fn select_random(scores: &[f32], rng: &mut impl Rng) -> Result<Selection> {
    if scores.is_empty() {
        return Err(EvaluatorError::NoCandidates);
    }
    Ok(Selection {
        index: rng.random_range(0..scores.len()),
        scores: scores.to_vec(),
    })
}

/// Not in the paper: the candidate the others agree with most, among the `keep` best
/// scored. Each of those gets the mean distance (average displacement over the waypoints)
/// from its polyline to every other candidate's, and the least wins: the medoid, a
/// stand-in for the generator's densest mode. `keep` of N is the plain medoid, 1 is
/// [`select_best`]. `trajectories` holds one slice of `horizon` waypoints per score,
/// flattened as `[x0, y0, x1, y1, ...]`. With `eligible` (one flag per score), only the
/// flagged candidates can be kept (all of them still count as the others to agree with);
/// where none is flagged, all are. Ties go to the better score, then to the lower index
/// (so that `keep` 1 is [`select_best`], and two candidates, always equally far from each
/// other, give the better scored).
pub fn select_consensus(
    scores: &[f32],
    trajectories: &[f32],
    horizon: usize,
    keep: usize,
    eligible: Option<&[bool]>,
) -> Result<Selection> {
    let stride = crate::target::check_trajectories(trajectories, horizon)?;
    if trajectories.len() / stride != scores.len() {
        return Err(EvaluatorError::Shape {
            what: "consensus candidates",
            expected: format!("{} trajectories, one per score", scores.len()),
            got: format!("{}", trajectories.len() / stride),
        });
    }
    select_best(scores)?;
    if trajectories.iter().any(|v| !v.is_finite()) {
        return Err(EvaluatorError::NonFinite {
            what: "trajectories",
        });
    }
    if keep == 0 {
        return Err(EvaluatorError::Config {
            field: "keep",
            reason: "consensus among zero candidates".into(),
        });
    }
    if let Some(flags) = eligible
        && flags.len() != scores.len()
    {
        return Err(EvaluatorError::Shape {
            what: "consensus eligibility flags",
            expected: format!("{}, one per score", scores.len()),
            got: format!("{}", flags.len()),
        });
    }
    let any_eligible = eligible.is_some_and(|f| f.iter().any(|&e| e));
    let mut order: Vec<usize> = (0..scores.len())
        .filter(|&k| !any_eligible || eligible.is_some_and(|f| f[k]))
        .collect();
    // Best score first; a stable sort keeps the lower index first among equal scores
    // (finite, checked above: no NaN, and -0.0 equals 0.0 as in `select_best`).
    order.sort_by(|&i, &j| {
        scores[j]
            .partial_cmp(&scores[i])
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let kept = &order[..keep.min(order.len())];
    let traj = |k: usize| &trajectories[k * stride..(k + 1) * stride];
    let spread = |k: usize| -> f64 {
        (0..scores.len())
            .filter(|&j| j != k)
            .map(|j| mean_displacement(traj(k), traj(j)))
            .sum()
    };
    // In score order with a strict comparison: ties go to the better scored.
    let mut best = (usize::MAX, f64::INFINITY);
    for &k in kept {
        let s = spread(k);
        if s < best.1 {
            best = (k, s);
        }
    }
    Ok(Selection {
        index: best.0,
        scores: scores.to_vec(),
    })
}

/// Mean Euclidean distance between corresponding waypoints of two flattened polylines.
fn mean_displacement(a: &[f32], b: &[f32]) -> f64 {
    let n = a.len() / 2;
    a.chunks(2)
        .zip(b.chunks(2))
        .map(|(p, q)| ((p[0] - q[0]) as f64).hypot((p[1] - q[1]) as f64))
        .sum::<f64>()
        / n.max(1) as f64
}

/// Spearman rank correlation of two equally long score lists (average ranks for ties).
pub fn spearman(a: &[f32], b: &[f32]) -> Result<f32> {
    if a.len() != b.len() || a.len() < 2 {
        return Err(EvaluatorError::Shape {
            what: "rank correlation inputs",
            expected: "two lists of the same length >= 2".into(),
            got: format!("{} and {}", a.len(), b.len()),
        });
    }
    if a.iter().chain(b).any(|v| !v.is_finite()) {
        return Err(EvaluatorError::NonFinite {
            what: "rank correlation inputs",
        });
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let n = a.len() as f64;
    let mean = (n + 1.0) / 2.0;
    let (mut cov, mut va, mut vb) = (0.0, 0.0, 0.0);
    for (x, y) in ra.iter().zip(&rb) {
        cov += (x - mean) * (y - mean);
        va += (x - mean).powi(2);
        vb += (y - mean).powi(2);
    }
    if va == 0.0 || vb == 0.0 {
        return Ok(0.0);
    }
    Ok((cov / (va * vb).sqrt()) as f32)
}

fn ranks(v: &[f32]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&i, &j| v[i].total_cmp(&v[j]));
    let mut ranks = vec![0.0; v.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && v[order[j + 1]] == v[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            ranks[k] = rank;
        }
        i = j + 1;
    }
    ranks
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn best_is_the_argmax_with_lowest_index_on_ties() {
        assert_eq!(select_best(&[0.1, 0.7, 0.3]).unwrap().index, 1);
        assert_eq!(select_best(&[0.5, 0.9, 0.9, 0.2]).unwrap().index, 1);
        assert_eq!(select_best(&[-1.0]).unwrap().index, 0);
        assert_eq!(select_best(&[]), Err(EvaluatorError::NoCandidates));
        assert!(select_best(&[0.1, f32::NAN]).is_err());
    }

    #[test]
    fn random_selection_is_seeded_and_covers_all() {
        let scores = [0.0; 4];
        let pick = |seed| {
            select_random(&scores, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed))
                .unwrap()
                .index
        };
        assert_eq!(pick(3), pick(3));
        let seen: std::collections::HashSet<usize> = (0..64).map(pick).collect();
        assert_eq!(seen.len(), 4);
    }

    #[test]
    fn consensus_picks_the_medoid_among_the_best_scored() {
        // Four plans going left, one right: the second left plan is the medoid.
        let line = |dy: f32| -> Vec<f32> {
            (1..=4)
                .flat_map(|k| [0.25 * k as f32, dy * k as f32])
                .collect()
        };
        let flat = [line(0.10), line(0.12), line(0.15), line(0.16), line(-0.2)].concat();
        let scores = [0.0, 0.1, 0.2, 0.3, 5.0];
        assert_eq!(
            select_consensus(&scores, &flat, 4, 5, None).unwrap().index,
            1
        );
        // Keep 1: the evaluator's best; keep 2: the better of the right plan and the
        // last left one, which agrees with more.
        assert_eq!(
            select_consensus(&scores, &flat, 4, 1, None).unwrap().index,
            4
        );
        assert_eq!(
            select_consensus(&scores, &flat, 4, 2, None).unwrap().index,
            3
        );
        // More to keep than there are: all of them.
        assert_eq!(
            select_consensus(&scores, &flat, 4, 9, None).unwrap().index,
            1
        );
        // Only the eligible ones can win, the others still count: without the second
        // plan the medoid is the first; with none eligible, all are.
        let eligible = [true, false, true, true, true];
        let pick = |e: &[bool]| {
            select_consensus(&scores, &flat, 4, 5, Some(e))
                .unwrap()
                .index
        };
        assert_eq!(pick(&eligible), 0);
        assert_eq!(pick(&[false; 5]), 1);
        assert_eq!(pick(&[false, false, false, false, true]), 4);
        // Two candidates are always equally far from each other: the better scored wins,
        // and keeping one is the evaluator's choice, -0.0 and 0.0 alike.
        let two = [line(0.1), line(-0.1)].concat();
        assert_eq!(
            select_consensus(&[0.0, 1.0], &two, 4, 2, None)
                .unwrap()
                .index,
            1
        );
        assert_eq!(
            select_consensus(&[-0.0, 0.0], &two, 4, 1, None)
                .unwrap()
                .index,
            0
        );
        assert_eq!(select_best(&[-0.0, 0.0]).unwrap().index, 0);
        assert!(select_consensus(&[], &[], 4, 1, None).is_err());
        // Bad input is an error.
        assert!(select_consensus(&scores, &flat, 4, 5, Some(&[true; 4])).is_err());
        assert!(select_consensus(&scores, &flat[..32], 4, 4, None).is_err());
        assert!(select_consensus(&scores, &flat, 4, 0, None).is_err());
        let mut nan = flat.clone();
        nan[5] = f32::NAN;
        assert!(select_consensus(&scores, &nan, 4, 4, None).is_err());
        assert!(select_consensus(&[0.0, f32::NAN, 0.0, 0.0, 0.0], &flat, 4, 4, None).is_err());
    }

    #[test]
    fn spearman_of_known_orders() {
        assert!((spearman(&[1.0, 2.0, 3.0], &[10.0, 20.0, 30.0]).unwrap() - 1.0).abs() < 1e-6);
        assert!((spearman(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]).unwrap() + 1.0).abs() < 1e-6);
        // One swap among four: 1 - 6*2/(4*15) = 0.8.
        assert!(
            (spearman(&[1.0, 2.0, 3.0, 4.0], &[1.0, 3.0, 2.0, 4.0]).unwrap() - 0.8).abs() < 1e-6
        );
        assert!(spearman(&[1.0], &[1.0]).is_err());
    }
}
