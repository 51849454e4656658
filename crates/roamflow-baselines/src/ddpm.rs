//! NoMaD's generator: a denoising diffusion model (DDPM) predicting the noise `ε`.
//!
//! Training (Ho et al. 2020, as NoMaD's `train.py` with diffusers' `DDPMScheduler`): draw a
//! timestep `k` uniformly from `0..K`, noise the data to `z = √ᾱ_k x + √(1 - ᾱ_k) ε` and
//! regress the network's output at time input `k / K` onto `ε` (plain MSE).
//!
//! Sampling from `z ~ N(0, I)` at level `K`:
//! - [`DdpmSampler::Ancestral`]: all `K` reverse steps of DDPM with the posterior variance
//!   (diffusers' `fixed_small`), NoMaD's deployment (`K = 10`, 10 network passes);
//! - [`DdpmSampler::Ddim`]: deterministic DDIM jumps (η = 0) over `S <= K` evenly spaced
//!   levels ([`NoiseSchedule::levels`]), the few-step reference, or over given levels
//!   ([`DdpmSampler::DdimLevels`]: the nested grids of progressive distillation).
//!
//! Each step estimates the clean sample `x̂ = (z - √(1 - ᾱ) ε̂) / √ᾱ` and, as NoMaD sets
//! `clip_sample = True`, clips it to `[-clip_range, clip_range]` (its actions are normalized to
//! `[-1, 1]`).

use burn::tensor::Tensor;
use rand::Rng;
use roamflow_meanflow::util::{check_dims, check_finite, randn, tensor_from};
use roamflow_meanflow::{MeanFlowError, MeanFlowLoss, Objective, VelocityModel};
use serde::{Deserialize, Serialize};

use crate::error::{BaselineError, Result};
use crate::guidance::Guidance;
use crate::schedule::NoiseSchedule;

/// How a [`Ddpm`] samples.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DdpmSampler {
    /// Every reverse step of the training schedule, with noise (NoMaD).
    Ancestral,
    /// Deterministic DDIM over this many steps.
    Ddim {
        /// Network passes, `1 ..= K`.
        steps: usize,
    },
    /// Deterministic DDIM through these levels: strictly decreasing from `K` to 0.
    DdimLevels(Vec<usize>),
}

impl DdpmSampler {
    /// The levels this sampler visits on `schedule`, from `K` to 0 (every level for the
    /// ancestral sampler); an error for a grid that does not fit the schedule.
    pub fn levels(&self, schedule: &NoiseSchedule) -> Result<Vec<usize>> {
        match self {
            Self::Ancestral => schedule.levels(schedule.steps()),
            Self::Ddim { steps } => schedule.levels(*steps),
            Self::DdimLevels(levels) => {
                let k = schedule.steps();
                let ok = levels.len() >= 2
                    && levels.first() == Some(&k)
                    && levels.last() == Some(&0)
                    && levels.windows(2).all(|w| w[0] > w[1]);
                if ok {
                    Ok(levels.clone())
                } else {
                    Err(BaselineError::config(
                        "sampler.levels",
                        format!("must fall strictly from {k} to 0, got {levels:?}"),
                    ))
                }
            }
        }
    }
}

/// Settings of NoMaD's DDPM.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DdpmConfig {
    /// `K`, the timesteps of the squared-cosine schedule. Default 10 (NoMaD's
    /// `num_diffusion_iters`).
    pub train_steps: usize,
    /// Clip every estimate of the clean sample to `[-clip_range, clip_range]`. Default
    /// true (NoMaD's `clip_sample = True`).
    pub clip_sample: bool,
    /// The clip's bound. Default 1 (NoMaD's actions are normalized to `[-1, 1]`).
    pub clip_range: f32,
    /// The sampler. Default [`DdpmSampler::Ancestral`].
    pub sampler: DdpmSampler,
}

impl Default for DdpmConfig {
    fn default() -> Self {
        Self {
            train_steps: 10,
            clip_sample: true,
            clip_range: 1.0,
            sampler: DdpmSampler::Ancestral,
        }
    }
}

/// NoMaD's DDPM generator (see the [module docs](self)).
#[derive(Clone, Debug, PartialEq)]
pub struct Ddpm {
    config: DdpmConfig,
    schedule: NoiseSchedule,
}

impl Ddpm {
    /// The generator, after checking the configuration.
    pub fn new(config: DdpmConfig) -> Result<Self> {
        let schedule = NoiseSchedule::squared_cosine(config.train_steps)?;
        let c = config.clip_range;
        if config.clip_sample && !(c.is_finite() && c > 0.0) {
            return Err(BaselineError::config(
                "clip_range",
                format!("must be positive and finite, got {c}"),
            ));
        }
        config.sampler.levels(&schedule)?;
        Ok(Self { config, schedule })
    }

    /// The configuration.
    pub fn config(&self) -> &DdpmConfig {
        &self.config
    }

    /// The noise schedule.
    pub fn schedule(&self) -> &NoiseSchedule {
        &self.schedule
    }

    /// The same model sampled another way (the schedule is unchanged).
    pub fn with_sampler(&self, sampler: DdpmSampler) -> Result<Self> {
        Self::new(DdpmConfig {
            sampler,
            ..self.config.clone()
        })
    }

    /// Network passes per sample.
    pub fn network_passes(&self) -> usize {
        match &self.config.sampler {
            DdpmSampler::Ancestral => self.schedule.steps(),
            DdpmSampler::Ddim { steps } => *steps,
            DdpmSampler::DdimLevels(levels) => levels.len() - 1,
        }
    }

    /// The network's noise estimate at `level >= 1` for `z: [B * candidates, T, D]`.
    pub(crate) fn predict_noise<M: VelocityModel>(
        &self,
        model: &M,
        z: Tensor<3>,
        level: usize,
        cond: Tensor<2>,
        candidates: usize,
    ) -> Tensor<3> {
        let b = cond.dims()[0];
        let t = Tensor::<1>::full([b], self.schedule.time_input(level - 1), &z.device());
        model.forward_candidates(z, t.clone(), t, cond, candidates)
    }

    /// The clean-sample estimate from `z` at `level` and its noise estimate, clipped as
    /// configured.
    pub(crate) fn clean_estimate(&self, z: Tensor<3>, eps: Tensor<3>, level: usize) -> Tensor<3> {
        let a = self.schedule.alpha_bar(level);
        let x = (z - eps.mul_scalar((1.0 - a).sqrt() as f32)).div_scalar(a.sqrt() as f32);
        self.clip(x)
    }

    fn clip(&self, x: Tensor<3>) -> Tensor<3> {
        if self.config.clip_sample {
            x.clamp(-self.config.clip_range, self.config.clip_range)
        } else {
            x
        }
    }

    /// [`Self::clean_estimate`], then steered by `guidance` (and clipped again).
    fn guided_estimate(
        &self,
        z: Tensor<3>,
        eps: Tensor<3>,
        level: usize,
        guidance: Option<&Guidance<'_>>,
    ) -> Result<Tensor<3>> {
        let x = self.clean_estimate(z, eps, level);
        match guidance {
            Some(g) => Ok(self.clip(g.apply(x)?)),
            None => Ok(x),
        }
    }

    /// One deterministic DDIM jump of `z` from `level` down to `next < level`.
    pub(crate) fn ddim_step<M: VelocityModel>(
        &self,
        model: &M,
        z: Tensor<3>,
        level: usize,
        next: usize,
        cond: Tensor<2>,
        candidates: usize,
    ) -> Tensor<3> {
        let eps = self.predict_noise(model, z.clone(), level, cond, candidates);
        let x = self.clean_estimate(z, eps.clone(), level);
        let a_next = self.schedule.alpha_bar(next);
        if next == 0 {
            return x;
        }
        x.mul_scalar(a_next.sqrt() as f32) + eps.mul_scalar((1.0 - a_next).sqrt() as f32)
    }

    /// [`Self::ddim_step`] with the clean-sample estimate steered by `guidance`; the noise
    /// estimate is re-derived from the guided estimate, so that the jump stays on the
    /// DDIM path through it.
    #[allow(clippy::too_many_arguments)]
    fn guided_ddim_step<M: VelocityModel>(
        &self,
        model: &M,
        z: Tensor<3>,
        level: usize,
        next: usize,
        cond: Tensor<2>,
        candidates: usize,
        guidance: Option<&Guidance<'_>>,
    ) -> Result<Tensor<3>> {
        let Some(guidance) = guidance.filter(|g| g.config.scale > 0.0) else {
            return Ok(self.ddim_step(model, z, level, next, cond, candidates));
        };
        let eps = self.predict_noise(model, z.clone(), level, cond, candidates);
        let x = self.guided_estimate(z.clone(), eps, level, Some(guidance))?;
        if next == 0 {
            return Ok(x);
        }
        let a = self.schedule.alpha_bar(level);
        let eps = (z - x.clone().mul_scalar(a.sqrt() as f32)).div_scalar((1.0 - a).sqrt() as f32);
        let a_next = self.schedule.alpha_bar(next);
        Ok(x.mul_scalar(a_next.sqrt() as f32) + eps.mul_scalar((1.0 - a_next).sqrt() as f32))
    }

    /// One ancestral DDPM step of `z` from `level` to `level - 1`, with the posterior
    /// variance; `noise` is the fresh Gaussian draw (unused at the last step).
    #[allow(clippy::too_many_arguments)]
    fn ancestral_step<M: VelocityModel>(
        &self,
        model: &M,
        z: Tensor<3>,
        level: usize,
        cond: Tensor<2>,
        candidates: usize,
        noise: Tensor<3>,
        guidance: Option<&Guidance<'_>>,
    ) -> Result<Tensor<3>> {
        let eps = self.predict_noise(model, z.clone(), level, cond, candidates);
        let x = self.guided_estimate(z.clone(), eps, level, guidance)?;
        let s = &self.schedule;
        let (a, a_prev) = (s.alpha_bar(level), s.alpha_bar(level - 1));
        let beta = s.beta(level - 1);
        let x_coeff = a_prev.sqrt() * beta / (1.0 - a);
        let z_coeff = (1.0 - beta).sqrt() * (1.0 - a_prev) / (1.0 - a);
        let mean = x.mul_scalar(x_coeff as f32) + z.mul_scalar(z_coeff as f32);
        if level == 1 {
            return Ok(mean);
        }
        let variance = (beta * (1.0 - a_prev) / (1.0 - a)).max(1e-20);
        Ok(mean + noise.mul_scalar(variance.sqrt() as f32))
    }

    /// Transports `z: [B * candidates, T, D]` at level `K` to samples under `cond: [B, C]`.
    fn run<M: VelocityModel>(
        &self,
        model: &M,
        mut z: Tensor<3>,
        cond: Tensor<2>,
        candidates: usize,
        rng: &mut impl Rng,
        guidance: Option<&Guidance<'_>>,
    ) -> Result<Tensor<3>> {
        match &self.config.sampler {
            DdpmSampler::Ancestral => {
                for level in (1..=self.schedule.steps()).rev() {
                    let noise = if level > 1 {
                        randn(rng, z.dims(), &z.device())
                    } else {
                        z.zeros_like()
                    };
                    z = self.ancestral_step(
                        model,
                        z,
                        level,
                        cond.clone(),
                        candidates,
                        noise,
                        guidance,
                    )?;
                }
            }
            sampler => {
                let levels = sampler.levels(&self.schedule)?;
                for w in levels.windows(2) {
                    z = self.guided_ddim_step(
                        model,
                        z,
                        w[0],
                        w[1],
                        cond.clone(),
                        candidates,
                        guidance,
                    )?;
                }
            }
        }
        Ok(z)
    }

    /// `candidates` samples for each of the `B` conditions of `cond: [B, C]`:
    /// `[B, candidates, T, D]`.
    pub fn generate<M: VelocityModel>(
        &self,
        model: &M,
        cond: Tensor<2>,
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Tensor<4>> {
        let (b, shape) = check_condition(model, &cond, candidates)?;
        let noise = randn(
            rng,
            [b * candidates, shape.horizon, shape.action_dim],
            &cond.device(),
        );
        let out = self.run(model, noise, cond, candidates, rng, None)?;
        Ok(out.reshape([b, candidates, shape.horizon, shape.action_dim]))
    }

    /// [`Self::generate`] with every denoising step steered by `guidance` (NaviDiffusor's
    /// cost guidance, see [`crate::guidance`]). With the same `rng` state the draws are
    /// the same as unguided, so a zero scale gives [`Self::generate`]'s samples exactly and
    /// a zero gradient gives them up to rounding (a DDIM path re-derives the noise
    /// estimate from the guided clean estimate, which also differs where the clip bit).
    pub fn generate_guided<M: VelocityModel>(
        &self,
        model: &M,
        cond: Tensor<2>,
        candidates: usize,
        guidance: &Guidance<'_>,
        rng: &mut impl Rng,
    ) -> Result<Tensor<4>> {
        guidance.config.validate()?;
        let (b, shape) = check_condition(model, &cond, candidates)?;
        let noise = randn(
            rng,
            [b * candidates, shape.horizon, shape.action_dim],
            &cond.device(),
        );
        let out = self.run(model, noise, cond, candidates, rng, Some(guidance))?;
        Ok(out.reshape([b, candidates, shape.horizon, shape.action_dim]))
    }
}

impl Objective for Ddpm {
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
        let k_steps = self.schedule.steps();
        let ks: Vec<usize> = (0..b).map(|_| rng.random_range(0..k_steps)).collect();
        let eps = randn(rng, [b, h, d], &device);
        let column = |f: &dyn Fn(usize) -> f64| {
            let v: Vec<f32> = ks.iter().map(|&k| f(k) as f32).collect();
            tensor_from(v, [b], &device)
        };
        let signal = column(&|k| self.schedule.alpha_bar(k + 1).sqrt()).reshape([b, 1, 1]);
        let noise_scale =
            column(&|k| (1.0 - self.schedule.alpha_bar(k + 1)).sqrt()).reshape([b, 1, 1]);
        let t = column(&|k| self.schedule.time_input(k) as f64);
        let z = x * signal + eps.clone() * noise_scale;
        let pred = model.forward(z, t.clone(), t, cond);
        Ok(regression_loss(pred, eps))
    }
}

/// Plain MSE of `pred` onto `target` (both `[B, T, D]`), with the diagnostics every
/// objective reports.
pub(crate) fn regression_loss(pred: Tensor<3>, target: Tensor<3>) -> MeanFlowLoss {
    let [b, _, _] = pred.dims();
    let diff = pred - target.clone();
    let per_sample_error = diff
        .clone()
        .powi_scalar(2)
        .reshape([b as i32, -1])
        .sum_dim(1);
    let per_sample_error = per_sample_error.reshape([b]).detach();
    let loss = diff.powi_scalar(2).mean();
    MeanFlowLoss {
        mse: loss.clone().detach(),
        loss,
        per_sample_error,
        mean_abs_target: target.abs().mean().detach(),
        model_dependent_target: Vec::new(),
    }
}

/// Checks `x: [B, T, D]` and `cond: [B, C]` against the model and their values; returns `B`.
pub(crate) fn check_batch<M: VelocityModel>(
    model: &M,
    x: &Tensor<3>,
    cond: &Tensor<2>,
) -> roamflow_meanflow::Result<usize> {
    let shape = model.shape();
    check_dims("x", x, [None, Some(shape.horizon), Some(shape.action_dim)])?;
    let b = x.dims()[0];
    if b == 0 {
        return Err(MeanFlowError::shape(
            "x",
            "a batch of at least one",
            &x.dims(),
        ));
    }
    check_dims("cond", cond, [Some(b), Some(shape.cond_dim)])?;
    check_finite("x", x)?;
    check_finite("cond", cond)?;
    Ok(b)
}

/// Checks a sampling request; returns `B` and the model's shape.
pub(crate) fn check_condition<M: VelocityModel>(
    model: &M,
    cond: &Tensor<2>,
    candidates: usize,
) -> Result<(usize, roamflow_meanflow::ModelShape)> {
    let shape = model.shape();
    Ok((
        roamflow_meanflow::model::check_condition(shape, cond, candidates)?,
        shape,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Module;
    use burn::tensor::Device;
    use roamflow_meanflow::ModelShape;
    use roamflow_meanflow::util::to_vec;

    /// Predicts the noise 0.3 everywhere.
    #[derive(Module, Debug)]
    struct ConstantNoise {
        value: f32,
    }

    impl VelocityModel for ConstantNoise {
        fn shape(&self) -> ModelShape {
            ModelShape {
                horizon: 1,
                action_dim: 1,
                cond_dim: 1,
            }
        }

        fn forward(&self, z: Tensor<3>, _r: Tensor<1>, _t: Tensor<1>, _c: Tensor<2>) -> Tensor<3> {
            z.zeros_like().add_scalar(self.value)
        }
    }

    #[test]
    fn an_ancestral_step_is_diffusers_step() {
        // diffusers 0.11.1 DDPMScheduler(10, "squaredcos_cap_v2", clip_sample=True).step(
        // model_output=0.3, timestep=t, sample=0.7) with variance noise -0.5, recomputed in
        // Python: t = 4 (level 5) gives 0.4836952386; t = 9 (level 10), where the clean
        // estimate 81.49 is clipped to 1, gives -0.3170324831.
        let ddpm = Ddpm::new(DdpmConfig::default()).unwrap();
        let device = Device::flex();
        let model = ConstantNoise { value: 0.3 };
        let cond = Tensor::<2>::zeros([1, 1], &device);
        for (level, expected) in [(5, 0.483_695_24_f32), (10, -0.317_032_5)] {
            let z = Tensor::<3>::full([1, 1, 1], 0.7, &device);
            let noise = Tensor::<3>::full([1, 1, 1], -0.5, &device);
            let out = ddpm
                .ancestral_step(&model, z, level, cond.clone(), 1, noise, None)
                .unwrap();
            let out = to_vec(out).unwrap()[0];
            assert!(
                (out - expected).abs() < 1e-5,
                "level {level}: {out} vs {expected}"
            );
        }
        // The last step adds no noise: the mean alone.
        let z = Tensor::<3>::full([1, 1, 1], 0.7, &device);
        let noise = Tensor::<3>::full([1, 1, 1], 100.0, &device);
        let out = to_vec(
            ddpm.ancestral_step(&model, z, 1, cond, 1, noise, None)
                .unwrap(),
        )
        .unwrap()[0];
        let a = 0.972_092_737_1_f64;
        let expected = ((0.7 - (1.0 - a).sqrt() * 0.3) / a.sqrt()) as f32;
        assert!(
            (out - expected).abs() < 1e-5,
            "level 1: {out} vs {expected}"
        );
    }
}
