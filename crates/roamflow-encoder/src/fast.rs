//! A fused inference pass for Flex: BatchNorm (as a per-channel affine map), optionally
//! followed by SiLU, over an NCHW tensor in one sweep over its values.
//!
//! burn-flex evaluates `sigmoid` with a branchy scalar `exp` (about 15 ns per value on this
//! machine, more than the convolution before it), so [`norm_silu`] replaces
//! `silu(batch_norm(x))` with a branchless, auto-vectorised `exp` (Cephes' `expf`
//! polynomial, relative error below 2e-7) when the tensor lives on a plain (non-autodiff)
//! Flex device. Training and other devices keep burn's own ops.

use burn::tensor::{Device, Tensor, TensorData};

/// `exp(x)` for `x` in about `[-87, 88]` (clamped outside), branchless.
#[inline(always)]
fn exp_fast(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest with the 1.5 * 2^23 trick: `f32::round`/`floor` are library calls
    // without SSE4.1 and would stop the loop from vectorising.
    const MAGIC: f32 = 12_582_912.0;
    let n = (x * std::f32::consts::LOG2_E + MAGIC) - MAGIC;
    let r = x - n * 0.693_359_4 - n * -2.121_944_4e-4;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let y = p * r * r + r + 1.0;
    // 2^n from the low mantissa bits of `n + 127 + MAGIC` (no float-to-int cast).
    y * f32::from_bits((n + (127.0 + MAGIC)).to_bits() << 23)
}

/// Whether the fused path applies to tensors on `device`.
pub(crate) fn applies(device: &Device) -> bool {
    !device.is_autodiff() && *device == Device::flex()
}

/// `silu(x * scale[c] + shift[c])` over `[B, C, H, W]`; `scale`/`shift` of length `C`, or
/// plain SiLU when `None`.
pub(crate) fn norm_silu(x: Tensor<4>, affine: Option<(&[f32], &[f32])>) -> Tensor<4> {
    norm_act(x, affine, true)
}

/// `x * scale[c] + shift[c]` over `[B, C, H, W]`, followed by SiLU when `act`.
pub(crate) fn norm_act(x: Tensor<4>, affine: Option<(&[f32], &[f32])>, act: bool) -> Tensor<4> {
    let device = x.device();
    let [b, c, h, w] = x.dims();
    let hw = h * w;
    let mut data = x.into_data().convert::<f32>();
    if let Ok(v) = data.as_mut_slice::<f32>() {
        for (i, plane) in v.chunks_exact_mut(hw).enumerate() {
            let (s, t) = match affine {
                Some((s, t)) => (s[i % c], t[i % c]),
                None => (1.0, 0.0),
            };
            if act {
                for e in plane.iter_mut() {
                    let y = *e * s + t;
                    *e = y / (1.0 + exp_fast(-y));
                }
            } else {
                for e in plane.iter_mut() {
                    *e = *e * s + t;
                }
            }
        }
    }
    Tensor::from_data(
        TensorData::new(data.try_into_vec::<f32>().unwrap_or_default(), [b, c, h, w]),
        &device,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;
    use burn::tensor::activation::silu;

    #[test]
    fn exp_fast_matches_std() {
        let mut worst = 0.0f32;
        for i in -8700..8800 {
            let x = i as f32 * 0.01 + 0.003;
            let rel = ((exp_fast(x) - x.exp()) / x.exp()).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 5e-7, "relative error {worst}");
        assert!(exp_fast(-1000.0) > 0.0 && exp_fast(-1000.0) < 1e-37);
        assert!(exp_fast(1000.0).is_finite());
    }

    #[test]
    fn fused_pass_matches_burn_ops() {
        let device = Device::flex();
        let x = Tensor::<4>::random([2, 3, 5, 4], Distribution::Normal(0.0, 4.0), &device);
        let (s, t) = ([0.5f32, -2.0, 1.5], [0.1f32, 0.0, -3.0]);
        let st = Tensor::<1>::from_floats(s, &device).reshape([1, 3, 1, 1]);
        let tt = Tensor::<1>::from_floats(t, &device).reshape([1, 3, 1, 1]);
        let want: Vec<f32> = silu(x.clone() * st + tt).into_data().try_to_vec().unwrap();
        let got: Vec<f32> = norm_silu(x.clone(), Some((&s, &t)))
            .into_data()
            .try_to_vec()
            .unwrap();
        for (a, b) in want.iter().zip(&got) {
            assert!((a - b).abs() <= 1e-6 * (1.0 + a.abs()), "{a} vs {b}");
        }
        let want: Vec<f32> = silu(x.clone()).into_data().try_to_vec().unwrap();
        let got: Vec<f32> = norm_silu(x, None).into_data().try_to_vec().unwrap();
        for (a, b) in want.iter().zip(&got) {
            assert!((a - b).abs() <= 1e-6 * (1.0 + a.abs()), "{a} vs {b}");
        }
    }
}
