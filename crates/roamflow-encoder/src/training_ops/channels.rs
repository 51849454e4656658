//! Per-channel operations of squeeze-excitation on NCHW `f32` planes: the global average
//! and the scaling by a per-(image, channel) gate, forward and backward, one plane per
//! rayon work item (each sum over a plane taken by one thread, in order).

use rayon::prelude::*;

use super::lanes::{dot, sum};

/// Planes a rayon task takes at least (about 16k values).
fn min_planes(hw: usize) -> usize {
    (16_384 / hw.max(1)).max(1)
}

/// The mean of each `hw`-value plane of `x`.
pub(crate) fn plane_means(x: &[f32], hw: usize) -> Vec<f32> {
    x.par_chunks(hw)
        .with_min_len(min_planes(hw))
        .map(|p| sum(p) / hw as f32)
        .collect()
}

/// The gradient of [`plane_means`]: each plane filled with its mean's gradient over `hw`.
pub(crate) fn plane_means_grad(dmean: &[f32], hw: usize) -> Vec<f32> {
    let mut dx = vec![0.0f32; dmean.len() * hw];
    dx.par_chunks_mut(hw)
        .with_min_len(min_planes(hw))
        .zip(dmean.par_iter())
        .for_each(|(p, &d)| p.fill(d / hw as f32));
    dx
}

/// Each `hw`-value plane `i` of `x` times `gate[i]`.
pub(crate) fn scale_planes(x: &[f32], gate: &[f32], hw: usize) -> Vec<f32> {
    let mut y = vec![0.0f32; x.len()];
    y.par_chunks_mut(hw)
        .with_min_len(min_planes(hw))
        .zip(x.par_chunks(hw))
        .zip(gate.par_iter())
        .for_each(|((out, p), &g)| {
            for (o, &v) in out.iter_mut().zip(p) {
                *o = v * g;
            }
        });
    y
}

/// The gradients of [`scale_planes`] given `dy`: with respect to `x` (`dy` scaled by the
/// gate) when `input`, and to the gate (each plane's `sum(dy * x)`) when `gate_grad`.
pub(crate) fn scale_planes_grad(
    x: &[f32],
    gate: &[f32],
    dy: &[f32],
    hw: usize,
    input: bool,
    gate_grad: bool,
) -> (Option<Vec<f32>>, Option<Vec<f32>>) {
    let dx = input.then(|| scale_planes(dy, gate, hw));
    let dgate = gate_grad.then(|| {
        dy.par_chunks(hw)
            .with_min_len(min_planes(hw))
            .zip(x.par_chunks(hw))
            .map(|(d, p)| dot(d, p))
            .collect()
    });
    (dx, dgate)
}
