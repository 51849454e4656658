//! Deterministic inputs and the tolerance check the kernels' tests share.

/// Deterministic values in about `[-2, 2]`.
pub(super) fn wave(n: usize, phase: f32) -> Vec<f32> {
    (0..n)
        .map(|i| 2.0 * (i as f32 * 0.37 + phase).sin())
        .collect()
}

pub(super) fn close(got: &[f32], want: &[f32]) {
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() <= 2e-6 * (1.0 + w.abs()), "{g} vs {w}");
    }
}
