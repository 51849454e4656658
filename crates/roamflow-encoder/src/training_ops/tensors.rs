//! The glue the ops share: a Flex tensor's values as an `f32` slice and back, the
//! per-channel shape checks of the norms, their gradients and how they reach the graph,
//! and the autodiff tensor type.

use std::borrow::Cow;

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Flex, TensorMetadata};
use burn::tensor::{DType, Shape, TensorData};

use super::batch_norm::Planes;

/// A float tensor of `Autodiff<Flex>` with the checkpoint strategy `C`: what the ops take
/// and return on an autodiff device.
pub(super) type AutodiffFloat<C> = FloatTensor<Autodiff<Flex, C>>;

/// `x`'s values as a contiguous `f32` slice, copied only when `x` is strided.
///
/// # Panics
///
/// If `x` does not hold `f32` values (the wrappers below check every input first).
pub(super) fn values(x: &FlexTensor) -> Cow<'_, [f32]> {
    assert_eq!(x.dtype(), DType::F32, "training_ops take f32 tensors");
    match x.as_slice::<f32>() {
        Some(v) => Cow::Borrowed(v),
        None => Cow::Owned(
            x.to_contiguous()
                .as_slice::<f32>()
                .expect("a contiguous f32 tensor has an f32 slice")
                .to_vec(),
        ),
    }
}

pub(super) fn flex_tensor(values: Vec<f32>, shape: impl Into<Shape>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape.into()))
}

/// `gamma` and `beta` hold one value per channel.
pub(super) fn assert_affine(gamma: &FlexTensor, beta: &FlexTensor, channels: usize, op: &str) {
    assert!(
        gamma.shape().num_elements() == channels && beta.shape().num_elements() == channels,
        "{op}: gamma {:?} and beta {:?} for {channels} channels",
        gamma.shape(),
        beta.shape()
    );
}

/// The gradients of a normalization with a per-channel affine map (BatchNorm, GroupNorm).
pub(crate) struct AffineGrads {
    /// With respect to the input, `[b, c, hw]`.
    pub x: Vec<f32>,
    /// With respect to `gamma`.
    pub gamma: Vec<f32>,
    /// With respect to `beta`.
    pub beta: Vec<f32>,
}

impl AffineGrads {
    /// Hands each gradient to its parent (the input's of `shape`, then `gamma`'s and
    /// `beta`'s of `channels` values), where the graph tracks that parent.
    pub(super) fn register(
        self,
        grads: &mut Gradients,
        parents: [Option<NodeId>; 3],
        shape: Shape,
        channels: usize,
    ) {
        let [x, gamma, beta] = parents;
        for (node, values, shape) in [
            (x, self.x, shape),
            (gamma, self.gamma, [channels].into()),
            (beta, self.beta, [channels].into()),
        ] {
            if let Some(id) = node {
                grads.register::<Flex>(id, flex_tensor(values, shape));
            }
        }
    }
}

pub(super) fn planes(x: &FlexTensor) -> Planes {
    let s = x.shape();
    Planes {
        batch: s[0],
        channels: s[1],
        hw: s.num_elements() / (s[0] * s[1]).max(1),
    }
}
