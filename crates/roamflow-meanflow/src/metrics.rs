//! Sample-quality metrics on the host.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::error::{MeanFlowError, Result};
use crate::util::randn_vec;

/// Sliced Wasserstein-2 distance between two point sets of dimension `dim` (row-major, `a`
/// and `b` may have different sizes):
///
/// `SW2 = sqrt(mean_θ W2²(θ·a, θ·b))` over `projections` random unit directions θ drawn
/// from `seed`; each 1-D W2² is computed exactly between the empirical quantile functions
/// (on the union of both sets' quantile levels).
///
/// Same seed, same directions: distances computed with one seed are comparable.
pub fn sliced_wasserstein(
    a: &[f32],
    b: &[f32],
    dim: usize,
    projections: usize,
    seed: u64,
) -> Result<f64> {
    if dim == 0 || projections == 0 {
        return Err(MeanFlowError::config(
            "dim/projections",
            "must both be >= 1",
        ));
    }
    for (name, set) in [("a", a), ("b", b)] {
        if set.is_empty() || set.len() % dim != 0 {
            return Err(MeanFlowError::shape(
                name,
                format!("a non-empty multiple of dim = {dim} values"),
                &[set.len()],
            ));
        }
        if set.iter().any(|x| !x.is_finite()) {
            return Err(MeanFlowError::NonFinite { what: name.into() });
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut total = 0.0;
    let mut pa = vec![0.0f64; a.len() / dim];
    let mut pb = vec![0.0f64; b.len() / dim];
    for _ in 0..projections {
        let mut theta: Vec<f64> = randn_vec(&mut rng, dim)
            .into_iter()
            .map(f64::from)
            .collect();
        let norm = theta.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-12);
        theta.iter_mut().for_each(|x| *x /= norm);
        project(a, &theta, &mut pa);
        project(b, &theta, &mut pb);
        total += w2_squared_1d(&mut pa, &mut pb);
    }
    Ok((total / projections as f64).sqrt())
}

fn project(points: &[f32], theta: &[f64], out: &mut [f64]) {
    for (o, p) in out.iter_mut().zip(points.chunks_exact(theta.len())) {
        *o = p.iter().zip(theta).map(|(x, t)| *x as f64 * t).sum();
    }
}

/// Exact squared W2 between two 1-D empirical distributions (sorts in place).
fn w2_squared_1d(a: &mut [f64], b: &mut [f64]) -> f64 {
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (na, nb) = (a.len() as f64, b.len() as f64);
    let (mut i, mut j) = (0usize, 0usize);
    let mut level = 0.0f64;
    let mut acc = 0.0;
    while i < a.len() && j < b.len() {
        let next_a = (i + 1) as f64 / na;
        let next_b = (j + 1) as f64 / nb;
        let next = next_a.min(next_b);
        let diff = a[i] - b[j];
        acc += (next - level) * diff * diff;
        level = next;
        if next_a <= next {
            i += 1;
        }
        if next_b <= next {
            j += 1;
        }
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_sets_are_at_distance_zero() {
        let a = [0.0, 1.0, 2.0, -1.0, 0.5, 0.25];
        assert_eq!(sliced_wasserstein(&a, &a, 2, 16, 1).unwrap(), 0.0);
    }

    #[test]
    fn a_shift_is_measured_exactly() {
        // Shifting every point by s moves each projection by s·θ; mean over θ of (s·θ)² is
        // |s|² / dim in expectation. In 1-D it is exactly |s|.
        let a: Vec<f32> = (0..50).map(|i| i as f32 * 0.1).collect();
        let b: Vec<f32> = a.iter().map(|x| x + 0.7).collect();
        let d = sliced_wasserstein(&a, &b, 1, 4, 3).unwrap();
        assert!((d - 0.7).abs() < 1e-5, "{d}");
    }

    #[test]
    fn unequal_sizes_use_quantiles() {
        // {0, 1} against {0, 0.5, 1, ...}: the 1-D W2 between U{0,1} and U{0,1/3,2/3,1}.
        let a = [0.0f32, 1.0];
        let b = [0.0f32, 1.0 / 3.0, 2.0 / 3.0, 1.0];
        let d = sliced_wasserstein(&a, &b, 1, 1, 0).unwrap();
        // Levels: [0,.25]: 0 vs 0; [.25,.5]: 0 vs 1/3; [.5,.75]: 1 vs 2/3; [.75,1]: 1 vs 1.
        let expected = (0.25 * (1.0f64 / 9.0) * 2.0).sqrt();
        assert!((d - expected).abs() < 1e-6, "{d} vs {expected}");
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(sliced_wasserstein(&[1.0, 2.0, 3.0], &[1.0, 2.0], 2, 4, 0).is_err());
        assert!(sliced_wasserstein(&[f32::NAN, 2.0], &[1.0, 2.0], 2, 4, 0).is_err());
        assert!(sliced_wasserstein(&[], &[1.0, 2.0], 2, 4, 0).is_err());
    }
}
