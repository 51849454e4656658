//! # roamflow-meanflow
//!
//! RoamFlow's trajectory generator (the paper's Sections III-A and III-B): a conditional
//! 1-D UNet that predicts MeanFlow's *average* velocity `u(z, r, t | C_t)`, so that one
//! network pass turns Gaussian noise into an action sequence, and the stochastic K-step
//! version of the same network whose log-likelihood PPO needs in Stage II.
//!
//! - [`ConditionalUnet1D`] ([`UnetConfig`]): NoMaD's UNet over `[B, T, D]` action
//!   sequences (`down_dims [64, 128, 256]`, kernel 3, GroupNorm(8), Mish, skips), with FiLM
//!   scale and bias from `[time features, C_t]`; the times enter as sinusoidal embeddings of
//!   `(t, t - r)` or `(r, t)` ([`TimeInput`]).
//! - [`MeanFlow`] ([`MeanFlowConfig`]): the objective — the `(r, t)` sampler, the
//!   stop-gradient target `v - (t - r) du/dt`, the adaptive weight and [`Diagnostics`].
//!   `du/dt` comes from an exact forward-mode tangent pass ([`JvpMethod::Exact`], the
//!   default; see [`dual`]), a central finite difference, or α-Flow's discrete target.
//! - [`Sampler`]: MeanFlow's one-step `x = e - u(e, 0, 1)` and its K-step form, Euler for
//!   flow matching, `N` candidates per condition in one batched pass (the UNet runs its
//!   time and FiLM path once per condition, [`VelocityModel::forward_candidates`]).
//! - [`StochasticPolicy`] ([`NoiseHead`], [`TransportConfig`]): the chain
//!   `x_{k+1} ~ N(x_k - (t_k - t_{k+1}) u(x_k, t_{k+1}, t_k), σ²)`, its sampling, the
//!   log-probability and entropy of stored chains.
//! - [`Trainer`]: AdamW on the objective (any [`Objective`]; the baselines bring theirs); [`save_weights`] / [`load_weights`]; [`toy`]:
//!   MeanFlow against flow matching on eight Gaussians; [`sliced_wasserstein`].
//!
//! Any network implementing [`VelocityModel`] works with the objective, the samplers and
//! the transport; [`MlpVelocity`] is a small one for low-dimensional problems. The
//! building blocks ([`layers`]) carry tangents ([`dual`]), so a new network built from them
//! gets the exact JVP for free.
//!
//! Sizes: [`UnetConfig::paper`] (the default, NoMaD's, 4.8 M parameters),
//! [`UnetConfig::small`] (1.0 M) and [`UnetConfig::tiny`] (51 k, for tests). Measured costs
//! and the toy comparison are in `docs/results.md` (section roamflow-meanflow).
//!
//! ## Time convention
//!
//! MeanFlow's own: data at `t = 0`, noise at `t = 1`, `z_t = (1 - t) x + t e`,
//! `v = e - x`, `0 <= r <= t <= 1`; one step is `x = e - u(e, r = 0, t = 1)`.
//!
//! ## Quick start
//!
//! ```
//! use burn::module::Module;
//! use burn::tensor::{Device, Tensor};
//! use rand::SeedableRng;
//! use roamflow_meanflow::{
//!     MeanFlow, MeanFlowConfig, Sampler, Trainer, TrainerConfig, UnetConfig, VelocityModel,
//! };
//!
//! let device = Device::flex().autodiff();
//! let config = UnetConfig::tiny(); // T = 8, D = 2, C = 16
//! let model = config.init(&device)?;
//! let mut trainer = Trainer::new(model, MeanFlow::new(MeanFlowConfig::default())?,
//!     TrainerConfig::default())?;
//!
//! let x = Tensor::<3>::zeros([4, 8, 2], &device); // expert trajectories
//! let cond = Tensor::<2>::ones([4, 16], &device); // C_t
//! let diagnostics = trainer.step(x, cond)?;
//! assert!(diagnostics.loss.is_finite());
//!
//! // Eight candidate trajectories for one condition, one network pass.
//! let model = trainer.into_model().valid();
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let cond = Tensor::<2>::ones([1, 16], &Device::flex());
//! let candidates = Sampler::MeanFlow { steps: 1 }.generate(&model, cond, 8, &mut rng)?;
//! assert_eq!(candidates.dims(), [1, 8, 8, 2]);
//! # Ok::<(), roamflow_meanflow::MeanFlowError>(())
//! ```
//!
//! ## Determinism
//!
//! Every random choice (initial weights, noise, times, chain noise) is drawn on the host
//! from a caller-seeded RNG, never from burn's global backend generator: the same seed
//! gives the same numbers in every thread.

#![warn(missing_docs)]

pub mod checkpoint;
pub mod dual;
pub mod embedding;
pub mod error;
pub mod jvp;
pub mod layers;
pub mod metrics;
pub mod mlp;
pub mod model;
pub mod objective;
pub mod sampler;
pub mod toy;
pub mod train;
pub mod transport;
pub mod unet;
pub mod util;

pub use checkpoint::{load_weights, save_weights};
pub use embedding::{TimeEmbeddingConfig, TimeInput};
pub use error::{MeanFlowError, Result};
pub use jvp::{JvpMethod, time_derivative};
pub use metrics::sliced_wasserstein;
pub use mlp::{MlpVelocity, MlpVelocityConfig};
pub use model::{ModelShape, VelocityModel};
pub use objective::{
    AdaptiveWeight, Diagnostics, ErrorReduction, MeanFlow, MeanFlowConfig, MeanFlowLoss, Objective,
    TimeDistribution, TimeSamples,
};
pub use sampler::{Sampler, time_grid};
pub use train::{Trainer, TrainerConfig};
pub use transport::{
    Chain, ChainLikelihood, Exploration, NoiseHead, NoiseHeadConfig, StochasticPolicy,
    TransportConfig,
};
pub use unet::{ConditionalUnet1D, UnetConfig};
