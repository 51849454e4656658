//! Stochastic transport: MeanFlow as a K-step Gaussian Markov chain with a learned noise
//! head, whose likelihood PPO needs (the paper's Eqs. 9–11; ReinFlow's construction).
//!
//! On the grid `t_k = 1 - k / K`:
//!
//! ```text
//! x_0     ~ N(0, I)
//! μ_k     = x_k - (t_k - t_{k+1}) u(x_k, r = t_{k+1}, t = t_k | c)
//! x_{k+1} ~ N(μ_k, diag σ_k²),    σ_k = g(c, t_k, t_{k+1} [, x_k])
//! log π   = log N(x_0; 0, I) + Σ_k log N(x_{k+1}; μ_k, σ_k²)
//! ```
//!
//! The noise head `g` is a small tanh MLP on `C_t` and the sinusoidal embedding of the step's
//! two times (optionally also on `x_k`, as the paper writes `Σ(X^k, Z, t_k)`); its
//! per-dimension output is squashed so that `log σ` lies in `[log σ_min, log σ_max]`
//! (ReinFlow's bounded log-variance; the paper's range 0.08–0.14 is the default). Its output
//! layer starts at zero, so a fresh head gives `σ = sqrt(σ_min σ_max)` everywhere.
//!
//! With [`Exploration::Deterministic`] every transition is its mean, which is exactly
//! [`Sampler::MeanFlow`](crate::Sampler::MeanFlow) with `K` steps. The time grid and the
//! number of steps live in the [`StochasticPolicy`] itself, so a rollout and the
//! recomputation of its likelihood cannot disagree on them.
//!
//! Like ReinFlow, [`TransportConfig::normalize_log_prob`] (default on) divides the
//! log-probability and the entropy by `(K + 1) T D`, a per-dimension, per-step average;
//! [`TransportConfig::noise_clip`] clips the standard normal draws (ReinFlow: 3), and the
//! stored chain's density is evaluated as the untruncated Gaussian.

use std::f64::consts::PI;

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dual::{self, Dual};
use crate::embedding::TimeEmbeddingConfig;
use crate::error::{MeanFlowError, Result};
use crate::layers::{Activation, Mlp};
use crate::model::{ModelShape, VelocityModel};
use crate::sampler::{mean_flow_step, time_grid};
use crate::util::{check_dims, check_finite, randn_vec, tensor_from};

/// Configuration of a [`NoiseHead`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NoiseHeadConfig {
    /// Hidden widths of the tanh MLP. Default `[64, 64]`.
    pub hidden: Vec<usize>,
    /// Embedding of the step's two times. Default 16 sinusoids per time.
    pub time_embedding: TimeEmbeddingConfig,
    /// Smallest standard deviation. Default 0.08 (the paper's range).
    pub sigma_min: f32,
    /// Largest standard deviation. Default 0.14.
    pub sigma_max: f32,
    /// Also feed the current state `x_k` (the paper's `Σ(X^k, Z, t_k)`). Default false.
    pub use_state: bool,
    /// Seed of the initial weights. Default 0.
    pub seed: u64,
}

impl Default for NoiseHeadConfig {
    fn default() -> Self {
        Self {
            hidden: vec![64, 64],
            time_embedding: TimeEmbeddingConfig::with_dim(16),
            sigma_min: 0.08,
            sigma_max: 0.14,
            use_state: false,
            seed: 0,
        }
    }
}

impl NoiseHeadConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if !(self.sigma_min.is_finite() && self.sigma_min > 0.0) {
            return Err(MeanFlowError::config(
                "sigma_min",
                format!("must be positive, got {}", self.sigma_min),
            ));
        }
        if !(self.sigma_max.is_finite() && self.sigma_max >= self.sigma_min) {
            return Err(MeanFlowError::config(
                "sigma_max",
                format!(
                    "must be >= sigma_min = {}, got {}",
                    self.sigma_min, self.sigma_max
                ),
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

    /// Builds a noise head for a velocity model of the given shape.
    pub fn init(&self, shape: ModelShape, device: &Device) -> Result<NoiseHead> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let out = shape.horizon * shape.action_dim;
        let d_in = shape.cond_dim
            + self.time_embedding.output_dim()
            + if self.use_state { out } else { 0 };
        Ok(NoiseHead {
            net: Mlp::new(
                d_in,
                &self.hidden,
                out,
                Activation::Tanh,
                true,
                &mut rng,
                device,
            ),
            horizon: shape.horizon,
            action_dim: shape.action_dim,
            cond_dim: shape.cond_dim,
            log_sigma_min: self.sigma_min.ln(),
            log_sigma_max: self.sigma_max.ln(),
            use_state: self.use_state,
            time_embedding: self.time_embedding.clone(),
        })
    }
}

/// The learned per-dimension standard deviation of each transition.
#[derive(Module, Debug)]
pub struct NoiseHead {
    /// The tanh MLP.
    pub net: Mlp,
    horizon: usize,
    action_dim: usize,
    cond_dim: usize,
    log_sigma_min: f32,
    log_sigma_max: f32,
    use_state: bool,
    #[module(skip)]
    time_embedding: TimeEmbeddingConfig,
}

impl NoiseHead {
    /// `log σ: [B, T, D]` of the transition from `t` to `t_next` at state `x: [B, T, D]`.
    pub fn log_sigma(&self, x: Tensor<3>, cond: Tensor<2>, t: f32, t_next: f32) -> Tensor<3> {
        let [b, h, d] = x.dims();
        let device = x.device();
        let emb = self.time_embedding.embed(
            Dual::constant(Tensor::full([b], t_next, &device)),
            Dual::constant(Tensor::full([b], t, &device)),
        );
        let mut parts = vec![Dual::constant(cond), emb];
        if self.use_state {
            parts.push(Dual::constant(x.reshape([b, h * d])));
        }
        let raw = self.net.forward(dual::cat(parts, 1)).primal;
        let span = self.log_sigma_max - self.log_sigma_min;
        // log σ = log σ_min + (log σ_max - log σ_min) (tanh(raw) + 1) / 2
        raw.tanh()
            .add_scalar(1.0)
            .mul_scalar(0.5 * span)
            .add_scalar(self.log_sigma_min)
            .reshape([b, h, d])
    }

    /// The bounds `(σ_min, σ_max)`.
    pub fn sigma_range(&self) -> (f32, f32) {
        (self.log_sigma_min.exp(), self.log_sigma_max.exp())
    }

    fn matches(&self, shape: ModelShape) -> bool {
        self.horizon == shape.horizon
            && self.action_dim == shape.action_dim
            && self.cond_dim == shape.cond_dim
    }
}

/// Settings of the chain.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TransportConfig {
    /// K, the number of transitions. Default 1 (the one-step policy the paper deploys).
    pub steps: usize,
    /// Clip the standard normal draws to `±noise_clip`. Default `Some(3.0)` (ReinFlow).
    pub noise_clip: Option<f32>,
    /// Divide log-probability and entropy by `(K + 1) T D`. Default true (ReinFlow).
    pub normalize_log_prob: bool,
}

impl Default for TransportConfig {
    fn default() -> Self {
        Self {
            steps: 1,
            noise_clip: Some(3.0),
            normalize_log_prob: true,
        }
    }
}

impl TransportConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.steps == 0 {
            return Err(MeanFlowError::config("steps", "must be >= 1"));
        }
        if let Some(c) = self.noise_clip
            && !(c.is_finite() && c > 0.0)
        {
            return Err(MeanFlowError::config(
                "noise_clip",
                format!("must be positive, got {c}"),
            ));
        }
        Ok(())
    }
}

/// Whether transitions are sampled or replaced by their means.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Exploration {
    /// `x_{k+1} ~ N(μ_k, σ_k²)`.
    Stochastic,
    /// `x_{k+1} = μ_k`: the deterministic MeanFlow sampler.
    Deterministic,
}

/// A sampled chain.
#[derive(Clone, Debug)]
pub struct Chain {
    /// All states `x_0 .. x_K`: `[B, K + 1, T, D]`.
    pub states: Tensor<4>,
    /// `log π` of each chain (normalised as configured): `[B]`; `None` for a
    /// deterministic chain, which has no density.
    pub log_prob: Option<Tensor<1>>,
}

impl Chain {
    /// The final state `x_K` (the trajectory to execute): `[B, T, D]`.
    pub fn action(&self) -> Tensor<3> {
        let [b, k1, h, d] = self.states.dims();
        self.states
            .clone()
            .slice([0..b, k1 - 1..k1, 0..h, 0..d])
            .reshape([b, h, d])
    }
}

/// The likelihood terms of stored chains.
#[derive(Clone, Debug)]
pub struct ChainLikelihood {
    /// `log π` per chain: `[B]`, with autodiff graph when the policy is on an autodiff
    /// device.
    pub log_prob: Tensor<1>,
    /// Entropy of the chain distribution (the Gaussians' entropies): `[B]`.
    pub entropy: Tensor<1>,
}

/// A velocity model plus a noise head: the stochastic policy of Stage II.
#[derive(Module, Debug)]
pub struct StochasticPolicy<M> {
    /// The MeanFlow network.
    pub velocity: M,
    /// The noise head.
    pub noise: NoiseHead,
    #[module(skip)]
    config: TransportConfig,
}

fn half_log_two_pi() -> f64 {
    0.5 * (2.0 * PI).ln()
}

fn row_sum(x: Tensor<3>) -> Tensor<1> {
    let [b, h, d] = x.dims();
    x.reshape([b, h * d]).sum_dim(1).reshape([b])
}

/// `Σ_dims log N(x; mean, exp(log_sigma)²)` per row, without the constant.
fn transition_log_prob(x: Tensor<3>, mean: Tensor<3>, log_sigma: Tensor<3>) -> Tensor<1> {
    let z = (x - mean) / log_sigma.clone().exp();
    row_sum(z.square().mul_scalar(-0.5) - log_sigma)
}

impl<M: VelocityModel> StochasticPolicy<M> {
    /// Combines a velocity model and a noise head built for the same shape.
    pub fn new(velocity: M, noise: NoiseHead, config: TransportConfig) -> Result<Self> {
        config.validate()?;
        let shape = velocity.shape();
        if !noise.matches(shape) {
            return Err(MeanFlowError::config(
                "noise",
                format!(
                    "noise head built for T = {}, D = {}, C = {} but the velocity model has {shape:?}",
                    noise.horizon, noise.action_dim, noise.cond_dim
                ),
            ));
        }
        Ok(Self {
            velocity,
            noise,
            config,
        })
    }

    /// The chain settings.
    pub fn config(&self) -> &TransportConfig {
        &self.config
    }

    /// The time grid `t_0 = 1 > ... > t_K = 0`.
    pub fn time_grid(&self) -> Vec<f32> {
        time_grid(self.config.steps)
    }

    fn dims_per_chain(&self) -> f64 {
        let s = self.velocity.shape();
        ((self.config.steps + 1) * s.horizon * s.action_dim) as f64
    }

    fn initial_log_prob(&self, x0: Tensor<3>) -> Tensor<1> {
        let s = self.velocity.shape();
        let n = (s.horizon * s.action_dim) as f64;
        row_sum(x0.square().mul_scalar(-0.5)).sub_scalar(n * half_log_two_pi())
    }

    fn normalize(&self, x: Tensor<1>) -> Tensor<1> {
        if self.config.normalize_log_prob {
            x.div_scalar(self.dims_per_chain())
        } else {
            x
        }
    }

    /// Samples `B` chains under `cond: [B, C]`, drawing `x_0` and the transition noise from
    /// `rng`.
    pub fn sample(
        &self,
        cond: Tensor<2>,
        exploration: Exploration,
        rng: &mut impl Rng,
    ) -> Result<Chain> {
        let s = self.velocity.shape();
        check_dims("cond", &cond, [None, Some(s.cond_dim)])?;
        let b = cond.dims()[0];
        let n = b * s.horizon * s.action_dim;
        let x0 = tensor_from(
            randn_vec(rng, n),
            [b, s.horizon, s.action_dim],
            &cond.device(),
        );
        self.sample_from(x0, cond, exploration, rng)
    }

    /// Samples chains starting at `x0: [B, T, D]`; `rng` draws the transition noise.
    pub fn sample_from(
        &self,
        x0: Tensor<3>,
        cond: Tensor<2>,
        exploration: Exploration,
        rng: &mut impl Rng,
    ) -> Result<Chain> {
        let s = self.velocity.shape();
        check_dims("x0", &x0, [None, Some(s.horizon), Some(s.action_dim)])?;
        let [b, h, d] = x0.dims();
        if b == 0 {
            return Err(MeanFlowError::shape(
                "x0",
                "a batch of at least one",
                &x0.dims(),
            ));
        }
        check_dims("cond", &cond, [Some(b), Some(s.cond_dim)])?;
        check_finite("cond", &cond)?;
        check_finite("x0", &x0)?;

        let device = x0.device();
        let grid = self.time_grid();
        let mut states = Vec::with_capacity(grid.len());
        let mut log_prob = match exploration {
            Exploration::Stochastic => Some(self.initial_log_prob(x0.clone())),
            Exploration::Deterministic => None,
        };
        let mut x = x0;
        for w in grid.windows(2) {
            let (t, t_next) = (w[0], w[1]);
            states.push(x.clone());
            let mean = mean_flow_step(&self.velocity, x.clone(), t_next, t, cond.clone());
            x = match exploration {
                Exploration::Deterministic => mean,
                Exploration::Stochastic => {
                    let log_sigma = self.noise.log_sigma(x.clone(), cond.clone(), t, t_next);
                    let mut eps = randn_vec(rng, b * h * d);
                    if let Some(c) = self.config.noise_clip {
                        eps.iter_mut().for_each(|e| *e = e.clamp(-c, c));
                    }
                    let eps = tensor_from(eps, [b, h, d], &device);
                    let next = mean.clone() + log_sigma.clone().exp() * eps;
                    let lp = transition_log_prob(next.clone(), mean, log_sigma)
                        .sub_scalar((h * d) as f64 * half_log_two_pi());
                    log_prob = log_prob.map(|acc| acc + lp);
                    next
                }
            };
        }
        states.push(x);
        Ok(Chain {
            states: Tensor::stack(states, 1),
            log_prob: log_prob.map(|lp| self.normalize(lp)),
        })
    }

    /// `log π` and entropy of stored chains `states: [B, K + 1, T, D]` under
    /// `cond: [B, C]`, with the current parameters (tracked when on an autodiff device).
    pub fn log_prob(&self, states: Tensor<4>, cond: Tensor<2>) -> Result<ChainLikelihood> {
        let s = self.velocity.shape();
        let k = self.config.steps;
        check_dims(
            "states",
            &states,
            [None, Some(k + 1), Some(s.horizon), Some(s.action_dim)],
        )?;
        let [b, _, h, d] = states.dims();
        if b == 0 {
            return Err(MeanFlowError::shape(
                "states",
                "a batch of at least one",
                &states.dims(),
            ));
        }
        check_dims("cond", &cond, [Some(b), Some(s.cond_dim)])?;
        check_finite("cond", &cond)?;
        check_finite("states", &states)?;

        let state = |i: usize| {
            states
                .clone()
                .slice([0..b, i..i + 1, 0..h, 0..d])
                .reshape([b, h, d])
        };
        let per_step = (h * d) as f64;
        let mut log_prob = self.initial_log_prob(state(0));
        let mut entropy_sum: Option<Tensor<1>> = None;
        let grid = self.time_grid();
        for (i, w) in grid.windows(2).enumerate() {
            let (t, t_next) = (w[0], w[1]);
            let x = state(i);
            let mean = mean_flow_step(&self.velocity, x.clone(), t_next, t, cond.clone());
            let log_sigma = self.noise.log_sigma(x, cond.clone(), t, t_next);
            let lp = transition_log_prob(state(i + 1), mean, log_sigma.clone())
                .sub_scalar(per_step * half_log_two_pi());
            log_prob = log_prob + lp;
            let ent = row_sum(log_sigma);
            entropy_sum = Some(match entropy_sum {
                Some(acc) => acc + ent,
                None => ent,
            });
        }
        // Each Gaussian dimension contributes 1/2 (1 + ln 2π) + log σ (σ = 1 for x_0).
        let constant = self.dims_per_chain() * (0.5 + half_log_two_pi());
        let entropy = entropy_sum
            .expect("at least one transition")
            .add_scalar(constant);
        Ok(ChainLikelihood {
            log_prob: self.normalize(log_prob),
            entropy: self.normalize(entropy),
        })
    }

    /// `log π` and entropy of stored tuples of chains, `chains` per condition:
    /// `states: [B * chains, K + 1, T, D]`, condition `b`'s chains at rows
    /// `b * chains .. (b + 1) * chains`, under `cond: [B, C]`. Each is the mean over the
    /// tuple's chains of [`log_prob`](Self::log_prob)'s normalized figures, so that a
    /// tuple's ratio is the geometric mean of its chains' (the tuple's density ratio,
    /// normalized per dimension like a single chain's). For policies whose action is a
    /// tuple from which something else picks deterministically, such as an evaluator
    /// choosing among candidates.
    pub fn tuple_log_prob(
        &self,
        states: Tensor<4>,
        cond: Tensor<2>,
        chains: usize,
    ) -> Result<ChainLikelihood> {
        let [rows, ..] = states.dims();
        let [b, c] = cond.dims();
        if chains == 0 || rows != b * chains {
            return Err(MeanFlowError::shape(
                "states",
                format!("{b} conditions x {chains} chains per tuple (at least one)"),
                &states.dims(),
            ));
        }
        if chains == 1 {
            return self.log_prob(states, cond);
        }
        // Each condition once per chain of its tuple.
        let repeated = cond
            .reshape([b, 1, c])
            .expand([b, chains, c])
            .reshape([rows, c]);
        let each = self.log_prob(states, repeated)?;
        let per_tuple = |t: Tensor<1>| t.reshape([b, chains]).mean_dim(1).reshape([b]);
        Ok(ChainLikelihood {
            log_prob: per_tuple(each.log_prob),
            entropy: per_tuple(each.entropy),
        })
    }
}
