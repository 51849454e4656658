//! The critic: an MLP from the frozen condition `C_t` to the value of the state, trained on
//! GAE's returns with its own optimizer (the actor's learning rate is 10–50x lower in the
//! fine-tunes PPO for flow policies follows).

use burn::module::{Module, Param};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::mish;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Result, RlError};

/// The value head's shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValueConfig {
    /// Width of the condition. Default 256 (NoMaD's `C_t`).
    pub input_dim: usize,
    /// Hidden widths (Mish between layers). Default `[256, 256]`.
    pub hidden: Vec<usize>,
    /// Seed of the weights. Default 0.
    pub seed: u64,
}

impl Default for ValueConfig {
    fn default() -> Self {
        Self {
            input_dim: 256,
            hidden: vec![256, 256],
            seed: 0,
        }
    }
}

/// `V(C_t)`.
#[derive(Module, Debug)]
pub struct ValueHead {
    layers: Vec<Linear>,
    output: Linear,
    #[module(skip)]
    input_dim: usize,
}

/// A linear layer with PyTorch's default range, `U(-1/sqrt(fan_in), 1/sqrt(fan_in))` for
/// the weights, zero biases, drawn from `rng`.
fn seeded_linear(fan_in: usize, fan_out: usize, rng: &mut ChaCha8Rng, device: &Device) -> Linear {
    let bound = 1.0 / (fan_in as f32).sqrt();
    let weights: Vec<f32> = (0..fan_in * fan_out)
        .map(|_| rng.random_range(-bound..bound))
        .collect();
    let mut layer = LinearConfig::new(fan_in, fan_out).init(device);
    layer.weight = Param::from_tensor(Tensor::from_data(
        TensorData::new(weights, [fan_in, fan_out]),
        device,
    ));
    layer.bias = Some(Param::from_tensor(Tensor::zeros([fan_out], device)));
    layer
}

impl ValueConfig {
    /// Builds the head on `device`, its weights drawn from `seed`.
    pub fn init(&self, device: &Device) -> Result<ValueHead> {
        if self.input_dim == 0 || self.hidden.contains(&0) {
            return Err(RlError::InvalidConfig {
                field: "value.input_dim / value.hidden",
                reason: "widths must be positive".into(),
            });
        }
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let mut layers = Vec::new();
        let mut width = self.input_dim;
        for &h in &self.hidden {
            layers.push(seeded_linear(width, h, &mut rng, device));
            width = h;
        }
        let output = seeded_linear(width, 1, &mut rng, device);
        Ok(ValueHead {
            layers,
            output,
            input_dim: self.input_dim,
        })
    }
}

impl ValueHead {
    /// Values `[B]` of conditions `[B, input_dim]`; a wrong width or a NaN is an error.
    pub fn forward(&self, cond: Tensor<2>) -> Result<Tensor<1>> {
        let [b, c] = cond.dims();
        if c != self.input_dim {
            return Err(RlError::LengthMismatch {
                what: "condition width",
                got: c,
                want: self.input_dim,
            });
        }
        if cond.clone().contains_nan().into_scalar::<bool>() {
            return Err(RlError::NonFinite {
                what: "condition",
                index: 0,
                value: f32::NAN,
            });
        }
        let mut x = cond;
        for layer in &self.layers {
            x = mish(layer.forward(x));
        }
        Ok(self.output.forward(x).reshape([b]))
    }
}

/// The critic's loss: `mean((V - returns)^2) / 2`.
pub fn value_loss(values: Tensor<1>, returns: Tensor<1>) -> Result<Tensor<1>> {
    let (n, m) = (values.dims()[0], returns.dims()[0]);
    if n != m || n == 0 {
        return Err(RlError::LengthMismatch {
            what: "returns",
            got: m,
            want: n.max(1),
        });
    }
    Ok((values - returns.detach())
        .powi_scalar(2)
        .mean()
        .mul_scalar(0.5))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::optim::{AdamConfig, GradientsParams};
    use burn::tensor::Distribution;

    fn values(t: Tensor<1>) -> Vec<f32> {
        t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
    }

    #[test]
    fn the_seed_fixes_the_weights() {
        let d = Device::flex();
        let config = ValueConfig {
            input_dim: 6,
            hidden: vec![16, 16],
            seed: 3,
        };
        let x = Tensor::<2>::from_floats([[0.1, -0.4, 0.3, 0.9, -1.0, 0.2]], &d);
        let a = values(config.init(&d).unwrap().forward(x.clone()).unwrap());
        let b = values(config.init(&d).unwrap().forward(x.clone()).unwrap());
        let other = ValueConfig {
            seed: 4,
            ..config.clone()
        };
        let c = values(other.init(&d).unwrap().forward(x).unwrap());
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn the_head_fits_returns_with_its_own_optimizer() {
        let d = Device::flex().autodiff();
        d.seed(5);
        let x = Tensor::<2>::random([128, 8], Distribution::Uniform(-1.0, 1.0), &d);
        // A target the MLP can represent: a smooth function of the condition.
        let target = x.clone().sum_dim(1).reshape([128]).tanh().mul_scalar(3.0);
        let mut head = ValueConfig {
            input_dim: 8,
            hidden: vec![32, 32],
            seed: 1,
        }
        .init(&d)
        .unwrap();
        let mut optim = AdamConfig::new().init();
        let loss_of = |h: &ValueHead| {
            values(value_loss(h.forward(x.clone()).unwrap(), target.clone()).unwrap())[0]
        };
        let before = loss_of(&head);
        for _ in 0..300 {
            let loss = value_loss(head.forward(x.clone()).unwrap(), target.clone()).unwrap();
            let grads = GradientsParams::from_grads(loss.backward(), &head);
            head = optim.step(3e-3, head, grads);
        }
        let after = loss_of(&head);
        assert!(after < before / 10.0, "loss {before} -> {after}");
    }

    #[test]
    fn bad_inputs_are_errors() {
        let d = Device::flex();
        let head = ValueConfig {
            input_dim: 4,
            hidden: vec![8],
            seed: 0,
        }
        .init(&d)
        .unwrap();
        assert!(head.forward(Tensor::zeros([2, 5], &d)).is_err());
        assert!(
            head.forward(Tensor::<2>::from_floats([[f32::NAN, 0.0, 0.0, 0.0]], &d))
                .is_err()
        );
        assert!(value_loss(Tensor::zeros([3], &d), Tensor::zeros([2], &d)).is_err());
        assert!(
            ValueConfig {
                input_dim: 0,
                ..ValueConfig::default()
            }
            .init(&d)
            .is_err()
        );
    }
}
