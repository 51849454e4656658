//! # RoamFlow
//!
//! RoamFlow is a one-step generative policy for image-goal navigation: from the current
//! RGB-D frame and a goal image it proposes several future trajectories with a single
//! MeanFlow network pass, scores them with a learned evaluator and drives the best one.
//! This root package composes the component crates under `crates/` into the policy, the
//! datasets, the two training stages, the navigation loop and the benchmark.
//!
//! What is here today:
//! - [`device`]: the runtime choice of compute device (`flex`, `ndarray`, `cuda:N`, `wgpu`)
//!   shared by every example, test and benchmark.
//! - [`dataset`]: expert demonstrations (Hybrid A* in the simulator, replayed at 10 Hz and
//!   rendered): collection, the on-disk format, loading.
//! - [`actions`]: waypoints in the robot frame and their normalized form.
//! - [`policy`]: [`RoamFlowPolicy`], encoder + MeanFlow generator + evaluator + distance
//!   head, with `act` and one-file checkpoints.
//! - [`stage1`]: imitation learning (the paper's Stage I) with resumable checkpoints,
//!   curves and offline metrics.
//! - [`navigation`]: topological graphs (route and coverage), agents that see what a robot
//!   sees (the learned one, the expert and straight-line references), and the benchmark
//!   that runs them at 10 Hz on identical episodes (SR, SPL, CR, inference time).
//! - [`plot`]: PNG line charts of training curves.
//! - [`config_file`]: the config structs as TOML or JSON files, read strictly.
//! - [`machine`]: the CPU and SIMD features a run was made on (closed-loop runs repeat on
//!   one machine only).
//!
//! ## Quick start
//!
//! ```
//! use roamflow::device::DeviceSpec;
//! use burn::tensor::Tensor;
//!
//! let device = DeviceSpec::parse("flex")?.device(false)?;
//! let x = Tensor::<2>::ones([2, 3], &device);
//! assert_eq!(x.sum().into_scalar::<f32>(), 6.0);
//! # Ok::<(), roamflow::device::DeviceError>(())
//! ```
//!
//! ## Feature flags
//! - `ndarray`: the burn-ndarray CPU backend (deprecated upstream; for comparison only).
//! - `cuda`: NVIDIA GPUs through burn-cuda.
//! - `wgpu`: any GPU through WGPU.
//!
//! burn-flex, the pure-Rust CPU backend, is always compiled in and is the default.

pub mod actions;
pub mod atomic;
pub mod checkpoint;
pub mod cli;
pub mod config_file;
pub mod dataset;
pub mod device;
pub mod error;
pub mod guidance;
pub mod machine;
pub mod navigation;
pub mod plot;
pub mod policy;
pub mod progress;
pub mod scan;
pub mod stage1;
pub mod stage2;
pub mod table;

pub use device::{DeviceError, DeviceSpec};
pub use error::{Error, Result};
pub use policy::{Action, GeneratorMethod, Observation, PolicyConfig, RoamFlowPolicy};
