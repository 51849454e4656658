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
