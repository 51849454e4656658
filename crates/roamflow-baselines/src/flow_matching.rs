//! FlowNav's generator: conditional flow matching on straight paths, integrated with Euler.
//!
//! FlowNav trains with torchcfm's `ConditionalFlowMatcher(sigma = 0)`: a time `t` drawn
//! uniformly from `[0, 1]`, the point `z_t` on the straight line between noise and data and
//! the regression target `e - x` (written here in MeanFlow's convention, data at `t = 0` and
//! noise at `t = 1`: `z_t = (1 - t) x + t e`), plain MSE. It samples with
//! `odeint(..., linspace(0, 1, 10), method = "euler")`: 10 time points, so **9** Euler
//! steps, the default here.
//!
//! The network is the same [`VelocityModel`] as MeanFlow's, queried at `r = t` (the
//! instantaneous velocity); sampling is [`Sampler::Euler`].

use burn::tensor::Tensor;
use rand::Rng;
use roamflow_meanflow::util::{randn, tensor_from};
use roamflow_meanflow::{MeanFlowLoss, Objective, Sampler, VelocityModel};
use serde::{Deserialize, Serialize};

use crate::ddpm::{check_batch, regression_loss};
use crate::error::{BaselineError, Result};

/// Settings of FlowNav's flow matching.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct FlowMatchingConfig {
    /// Euler steps at inference. Default 9 (FlowNav's 10 time points).
    pub steps: usize,
}

impl Default for FlowMatchingConfig {
    fn default() -> Self {
        Self { steps: 9 }
    }
}

/// FlowNav's conditional flow matching (see the [module docs](self)).
#[derive(Clone, Debug, PartialEq)]
pub struct FlowMatching {
    config: FlowMatchingConfig,
}

impl FlowMatching {
    /// The generator, after checking the configuration.
    pub fn new(config: FlowMatchingConfig) -> Result<Self> {
        if config.steps == 0 {
            return Err(BaselineError::config("steps", "must be >= 1"));
        }
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &FlowMatchingConfig {
        &self.config
    }

    /// Network passes per sample: the Euler steps.
    pub fn network_passes(&self) -> usize {
        self.config.steps
    }

    /// The sampler: Euler over [`FlowMatchingConfig::steps`].
    pub fn sampler(&self) -> Sampler {
        Sampler::Euler {
            steps: self.config.steps,
        }
    }

    /// `candidates` samples per condition of `cond: [B, C]`: `[B, candidates, T, D]`.
    pub fn generate<M: VelocityModel>(
        &self,
        model: &M,
        cond: Tensor<2>,
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Tensor<4>> {
        Ok(self.sampler().generate(model, cond, candidates, rng)?)
    }
}

impl Objective for FlowMatching {
    fn loss<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        rng: &mut impl Rng,
    ) -> roamflow_meanflow::Result<MeanFlowLoss> {
        let b = check_batch(model, &x, &cond)?;
        let [_, h, d] = x.dims();
        let device = x.device();
        let times: Vec<f32> = (0..b).map(|_| rng.random::<f32>()).collect();
        let e = randn(rng, [b, h, d], &device);
        let t = tensor_from(times, [b], &device);
        let t3 = t.clone().reshape([b, 1, 1]);
        let z = x.clone() * (t3.clone().neg() + 1.0) + e.clone() * t3;
        let pred = model.forward(z, t.clone(), t, cond);
        Ok(regression_loss(pred, e - x))
    }
}
