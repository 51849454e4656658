//! The folded layers: 1x1, depthwise and stem convolutions with their BatchNorm folded in
//! (or a GroupNorm kept, applied per image), squeeze-excitation, and the MBConv block.

use super::workspace::slot;
use crate::kernels::{self, Window};

/// A 1x1 convolution with its norm folded in: `y = x w + bias`, `w` row-major
/// `[c_in, c_out]`.
#[derive(Clone, Debug)]
pub(super) struct Pointwise {
    pub(super) c_in: usize,
    pub(super) c_out: usize,
    pub(super) weight: Vec<f32>,
    pub(super) bias: Vec<f32>,
    /// A GroupNorm after the convolution (then `weight` is unscaled and `bias` zero).
    pub(super) group: Option<GroupStats>,
}

/// A depthwise kxk convolution with its norm folded in; `weight` is `[k * k, c]`.
#[derive(Clone, Debug)]
pub(super) struct Depthwise {
    pub(super) window: Window,
    pub(super) weight: Vec<f32>,
    pub(super) bias: Vec<f32>,
    /// As in [`Pointwise`].
    pub(super) group: Option<GroupStats>,
}

/// The stem: a dense kxk convolution as a GEMM over patches, `weight` `[k * k * c_in,
/// c_out]` with rows ordered `(ky, kx, channel)`.
#[derive(Clone, Debug)]
pub(super) struct Stem {
    pub(super) window: Window,
    pub(super) c_in: usize,
    pub(super) c_out: usize,
    pub(super) weight: Vec<f32>,
    pub(super) bias: Vec<f32>,
    /// As in [`Pointwise`].
    pub(super) group: Option<GroupStats>,
}

/// A GroupNorm, which cannot be folded (its statistics come from the input): normalised
/// per sample over each group of `c / groups` channels and all pixels, then `gamma`,
/// `beta` per channel.
#[derive(Clone, Debug)]
pub(super) struct GroupStats {
    pub(super) groups: usize,
    pub(super) gamma: Vec<f32>,
    pub(super) beta: Vec<f32>,
    pub(super) eps: f32,
}

impl GroupStats {
    /// Normalises `x` (`[rows, c]`, one sample's activation) in place, then SiLU when `act`.
    /// `scratch` holds `4 c` values.
    pub(super) fn apply(&self, x: &mut [f32], act: bool, scratch: &mut Vec<f32>) {
        let c = self.gamma.len();
        let rows = x.len() / c;
        let per_group = c / self.groups;
        let count = (rows * per_group) as f32;
        let buf = slot(scratch, 4 * c);
        buf.fill(0.0);
        let (sums, rest) = buf.split_at_mut(c);
        let (mean, rest) = rest.split_at_mut(c);
        let (scale, shift) = rest.split_at_mut(c);
        kernels::add_column_sums(x, sums);
        for g in 0..self.groups {
            let channels = g * per_group..(g + 1) * per_group;
            let m = sums[channels.clone()].iter().sum::<f32>() / count;
            mean[channels].fill(m);
        }
        // Two passes, as burn: the variance of the centred values.
        sums.fill(0.0);
        kernels::add_centered_squares(x, mean, sums);
        for g in 0..self.groups {
            let channels = g * per_group..(g + 1) * per_group;
            let var = sums[channels.clone()].iter().sum::<f32>() / count;
            let inv = 1.0 / (var + self.eps).sqrt();
            for ch in channels {
                scale[ch] = self.gamma[ch] * inv;
                shift[ch] = self.beta[ch] - mean[ch] * scale[ch];
            }
        }
        kernels::scale_columns(x, scale);
        if act {
            kernels::bias_silu(x, shift);
        } else {
            kernels::bias_add(x, shift, None);
        }
    }
}

/// Squeeze-excitation: `w1` `[c_se, c]`, `w2t` `[c_se, c]` (the excite weight transposed).
#[derive(Clone, Debug)]
pub(super) struct SqueezeExcite {
    pub(super) c_se: usize,
    pub(super) w1: Vec<f32>,
    pub(super) b1: Vec<f32>,
    pub(super) w2t: Vec<f32>,
    pub(super) b2: Vec<f32>,
}

#[derive(Clone, Debug)]
pub(super) struct Block {
    pub(super) expand: Option<Pointwise>,
    pub(super) depthwise: Depthwise,
    pub(super) se: SqueezeExcite,
    pub(super) project: Pointwise,
    pub(super) residual: bool,
}
