//! Folded inference backbones: an [`EfficientNet`] with every BatchNorm folded into its
//! convolution, run on the host by the kernels of `crate::kernels` instead of burn's ops.
//!
//! Why: on a CPU, burn-flex spends B0's batch-1 time in per-op overheads (one NCHW tensor
//! per layer, a host round trip for the fused norm, page faults on fresh buffers) and in
//! scalar depthwise loops. A folded copy keeps the activations channels-last in reused
//! buffers, makes every 1x1 convolution one GEMM, and fuses bias + SiLU (and the
//! squeeze-excitation pooling) into the pass that produces each activation.
//!
//! A [`FoldedEfficientNet`] is a snapshot: it does not follow later changes to the module it
//! was made from. Make it after training (or loading), for inference only.
//!
//! ```
//! use burn::tensor::{Device, Distribution, Tensor};
//! use roamflow_encoder::EfficientNetConfig;
//!
//! let device = Device::flex();
//! let net = EfficientNetConfig { width_mult: 0.25, depth_mult: 0.25, ..EfficientNetConfig::b0(3) }
//!     .init(&device)?;
//! let folded = net.fold_for_inference()?;
//! let x = Tensor::<4>::random([2, 3, 32, 32], Distribution::Normal(0.0, 1.0), &device);
//! let want = net.forward(x.clone())?.into_data().to_vec::<f32>().unwrap();
//! let got = folded.forward_tensor(x)?.into_data().to_vec::<f32>().unwrap();
//! for (g, w) in got.iter().zip(&want) {
//!     assert!((g - w).abs() <= 1e-4 * (1.0 + w.abs()));
//! }
//! # Ok::<(), roamflow_encoder::EncoderError>(())
//! ```
//!
//! [`EfficientNet`]: crate::EfficientNet

mod fold;
mod layers;
mod network;
mod pointwise_gemm;
mod workspace;

pub use network::FoldedEfficientNet;

pub(crate) use fold::bn_affine;
