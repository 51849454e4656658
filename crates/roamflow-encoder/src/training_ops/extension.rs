//! The [`TrainingOps`] backend extension: the trait, and its implementations for Flex and
//! for `Autodiff<Flex>`, which hand each op to its module (the Flex forward, and the
//! forward that registers the op's `Backward` step).

use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Flex, backend_extension};

use super::{batch_norm_op, depthwise_op, group_norm_op, pointwise_op, squeeze_excite};

/// Custom backbone operations with their own backward passes.
///
/// Like burn's own ops, these check their inputs with assertions (shapes, `f32` values)
/// and panic on a mismatch; [`crate::EfficientNet`] only calls them with inputs it has
/// checked, and falls back to burn's ops otherwise.
#[backend_extension(Flex, Autodiff)]
pub trait TrainingOps: Backend {
    /// Depthwise convolution of `x` (`[b, c, h, w]`) with `weight` (`[c, 1, k, k]`), no
    /// bias, no dilation, the same `stride` and `padding` on both axes.
    fn depthwise_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self>;

    /// 1x1 convolution of `x` (`[b, c_in, h, w]`) with `weight` (`[c_out, c_in, 1, 1]`) and
    /// `bias` (`[c_out]`; zeros for a layer without one), stride 1, no padding.
    fn pointwise_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// The mean of each `[h, w]` plane of `x` (`[b, c, h, w]`): `[b, c, 1, 1]`.
    fn plane_mean(x: FloatTensor<Self>) -> FloatTensor<Self>;

    /// `x` (`[b, c, h, w]`) with each plane scaled by `gate` (`[b, c, 1, 1]`):
    /// squeeze-excitation's excite step.
    fn scale_planes(x: FloatTensor<Self>, gate: FloatTensor<Self>) -> FloatTensor<Self>;

    /// GroupNorm of `x` (`[b, c, ...]`) in `groups` groups with per-channel `gamma` and
    /// `beta`, then SiLU when `act`.
    fn group_norm_act(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        groups: usize,
        epsilon: f64,
        act: bool,
    ) -> FloatTensor<Self>;

    /// BatchNorm of `x` (`[b, c, ...]`) with the batch's statistics, then SiLU when `act`:
    /// `(output, mean, biased variance)`. Only the output carries gradients.
    fn batch_norm_act_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
        act: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>);
}

impl TrainingOps for Flex {
    fn depthwise_conv2d(
        x: FlexTensor,
        weight: FlexTensor,
        stride: usize,
        padding: usize,
    ) -> FlexTensor {
        depthwise_op::flex_depthwise_conv2d(x, weight, stride, padding)
    }

    fn pointwise_conv2d(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> FlexTensor {
        pointwise_op::flex_pointwise_conv2d(x, weight, bias)
    }

    fn plane_mean(x: FlexTensor) -> FlexTensor {
        squeeze_excite::flex_plane_mean(x)
    }

    fn scale_planes(x: FlexTensor, gate: FlexTensor) -> FlexTensor {
        squeeze_excite::flex_scale_planes(x, gate)
    }

    fn group_norm_act(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        groups: usize,
        epsilon: f64,
        act: bool,
    ) -> FlexTensor {
        group_norm_op::flex_group_norm_act(x, gamma, beta, groups, epsilon, act)
    }

    fn batch_norm_act_train(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        epsilon: f64,
        act: bool,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        batch_norm_op::flex_batch_norm_act_train(x, gamma, beta, epsilon, act)
    }
}

impl<C: CheckpointStrategy> TrainingOps for Autodiff<Flex, C> {
    fn depthwise_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        depthwise_op::autodiff_depthwise_conv2d::<C>(x, weight, stride, padding)
    }

    fn pointwise_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        pointwise_op::autodiff_pointwise_conv2d::<C>(x, weight, bias)
    }

    fn plane_mean(x: FloatTensor<Self>) -> FloatTensor<Self> {
        squeeze_excite::autodiff_plane_mean::<C>(x)
    }

    fn scale_planes(x: FloatTensor<Self>, gate: FloatTensor<Self>) -> FloatTensor<Self> {
        squeeze_excite::autodiff_scale_planes::<C>(x, gate)
    }

    fn group_norm_act(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        groups: usize,
        epsilon: f64,
        act: bool,
    ) -> FloatTensor<Self> {
        group_norm_op::autodiff_group_norm_act::<C>(x, gamma, beta, groups, epsilon, act)
    }

    fn batch_norm_act_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
        act: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        batch_norm_op::autodiff_batch_norm_act_train::<C>(x, gamma, beta, epsilon, act)
    }
}
