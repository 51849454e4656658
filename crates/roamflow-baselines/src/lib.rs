//! # roamflow-baselines
//!
//! The generative navigation policies the RoamFlow paper compares against (its Table I),
//! as interchangeable **generators** on RoamFlow's own conditional 1-D UNet
//! ([`roamflow_meanflow::ConditionalUnet1D`], the same widths and FiLM conditioning on
//! `C_t`), so that a row of the table differs from RoamFlow's only where the method does:
//!
//! - [`Ddpm`]: NoMaD's denoising diffusion, noise prediction on the squared-cosine schedule
//!   with 10 timesteps ([`NoiseSchedule`]), 10 ancestral steps at inference, or DDIM over
//!   fewer ([`DdpmSampler`]);
//! - [`FlowMatching`]: FlowNav's conditional flow matching on straight paths, 9 Euler steps;
//! - [`MeanFlowGenerator`]: RoamFlow's MeanFlow, one step, behind the same trait;
//! - [`Bridge`]: NaviBridger's diffusion bridge, 10 steps from a prior trajectory
//!   ([`TrajectoryPrior`]) to the expert's instead of from Gaussian noise;
//! - [`guidance`]: NaviDiffusor's cost guidance, a differentiable cost's gradient
//!   steering every denoising step of [`Ddpm::generate_guided`];
//! - the distilled students ([`distill`]): [`ProgressiveDistillation`] of a DDPM teacher
//!   (NoMaD + distillation, nested DDIM grids 10 → 5 → 3 → 2 → 1) and
//!   [`OneStepDistillation`] of a flow-matching teacher (FlowNav + distillation; a
//!   regression onto the teacher's ODE solution, not the paper's score distillation).
//!
//! Every generator is a training [`Objective`](roamflow_meanflow::Objective) (so
//! [`roamflow_meanflow::Trainer`] trains any of them) and a sampler ([`Generator`]).
//! [`GeneratorConfig`] builds one from a config file ([`AnyGenerator`]). [`toy`] trains
//! them all on eight Gaussians at the same budget. All times follow MeanFlow's convention
//! (data at `t = 0`, noise at `t = 1`); DDPM's timestep `k` enters the network as
//! `t = r = k / K`.
//!
//! In the root package a policy's network can be any of these generators
//! (`PolicyConfig::method`), trained by Stage I (the distilled students by
//! `stage1::distill`) and run by the navigation harness.
//!
//! ## Example
//!
//! ```
//! use burn::module::Module;
//! use burn::tensor::{Device, Tensor};
//! use rand::SeedableRng;
//! use roamflow_baselines::{Ddpm, DdpmConfig, Generator};
//! use roamflow_meanflow::{Trainer, TrainerConfig, UnetConfig};
//!
//! let device = Device::flex().autodiff();
//! let model = UnetConfig::tiny().init(&device)?; // T = 8, D = 2, C = 16
//! let ddpm = Ddpm::new(DdpmConfig::default())?; // NoMaD's: K = 10, clipped to [-1, 1]
//! let mut trainer = Trainer::new(model, ddpm.clone(), TrainerConfig::default())?;
//! let x = Tensor::<3>::zeros([4, 8, 2], &device); // normalized expert actions
//! let cond = Tensor::<2>::ones([4, 16], &device); // C_t
//! assert!(trainer.step(x, cond)?.loss.is_finite());
//!
//! // Eight candidates for one condition: 10 denoising passes.
//! let model = trainer.into_model().valid();
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let cond = Tensor::<2>::ones([1, 16], &Device::flex());
//! let candidates = ddpm.generate(&model, cond, 8, &mut rng)?;
//! assert_eq!(candidates.dims(), [1, 8, 8, 2]);
//! assert_eq!(Generator::network_passes(&ddpm), 10);
//! # Ok::<(), roamflow_baselines::BaselineError>(())
//! ```
//!
//! ## Determinism
//!
//! Every random draw (timesteps, noise, the ancestral sampler's fresh noise) comes from
//! the caller's RNG on the host: the same seed gives the same losses and samples.

#![warn(missing_docs)]

pub mod bridge;
pub mod ddpm;
pub mod distill;
pub mod error;
pub mod flow_matching;
pub mod generator;
pub mod guidance;
pub mod schedule;
pub mod toy;

pub use bridge::{Bridge, BridgeConfig, TrajectoryPrior};
pub use ddpm::{Ddpm, DdpmConfig, DdpmSampler};
pub use distill::{OneStepDistillation, ProgressiveDistillation, halve_levels, progressive_rounds};
pub use error::{BaselineError, Result};
pub use flow_matching::{FlowMatching, FlowMatchingConfig};
pub use generator::{AnyGenerator, Generator, GeneratorConfig, GeneratorKind, MeanFlowGenerator};
pub use guidance::{Guidance, GuidanceConfig, SampleCost};
pub use schedule::NoiseSchedule;
