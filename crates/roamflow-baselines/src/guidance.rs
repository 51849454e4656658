//! Cost guidance for diffusion sampling, as NaviDiffusor steers NoMaD's DDPM.
//!
//! NaviDiffusor (arXiv 2504.10003) trains a plain ε-prediction DDPM and, at every
//! denoising step, moves the sample down the gradient of a differentiable cost `F(P; O)`
//! computed from the current observation (obstacles, in the spirit of classifier
//! guidance), without retraining; a last stage picks one of the guided candidates. Its
//! code is not public (the repository holds a README only), so the exact form is ours:
//! at each step the clean-sample estimate `x̂` takes [`GuidanceConfig::steps_per_level`]
//! gradient steps `x̂ ← x̂ - scale · g / max(1, ‖g‖)` (`g = ∇F(x̂)`, its norm per sample,
//! so that `scale` bounds the step), is clipped as the sampler clips, and the step goes
//! on from the guided estimate. Guiding `x̂` rather than the posterior mean keeps the
//! guidance alive at the last step, where the mean is `x̂` itself and the posterior
//! variance that classifier guidance scales by is near zero.
//!
//! The cost is the caller's ([`SampleCost`]): it sees samples in the generator's
//! (normalized) space and returns each sample's cost and its gradient there. The root
//! package's obstacle cost from the current depth image is one.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use crate::error::{BaselineError, Result};

/// A differentiable cost of samples, the guidance's objective.
pub trait SampleCost {
    /// The cost of each row of `x: [N, T, D]` (`N = B * candidates`, the candidates of
    /// condition 0 first) and its gradient with respect to `x`, `[N, T, D]`.
    fn cost_and_gradient(&self, x: Tensor<3>) -> Result<(Vec<f32>, Tensor<3>)>;
}

/// How strongly guidance steers.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GuidanceConfig {
    /// Largest move of a sample per gradient step, in the generator's space (actions
    /// normalized to `[-1, 1]`). Default 0.1.
    pub scale: f32,
    /// Gradient steps on the clean-sample estimate per denoising step. Default 1.
    pub steps_per_level: usize,
}

impl Default for GuidanceConfig {
    fn default() -> Self {
        Self {
            scale: 0.1,
            steps_per_level: 1,
        }
    }
}

impl GuidanceConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if !(self.scale.is_finite() && self.scale >= 0.0) {
            return Err(BaselineError::config(
                "guidance.scale",
                format!("must be finite and >= 0, got {}", self.scale),
            ));
        }
        if self.steps_per_level == 0 {
            return Err(BaselineError::config(
                "guidance.steps_per_level",
                "must be >= 1",
            ));
        }
        Ok(())
    }
}

/// A cost with its strength: what a guided sampler takes.
#[derive(Clone, Copy)]
pub struct Guidance<'a> {
    /// The cost.
    pub cost: &'a dyn SampleCost,
    /// Its strength.
    pub config: &'a GuidanceConfig,
}

impl Guidance<'_> {
    /// `x: [N, T, D]` after the configured gradient steps (unclipped: the sampler clips).
    pub fn apply(&self, mut x: Tensor<3>) -> Result<Tensor<3>> {
        let [n, t, d] = x.dims();
        for _ in 0..self.config.steps_per_level {
            let (costs, grad) = self.cost.cost_and_gradient(x.clone())?;
            if costs.len() != n || grad.dims() != [n, t, d] {
                return Err(BaselineError::Cost {
                    reason: format!(
                        "{} costs and a gradient of {:?} for samples of {:?}",
                        costs.len(),
                        grad.dims(),
                        [n, t, d]
                    ),
                });
            }
            // Per-sample norm, at least 1: the step is at most `scale` long.
            let norm = grad
                .clone()
                .powi_scalar(2)
                .sum_dim(2)
                .sum_dim(1)
                .sqrt()
                .clamp_min(1.0);
            x = x - (grad / norm).mul_scalar(self.config.scale);
        }
        Ok(x)
    }
}
