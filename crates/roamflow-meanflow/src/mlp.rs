//! A small MLP velocity model, for low-dimensional problems (the toy example, tests) where a
//! UNet over time would be pointless.

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dual::{self, Dual};
use crate::embedding::TimeEmbeddingConfig;
use crate::error::{MeanFlowError, Result};
use crate::layers::{Activation, Mlp};
use crate::model::{ModelShape, VelocityModel};

/// Configuration of an [`MlpVelocity`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MlpVelocityConfig {
    /// T. Default 1.
    pub horizon: usize,
    /// D. Default 2.
    pub action_dim: usize,
    /// C, the condition width (0 for an unconditional model). Default 0.
    pub cond_dim: usize,
    /// Hidden widths. Default `[128, 128, 128]`.
    pub hidden: Vec<usize>,
    /// Hidden activation. Default SiLU.
    pub activation: Activation,
    /// Time embedding. Default: `(t, t - r)`, 16 sinusoids each, scale 10.
    pub time_embedding: TimeEmbeddingConfig,
    /// Seed of the initial weights. Default 0.
    pub seed: u64,
}

impl Default for MlpVelocityConfig {
    fn default() -> Self {
        Self {
            horizon: 1,
            action_dim: 2,
            cond_dim: 0,
            hidden: vec![128, 128, 128],
            activation: Activation::Silu,
            time_embedding: TimeEmbeddingConfig::with_dim(16),
            seed: 0,
        }
    }
}

impl MlpVelocityConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.horizon == 0 || self.action_dim == 0 {
            return Err(MeanFlowError::config(
                "horizon/action_dim",
                "must both be at least 1",
            ));
        }
        if let Some(i) = self.hidden.iter().position(|&h| h == 0) {
            return Err(MeanFlowError::config(
                format!("hidden[{i}]"),
                "must be >= 1",
            ));
        }
        self.time_embedding.validate("time_embedding")
    }

    /// Builds the model on `device` (give an autodiff device to train it).
    pub fn init(&self, device: &Device) -> Result<MlpVelocity> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let out = self.horizon * self.action_dim;
        let d_in = out + self.time_embedding.output_dim() + self.cond_dim;
        Ok(MlpVelocity {
            net: Mlp::new(
                d_in,
                &self.hidden,
                out,
                self.activation,
                false,
                &mut rng,
                device,
            ),
            horizon: self.horizon,
            action_dim: self.action_dim,
            cond_dim: self.cond_dim,
            time_embedding: self.time_embedding.clone(),
        })
    }
}

/// `u(z, r, t | c) = MLP([flatten(z), emb(t), emb(t - r), c])`, reshaped to `[B, T, D]`.
#[derive(Module, Debug)]
pub struct MlpVelocity {
    /// The network.
    pub net: Mlp,
    horizon: usize,
    action_dim: usize,
    cond_dim: usize,
    #[module(skip)]
    time_embedding: TimeEmbeddingConfig,
}

impl MlpVelocity {
    fn run(&self, z: Dual<3>, r: Dual<1>, t: Dual<1>, cond: Tensor<2>) -> Dual<3> {
        let [b, h, d] = z.primal.dims();
        let mut parts = vec![
            z.map_linear(|x| x.reshape([b, h * d])),
            self.time_embedding.embed(r, t),
        ];
        if self.cond_dim > 0 {
            parts.push(Dual::constant(cond));
        }
        let x = dual::cat(parts, 1);
        self.net.forward(x).map_linear(|y| y.reshape([b, h, d]))
    }
}

impl VelocityModel for MlpVelocity {
    fn shape(&self) -> ModelShape {
        ModelShape {
            horizon: self.horizon,
            action_dim: self.action_dim,
            cond_dim: self.cond_dim,
        }
    }

    fn forward(&self, z: Tensor<3>, r: Tensor<1>, t: Tensor<1>, cond: Tensor<2>) -> Tensor<3> {
        self.run(
            Dual::constant(z),
            Dual::constant(r),
            Dual::constant(t),
            cond,
        )
        .primal
    }

    fn forward_dual(&self, z: Dual<3>, r: Dual<1>, t: Dual<1>, cond: Tensor<2>) -> Option<Dual<3>> {
        Some(self.run(z, r, t, cond))
    }
}
