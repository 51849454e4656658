//! GroupNorm, optionally followed by SiLU, on NCHW `f32` tensors: forward and backward with
//! one rayon work item per `(image, group)`, whose channels are contiguous in NCHW.
//!
//! Statistics are the segment's mean and biased variance, as burn's `GroupNorm`. The
//! backward recomputes the pre-activation from the input, the statistics kept from the
//! forward and the affine parameters; per-channel parameter gradients are summed per
//! image and then over images in batch order, so results do not depend on the thread
//! count.

use rayon::prelude::*;

use super::lanes::{affine_act, centered_squares, dot, sum};
use super::tensors::AffineGrads;
use crate::kernels::{madd, sigmoid};

/// The extents of one `[b, c, hw]` activation in `groups` groups.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Groups {
    pub batch: usize,
    pub channels: usize,
    pub hw: usize,
    pub groups: usize,
}

impl Groups {
    fn per_group(&self) -> usize {
        self.channels / self.groups
    }

    fn segment(&self) -> usize {
        self.per_group() * self.hw
    }
}

simd_kernel! {
    /// Over one plane with `xhat = (x - mean) * inv_std`: writes `gxh = gamma * g` into `out`,
    /// where `g` is the gradient reaching the pre-activation `y = xhat * gamma + beta`, and
    /// returns `(sum g, sum g * xhat)` (the parameter gradients' parts).
    #[allow(clippy::too_many_arguments)]
    fn plane_grad<FMA>(
        x: &[f32],
        dout: &[f32],
        mean: f32,
        inv_std: f32,
        gamma: f32,
        beta: f32,
        act: bool,
        out: &mut [f32],
    ) -> (f32, f32) {
        let mut sg = [0.0f32; 8];
        let mut sgx = [0.0f32; 8];
        for (i, ((o, &v), &d)) in out.iter_mut().zip(x).zip(dout).enumerate() {
            let xhat = (v - mean) * inv_std;
            let g = if act {
                let y = madd::<FMA>(xhat, gamma, beta);
                let s = sigmoid::<FMA>(y);
                d * s * madd::<FMA>(y, 1.0 - s, 1.0)
            } else {
                d
            };
            sg[i % 8] += g;
            sgx[i % 8] = madd::<FMA>(g, xhat, sgx[i % 8]);
            *o = g * gamma;
        }
        (sg.iter().sum(), sgx.iter().sum())
    }
}

/// The forward pass's outputs.
pub(crate) struct Forward {
    /// `act(group_norm(x))`, `[b, c, hw]`.
    pub output: Vec<f32>,
    /// Per-`(image, group)` mean, `[b, groups]`.
    pub mean: Vec<f32>,
    /// Per-`(image, group)` `1 / sqrt(var + eps)`, `[b, groups]`.
    pub inv_std: Vec<f32>,
}

/// GroupNorm with per-channel `gamma` and `beta`, then SiLU when `act`.
pub(crate) fn forward(
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    epsilon: f32,
    act: bool,
    p: Groups,
) -> Forward {
    let (seg, pg) = (p.segment(), p.per_group());
    let n = seg as f32;
    let mut output = vec![0.0f32; p.batch * p.channels * p.hw];
    let mut stats = vec![(0.0f32, 0.0f32); p.batch * p.groups];
    output
        .par_chunks_mut(seg)
        .zip(x.par_chunks(seg))
        .zip(stats.par_iter_mut())
        .enumerate()
        .for_each(|(i, ((out, xs), st))| {
            let mean = sum(xs) / n;
            let inv_std = 1.0 / (centered_squares(xs, mean) / n + epsilon).sqrt();
            *st = (mean, inv_std);
            let g = i % p.groups;
            for (j, (o, xp)) in out
                .chunks_exact_mut(p.hw)
                .zip(xs.chunks_exact(p.hw))
                .enumerate()
            {
                let c = g * pg + j;
                let scale = gamma[c] * inv_std;
                affine_act(xp, scale, beta[c] - mean * scale, act, o);
            }
        });
    let (mean, inv_std) = stats.into_iter().unzip();
    Forward {
        output,
        mean,
        inv_std,
    }
}

/// Gradients of [`forward`] given the gradient of its output.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    mean: &[f32],
    inv_std: &[f32],
    act: bool,
    dout: &[f32],
    p: Groups,
) -> AffineGrads {
    let (seg, pg) = (p.segment(), p.per_group());
    let n = seg as f32;
    let mut dx = vec![0.0f32; p.batch * p.channels * p.hw];
    // Per (image, channel): (sum g, sum g * xhat), for the parameter gradients.
    let mut channel_sums = vec![(0.0f32, 0.0f32); p.batch * p.channels];
    dx.par_chunks_mut(seg)
        .zip(channel_sums.par_chunks_mut(pg))
        .enumerate()
        .for_each(|(i, (d, sums))| {
            let g = i % p.groups;
            let (m, inv) = (mean[i], inv_std[i]);
            let xs = &x[i * seg..(i + 1) * seg];
            let ds = &dout[i * seg..(i + 1) * seg];
            for (j, sum) in sums.iter_mut().enumerate() {
                let c = g * pg + j;
                let r = j * p.hw..(j + 1) * p.hw;
                *sum = plane_grad(
                    &xs[r.clone()],
                    &ds[r.clone()],
                    m,
                    inv,
                    gamma[c],
                    beta[c],
                    act,
                    &mut d[r],
                );
            }
            // d holds gxh = gamma * g; the segment's means of gxh and gxh * xhat.
            let sum_gxh = sum(d);
            let mean_gxh = sum_gxh / n;
            // sum(gxh * xhat) = inv * (sum(gxh * x) - mean * sum(gxh)).
            let mean_gxh_xhat = inv * (dot(d, xs) - m * sum_gxh) / n;
            for (o, &v) in d.iter_mut().zip(xs) {
                let xhat = (v - m) * inv;
                *o = inv * (*o - mean_gxh - xhat * mean_gxh_xhat);
            }
        });
    let mut beta_grad = vec![0.0f32; p.channels];
    let mut gamma_grad = vec![0.0f32; p.channels];
    for image in channel_sums.chunks_exact(p.channels) {
        for ((bg, gg), &(sg, sgx)) in beta_grad.iter_mut().zip(gamma_grad.iter_mut()).zip(image) {
            *bg += sg;
            *gg += sgx;
        }
    }
    AffineGrads {
        x: dx,
        gamma: gamma_grad,
        beta: beta_grad,
    }
}
