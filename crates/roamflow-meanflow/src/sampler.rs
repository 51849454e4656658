//! Samplers: noise at `t = 1` to data at `t = 0`.
//!
//! On the grid `t_i = 1 - i / K`, `i = 0..=K`:
//!
//! - [`Sampler::MeanFlow`]: `z <- z - (t_i - t_{i+1}) u(z, r = t_{i+1}, t = t_i)`; with
//!   `K = 1` this is MeanFlow's one-step `x = e - u(e, 0, 1)`.
//! - [`Sampler::Euler`]: `z <- z - (t_i - t_{i+1}) u(z, r = t_i, t = t_i)`, the Euler method
//!   on the instantaneous velocity (`r = t`), for flow-matching models.
//!
//! [`Sampler::generate`] draws `N` candidates per condition in one batched pass of `B * N`
//! rows, through [`VelocityModel::forward_candidates`] (the UNet computes its time and
//! FiLM path once per condition there).
//! For inference give a model on a plain device or call [`valid()`](burn::module::Module::valid)
//! first, so that no autodiff graph is recorded.

use burn::tensor::Tensor;
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{MeanFlowError, Result};
use crate::model::{VelocityModel, check_condition};
use crate::util::{check_dims, check_finite, randn};

/// A deterministic sampler with its number of steps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Sampler {
    /// MeanFlow jumps over `steps` equal intervals (1 = one network pass).
    MeanFlow {
        /// Number of network passes.
        steps: usize,
    },
    /// Euler steps on the instantaneous velocity.
    Euler {
        /// Number of network passes.
        steps: usize,
    },
}

impl Default for Sampler {
    fn default() -> Self {
        Self::MeanFlow { steps: 1 }
    }
}

/// The time grid `t_i = (K - i) / K`, `i = 0..=K`, from 1 down to 0 (exact ends).
pub fn time_grid(steps: usize) -> Vec<f32> {
    (0..=steps)
        .map(|i| ((steps - i) as f64 / steps as f64) as f32)
        .collect()
}

/// One jump from `t` down to `t_next` with `u(z, r, t | cond)` (the rows of `z` are
/// `candidates` samples per row of `cond`): `z - (t - t_next) u`. With `r = t_next` this is
/// the MeanFlow step, which is also the mean of a transition of the stochastic transport;
/// with `r = t` an Euler step.
pub(crate) fn step<M: VelocityModel>(
    model: &M,
    z: Tensor<3>,
    r: f32,
    t: f32,
    t_next: f32,
    cond: Tensor<2>,
    candidates: usize,
) -> Tensor<3> {
    let b = cond.dims()[0];
    let device = z.device();
    let rr = Tensor::<1>::full([b], r, &device);
    let tt = Tensor::<1>::full([b], t, &device);
    let u = model.forward_candidates(z.clone(), rr, tt, cond, candidates);
    z - u.mul_scalar(t - t_next)
}

/// The MeanFlow jump from `t` down to `r` for one sample per condition row.
pub(crate) fn mean_flow_step<M: VelocityModel>(
    model: &M,
    z: Tensor<3>,
    r: f32,
    t: f32,
    cond: Tensor<2>,
) -> Tensor<3> {
    step(model, z, r, t, r, cond, 1)
}

impl Sampler {
    /// Number of network passes.
    pub fn steps(&self) -> usize {
        match *self {
            Self::MeanFlow { steps } | Self::Euler { steps } => steps,
        }
    }

    /// Checks the number of steps.
    pub fn validate(&self) -> Result<()> {
        if self.steps() == 0 {
            return Err(MeanFlowError::config("sampler.steps", "must be >= 1"));
        }
        Ok(())
    }

    /// Transports `noise: [B, T, D]` (at `t = 1`) to samples `[B, T, D]` (at `t = 0`)
    /// under `cond: [B, C]`.
    pub fn run<M: VelocityModel>(
        &self,
        model: &M,
        noise: Tensor<3>,
        cond: Tensor<2>,
    ) -> Result<Tensor<3>> {
        self.validate()?;
        let shape = model.shape();
        check_dims(
            "noise",
            &noise,
            [None, Some(shape.horizon), Some(shape.action_dim)],
        )?;
        let b = noise.dims()[0];
        if b == 0 {
            return Err(MeanFlowError::shape(
                "noise",
                "a batch of at least one",
                &noise.dims(),
            ));
        }
        check_dims("cond", &cond, [Some(b), Some(shape.cond_dim)])?;
        check_finite("cond", &cond)?;
        Ok(self.run_unchecked(model, noise, cond, 1))
    }

    /// `noise: [B * candidates, T, D]`, `cond: [B, C]`, shapes already checked.
    fn run_unchecked<M: VelocityModel>(
        &self,
        model: &M,
        noise: Tensor<3>,
        cond: Tensor<2>,
        candidates: usize,
    ) -> Tensor<3> {
        let grid = time_grid(self.steps());
        let mut z = noise;
        for w in grid.windows(2) {
            let (t, t_next) = (w[0], w[1]);
            // MeanFlow: u(z, t_next, t); Euler: the instantaneous velocity u(z, t, t).
            let r = match self {
                Self::MeanFlow { .. } => t_next,
                Self::Euler { .. } => t,
            };
            z = step(model, z, r, t, t_next, cond.clone(), candidates);
        }
        z
    }

    /// `candidates` samples for each of the `B` conditions in `cond: [B, C]`, in one
    /// batched pass of `B * candidates` rows: returns `[B, candidates, T, D]`.
    pub fn generate<M: VelocityModel>(
        &self,
        model: &M,
        cond: Tensor<2>,
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Tensor<4>> {
        self.validate()?;
        let shape = model.shape();
        let b = check_condition(shape, &cond, candidates)?;
        let n = b * candidates;
        let noise = randn(rng, [n, shape.horizon, shape.action_dim], &cond.device());
        let out = self.run_unchecked(model, noise, cond, candidates);
        Ok(out.reshape([b, candidates, shape.horizon, shape.action_dim]))
    }
}
