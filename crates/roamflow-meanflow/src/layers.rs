//! The building blocks of the networks, each with a forward pass over [`Dual`] values (value
//! plus tangent) and a seeded initialisation.
//!
//! Parameters are initialised on the host from a caller-seeded RNG with PyTorch's defaults
//! (uniform in `±1/sqrt(fan_in)` for weights and biases), so the same seed gives the same
//! network on every device and in every thread; burn's global backend RNG is never touched.

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::module::{conv_transpose1d, conv1d};
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;

use crate::dual::{self, Dual};
use crate::util::uniform_vec;

fn param<const D: usize>(values: Vec<f32>, shape: [usize; D], device: &Device) -> Param<Tensor<D>> {
    Param::from_data(TensorData::new(values, shape), device)
}

/// A dense layer with PyTorch's default initialisation, drawn from `rng`.
pub fn seeded_linear(d_in: usize, d_out: usize, rng: &mut impl Rng, device: &Device) -> Linear {
    let bound = 1.0 / (d_in.max(1) as f32).sqrt();
    Linear {
        weight: param(uniform_vec(rng, d_in * d_out, bound), [d_in, d_out], device),
        bias: Some(param(uniform_vec(rng, d_out, bound), [d_out], device)),
    }
}

/// A dense layer whose weight and bias start at zero.
pub fn zero_linear(d_in: usize, d_out: usize, device: &Device) -> Linear {
    Linear {
        weight: param(vec![0.0; d_in * d_out], [d_in, d_out], device),
        bias: Some(param(vec![0.0; d_out], [d_out], device)),
    }
}

/// A kernel of `shape` and a bias of `c_out` values, uniform in `±1/sqrt(fan_in)`
/// (PyTorch's default for convolutions), drawn in that order.
fn seeded_kernel(
    shape: [usize; 3],
    c_out: usize,
    fan_in: usize,
    rng: &mut impl Rng,
    device: &Device,
) -> (Param<Tensor<3>>, Param<Tensor<1>>) {
    let bound = 1.0 / (fan_in.max(1) as f32).sqrt();
    let weight = param(
        uniform_vec(rng, shape.iter().product(), bound),
        shape,
        device,
    );
    (
        weight,
        param(uniform_vec(rng, c_out, bound), [c_out], device),
    )
}

/// `op(x, w, bias)`, linear in `x` but for the bias, over a dual: the tangent is the same
/// map without the bias.
fn affine_in_x(
    x: Dual<3>,
    weight: &Param<Tensor<3>>,
    bias: &Param<Tensor<1>>,
    op: impl Fn(Tensor<3>, Tensor<3>, Option<Tensor<1>>) -> Tensor<3>,
) -> Dual<3> {
    let w = weight.val();
    let tangent = x.tangent.map(|dx| op(dx, w.clone(), None));
    let primal = op(x.primal, w, Some(bias.val()));
    Dual { primal, tangent }
}

/// 1-D convolution over `[B, C, L]` with symmetric zero padding.
#[derive(Module, Debug)]
pub struct Conv1dLayer {
    /// `[c_out, c_in, kernel]`.
    pub weight: Param<Tensor<3>>,
    /// `[c_out]`.
    pub bias: Param<Tensor<1>>,
    /// Stride.
    pub stride: usize,
    /// Zero padding on each side.
    pub padding: usize,
}

impl Conv1dLayer {
    /// A convolution with PyTorch's default initialisation drawn from `rng`.
    pub fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let (weight, bias) =
            seeded_kernel([c_out, c_in, kernel], c_out, c_in * kernel, rng, device);
        Self {
            weight,
            bias,
            stride,
            padding,
        }
    }

    /// Forward over a dual; the tangent is the same convolution without bias.
    pub fn forward(&self, x: Dual<3>) -> Dual<3> {
        let options = ConvOptions::new([self.stride], [self.padding], [1], 1);
        affine_in_x(x, &self.weight, &self.bias, |x, w, b| {
            conv1d(x, w, b, options.clone())
        })
    }
}

/// Transposed 1-D convolution (NoMaD's `Upsample1d` is kernel 4, stride 2, padding 1).
#[derive(Module, Debug)]
pub struct ConvTranspose1dLayer {
    /// `[c_in, c_out, kernel]`.
    pub weight: Param<Tensor<3>>,
    /// `[c_out]`.
    pub bias: Param<Tensor<1>>,
    /// Stride.
    pub stride: usize,
    /// Padding.
    pub padding: usize,
}

impl ConvTranspose1dLayer {
    /// A transposed convolution with PyTorch's default initialisation drawn from `rng`.
    pub fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        // PyTorch computes fan_in of a transposed conv from weight.size(1) * kernel.
        let (weight, bias) =
            seeded_kernel([c_in, c_out, kernel], c_out, c_out * kernel, rng, device);
        Self {
            weight,
            bias,
            stride,
            padding,
        }
    }

    /// Forward over a dual; the tangent is the same map without bias.
    pub fn forward(&self, x: Dual<3>) -> Dual<3> {
        let options = ConvTransposeOptions::new([self.stride], [self.padding], [0], [1], 1);
        affine_in_x(x, &self.weight, &self.bias, |x, w, b| {
            conv_transpose1d(x, w, b, options.clone())
        })
    }
}

/// Group normalisation over `[B, C, L]` with a per-channel affine map.
#[derive(Module, Debug)]
pub struct GroupNormLayer {
    /// Scale, `[C]`, initialised to one.
    pub gamma: Param<Tensor<1>>,
    /// Shift, `[C]`, initialised to zero.
    pub beta: Param<Tensor<1>>,
    /// Number of groups (must divide `C`).
    pub groups: usize,
    /// Added to the variance.
    pub epsilon: f64,
}

impl GroupNormLayer {
    /// GroupNorm with `groups` groups over `channels` channels (PyTorch's eps 1e-5).
    pub fn new(groups: usize, channels: usize, device: &Device) -> Self {
        Self {
            gamma: param(vec![1.0; channels], [channels], device),
            beta: param(vec![0.0; channels], [channels], device),
            groups,
            epsilon: 1e-5,
        }
    }

    /// Forward over a dual.
    ///
    /// With `xc = x - mean`, `s = sqrt(var + eps)` and `x̂ = xc / s` per group, the tangent is
    /// `dx̂ = (dxc - x̂ · mean(x̂ · dxc)) / s` with `dxc = dx - mean(dx)`, then `dy = γ dx̂`.
    pub fn forward(&self, x: Dual<3>) -> Dual<3> {
        let [b, c, l] = x.primal.dims();
        let g = self.groups;
        let grouped = [b, g, (c / g) * l];
        let xg = x.primal.reshape(grouped);
        let mean = xg.clone().mean_dim(2);
        let xc = xg - mean;
        let var = xc.clone().square().mean_dim(2);
        let std = var.add_scalar(self.epsilon).sqrt();
        let xhat = xc / std.clone();
        let gamma = self.gamma.val().reshape([1, c, 1]);
        let beta = self.beta.val().reshape([1, c, 1]);
        let tangent = x.tangent.map(|dx| {
            let dxg = dx.reshape(grouped);
            let dxc = dxg.clone() - dxg.mean_dim(2);
            let proj = (xhat.clone() * dxc.clone()).mean_dim(2);
            let dxhat = (dxc - xhat.clone() * proj) / std.clone();
            dxhat.reshape([b, c, l]) * gamma.clone()
        });
        let primal = xhat.reshape([b, c, l]) * gamma + beta;
        Dual { primal, tangent }
    }
}

/// A small MLP `Linear -> act -> ... -> Linear` with the activation chosen at construction.
#[derive(Module, Debug)]
pub struct Mlp {
    /// Hidden layers, each followed by the activation.
    pub hidden: Vec<Linear>,
    /// The output layer (no activation).
    pub output: Linear,
    /// Which activation the hidden layers use.
    #[module(skip)]
    pub activation: Activation,
}

/// The hidden-layer activation of an [`Mlp`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub enum Activation {
    /// `x sigmoid(x)`.
    #[default]
    Silu,
    /// `x tanh(softplus(x))`.
    Mish,
    /// `tanh(x)`.
    Tanh,
}

impl Mlp {
    /// An MLP `d_in -> hidden... -> d_out` with seeded PyTorch-default initialisation; with
    /// `zero_output` the output layer starts at zero.
    pub(crate) fn new(
        d_in: usize,
        hidden: &[usize],
        d_out: usize,
        activation: Activation,
        zero_output: bool,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        let mut layers = Vec::with_capacity(hidden.len());
        let mut width = d_in;
        for &h in hidden {
            layers.push(seeded_linear(width, h, rng, device));
            width = h;
        }
        let output = if zero_output {
            zero_linear(width, d_out, device)
        } else {
            seeded_linear(width, d_out, rng, device)
        };
        Self {
            hidden: layers,
            output,
            activation,
        }
    }

    /// Forward over a dual `[B, d_in] -> [B, d_out]`.
    pub fn forward(&self, x: Dual<2>) -> Dual<2> {
        let mut h = x;
        for layer in &self.hidden {
            h = dual::linear(layer, h);
            h = match self.activation {
                Activation::Silu => dual::silu(h),
                Activation::Mish => dual::mish(h),
                Activation::Tanh => dual::tanh(h),
            };
        }
        dual::linear(&self.output, h)
    }
}
