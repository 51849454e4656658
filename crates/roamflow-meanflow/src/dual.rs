//! Forward-mode differentiation by dual numbers: every layer of this crate's networks maps a
//! value *and* its directional derivative (its tangent) in one pass.
//!
//! burn has first-order reverse-mode autodiff only, but MeanFlow's target needs the JVP
//! `du/dt = v · ∂u/∂z + ∂u/∂t` (see [`crate::jvp`]). The networks here are built from layers
//! with closed-form derivatives (linear maps, convolutions, GroupNorm, Mish, SiLU, FiLM and
//! sinusoidal embeddings), so the exact JVP is one extra "tangent" pass alongside the
//! forward pass. A [`Dual`] whose tangent is `None` is an ordinary forward pass: the same code
//! computes both, so the primal output of the tangent pass is bit-for-bit the plain forward.
//!
//! Naming rule: a function here is named after the layer it differentiates and takes the
//! layer plus a [`Dual`] input.

use burn::nn::Linear;
use burn::tensor::activation;
use burn::tensor::module::linear as linear_op;
use burn::tensor::{Tensor, TensorData};

/// A tensor and, optionally, its tangent (its directional derivative along the tangent
/// direction of the inputs). `None` means the tangent is zero (a constant).
#[derive(Clone, Debug)]
pub struct Dual<const D: usize> {
    /// The value.
    pub primal: Tensor<D>,
    /// The derivative of the value along the input tangent; `None` for a constant.
    pub tangent: Option<Tensor<D>>,
}

impl<const D: usize> Dual<D> {
    /// A value with a tangent.
    pub fn new(primal: Tensor<D>, tangent: Tensor<D>) -> Self {
        Self {
            primal,
            tangent: Some(tangent),
        }
    }

    /// A constant: zero tangent.
    pub fn constant(primal: Tensor<D>) -> Self {
        Self {
            primal,
            tangent: None,
        }
    }

    /// A value with an optional tangent.
    pub fn with_tangent(primal: Tensor<D>, tangent: Option<Tensor<D>>) -> Self {
        Self { primal, tangent }
    }

    /// Applies the same *linear* map to value and tangent (reshapes, transposes, slicing,
    /// scaling by a constant...).
    pub fn map_linear<const E: usize>(self, f: impl Fn(Tensor<D>) -> Tensor<E>) -> Dual<E> {
        Dual {
            tangent: self.tangent.map(&f),
            primal: f(self.primal),
        }
    }

    /// Drops the tangent.
    pub fn into_primal(self) -> Tensor<D> {
        self.primal
    }
}

/// `a + b`.
impl<const D: usize> std::ops::Add for Dual<D> {
    type Output = Self;

    fn add(self, other: Self) -> Self {
        Self {
            primal: self.primal + other.primal,
            tangent: add_opt(self.tangent, other.tangent),
        }
    }
}

/// `a - b`.
impl<const D: usize> std::ops::Sub for Dual<D> {
    type Output = Self;

    fn sub(self, other: Self) -> Self {
        Self {
            primal: self.primal - other.primal,
            tangent: match (self.tangent, other.tangent) {
                (Some(a), Some(b)) => Some(a - b),
                (Some(a), None) => Some(a),
                (None, Some(b)) => Some(b.neg()),
                (None, None) => None,
            },
        }
    }
}

/// `a * b`, elementwise (product rule).
impl<const D: usize> std::ops::Mul for Dual<D> {
    type Output = Self;

    fn mul(self, other: Self) -> Self {
        let tangent = match (self.tangent, other.tangent) {
            (Some(da), Some(db)) => Some(da * other.primal.clone() + self.primal.clone() * db),
            (Some(da), None) => Some(da * other.primal.clone()),
            (None, Some(db)) => Some(self.primal.clone() * db),
            (None, None) => None,
        };
        Self {
            primal: self.primal * other.primal,
            tangent,
        }
    }
}

/// Concatenates duals along `dim`; a missing tangent counts as zeros.
pub fn cat<const D: usize>(parts: Vec<Dual<D>>, dim: usize) -> Dual<D> {
    let any_tangent = parts.iter().any(|p| p.tangent.is_some());
    let tangent = any_tangent.then(|| {
        Tensor::cat(
            parts
                .iter()
                .map(|p| p.tangent.clone().unwrap_or_else(|| p.primal.zeros_like()))
                .collect(),
            dim,
        )
    });
    let primal = Tensor::cat(parts.into_iter().map(|p| p.primal).collect(), dim);
    Dual { primal, tangent }
}

fn add_opt<const D: usize>(a: Option<Tensor<D>>, b: Option<Tensor<D>>) -> Option<Tensor<D>> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a + b),
        (a, None) => a,
        (None, b) => b,
    }
}

/// A dense layer `y = x W + b`; tangent `dy = dx W`.
pub fn linear<const D: usize>(layer: &Linear, x: Dual<D>) -> Dual<D> {
    let weight = layer.weight.val();
    let tangent = x.tangent.map(|dx| linear_op(dx, weight.clone(), None));
    let primal = linear_op(x.primal, weight, layer.bias.as_ref().map(|b| b.val()));
    Dual { primal, tangent }
}

/// Mish, `y = x tanh(softplus(x))`; `dy = dx (tanh(sp) + x sigmoid(x) (1 - tanh(sp)^2))`.
///
/// Evaluated with a single exponential: with `e = exp(x)` and `n = e (e + 2)`,
/// `tanh(softplus(x)) = n / (n + 2)` and `sigmoid(x) = e / (1 + e)`. The exponent is
/// clamped at 20, beyond which `tanh(softplus(x)) = 1` in f32. (burn's `mish` goes through
/// `log1p`, `expm1` and `tanh`, which cost about a fifth of a UNet forward pass on Flex.)
pub fn mish<const D: usize>(x: Dual<D>) -> Dual<D> {
    let e = x.primal.clone().clamp_max(20.0).exp();
    let n = e.clone() * e.clone().add_scalar(2.0);
    let g = n.clone() / n.add_scalar(2.0);
    let primal = x.primal.clone() * g.clone();
    let tangent = x.tangent.map(|dx| {
        let sig = e.clone() / e.add_scalar(1.0);
        let deriv = g.clone() + x.primal * sig * g.square().neg().add_scalar(1.0);
        dx * deriv
    });
    Dual { primal, tangent }
}

/// SiLU, `y = x sigmoid(x)`; `dy = dx sigmoid(x) (1 + x (1 - sigmoid(x)))`.
pub fn silu<const D: usize>(x: Dual<D>) -> Dual<D> {
    match x.tangent {
        None => Dual::constant(activation::silu(x.primal)),
        Some(dx) => {
            let sig = activation::sigmoid(x.primal.clone());
            let primal = x.primal.clone() * sig.clone();
            let deriv = sig.clone() * (x.primal * (sig.neg().add_scalar(1.0))).add_scalar(1.0);
            Dual::new(primal, dx * deriv)
        }
    }
}

/// tanh; `dy = dx (1 - tanh(x)^2)`.
pub fn tanh<const D: usize>(x: Dual<D>) -> Dual<D> {
    let primal = x.primal.tanh();
    let tangent = x
        .tangent
        .map(|dx| dx * primal.clone().square().neg().add_scalar(1.0));
    Dual { primal, tangent }
}

/// Sinusoidal embedding of a batch of scalars: `[B] -> [B, dim]`, the first half
/// `sin(scale · t · f_i)`, the second `cos(scale · t · f_i)`, with frequencies
/// `f_i = max_period^(-i / half)` for `i in 0..half` (`half = dim / 2`).
///
/// Tangent: `d sin(a) = cos(a) da`, `d cos(a) = -sin(a) da` with `da = scale · dt · f_i`.
pub fn sinusoidal(t: Dual<1>, dim: usize, scale: f32, max_period: f32) -> Dual<2> {
    let half = dim / 2;
    let device = t.primal.device();
    let freqs: Vec<f32> = (0..half)
        .map(|i| scale * (-(max_period.ln()) * i as f32 / half as f32).exp())
        .collect();
    let freqs = Tensor::<2>::from_data(TensorData::new(freqs, [1, half]), &device);
    let args = t.primal.unsqueeze_dim::<2>(1) * freqs.clone();
    let sin = args.clone().sin();
    let cos = args.cos();
    let tangent = t.tangent.map(|dt| {
        let dargs = dt.unsqueeze_dim::<2>(1) * freqs;
        Tensor::cat(
            vec![cos.clone() * dargs.clone(), sin.clone().neg() * dargs],
            1,
        )
    });
    Dual {
        primal: Tensor::cat(vec![sin, cos], 1),
        tangent,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::layers::{Conv1dLayer, ConvTranspose1dLayer, GroupNormLayer};
    use crate::util::{randn, to_vec};
    use burn::tensor::Device;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Relative L2 error of the tangent of `f` at `x` along `dx` against a central
    /// difference with step `eps`.
    fn check<const D: usize, const E: usize>(
        f: impl Fn(Dual<D>) -> Dual<E>,
        x: Tensor<D>,
        dx: Tensor<D>,
        eps: f32,
    ) -> f64 {
        let tangent = f(Dual::new(x.clone(), dx.clone())).tangent.unwrap();
        let plus = f(Dual::constant(x.clone() + dx.clone().mul_scalar(eps))).primal;
        let minus = f(Dual::constant(x - dx.mul_scalar(eps))).primal;
        let fd = to_vec((plus - minus).div_scalar(2.0 * eps)).unwrap();
        let tg = to_vec(tangent).unwrap();
        let num: f64 = fd
            .iter()
            .zip(&tg)
            .map(|(a, b)| ((a - b) as f64).powi(2))
            .sum();
        let den: f64 = tg.iter().map(|b| (*b as f64).powi(2)).sum();
        (num / den).sqrt()
    }

    #[test]
    fn every_building_block_matches_a_central_difference() {
        let device = Device::flex();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let x = randn::<3>(&mut rng, [3, 8, 6], &device).mul_scalar(2.0);
        let dx = randn::<3>(&mut rng, [3, 8, 6], &device);
        let eps = 1e-2;
        type Activation = fn(Dual<3>) -> Dual<3>;
        let act: [(&str, Activation); 3] = [("mish", mish), ("silu", silu), ("tanh", tanh)];
        for (name, f) in act {
            let err = check(f, x.clone(), dx.clone(), eps);
            assert!(err < 1e-3, "{name}: {err}");
        }
        let gn = GroupNormLayer::new(4, 8, &device);
        let err = check(|x| gn.forward(x), x.clone(), dx.clone(), eps);
        assert!(err < 1e-3, "group norm: {err}");
        let conv = Conv1dLayer::new(8, 5, 3, 2, 1, &mut rng, &device);
        let err = check(|x| conv.forward(x), x.clone(), dx.clone(), eps);
        assert!(err < 1e-3, "conv: {err}");
        let up = ConvTranspose1dLayer::new(8, 4, 4, 2, 1, &mut rng, &device);
        assert_eq!(
            up.forward(Dual::constant(x.clone())).primal.dims(),
            [3, 4, 12]
        );
        let err = check(|x| up.forward(x), x.clone(), dx.clone(), eps);
        assert!(err < 1e-3, "conv transpose: {err}");

        let t = Tensor::<1>::from_floats([0.1, 0.5, 0.9], &device);
        let dt = Tensor::<1>::from_floats([1.0, -0.5, 2.0], &device);
        let err = check(|t| sinusoidal(t, 16, 10.0, 10_000.0), t, dt, 1e-3);
        assert!(err < 1e-3, "sinusoidal: {err}");
    }

    #[test]
    fn mish_matches_burns_definition() {
        let device = Device::flex();
        let values: Vec<f32> = (-400..=400).map(|i| i as f32 * 0.125).collect();
        let x = Tensor::<1>::from_floats(values.as_slice(), &device);
        let ours = to_vec(mish(Dual::constant(x.clone())).primal).unwrap();
        let burn = to_vec(activation::mish(x)).unwrap();
        for ((a, b), v) in ours.iter().zip(&burn).zip(&values) {
            assert!(
                (a - b).abs() <= 1e-6 * (1.0 + b.abs()),
                "mish({v}): {a} vs {b}"
            );
        }
    }

    #[test]
    fn product_rule_and_constants() {
        let device = Device::flex();
        let a = Dual::new(
            Tensor::<1>::from_floats([2.0, 3.0], &device),
            Tensor::<1>::from_floats([1.0, 0.0], &device),
        );
        let b = Dual::constant(Tensor::<1>::from_floats([5.0, 7.0], &device));
        let p = a.clone() * b.clone();
        assert_eq!(to_vec(p.primal).unwrap(), vec![10.0, 21.0]);
        assert_eq!(to_vec(p.tangent.unwrap()).unwrap(), vec![5.0, 0.0]);
        let s = b.clone() - a;
        assert_eq!(to_vec(s.tangent.unwrap()).unwrap(), vec![-1.0, 0.0]);
        // Constants stay constants: no tangent is ever materialised.
        assert!((b.clone() * b.clone() + b).tangent.is_none());
    }
}
