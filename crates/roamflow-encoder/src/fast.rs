//! A fused inference pass for Flex: BatchNorm (as a per-channel affine map), optionally
//! followed by SiLU, over an NCHW tensor in one sweep over its values.
//!
//! burn-flex evaluates `sigmoid` with a branchy scalar `exp` (about 15 ns per value on this
//! machine, more than the convolution before it), so [`norm_silu`] replaces
//! `silu(batch_norm(x))` with a branchless, auto-vectorised `exp` (Cephes' `expf`
//! polynomial, relative error below 2e-7) when the tensor lives on a plain (non-autodiff)
//! Flex device. Training and other devices keep burn's own ops.

use burn::tensor::{Device, Tensor, TensorData};

use crate::kernels::{madd, silu};

simd_kernel! {
    /// NCHW planes of `hw` values, channel `i % scale.len()` for plane `i`:
    /// `x * scale + shift`, then SiLU when `act`.
    fn planes_affine_act<FMA>(v: &mut [f32], hw: usize, scale: &[f32], shift: &[f32], act: bool) {
        let c = scale.len();
        for (i, plane) in v.chunks_exact_mut(hw).enumerate() {
            let (s, t) = (scale[i % c], shift[i % c]);
            if act {
                for e in plane.iter_mut() {
                    *e = silu::<FMA>(madd::<FMA>(*e, s, t));
                }
            } else {
                for e in plane.iter_mut() {
                    *e = madd::<FMA>(*e, s, t);
                }
            }
        }
    }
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
        let ones = vec![1.0; c];
        let zeros = vec![0.0; c];
        let (scale, shift) = affine.unwrap_or((&ones, &zeros));
        planes_affine_act(v, hw, scale, shift, act);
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
