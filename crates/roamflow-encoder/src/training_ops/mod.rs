//! Training-time kernels for the backbones on Flex with autodiff, with hand-written
//! backward passes that share their work between rayon's threads: the depthwise and 1x1
//! convolutions, squeeze-excitation's plane means and scaling, and BatchNorm (batch
//! statistics) or GroupNorm followed by SiLU.
//!
//! burn-flex has a fast depthwise *forward*, but its backward goes through burn's generic
//! grouped-convolution code: the weight gradient is one full convolution plus a slice
//! assignment per channel, the input gradient a transposed convolution with one tiny GEMM
//! per batch item and channel. BatchNorm with batch statistics and SiLU are a dozen
//! element-wise ops each way. In a `small` Stage I step those two took more than half the
//! time (the session-8 profile in `docs/results.md`).
//!
//! The operations are a burn backend extension ([`TrainingOps`], `#[backend_extension]`)
//! implemented for Flex and for `Autodiff<Flex>`, where each registers its own `Backward`
//! step. [`crate::EfficientNet`] uses them on a Flex device with autodiff and `f32` values.
//! Every other device keeps burn's own ops, and so does inference (the folded path in
//! [`crate::folded`] and the fused pass in `fast` cover it). [`with_burn_ops`] runs burn's
//! ops on Flex too: the reference path.
//!
//! ```
//! use burn::tensor::{Device, Distribution, Tensor};
//! use roamflow_encoder::{EfficientNetConfig, training_ops};
//!
//! let device = Device::flex().autodiff();
//! let net = EfficientNetConfig { width_mult: 0.25, depth_mult: 0.25, ..EfficientNetConfig::b0(3) }
//!     .init(&device)?;
//! device.seed(0);
//! let x = Tensor::<4>::random([4, 3, 64, 64], Distribution::Normal(0.0, 1.0), &device);
//! let fast = net.forward(x.clone())?; // the training kernels
//! let reference = training_ops::with_burn_ops(|| net.forward(x))?; // burn's ops
//! let largest = |t: Tensor<2>| -> f32 { t.abs().max().into_data().convert::<f32>().try_to_vec().unwrap()[0] };
//! assert!(largest(fast - reference.clone()) <= 1e-3 * largest(reference));
//! # Ok::<(), roamflow_encoder::EncoderError>(())
//! ```

mod batch_norm;
mod batch_norm_op;
mod channels;
mod depthwise;
mod depthwise_op;
mod extension;
mod group_norm;
mod group_norm_op;
mod lanes;
mod pointwise;
mod pointwise_op;
mod selection;
mod squeeze_excite;
mod tensors;
#[cfg(test)]
mod tests;

pub use extension::TrainingOps;
pub use selection::{burn_ops_only, with_burn_ops};

pub(crate) use batch_norm_op::{batch_norm_act, batch_norm_applies};
pub(crate) use depthwise_op::{depthwise_applies, depthwise_conv2d};
pub(crate) use group_norm_op::group_norm_act;
pub(crate) use pointwise_op::{pointwise_applies, pointwise_conv2d};
pub(crate) use selection::applies;
pub(crate) use squeeze_excite::squeeze_excite;
