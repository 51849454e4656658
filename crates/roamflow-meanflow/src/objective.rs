//! The MeanFlow training objective (Geng et al. 2025), in MeanFlow's own time convention.
//!
//! With data `x` at `t = 0` and noise `e ~ N(0, I)` at `t = 1`:
//!
//! ```text
//! z_t   = (1 - t) x + t e,            v = e - x
//! u_tgt = sg(v - (t - r) du/dt),      du/dt = v · ∂u/∂z + ∂u/∂t   (r fixed)
//! Δ     = u_θ(z_t, r, t | c) - u_tgt
//! L     = mean_b  w_b ||Δ_b||²,       w_b = 1 / sg(||Δ_b||² + c)^p
//! ```
//!
//! `||Δ||²` is the mean (default) or sum of squares over the `T x D` elements of one
//! sample. Rows with `r = t` are plain flow matching (`u_tgt = v`), so
//! [`MeanFlowConfig::flow_matching`] (no row with `r != t`) *is* the flow-matching
//! objective. Times come from [`TimeDistribution`]: two draws, `t` the larger and `r` the
//! smaller, then the first `1 - ratio_r_neq_t` share of the batch gets `r = t` (the official
//! JAX sampler).
//!
//! Defaults follow the robot-policy ports of MeanFlow (MP1, DMPO): logit-normal(-0.4, 1.0)
//! times, half the rows with `r != t`, `p = 0.5`, `c = 1e-3` on the per-element mean.

use burn::tensor::{Bool, Device, Tensor, TensorData};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::dual::Dual;
use crate::error::{MeanFlowError, Result};
use crate::jvp::{JvpMethod, time_derivative};
use crate::model::VelocityModel;
use crate::util::{check_dims, check_finite, randn, tensor_from, to_vec};

/// Distribution of the two time draws.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum TimeDistribution {
    /// `sigmoid(N(mean, std²))`.
    LogitNormal {
        /// Mean of the normal before the sigmoid.
        mean: f64,
        /// Standard deviation of the normal before the sigmoid.
        std: f64,
    },
    /// Uniform on `[0, 1]`.
    Uniform,
}

impl Default for TimeDistribution {
    fn default() -> Self {
        Self::LogitNormal {
            mean: -0.4,
            std: 1.0,
        }
    }
}

impl TimeDistribution {
    /// One draw.
    pub fn sample(&self, rng: &mut impl Rng) -> f32 {
        match *self {
            Self::LogitNormal { mean, std } => {
                let n: f64 = StandardNormal.sample(rng);
                (1.0 / (1.0 + (-(mean + std * n)).exp())) as f32
            }
            Self::Uniform => rng.random::<f32>(),
        }
    }
}

/// MeanFlow's adaptive loss weight `w = 1 / sg(||Δ||² + eps)^power`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct AdaptiveWeight {
    /// `p`; 0 turns the weight off (plain squared error). Default 0.5.
    pub power: f64,
    /// `c`. Default 1e-3.
    pub eps: f64,
}

impl Default for AdaptiveWeight {
    fn default() -> Self {
        Self {
            power: 0.5,
            eps: 1e-3,
        }
    }
}

/// How the per-sample squared error `||Δ||²` reduces over the `T x D` elements.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub enum ErrorReduction {
    /// Mean over elements (the robot-policy ports; the default).
    #[default]
    Mean,
    /// Sum over elements (the official image code).
    Sum,
}

/// Configuration of the [`MeanFlow`] objective.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MeanFlowConfig {
    /// Distribution of the time draws. Default logit-normal(-0.4, 1.0).
    pub time_distribution: TimeDistribution,
    /// Share of each batch with `r != t`, in `[0, 1]`. Default 0.5. 0 is flow matching.
    pub ratio_r_neq_t: f64,
    /// How the target's `du/dt` is obtained. Default [`JvpMethod::Exact`].
    pub jvp: JvpMethod,
    /// The adaptive loss weight. Default `p = 0.5`, `c = 1e-3`.
    pub adaptive_weight: AdaptiveWeight,
    /// Reduction of the squared error over one sample. Default mean.
    pub reduction: ErrorReduction,
}

impl Default for MeanFlowConfig {
    fn default() -> Self {
        Self {
            time_distribution: TimeDistribution::default(),
            ratio_r_neq_t: 0.5,
            jvp: JvpMethod::Exact,
            adaptive_weight: AdaptiveWeight::default(),
            reduction: ErrorReduction::Mean,
        }
    }
}

impl MeanFlowConfig {
    /// The same objective with every row `r = t`: conditional flow matching.
    pub fn flow_matching() -> Self {
        Self {
            ratio_r_neq_t: 0.0,
            ..Self::default()
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.ratio_r_neq_t) {
            return Err(MeanFlowError::config(
                "ratio_r_neq_t",
                format!("must be in [0, 1], got {}", self.ratio_r_neq_t),
            ));
        }
        if let TimeDistribution::LogitNormal { mean, std } = self.time_distribution
            && !(mean.is_finite() && std.is_finite() && std > 0.0)
        {
            return Err(MeanFlowError::config(
                "time_distribution",
                format!("logit-normal needs a finite mean and a positive std, got ({mean}, {std})"),
            ));
        }
        let w = self.adaptive_weight;
        if !(w.power.is_finite() && w.power >= 0.0) {
            return Err(MeanFlowError::config(
                "adaptive_weight.power",
                format!("must be >= 0, got {}", w.power),
            ));
        }
        if !(w.eps.is_finite() && w.eps > 0.0) {
            return Err(MeanFlowError::config(
                "adaptive_weight.eps",
                format!("must be > 0, got {}", w.eps),
            ));
        }
        self.jvp.validate()
    }
}

/// The `(r, t)` pairs of one batch, on the host.
#[derive(Clone, Debug, PartialEq)]
pub struct TimeSamples {
    /// Interval starts.
    pub r: Vec<f32>,
    /// Interval ends (`r <= t`).
    pub t: Vec<f32>,
}

impl TimeSamples {
    /// Number of rows with `r != t`.
    pub fn count_r_neq_t(&self) -> usize {
        self.r.iter().zip(&self.t).filter(|(r, t)| r != t).count()
    }

    fn validate(&self, batch: usize) -> Result<()> {
        if self.r.len() != batch || self.t.len() != batch {
            return Err(MeanFlowError::shape(
                "times",
                format!("{batch} values of r and of t"),
                &[self.r.len(), self.t.len()],
            ));
        }
        for (i, (&r, &t)) in self.r.iter().zip(&self.t).enumerate() {
            if !(r.is_finite() && t.is_finite() && 0.0 <= r && r <= t && t <= 1.0) {
                return Err(MeanFlowError::config(
                    format!("times[{i}]"),
                    format!("need 0 <= r <= t <= 1, got r = {r}, t = {t}"),
                ));
            }
        }
        Ok(())
    }
}

/// The loss of one batch, as tensors (the loss keeps its autodiff graph). Every
/// [`Objective`] returns one; an objective without a `(r, t)` sampler reports
/// `share_r_neq_t() = 0`, and `mean_abs_target` is the mean magnitude of whatever it regresses
/// onto.
#[derive(Clone, Debug)]
pub struct MeanFlowLoss {
    /// The weighted loss, one element; call `backward()` on it.
    pub loss: Tensor<1>,
    /// The unweighted mean of `||Δ||²` (detached).
    pub mse: Tensor<1>,
    /// `||Δ_b||²` of every row, `[B]` (detached).
    pub per_sample_error: Tensor<1>,
    /// Mean of `|u_tgt|` over all elements (detached).
    pub mean_abs_target: Tensor<1>,
    /// For every row, whether its target contains the model's own output (MeanFlow's rows
    /// with `r != t`, whose target `v − (t − r) du/dt` uses the current model's JVP). Only
    /// the other rows' errors are against a fixed target, so only they compare between
    /// two versions of a model. Empty for an objective without `(r, t)` times.
    pub model_dependent_target: Vec<bool>,
}

impl MeanFlowLoss {
    /// Share of rows with `r != t` (0 for an objective without `(r, t)` times).
    pub fn share_r_neq_t(&self) -> f64 {
        let rows = self.model_dependent_target.len().max(1) as f64;
        self.model_dependent_target.iter().filter(|&&d| d).count() as f64 / rows
    }

    /// The sum of [`per_sample_error`](Self::per_sample_error) over the rows whose target is
    /// fixed and over those whose target depends on the model, with the two row counts:
    /// `((fixed_sum, fixed_rows), (dependent_sum, dependent_rows))`. One host read.
    pub fn error_by_target_kind(&self) -> Result<((f64, usize), (f64, usize))> {
        let errors = to_vec(self.per_sample_error.clone().inner())?;
        let mut fixed = (0.0, 0);
        let mut dependent = (0.0, 0);
        for (k, e) in errors.iter().enumerate() {
            let part = if self.model_dependent_target.get(k).copied().unwrap_or(false) {
                &mut dependent
            } else {
                &mut fixed
            };
            part.0 += *e as f64;
            part.1 += 1;
        }
        Ok((fixed, dependent))
    }
}

/// Host-side numbers describing one batch.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Diagnostics {
    /// The weighted loss.
    pub loss: f64,
    /// The unweighted mean squared error.
    pub mse: f64,
    /// Mean `|u_tgt|`.
    pub mean_abs_target: f64,
    /// Share of rows with `r != t`.
    pub share_r_neq_t: f64,
}

impl MeanFlowLoss {
    /// Reads the numbers back to the host (one synchronisation).
    pub fn diagnostics(&self) -> Result<Diagnostics> {
        let values = to_vec(Tensor::cat(
            vec![
                self.loss.clone().detach().inner(),
                self.mse.clone().inner(),
                self.mean_abs_target.clone().inner(),
            ],
            0,
        ))?;
        Ok(Diagnostics {
            loss: values[0] as f64,
            mse: values[1] as f64,
            mean_abs_target: values[2] as f64,
            share_r_neq_t: self.share_r_neq_t(),
        })
    }
}

/// A training objective for a [`VelocityModel`]: the loss of one batch of data under its
/// conditions, drawing whatever noise and times it needs from `rng`. [`MeanFlow`] is one;
/// the baselines' objectives (DDPM's noise prediction, flow matching) are others, so that
/// one [`Trainer`](crate::Trainer) trains them all.
pub trait Objective {
    /// The loss of `x: [B, T, D]` under `cond: [B, C]` (bad shapes and non-finite inputs
    /// are errors). The loss keeps its autodiff graph when the model is on an autodiff
    /// device.
    fn loss<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        rng: &mut impl Rng,
    ) -> Result<MeanFlowLoss>;
}

impl Objective for MeanFlow {
    fn loss<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        rng: &mut impl Rng,
    ) -> Result<MeanFlowLoss> {
        MeanFlow::loss(self, model, x, cond, rng)
    }
}

/// The MeanFlow objective (see the [module docs](self)).
#[derive(Clone, Debug, PartialEq)]
pub struct MeanFlow {
    config: MeanFlowConfig,
}

impl MeanFlow {
    /// The objective with a validated configuration.
    pub fn new(config: MeanFlowConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &MeanFlowConfig {
        &self.config
    }

    /// Draws the `(r, t)` pairs of a batch of `batch` rows.
    pub fn sample_times(&self, batch: usize, rng: &mut impl Rng) -> TimeSamples {
        let n_neq = (self.config.ratio_r_neq_t * batch as f64).round() as usize;
        let mut r = Vec::with_capacity(batch);
        let mut t = Vec::with_capacity(batch);
        for i in 0..batch {
            let a = self.config.time_distribution.sample(rng);
            let b = self.config.time_distribution.sample(rng);
            let (hi, lo) = if a >= b { (a, b) } else { (b, a) };
            t.push(hi);
            r.push(if i < n_neq { lo } else { hi });
        }
        TimeSamples { r, t }
    }

    /// The loss of a batch of data `x: [B, T, D]` under `cond: [B, C]`, drawing the noise
    /// and the times from `rng`.
    ///
    /// Give a model and tensors on an autodiff device to train; the target is computed
    /// without gradient tracking either way.
    pub fn loss<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        rng: &mut impl Rng,
    ) -> Result<MeanFlowLoss> {
        let [b, h, d] = x.dims();
        let times = self.sample_times(b, rng);
        let noise = randn(rng, [b, h, d], &x.device());
        self.loss_with(model, x, cond, noise, &times)
    }

    /// The loss with given noise `e: [B, T, D]` and times.
    pub fn loss_with<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        noise: Tensor<3>,
        times: &TimeSamples,
    ) -> Result<MeanFlowLoss> {
        let shape = model.shape();
        check_dims("x", &x, [None, Some(shape.horizon), Some(shape.action_dim)])?;
        let [b, h, d] = x.dims();
        if b == 0 {
            return Err(MeanFlowError::shape(
                "x",
                "a batch of at least one",
                &x.dims(),
            ));
        }
        check_dims("cond", &cond, [Some(b), Some(shape.cond_dim)])?;
        check_dims("noise", &noise, x.dims().map(Some))?;
        times.validate(b)?;
        check_finite("x", &x)?;
        check_finite("cond", &cond)?;

        let device = x.device();
        let n_neq = times.count_r_neq_t();
        let r = tensor_from(times.r.clone(), [b], &device);
        let t = tensor_from(times.t.clone(), [b], &device);
        let t3 = t.clone().reshape([b, 1, 1]);
        let z = x.clone() * t3.clone().neg().add_scalar(1.0) + noise.clone() * t3;
        let v = noise - x;

        let (u, target) = if n_neq == 0 {
            (model.forward(z, r, t, cond), v.clone())
        } else if self.config.jvp == JvpMethod::Exact {
            // One tangent pass gives both the prediction (tracked) and du/dt (detached).
            let out = model
                .forward_dual(
                    Dual::new(z, v.clone()),
                    Dual::constant(r),
                    Dual::new(t.clone(), t.ones_like()),
                    cond,
                )
                .ok_or_else(|| {
                    MeanFlowError::Unsupported(
                        "JvpMethod::Exact needs a model with a tangent pass; use \
                         JvpMethod::FiniteDifference"
                            .into(),
                    )
                })?;
            let dudt = out
                .tangent
                .map(|d| d.detach())
                .unwrap_or_else(|| out.primal.zeros_like().detach());
            let gap: Vec<f32> = times.t.iter().zip(&times.r).map(|(t, r)| t - r).collect();
            let gap = tensor_from(gap, [b], &device).reshape([b, 1, 1]);
            (out.primal, v.clone() - dudt * gap)
        } else {
            let target = self.target(model, &z, &r, &t, &cond, &v, times, &device)?;
            (model.forward(z, r, t, cond), target)
        };
        let target = target.detach();
        let err = (u - target.clone()).square().reshape([b, h * d]);
        let err2: Tensor<1> = match self.config.reduction {
            ErrorReduction::Mean => err.mean_dim(1),
            ErrorReduction::Sum => err.sum_dim(1),
        }
        .reshape([b]);
        let w = self.config.adaptive_weight;
        let loss = if w.power == 0.0 {
            err2.clone().mean()
        } else {
            let weight = err2
                .clone()
                .detach()
                .add_scalar(w.eps)
                .powf_scalar(w.power)
                .recip();
            (err2.clone() * weight).mean()
        };
        let per_sample_error = err2.detach();
        Ok(MeanFlowLoss {
            loss,
            mse: per_sample_error.clone().mean(),
            per_sample_error,
            mean_abs_target: target.abs().mean(),
            model_dependent_target: times.t.iter().zip(&times.r).map(|(t, r)| t != r).collect(),
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn target<M: VelocityModel>(
        &self,
        model: &M,
        z: &Tensor<3>,
        r: &Tensor<1>,
        t: &Tensor<1>,
        cond: &Tensor<2>,
        v: &Tensor<3>,
        times: &TimeSamples,
        device: &Device,
    ) -> Result<Tensor<3>> {
        let b = times.t.len();
        let gap: Vec<f32> = times.t.iter().zip(&times.r).map(|(t, r)| t - r).collect();
        match self.config.jvp {
            JvpMethod::AlphaFlow { alpha } => {
                // u_tgt = α v + (1 - α) u(z - α(t - r) v, r, t - α(t - r)); r = t rows use v.
                let step: Vec<f32> = gap.iter().map(|g| alpha * g).collect();
                let t_mid: Vec<f32> = times.t.iter().zip(&step).map(|(t, s)| t - s).collect();
                let step = tensor_from(step, [b], device).reshape([b, 1, 1]);
                let frozen = model.valid();
                let z_mid = z.clone().inner() - v.clone().inner() * step.clone().inner();
                let u_mid = frozen.forward(
                    z_mid,
                    r.clone().inner(),
                    tensor_from(t_mid, [b], device).inner(),
                    cond.clone().inner(),
                );
                let v_in = v.clone().inner();
                let mixed = v_in.clone().mul_scalar(alpha) + u_mid.mul_scalar(1.0 - alpha);
                let [_, h, d] = v.dims();
                let is_fm: Vec<bool> = gap
                    .iter()
                    .flat_map(|&g| std::iter::repeat_n(g == 0.0, h * d))
                    .collect();
                let is_fm =
                    Tensor::<3, Bool>::from_data(TensorData::new(is_fm, [b, h, d]), &v_in.device());
                Ok(mixed.mask_where(is_fm, v_in))
            }
            method => {
                let dudt = time_derivative(
                    model,
                    z.clone(),
                    r.clone(),
                    t.clone(),
                    cond.clone(),
                    v.clone(),
                    method,
                )?;
                let gap = tensor_from(gap, [b], device).inner().reshape([b, 1, 1]);
                Ok(v.clone().inner() - dudt * gap)
            }
        }
    }
}
