//! BatchNorm with batch statistics, optionally followed by SiLU, on NCHW `f32` tensors:
//! the forward pass and its gradients in two sweeps each.
//!
//! burn's `batch_norm_train` and its backward are built from a dozen element-wise Flex ops,
//! each allocating a tensor, and SiLU adds a scalar `exp` per value and three more ops
//! backward. Here the statistics are two passes per channel (the sum, then the centred
//! squares), the output one pass per plane,
//! and the backward recomputes the pre-activation from the input and the statistics
//! instead of storing it. The statistics follow burn's convention: the mean and the
//! *biased* variance, both returned for the running averages.
//!
//! Each channel's sums are taken by one thread in a fixed order, so results do not depend
//! on the thread count.

use rayon::prelude::*;

use super::lanes::{affine_act, centered_squares, sum};
use super::tensors::AffineGrads;
use crate::kernels::{madd, sigmoid};

/// The extents of one `[b, c, hw]` activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Planes {
    pub batch: usize,
    pub channels: usize,
    pub hw: usize,
}

impl Planes {
    fn count(&self) -> usize {
        self.batch * self.channels * self.hw
    }

    /// Planes a rayon task takes at least (about 16k values).
    fn min_planes(&self) -> usize {
        (16_384 / self.hw.max(1)).max(1)
    }

    /// Channels a rayon task takes at least.
    fn min_channels(&self) -> usize {
        (16_384 / (self.hw * self.batch).max(1)).max(1)
    }

    /// The index range of plane `(b, c)`.
    fn plane(&self, b: usize, c: usize) -> std::ops::Range<usize> {
        let start = (b * self.channels + c) * self.hw;
        start..start + self.hw
    }
}

simd_kernel! {
    /// Over one plane, with `xhat = (x - mean) * inv_std` and `y = xhat * gamma + beta`:
    /// writes the gradient reaching `y`, `g = dout * silu'(y)` (or `dout` without the
    /// activation), into `g`, and returns `(sum g, sum g * xhat)`.
    #[allow(clippy::too_many_arguments)]
    fn pre_activation_grad_plane<FMA>(
        x: &[f32],
        dout: &[f32],
        mean: f32,
        inv_std: f32,
        gamma: f32,
        beta: f32,
        act: bool,
        g: &mut [f32],
    ) -> (f32, f32) {
        if act {
            for ((o, &v), &d) in g.iter_mut().zip(x).zip(dout) {
                let y = madd::<FMA>((v - mean) * inv_std, gamma, beta);
                let s = sigmoid::<FMA>(y);
                *o = d * s * madd::<FMA>(y, 1.0 - s, 1.0);
            }
        } else {
            g.copy_from_slice(dout);
        }
        // Eight lanes of partial sums, so that the reductions vectorise.
        let mut sg = [0.0f32; 8];
        let mut sgx = [0.0f32; 8];
        let body = x.len() - x.len() % 8;
        for (x8, g8) in x[..body].chunks_exact(8).zip(g[..body].chunks_exact(8)) {
            for l in 0..8 {
                sg[l] += g8[l];
                sgx[l] = madd::<FMA>(g8[l], (x8[l] - mean) * inv_std, sgx[l]);
            }
        }
        let (mut tg, mut tgx) = (0.0f32, 0.0f32);
        for (&v, &gv) in x[body..].iter().zip(&g[body..]) {
            tg += gv;
            tgx = madd::<FMA>(gv, (v - mean) * inv_std, tgx);
        }
        (sg.iter().sum::<f32>() + tg, sgx.iter().sum::<f32>() + tgx)
    }
}

simd_kernel! {
    /// One plane of the input gradient, in place over `g` (from
    /// [`pre_activation_grad_plane`]): `dx = gamma * inv_std * (g - mean(g) - xhat * mean(g * xhat))`.
    fn input_grad_plane<FMA>(x: &[f32], mean: f32, inv_std: f32, scale: f32, mean_g: f32, mean_gx: f32, g: &mut [f32]) {
        for (o, &v) in g.iter_mut().zip(x) {
            let xhat = (v - mean) * inv_std;
            *o = scale * (*o - mean_g - xhat * mean_gx);
        }
    }
}

/// The forward pass's outputs.
pub(crate) struct Forward {
    /// `act(batch_norm(x))`, `[b, c, hw]`.
    pub output: Vec<f32>,
    /// Per-channel batch mean.
    pub mean: Vec<f32>,
    /// Per-channel biased batch variance.
    pub variance: Vec<f32>,
}

/// BatchNorm with the batch's statistics, then SiLU when `act`.
pub(crate) fn forward(
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    epsilon: f32,
    act: bool,
    p: Planes,
) -> Forward {
    let n = (p.batch * p.hw) as f32;
    let mut stats = vec![(0.0f32, 0.0f32); p.channels];
    stats
        .par_iter_mut()
        .with_min_len(p.min_channels())
        .enumerate()
        .for_each(|(c, (mean, var))| {
            let m = (0..p.batch).map(|b| sum(&x[p.plane(b, c)])).sum::<f32>() / n;
            let v = (0..p.batch)
                .map(|b| centered_squares(&x[p.plane(b, c)], m))
                .sum::<f32>()
                / n;
            *mean = m;
            *var = v;
        });
    let (mean, variance): (Vec<f32>, Vec<f32>) = stats.into_iter().unzip();
    let scale: Vec<f32> = (0..p.channels)
        .map(|c| gamma[c] / (variance[c] + epsilon).sqrt())
        .collect();
    let shift: Vec<f32> = (0..p.channels)
        .map(|c| beta[c] - mean[c] * scale[c])
        .collect();
    let mut output = vec![0.0f32; p.count()];
    output
        .par_chunks_mut(p.hw)
        .with_min_len(p.min_planes())
        .enumerate()
        .for_each(|(i, plane)| {
            let c = i % p.channels;
            affine_act(&x[i * p.hw..(i + 1) * p.hw], scale[c], shift[c], act, plane);
        });
    Forward {
        output,
        mean,
        variance,
    }
}

/// Gradients of [`forward`] given the gradient of its output, from the input, the
/// parameters and the statistics it returned. The gradient reaching the pre-activation is
/// computed once per value, with each plane's sums, and the input gradient is formed in
/// place over it; the per-plane sums are added up per channel in batch order.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    x: &[f32],
    gamma: &[f32],
    beta: &[f32],
    mean: &[f32],
    variance: &[f32],
    epsilon: f32,
    act: bool,
    dout: &[f32],
    p: Planes,
) -> AffineGrads {
    let n = (p.batch * p.hw) as f32;
    let inv_std: Vec<f32> = variance
        .iter()
        .map(|v| 1.0 / (v + epsilon).sqrt())
        .collect();
    let mut dx = vec![0.0f32; p.count()];
    let mut plane_sums = vec![(0.0f32, 0.0f32); p.batch * p.channels];
    dx.par_chunks_mut(p.hw)
        .zip(plane_sums.par_iter_mut())
        .with_min_len(p.min_planes())
        .enumerate()
        .for_each(|(i, (g, sums))| {
            let c = i % p.channels;
            let r = i * p.hw..(i + 1) * p.hw;
            *sums = pre_activation_grad_plane(
                &x[r.clone()],
                &dout[r],
                mean[c],
                inv_std[c],
                gamma[c],
                beta[c],
                act,
                g,
            );
        });
    let mut beta_grad = vec![0.0f32; p.channels];
    let mut gamma_grad = vec![0.0f32; p.channels];
    for image in plane_sums.chunks_exact(p.channels) {
        for ((bg, gg), &(sg, sgx)) in beta_grad.iter_mut().zip(gamma_grad.iter_mut()).zip(image) {
            *bg += sg;
            *gg += sgx;
        }
    }
    dx.par_chunks_mut(p.hw)
        .with_min_len(p.min_planes())
        .enumerate()
        .for_each(|(i, g)| {
            let c = i % p.channels;
            input_grad_plane(
                &x[i * p.hw..(i + 1) * p.hw],
                mean[c],
                inv_std[c],
                gamma[c] * inv_std[c],
                beta_grad[c] / n,
                gamma_grad[c] / n,
                g,
            );
        });
    AffineGrads {
        x: dx,
        gamma: gamma_grad,
        beta: beta_grad,
    }
}
