//! # roamflow-encoder
//!
//! RoamFlow's observation encoding (the paper's Section III-A), after NoMaD where the paper
//! is silent:
//!
//! - [`EfficientNet`] ([`EfficientNetConfig`]): torchvision's EfficientNet-B0 topology
//!   (stem, seven MBConv stages with squeeze-excitation and stochastic depth, the 1x1 head,
//!   global pooling) with width and depth multipliers, any input channel count (3 RGB,
//!   1 depth, 6 observation + goal) and BatchNorm or GroupNorm ([`NormKind`]).
//! - [`load_torchvision`]: a torchvision `efficientnet_b0` state dict (`.pth` or
//!   `.safetensors`) into the BatchNorm variant, adapting the stem to the channel count and
//!   reporting what it did ([`LoadReport`]).
//! - [`preprocess`]: RGB `u8` HWC to ImageNet-normalised NCHW, depth metres to `[0, 1]`.
//! - [`ObservationEncoder`] ([`EncoderConfig`]): RGB and depth backbones give the
//!   observation token, the 6-channel current+goal backbone the goal token; optional past
//!   frames, sinusoidal positions, a pre-norm Transformer (NoMaD's 256-d, 4 layers, 4 heads,
//!   feed-forward 1024 by default), optional goal masking; the output is `C_t`. A
//!   [`DistanceHead`] predicts the temporal distance to the goal.
//! - Named scales: [`EncoderConfig::tiny`] (tests), [`EncoderConfig::small`] (this CPU),
//!   [`EncoderConfig::paper`] (B0 at 96x96).
//! - [`save_weights`] / [`load_weights`]: burnpack checkpoints.
//!
//! Every initialisation is seeded (`seed` fields). Training-time randomness (dropout,
//! stochastic depth) uses burn's device RNG: seed it with `Device::seed`. Convolutions use
//! Kaiming-normal with fan-in (torchvision uses fan-out, which starves depthwise kernels).
//!
//! ## Train and inference
//!
//! On Flex with autodiff, the backbones' depthwise and 1x1 convolutions, squeeze-excitation
//! and their training BatchNorm or GroupNorm (+ SiLU) run through [`training_ops`]: a burn
//! backend extension with hand-written backward passes that share their work between
//! rayon's threads (a `small` Stage I step 2.4x faster, a B0 step 3x). [`training_ops::with_burn_ops`] runs burn's own ops instead, the
//! reference path the tests compare against.
//!
//! On an autodiff device the backbones use BatchNorm batch statistics and stochastic depth;
//! on a plain device (`module.valid()`) they use the running statistics, and on plain Flex
//! the BatchNorm (+ SiLU) after each convolution runs as one fused, vectorised pass over
//! the activations (burn-flex's scalar `sigmoid` cost more than the convolutions). An
//! untrained BatchNorm network in inference mode has tiny features (running statistics
//! 0 / 1); use GroupNorm where an untrained network must respond to its input.
//!
//! ## Quick start
//!
//! ```
//! use burn::tensor::Device;
//! use roamflow_encoder::{EncoderConfig, EncoderInput, preprocess};
//!
//! let device = Device::flex();
//! let config = EncoderConfig::tiny(); // 32x32 images
//! let encoder = config.init(&device)?;
//!
//! let rgb = vec![128u8; 32 * 32 * 3];
//! let depth = vec![2.5f32; 32 * 32];
//! let goal = vec![40u8; 32 * 32 * 3];
//! let input = EncoderInput::new(
//!     preprocess::rgb_to_tensor(&[&rgb], 32, 32, &device)?,
//!     preprocess::depth_to_tensor(&[&depth], 32, 32, 5.0, &device)?,
//!     preprocess::rgb_to_tensor(&[&goal], 32, 32, &device)?,
//! );
//! let out = encoder.forward(&input)?;
//! assert_eq!(out.context.dims(), [1, config.d_model]);
//! let steps = encoder.distance(out.context)?;
//! assert_eq!(steps.dims(), [1]);
//!
//! // A wrong channel count is an error, not a panic.
//! let bad = EncoderInput::new(input.goal.clone(), input.goal.clone(), input.goal.clone());
//! assert!(encoder.forward(&bad).is_err());
//! # Ok::<(), roamflow_encoder::EncoderError>(())
//! ```

pub mod checkpoint;
pub mod efficientnet;
pub mod error;
#[macro_use]
mod kernels; // before the modules that use `simd_kernel!`
mod fast;
pub mod folded;
pub mod fusion;
mod init;
pub mod preprocess;
pub mod torchvision;
pub mod training_ops;

pub use checkpoint::{load_weights, save_weights};
pub use efficientnet::{BackboneParams, EfficientNet, EfficientNetConfig, NormKind};
pub use error::{EncoderError, Result};
pub use folded::FoldedEfficientNet;
pub use fusion::{
    DistanceHead, EncoderConfig, EncoderInput, EncoderOutput, EncoderParams, FoldedBackbones,
    Frame, FusionTokens, GoalPoseHead, InferenceEncoder, ObservationEncoder,
};
pub use torchvision::{LoadReport, StemAdaptation, load_torchvision, torchvision_keys};
