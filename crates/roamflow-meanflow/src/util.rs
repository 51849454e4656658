//! Host-side helpers: seeded random numbers, tensor <-> `Vec` conversion and input checks.
//!
//! Every random number in this crate is drawn on the host from an RNG the caller seeds, then
//! uploaded; the backend's own (global) generator is never used, so the same seed gives the
//! same numbers on every device and in every test thread.

use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal, Uniform};

use crate::error::{MeanFlowError, Result};

/// `n` standard normal numbers.
pub(crate) fn randn_vec(rng: &mut impl Rng, n: usize) -> Vec<f32> {
    (0..n).map(|_| StandardNormal.sample(rng)).collect()
}

/// `n` numbers uniform in `[-bound, bound)`.
pub(crate) fn uniform_vec(rng: &mut impl Rng, n: usize, bound: f32) -> Vec<f32> {
    if bound <= 0.0 {
        return vec![0.0; n];
    }
    let dist = Uniform::new(-bound, bound).expect("bound is positive and finite");
    (0..n).map(|_| dist.sample(rng)).collect()
}

/// A standard normal tensor of the given shape, drawn from `rng`.
pub fn randn<const D: usize>(rng: &mut impl Rng, shape: [usize; D], device: &Device) -> Tensor<D> {
    let n = shape.iter().product();
    Tensor::from_data(TensorData::new(randn_vec(rng, n), shape), device)
}

/// The paper-size UNet ([`UnetConfig::default`](crate::UnetConfig), its seeded weights)
/// on `device` without autodiff, and one random condition row: what the generator
/// benchmarks of this crate and of its users time.
pub fn paper_unet_and_condition(device: &Device) -> Result<(crate::ConditionalUnet1D, Tensor<2>)> {
    use burn::module::Module;
    use rand::SeedableRng;
    let config = crate::UnetConfig::default();
    let model = config.init(device)?.valid();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    Ok((model, randn(&mut rng, [1, config.cond_dim], device)))
}

/// A tensor from host values (`values.len()` must equal the product of `shape`).
pub fn tensor_from<const D: usize>(
    values: Vec<f32>,
    shape: [usize; D],
    device: &Device,
) -> Tensor<D> {
    Tensor::from_data(TensorData::new(values, shape), device)
}

/// Reads a float tensor back to the host as `f32` values (row-major).
pub fn to_vec<const D: usize>(tensor: Tensor<D>) -> Result<Vec<f32>> {
    tensor
        .into_data()
        .try_into_vec_as::<f32>()
        .map_err(|e| MeanFlowError::Data(format!("{e:?}")))
}

/// Checks that `tensor` has exactly `expected` dims (`None` = any size).
pub fn check_dims<const D: usize>(
    what: &str,
    tensor: &Tensor<D>,
    expected: [Option<usize>; D],
) -> Result<()> {
    let dims = tensor.dims();
    let ok = dims
        .iter()
        .zip(expected.iter())
        .all(|(d, e)| e.is_none_or(|e| e == *d));
    if ok {
        Ok(())
    } else {
        let text: Vec<String> = expected
            .iter()
            .enumerate()
            .map(|(i, e)| match e {
                Some(n) => n.to_string(),
                None if i == 0 => "B".to_string(),
                None => "_".to_string(),
            })
            .collect();
        Err(MeanFlowError::shape(
            what,
            format!("[{}]", text.join(", ")),
            &dims,
        ))
    }
}

/// Fails when `tensor` holds NaN or infinite values (one small reduction and a host read).
pub fn check_finite<const D: usize>(what: &str, tensor: &Tensor<D>) -> Result<()> {
    let finite = tensor
        .clone()
        .is_finite()
        .all()
        .into_data()
        .try_into_vec::<bool>()
        .map_err(|e| MeanFlowError::Data(format!("{e:?}")))?;
    if finite.first().copied().unwrap_or(true) {
        Ok(())
    } else {
        Err(MeanFlowError::NonFinite { what: what.into() })
    }
}

/// Repeats every row of `cond` `n` times in place: `[B, C] -> [B * n, C]` with the copies of
/// row `b` at rows `b * n .. (b + 1) * n`.
pub fn repeat_rows(cond: Tensor<2>, n: usize) -> Tensor<2> {
    let [b, c] = cond.dims();
    if n == 1 {
        return cond;
    }
    if c == 0 {
        // An unconditional model's empty condition (burn's unsqueeze fails on a zero-width
        // tensor).
        return Tensor::zeros([b * n, 0], &cond.device());
    }
    cond.unsqueeze_dim::<3>(1)
        .repeat_dim(1, n)
        .reshape([b * n, c])
}
