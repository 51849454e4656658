//! A minimal training loop: AdamW over any [`VelocityModel`] on any [`Objective`] (the
//! MeanFlow objective by default).

use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{MeanFlowError, Result};
use crate::model::VelocityModel;
use crate::objective::{Diagnostics, MeanFlow, Objective};

/// Optimiser settings of a [`Trainer`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrainerConfig {
    /// Learning rate. Default 1e-4 (MP1, NoMaD).
    pub learning_rate: f64,
    /// AdamW weight decay. Default 1e-6.
    pub weight_decay: f32,
    /// Clip the gradient to this global norm. Default `Some(1.0)`.
    pub grad_clip_norm: Option<f32>,
    /// Seed of the noise and time draws. Default 0.
    pub seed: u64,
}

impl Default for TrainerConfig {
    fn default() -> Self {
        Self {
            learning_rate: 1e-4,
            weight_decay: 1e-6,
            grad_clip_norm: Some(1.0),
            seed: 0,
        }
    }
}

impl TrainerConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(MeanFlowError::config(
                "learning_rate",
                format!("must be positive, got {}", self.learning_rate),
            ));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return Err(MeanFlowError::config(
                "weight_decay",
                format!("must be >= 0, got {}", self.weight_decay),
            ));
        }
        if let Some(c) = self.grad_clip_norm
            && !(c.is_finite() && c > 0.0)
        {
            return Err(MeanFlowError::config(
                "grad_clip_norm",
                format!("must be positive, got {c}"),
            ));
        }
        Ok(())
    }
}

/// Trains a velocity model with an [`Objective`] (by default [`MeanFlow`]).
///
/// The model must live on an autodiff device (`Device::flex().autodiff()`); its noise and
/// time draws come from an RNG seeded by [`TrainerConfig::seed`], so the same seed, model
/// and batches give the same training curve.
pub struct Trainer<M: VelocityModel, O: Objective = MeanFlow> {
    model: Option<M>,
    optimizer: ModuleOptimizer,
    objective: O,
    learning_rate: f64,
    rng: ChaCha8Rng,
    steps: usize,
}

impl<M: VelocityModel, O: Objective> Trainer<M, O> {
    /// A trainer for `model` (on an autodiff device).
    pub fn new(model: M, objective: O, config: TrainerConfig) -> Result<Self> {
        config.validate()?;
        if !model.devices().iter().all(|d| d.is_autodiff()) {
            return Err(MeanFlowError::config(
                "model",
                "the model must be on an autodiff device to be trained (Device::flex().autodiff())",
            ));
        }
        let mut adamw = AdamWConfig::new().with_weight_decay(config.weight_decay);
        if let Some(c) = config.grad_clip_norm {
            adamw = adamw.with_grad_clipping(Some(GradientClippingConfig::Norm(c)));
        }
        Ok(Self {
            model: Some(model),
            optimizer: adamw.init(),
            objective,
            learning_rate: config.learning_rate,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
            steps: 0,
        })
    }

    /// One optimiser step on the batch `x: [B, T, D]`, `cond: [B, C]`.
    pub fn step(&mut self, x: Tensor<3>, cond: Tensor<2>) -> Result<Diagnostics> {
        let model = self
            .model
            .take()
            .expect("the model is put back after every step");
        let loss = match self.objective.loss(&model, x, cond, &mut self.rng) {
            Ok(loss) => loss,
            Err(e) => {
                self.model = Some(model);
                return Err(e);
            }
        };
        let diagnostics = loss.diagnostics();
        let grads = GradientsParams::from_grads(loss.loss.backward(), &model);
        self.model = Some(self.optimizer.step(self.learning_rate, model, grads));
        self.steps += 1;
        diagnostics
    }

    /// The model being trained.
    pub fn model(&self) -> &M {
        self.model
            .as_ref()
            .expect("the model is put back after every step")
    }

    /// The trained model.
    pub fn into_model(mut self) -> M {
        self.model
            .take()
            .expect("the model is put back after every step")
    }

    /// The objective.
    pub fn objective(&self) -> &O {
        &self.objective
    }

    /// Sets the learning rate of the following steps (for a schedule).
    pub fn set_learning_rate(&mut self, learning_rate: f64) {
        self.learning_rate = learning_rate;
    }

    /// Number of steps taken.
    pub fn steps(&self) -> usize {
        self.steps
    }
}
