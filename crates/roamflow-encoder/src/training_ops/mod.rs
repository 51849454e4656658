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
mod channels;
mod depthwise;
mod group_norm;
mod lanes;
mod pointwise;

use std::borrow::Cow;

use burn::backend::TensorMetadata;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, AutodiffBackend, Backend, Dispatch, Flex, backend_extension};
use burn::nn::{BatchNorm, GroupNorm};
use burn::tensor::{DType, Device, Shape, Tensor, TensorData};

use batch_norm::Planes;
use depthwise::Depthwise;
use group_norm::Groups;
use pointwise::Pointwise;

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

thread_local! {
    static BURN_OPS_ONLY: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Runs `f` with burn's own ops in place of these on the calling thread: the reference
/// path, for tests and for checking a suspected kernel bug. The setting is the calling
/// thread's: work `f` hands to another thread (a `rayon::ThreadPool::install`) does not
/// see it. It is restored when `f` returns or panics.
pub fn with_burn_ops<R>(f: impl FnOnce() -> R) -> R {
    struct Restore(bool);
    impl Drop for Restore {
        fn drop(&mut self) {
            BURN_OPS_ONLY.with(|b| b.set(self.0));
        }
    }
    let _restore = Restore(BURN_OPS_ONLY.with(|b| b.replace(true)));
    f()
}

/// Whether the custom training ops are used for tensors on `device`: Flex with autodiff,
/// outside [`with_burn_ops`]. (The callers also check that values are `f32`.)
pub(crate) fn applies(device: &Device) -> bool {
    !BURN_OPS_ONLY.with(|b| b.get())
        && device.is_autodiff()
        && device.clone().without_autodiff() == Device::flex()
}

/// `x`'s values as a contiguous `f32` slice, copied only when `x` is strided.
///
/// # Panics
///
/// If `x` does not hold `f32` values (the wrappers below check every input first).
fn values(x: &FlexTensor) -> Cow<'_, [f32]> {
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

fn flex_tensor(values: Vec<f32>, shape: impl Into<Shape>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values, shape.into()))
}

fn depthwise_geometry(
    x: &FlexTensor,
    weight: &FlexTensor,
    stride: usize,
    padding: usize,
) -> Depthwise {
    let xs = x.shape();
    let ws = weight.shape();
    assert!(
        xs.num_dims() == 4
            && ws.num_dims() == 4
            && ws[0] == xs[1]
            && ws[1] == 1
            && ws[2] == ws[3]
            && stride > 0,
        "depthwise_conv2d: x {xs:?} and weight {ws:?} (want [c, 1, k, k]), stride {stride}"
    );
    Depthwise {
        batch: xs[0],
        channels: xs[1],
        h: xs[2],
        w: xs[3],
        kernel: ws[2],
        stride,
        pad: padding,
    }
}

fn depthwise_forward(x: &FlexTensor, weight: &FlexTensor, g: Depthwise) -> FlexTensor {
    let out = depthwise::forward(&values(x), &values(weight), g);
    let (ho, wo) = g.out_hw();
    flex_tensor(out, [g.batch, g.channels, ho, wo])
}

fn pointwise_geometry(x: &FlexTensor, weight: &FlexTensor) -> Pointwise {
    let xs = x.shape();
    let ws = weight.shape();
    assert!(
        xs.num_dims() == 4 && ws.num_dims() == 4 && ws[1] == xs[1] && ws[2] == 1 && ws[3] == 1,
        "pointwise_conv2d: x {xs:?} and weight {ws:?} (want [c_out, c_in, 1, 1])"
    );
    Pointwise {
        batch: xs[0],
        c_in: xs[1],
        c_out: weight.shape()[0],
        hw: xs[2] * xs[3],
    }
}

fn pointwise_forward(
    x: &FlexTensor,
    weight: &FlexTensor,
    bias: &FlexTensor,
    g: Pointwise,
    shape: &Shape,
) -> FlexTensor {
    let out = pointwise::forward(&values(x), &values(weight), &values(bias), g);
    flex_tensor(out, [g.batch, g.c_out, shape[2], shape[3]])
}

fn groups_of(x: &FlexTensor, groups: usize) -> Groups {
    let p = planes(x);
    assert!(
        groups > 0 && p.channels.is_multiple_of(groups),
        "group_norm_act: {groups} groups for {} channels",
        p.channels
    );
    Groups {
        batch: p.batch,
        channels: p.channels,
        hw: p.hw,
        groups,
    }
}

fn group_norm_forward(
    x: &FlexTensor,
    gamma: &FlexTensor,
    beta: &FlexTensor,
    g: Groups,
    epsilon: f64,
    act: bool,
) -> (FlexTensor, Vec<f32>, Vec<f32>) {
    assert_affine(gamma, beta, g.channels, "group_norm_act");
    let f = group_norm::forward(
        &values(x),
        &values(gamma),
        &values(beta),
        epsilon as f32,
        act,
        g,
    );
    (flex_tensor(f.output, x.shape()), f.mean, f.inv_std)
}

/// `gamma` and `beta` hold one value per channel.
fn assert_affine(gamma: &FlexTensor, beta: &FlexTensor, channels: usize, op: &str) {
    assert!(
        gamma.shape().num_elements() == channels && beta.shape().num_elements() == channels,
        "{op}: gamma {:?} and beta {:?} for {channels} channels",
        gamma.shape(),
        beta.shape()
    );
}

fn planes(x: &FlexTensor) -> Planes {
    let s = x.shape();
    Planes {
        batch: s[0],
        channels: s[1],
        hw: s.num_elements() / (s[0] * s[1]).max(1),
    }
}

fn batch_norm_forward(
    x: &FlexTensor,
    gamma: &FlexTensor,
    beta: &FlexTensor,
    epsilon: f64,
    act: bool,
) -> (FlexTensor, FlexTensor, FlexTensor) {
    let p = planes(x);
    assert_affine(gamma, beta, p.channels, "batch_norm_act_train");
    let f = batch_norm::forward(
        &values(x),
        &values(gamma),
        &values(beta),
        epsilon as f32,
        act,
        p,
    );
    (
        flex_tensor(f.output, x.shape()),
        flex_tensor(f.mean, [p.channels]),
        flex_tensor(f.variance, [p.channels]),
    )
}

impl TrainingOps for Flex {
    fn depthwise_conv2d(
        x: FlexTensor,
        weight: FlexTensor,
        stride: usize,
        padding: usize,
    ) -> FlexTensor {
        let g = depthwise_geometry(&x, &weight, stride, padding);
        depthwise_forward(&x, &weight, g)
    }

    fn pointwise_conv2d(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> FlexTensor {
        let g = pointwise_geometry(&x, &weight);
        pointwise_forward(&x, &weight, &bias, g, &x.shape())
    }

    fn plane_mean(x: FlexTensor) -> FlexTensor {
        let s = x.shape();
        let means = channels::plane_means(&values(&x), s[2] * s[3]);
        flex_tensor(means, [s[0], s[1], 1, 1])
    }

    fn scale_planes(x: FlexTensor, gate: FlexTensor) -> FlexTensor {
        let s = x.shape();
        assert_eq!(
            gate.shape(),
            Shape::new([s[0], s[1], 1, 1]),
            "scale_planes: gate shape for x {s:?}"
        );
        let y = channels::scale_planes(&values(&x), &values(&gate), s[2] * s[3]);
        flex_tensor(y, s)
    }

    fn group_norm_act(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        groups: usize,
        epsilon: f64,
        act: bool,
    ) -> FlexTensor {
        let g = groups_of(&x, groups);
        group_norm_forward(&x, &gamma, &beta, g, epsilon, act).0
    }

    fn batch_norm_act_train(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        epsilon: f64,
        act: bool,
    ) -> (FlexTensor, FlexTensor, FlexTensor) {
        batch_norm_forward(&x, &gamma, &beta, epsilon, act)
    }
}

/// The depthwise convolution's backward step: the input and weight gradients.
#[derive(Debug)]
struct DepthwiseBackward;

impl Backward<Flex, 2> for DepthwiseBackward {
    type State = (NodeId, NodeId, Depthwise);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_weight] = ops.parents;
        let grad: FlexTensor = grads.consume::<Flex>(&ops.node);
        let (x_state, weight_state, g) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let weight: FlexTensor = checkpointer.retrieve_node_output(weight_state);
        let (dx, dw) = depthwise::backward(
            &values(&x),
            &values(&weight),
            &values(&grad),
            g,
            node_x.is_some(),
            node_weight.is_some(),
        );
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<Flex>(node.id, flex_tensor(dx, [g.batch, g.channels, g.h, g.w]));
        }
        if let (Some(node), Some(dw)) = (node_weight, dw) {
            grads.register::<Flex>(
                node.id,
                flex_tensor(dw, [g.channels, 1, g.kernel, g.kernel]),
            );
        }
    }
}

/// The 1x1 convolution's backward step: the input, weight and bias gradients.
#[derive(Debug)]
struct PointwiseBackward;

impl Backward<Flex, 3> for PointwiseBackward {
    /// The input and the weight (checkpointed), the geometry, the input's height and width.
    type State = (NodeId, NodeId, Pointwise, [usize; 2]);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_weight, node_bias] = ops.parents;
        let grad: FlexTensor = grads.consume::<Flex>(&ops.node);
        let (x_state, weight_state, g, [h, w]) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let weight: FlexTensor = checkpointer.retrieve_node_output(weight_state);
        let (dx, dw, db) = pointwise::backward(
            &values(&x),
            &values(&weight),
            &values(&grad),
            g,
            node_x.is_some(),
            node_weight.is_some(),
            node_bias.is_some(),
        );
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<Flex>(node.id, flex_tensor(dx, [g.batch, g.c_in, h, w]));
        }
        if let (Some(node), Some(dw)) = (node_weight, dw) {
            grads.register::<Flex>(node.id, flex_tensor(dw, [g.c_out, g.c_in, 1, 1]));
        }
        if let (Some(node), Some(db)) = (node_bias, db) {
            grads.register::<Flex>(node.id, flex_tensor(db, [g.c_out]));
        }
    }
}

/// The plane mean's backward step.
#[derive(Debug)]
struct PlaneMeanBackward;

impl Backward<Flex, 1> for PlaneMeanBackward {
    /// The input's shape.
    type State = Shape;

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        _checkpointer: &mut Checkpointer,
    ) {
        let [node_x] = ops.parents;
        let grad: FlexTensor = grads.consume::<Flex>(&ops.node);
        if let Some(node) = node_x {
            let shape = ops.state;
            let dx = channels::plane_means_grad(&values(&grad), shape[2] * shape[3]);
            grads.register::<Flex>(node.id, flex_tensor(dx, shape));
        }
    }
}

/// The plane scaling's backward step: the input and gate gradients.
#[derive(Debug)]
struct ScalePlanesBackward;

impl Backward<Flex, 2> for ScalePlanesBackward {
    /// The input and the gate (checkpointed).
    type State = (NodeId, NodeId);

    fn backward(
        self,
        ops: Ops<Self::State, 2>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_gate] = ops.parents;
        let grad: FlexTensor = grads.consume::<Flex>(&ops.node);
        let (x_state, gate_state) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let gate: FlexTensor = checkpointer.retrieve_node_output(gate_state);
        let s = x.shape();
        let (dx, dgate) = channels::scale_planes_grad(
            &values(&x),
            &values(&gate),
            &values(&grad),
            s[2] * s[3],
            node_x.is_some(),
            node_gate.is_some(),
        );
        if let (Some(node), Some(dx)) = (node_x, dx) {
            grads.register::<Flex>(node.id, flex_tensor(dx, s.clone()));
        }
        if let (Some(node), Some(dgate)) = (node_gate, dgate) {
            grads.register::<Flex>(node.id, flex_tensor(dgate, [s[0], s[1], 1, 1]));
        }
    }
}

/// The fused GroupNorm (+ SiLU) backward step: the input, `gamma` and `beta` gradients.
#[derive(Debug)]
struct GroupNormActBackward;

impl Backward<Flex, 3> for GroupNormActBackward {
    /// The input, gamma and beta (checkpointed), the geometry, the per-segment means and
    /// inverse deviations, act.
    type State = (NodeId, NodeId, NodeId, Groups, Vec<f32>, Vec<f32>, bool);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let grad: FlexTensor = grads.consume::<Flex>(&ops.node);
        let (x_state, gamma_state, beta_state, g, mean, inv_std, act) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let gamma: FlexTensor = checkpointer.retrieve_node_output(gamma_state);
        let beta: FlexTensor = checkpointer.retrieve_node_output(beta_state);
        let b = group_norm::backward(
            &values(&x),
            &values(&gamma),
            &values(&beta),
            &mean,
            &inv_std,
            act,
            &values(&grad),
            g,
        );
        if let Some(node) = node_x {
            grads.register::<Flex>(node.id, flex_tensor(b.x, x.shape()));
        }
        if let Some(node) = node_gamma {
            grads.register::<Flex>(node.id, flex_tensor(b.gamma, [g.channels]));
        }
        if let Some(node) = node_beta {
            grads.register::<Flex>(node.id, flex_tensor(b.beta, [g.channels]));
        }
    }
}

/// The fused BatchNorm (+ SiLU) backward step: the input, `gamma` and `beta` gradients.
#[derive(Debug)]
struct BatchNormActBackward;

impl Backward<Flex, 3> for BatchNormActBackward {
    /// The input, gamma and beta (checkpointed), the batch mean and variance, epsilon, act.
    type State = (NodeId, NodeId, NodeId, FlexTensor, FlexTensor, f64, bool);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let grad: FlexTensor = grads.consume::<Flex>(&ops.node);
        let (x_state, gamma_state, beta_state, mean, variance, epsilon, act) = ops.state;
        let x: FlexTensor = checkpointer.retrieve_node_output(x_state);
        let gamma: FlexTensor = checkpointer.retrieve_node_output(gamma_state);
        let beta: FlexTensor = checkpointer.retrieve_node_output(beta_state);
        let p = planes(&x);
        let b = batch_norm::backward(
            &values(&x),
            &values(&gamma),
            &values(&beta),
            &values(&mean),
            &values(&variance),
            epsilon as f32,
            act,
            &values(&grad),
            p,
        );
        if let Some(node) = node_x {
            grads.register::<Flex>(node.id, flex_tensor(b.x, x.shape()));
        }
        if let Some(node) = node_gamma {
            grads.register::<Flex>(node.id, flex_tensor(b.gamma, [p.channels]));
        }
        if let Some(node) = node_beta {
            grads.register::<Flex>(node.id, flex_tensor(b.beta, [p.channels]));
        }
    }
}

impl<C: CheckpointStrategy> TrainingOps for Autodiff<Flex, C> {
    fn depthwise_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: usize,
        padding: usize,
    ) -> FloatTensor<Self> {
        let g = depthwise_geometry(x.primitive(), weight.primitive(), stride, padding);
        match DepthwiseBackward
            .prepare::<C>([x.node(), weight.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let weight_state = prep.checkpoint(&weight);
                let out = depthwise_forward(x.primitive(), weight.primitive(), g);
                prep.finish((x_state, weight_state, g), out)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(depthwise_forward(x.primitive(), weight.primitive(), g))
            }
        }
    }

    fn pointwise_conv2d(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let shape = x.primitive().shape();
        let g = pointwise_geometry(x.primitive(), weight.primitive());
        let out = pointwise_forward(
            x.primitive(),
            weight.primitive(),
            bias.primitive(),
            g,
            &shape,
        );
        match PointwiseBackward
            .prepare::<C>([x.node(), weight.node(), bias.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let weight_state = prep.checkpoint(&weight);
                prep.finish((x_state, weight_state, g, [shape[2], shape[3]]), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }

    fn plane_mean(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let shape = x.primitive().shape();
        let out = Flex::plane_mean(x.primitive().clone());
        match PlaneMeanBackward
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish(shape, out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }

    fn scale_planes(x: FloatTensor<Self>, gate: FloatTensor<Self>) -> FloatTensor<Self> {
        let out = Flex::scale_planes(x.primitive().clone(), gate.primitive().clone());
        match ScalePlanesBackward
            .prepare::<C>([x.node(), gate.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let gate_state = prep.checkpoint(&gate);
                prep.finish((x_state, gate_state), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }

    fn group_norm_act(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        groups: usize,
        epsilon: f64,
        act: bool,
    ) -> FloatTensor<Self> {
        let g = groups_of(x.primitive(), groups);
        let (out, mean, inv_std) = group_norm_forward(
            x.primitive(),
            gamma.primitive(),
            beta.primitive(),
            g,
            epsilon,
            act,
        );
        match GroupNormActBackward
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let gamma_state = prep.checkpoint(&gamma);
                let beta_state = prep.checkpoint(&beta);
                prep.finish(
                    (x_state, gamma_state, beta_state, g, mean, inv_std, act),
                    out,
                )
            }
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }

    fn batch_norm_act_train(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
        act: bool,
    ) -> (FloatTensor<Self>, FloatTensor<Self>, FloatTensor<Self>) {
        let (out, mean, variance) = batch_norm_forward(
            x.primitive(),
            gamma.primitive(),
            beta.primitive(),
            epsilon,
            act,
        );
        let output = match BatchNormActBackward
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let x_state = prep.checkpoint(&x);
                let gamma_state = prep.checkpoint(&gamma);
                let beta_state = prep.checkpoint(&beta);
                prep.finish(
                    (
                        x_state,
                        gamma_state,
                        beta_state,
                        mean.clone(),
                        variance.clone(),
                        epsilon,
                        act,
                    ),
                    out,
                )
            }
            OpsKind::UnTracked(prep) => prep.finish(out),
        };
        (output, Self::from_inner(mean), Self::from_inner(variance))
    }
}

/// Whether `x` and `weight` can take [`TrainingOps::depthwise_conv2d`]: an autodiff Flex
/// device, `f32` values, a canonical depthwise weight `[c, 1, k, k]` for `c` input channels.
pub(crate) fn depthwise_applies(x: &Tensor<4>, weight: &Tensor<4>) -> bool {
    let [_, c, _, _] = x.dims();
    let [co, ci, kh, kw] = weight.dims();
    applies(&x.device())
        && x.dtype() == DType::F32
        && weight.dtype() == DType::F32
        && co == c
        && ci == 1
        && kh == kw
}

/// Depthwise convolution through [`TrainingOps`]; the caller checks [`depthwise_applies`].
pub(crate) fn depthwise_conv2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    stride: usize,
    padding: usize,
) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as TrainingOps>::depthwise_conv2d(
        x.into_dispatch(),
        weight.into_dispatch(),
        stride,
        padding,
    ))
}

/// Whether `x` and `weight` can take [`TrainingOps::pointwise_conv2d`]: an autodiff Flex
/// device, `f32` values, a `[c_out, c_in, 1, 1]` weight for `c_in` input channels.
pub(crate) fn pointwise_applies(x: &Tensor<4>, weight: &Tensor<4>) -> bool {
    let [_, c, _, _] = x.dims();
    let [_, ci, kh, kw] = weight.dims();
    applies(&x.device())
        && x.dtype() == DType::F32
        && weight.dtype() == DType::F32
        && ci == c
        && kh == 1
        && kw == 1
}

/// 1x1 convolution through [`TrainingOps`]; the caller checks [`pointwise_applies`] and that
/// the layer has stride 1, no padding and one group.
pub(crate) fn pointwise_conv2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
) -> Tensor<4> {
    // The extension takes no optional tensors: a layer without a bias gets constant zeros,
    // which carry no gradient.
    let bias = bias.unwrap_or_else(|| Tensor::zeros([weight.dims()[0]], &x.device()));
    Tensor::from_dispatch(<Dispatch as TrainingOps>::pointwise_conv2d(
        x.into_dispatch(),
        weight.into_dispatch(),
        bias.into_dispatch(),
    ))
}

/// Squeeze-excitation around `excite` (the two 1x1 layers with their activations, from
/// the plane means to the gate) through [`TrainingOps`]: `x * excite(mean_hw(x))`. The
/// caller checks [`applies`] and that values are `f32`.
pub(crate) fn squeeze_excite(
    x: Tensor<4>,
    excite: impl FnOnce(Tensor<4>) -> Tensor<4>,
) -> Tensor<4> {
    let means = Tensor::<4>::from_dispatch(<Dispatch as TrainingOps>::plane_mean(
        x.clone().into_dispatch(),
    ));
    let gate = excite(means);
    Tensor::from_dispatch(<Dispatch as TrainingOps>::scale_planes(
        x.into_dispatch(),
        gate.into_dispatch(),
    ))
}

/// `act(gn(x))` through [`TrainingOps`] for an affine GroupNorm whose group count divides
/// the channels; `None` (the caller uses burn's) otherwise. The caller checks [`applies`] and
/// that values are `f32`.
pub(crate) fn group_norm_act(gn: &GroupNorm, x: Tensor<4>, act: bool) -> Option<Tensor<4>> {
    let (Some(gamma), Some(beta)) = (&gn.gamma, &gn.beta) else {
        return None;
    };
    let c = x.dims()[1];
    let f32s = gamma.val().dtype() == DType::F32 && beta.val().dtype() == DType::F32;
    if !f32s
        || !gn.affine
        || gn.num_groups == 0
        || c != gn.num_channels
        || !c.is_multiple_of(gn.num_groups)
    {
        return None;
    }
    Some(Tensor::from_dispatch(
        <Dispatch as TrainingOps>::group_norm_act(
            x.into_dispatch(),
            gamma.val().into_dispatch(),
            beta.val().into_dispatch(),
            gn.num_groups,
            gn.epsilon,
            act,
        ),
    ))
}

/// Whether a training `bn` can take [`batch_norm_act`] for `x`: `f32` values and parameters,
/// one `gamma` per channel of `x`.
pub(crate) fn batch_norm_applies(bn: &BatchNorm, x: &Tensor<4>) -> bool {
    let gamma = bn.gamma.val();
    x.dtype() == DType::F32
        && gamma.dtype() == DType::F32
        && bn.beta.val().dtype() == DType::F32
        && gamma.dims()[0] == x.dims()[1]
}

/// `act(bn(x))` with the batch's statistics through [`TrainingOps`], updating `bn`'s running
/// averages exactly as burn's `BatchNorm::forward` does (momentum, biased variance). The
/// caller checks [`applies`], that `bn` is training, and that values are `f32`.
pub(crate) fn batch_norm_act(bn: &BatchNorm, x: Tensor<4>, act: bool) -> Tensor<4> {
    let device = x.device();
    let (output, mean, variance) = <Dispatch as TrainingOps>::batch_norm_act_train(
        x.into_dispatch(),
        bn.gamma.val().into_dispatch(),
        bn.beta.val().into_dispatch(),
        bn.epsilon,
        act,
    );
    let mean = Tensor::<1>::from_dispatch(mean).detach();
    let variance = Tensor::<1>::from_dispatch(variance).detach();
    let m = bn.momentum;
    let running_mean = bn.running_mean.value_sync().to_device(&device);
    let running_var = bn.running_var.value_sync().to_device(&device);
    bn.running_mean.update(
        running_mean
            .mul_scalar(1.0 - m)
            .add(mean.mul_scalar(m))
            .detach(),
    );
    bn.running_var.update(
        running_var
            .mul_scalar(1.0 - m)
            .add(variance.mul_scalar(m))
            .detach(),
    );
    Tensor::from_dispatch(output)
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::BatchNormConfig;
    use burn::tensor::Distribution;
    use burn::tensor::activation::silu;
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;

    fn device() -> Device {
        Device::flex().autodiff()
    }

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data()
            .convert::<f32>()
            .try_into_vec::<f32>()
            .unwrap()
    }

    /// `max |got - want| / max |want|`.
    fn rel_err(got: &[f32], want: &[f32]) -> f32 {
        assert_eq!(got.len(), want.len());
        let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
        got.iter()
            .zip(want)
            .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()))
            / scale
    }

    /// Output, input gradient and weight gradient of `f` under the loss `sum(out * dy)`.
    /// `dy` is drawn once by the caller: the device's generator is one per process, and a
    /// test on another thread may draw from it between a `seed` and a draw here.
    fn conv_grads(
        f: impl Fn(Tensor<4>, Tensor<4>) -> Tensor<4>,
        x: &Tensor<4>,
        w: &Tensor<4>,
        dy: &Tensor<4>,
    ) -> [Vec<f32>; 3] {
        let d = device();
        let x = Tensor::<4>::from_data(x.to_data(), &d).require_grad();
        let w = Tensor::<4>::from_data(w.to_data(), &d).require_grad();
        let y = f(x.clone(), w.clone());
        let dy = Tensor::<4>::from_data(dy.to_data(), &d);
        let grads = (y.clone() * dy).sum().backward();
        [
            values(y.detach()),
            values(x.grad(&grads).unwrap()),
            values(w.grad(&grads).unwrap()),
        ]
    }

    #[test]
    fn depthwise_forward_and_gradients_match_burn() {
        let d = device();
        for &(b, c, h, w, k, s) in &[
            (1, 3, 7, 5, 3, 1),
            (3, 5, 9, 6, 3, 2),
            (2, 4, 11, 11, 5, 1),
            (2, 3, 10, 7, 5, 2),
            (4, 8, 2, 3, 5, 2),
            (1, 16, 1, 1, 3, 1),
        ] {
            d.seed(7);
            let x = Tensor::<4>::random([b, c, h, w], Distribution::Normal(0.0, 1.0), &d);
            let wt = Tensor::<4>::random([c, 1, k, k], Distribution::Normal(0.0, 0.5), &d);
            let p = (k - 1) / 2;
            let o = (h + 2 * p - k) / s + 1;
            let ow = (w + 2 * p - k) / s + 1;
            let dy = Tensor::<4>::random([b, c, o, ow], Distribution::Normal(0.0, 1.0), &d);
            let want = conv_grads(
                |x, w| conv2d(x, w, None, ConvOptions::new([s, s], [p, p], [1, 1], c)),
                &x,
                &wt,
                &dy,
            );
            assert!(depthwise_applies(&x, &wt));
            let got = conv_grads(|x, w| depthwise_conv2d(x, w, s, p), &x, &wt, &dy);
            for (name, g, want) in [
                ("output", &got[0], &want[0]),
                ("dx", &got[1], &want[1]),
                ("dw", &got[2], &want[2]),
            ] {
                let e = rel_err(g, want);
                assert!(
                    e < 1e-4,
                    "{name} b{b} c{c} {h}x{w} k{k} s{s}: relative error {e}"
                );
            }
        }
    }

    #[test]
    fn pointwise_forward_and_gradients_match_burn() {
        let d = device();
        for &(b, ci, co, h, w, with_bias) in &[
            (1, 3, 5, 7, 5, false),
            (3, 16, 24, 4, 4, true),
            (2, 40, 8, 1, 1, true),
            (4, 7, 9, 3, 11, false),
        ] {
            d.seed(13);
            let x0 = Tensor::<4>::random([b, ci, h, w], Distribution::Normal(0.0, 1.0), &d);
            let w0 = Tensor::<4>::random([co, ci, 1, 1], Distribution::Normal(0.0, 0.5), &d);
            let b0 = Tensor::<1>::random([co], Distribution::Normal(0.0, 0.5), &d);
            let dy = Tensor::<4>::random([b, co, h, w], Distribution::Normal(0.0, 1.0), &d);
            let run = |custom: bool| {
                let x = Tensor::<4>::from_data(x0.to_data(), &d).require_grad();
                let wt = Tensor::<4>::from_data(w0.to_data(), &d).require_grad();
                let bias =
                    with_bias.then(|| Tensor::<1>::from_data(b0.to_data(), &d).require_grad());
                assert!(pointwise_applies(&x, &wt));
                let y = if custom {
                    pointwise_conv2d(x.clone(), wt.clone(), bias.clone())
                } else {
                    conv2d(
                        x.clone(),
                        wt.clone(),
                        bias.clone(),
                        ConvOptions::new([1, 1], [0, 0], [1, 1], 1),
                    )
                };
                let grads = (y.clone() * Tensor::from_data(dy.to_data(), &d))
                    .sum()
                    .backward();
                let mut out = vec![
                    values(y.detach()),
                    values(x.grad(&grads).unwrap()),
                    values(wt.grad(&grads).unwrap()),
                ];
                if let Some(bias) = bias {
                    out.push(values(bias.grad(&grads).unwrap()));
                }
                out
            };
            let (want, got) = (run(false), run(true));
            assert_eq!(want.len(), got.len());
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                let e = rel_err(g, w);
                assert!(
                    e < 1e-4,
                    "part {i} b{b} {ci}->{co} {h}x{w:?} bias {with_bias}: relative error {e}"
                );
            }
        }
    }

    #[test]
    fn squeeze_excite_matches_burn() {
        let d = device();
        for &(b, c, h, w) in &[(1, 3, 5, 7), (4, 16, 4, 4), (2, 40, 1, 1), (3, 9, 11, 3)] {
            d.seed(17);
            let x0 = Tensor::<4>::random([b, c, h, w], Distribution::Normal(0.0, 1.0), &d);
            let v0 = Tensor::<4>::random([1, c, 1, 1], Distribution::Normal(0.0, 1.0), &d);
            let dy = Tensor::<4>::random([b, c, h, w], Distribution::Normal(0.0, 1.0), &d);
            let run = |custom: bool| {
                let x = Tensor::<4>::from_data(x0.to_data(), &d).require_grad();
                let v = Tensor::<4>::from_data(v0.to_data(), &d).require_grad();
                // A gate that depends on the means through a parameter, as the excite layers do.
                let excite = |s: Tensor<4>| burn::tensor::activation::sigmoid(s * v.clone());
                let y = if custom {
                    squeeze_excite(x.clone(), excite)
                } else {
                    let s = x.clone().mean_dim(3).mean_dim(2);
                    x.clone() * excite(s)
                };
                let grads = (y.clone() * Tensor::from_data(dy.to_data(), &d))
                    .sum()
                    .backward();
                [
                    values(y.detach()),
                    values(x.grad(&grads).unwrap()),
                    values(v.grad(&grads).unwrap()),
                ]
            };
            let (want, got) = (run(false), run(true));
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                let e = rel_err(g, w);
                assert!(e < 1e-4, "part {i} b{b} c{c} {h}x{w:?}: relative error {e}");
            }
        }
    }

    #[test]
    fn group_norm_act_matches_burn() {
        use burn::nn::GroupNormConfig;
        let d = device();
        for &(b, c, groups, h, w, act) in &[
            (2, 6, 3, 5, 7, true),
            (1, 16, 1, 3, 3, false),
            (3, 32, 2, 1, 1, true),
            (2, 12, 12, 4, 9, true),
        ] {
            d.seed(19);
            let gamma = Tensor::<1>::random([c], Distribution::Normal(1.0, 0.5), &d).to_data();
            let beta = Tensor::<1>::random([c], Distribution::Normal(0.0, 0.5), &d).to_data();
            let x0 = Tensor::<4>::random([b, c, h, w], Distribution::Normal(0.5, 2.0), &d);
            let dy = Tensor::<4>::random([b, c, h, w], Distribution::Normal(0.0, 1.0), &d);
            let run = |custom: bool| {
                let gn = GroupNorm {
                    gamma: Some(burn::module::Param::from_tensor(Tensor::from_data(
                        gamma.clone(),
                        &d,
                    ))),
                    beta: Some(burn::module::Param::from_tensor(Tensor::from_data(
                        beta.clone(),
                        &d,
                    ))),
                    ..GroupNormConfig::new(groups, c).init(&d)
                };
                let x = Tensor::<4>::from_data(x0.to_data(), &d).require_grad();
                let y = if custom {
                    group_norm_act(&gn, x.clone(), act).unwrap()
                } else {
                    let y = gn.forward(x.clone());
                    if act { silu(y) } else { y }
                };
                let grads = (y.clone() * Tensor::from_data(dy.to_data(), &d))
                    .sum()
                    .backward();
                [
                    values(y.detach()),
                    values(x.grad(&grads).unwrap()),
                    values(gn.gamma.as_ref().unwrap().val().grad(&grads).unwrap()),
                    values(gn.beta.as_ref().unwrap().val().grad(&grads).unwrap()),
                ]
            };
            let (want, got) = (run(false), run(true));
            for (i, (g, w)) in got.iter().zip(&want).enumerate() {
                let e = rel_err(g, w);
                assert!(
                    e < 1e-4,
                    "part {i} b{b} c{c} g{groups} {h}x{w:?} act {act}: relative error {e}"
                );
            }
        }
    }

    #[test]
    fn depthwise_forward_on_plain_flex_matches_burn() {
        let d = Device::flex();
        d.seed(3);
        let x = Tensor::<4>::random([2, 6, 9, 8], Distribution::Normal(0.0, 1.0), &d);
        let w = Tensor::<4>::random([6, 1, 5, 5], Distribution::Normal(0.0, 1.0), &d);
        let want = values(conv2d(
            x.clone(),
            w.clone(),
            None,
            ConvOptions::new([2, 2], [2, 2], [1, 1], 6),
        ));
        let got = values(depthwise_conv2d(x, w, 2, 2));
        assert!(rel_err(&got, &want) < 1e-5);
    }

    #[test]
    fn batch_norm_act_matches_burn_with_running_statistics() {
        let d = device();
        for &(b, c, h, w, act) in &[
            (4, 3, 5, 7, true),
            (1, 5, 3, 3, false),
            (3, 8, 1, 1, true),
            (2, 16, 9, 4, false),
        ] {
            d.seed(5);
            let gamma = Tensor::<1>::random([c], Distribution::Normal(1.0, 0.5), &d).to_data();
            let beta = Tensor::<1>::random([c], Distribution::Normal(0.0, 0.5), &d).to_data();
            // Two layers with the same values but their own parameters and running state.
            let make = || BatchNorm {
                gamma: burn::module::Param::from_tensor(Tensor::from_data(gamma.clone(), &d)),
                beta: burn::module::Param::from_tensor(Tensor::from_data(beta.clone(), &d)),
                ..BatchNormConfig::new(c).init(&d)
            };
            let (reference, ours) = (make(), make());
            let x0 = Tensor::<4>::random([b, c, h, w], Distribution::Normal(0.5, 2.0), &d);
            let dy = Tensor::<4>::random([b, c, h, w], Distribution::Normal(0.0, 1.0), &d);
            let run = |bn: &BatchNorm, custom: bool| {
                let x = Tensor::<4>::from_data(x0.to_data(), &d).require_grad();
                let y = if custom {
                    batch_norm_act(bn, x.clone(), act)
                } else {
                    let y = bn.forward(x.clone());
                    if act { silu(y) } else { y }
                };
                let grads = (y.clone() * Tensor::from_data(dy.to_data(), &d))
                    .sum()
                    .backward();
                [
                    values(y.detach()),
                    values(x.grad(&grads).unwrap()),
                    values(bn.gamma.val().grad(&grads).unwrap()),
                    values(bn.beta.val().grad(&grads).unwrap()),
                    values(bn.running_mean.value()),
                    values(bn.running_var.value()),
                ]
            };
            let want = run(&reference, false);
            let got = run(&ours, true);
            for (name, g, w) in [
                "output",
                "dx",
                "dgamma",
                "dbeta",
                "running mean",
                "running var",
            ]
            .iter()
            .zip(&got)
            .zip(&want)
            .map(|((n, g), w)| (n, g, w))
            {
                let e = rel_err(g, w);
                assert!(
                    e < 1e-4,
                    "{name} b{b} c{c} {h}x{w:?} act {act}: relative error {e}"
                );
            }
        }
    }

    /// Every parameter gradient of `net` under `sum(features * r)`, in visiting order.
    fn backbone_grads(
        net: &crate::EfficientNet,
        x: &Tensor<4>,
        r: &Tensor<2>,
    ) -> Vec<(String, Vec<f32>)> {
        struct Collect<'a> {
            grads: &'a burn::tensor::Gradients,
            out: Vec<(String, Vec<f32>)>,
            path: Vec<String>,
        }
        impl burn::module::ModuleVisitor for Collect<'_> {
            fn enter_module(&mut self, name: &str, _container_type: &str) {
                self.path.push(name.to_string());
            }
            fn exit_module(&mut self, _name: &str, _container_type: &str) {
                self.path.pop();
            }
            fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
                if let Some(g) = param.val().grad(self.grads) {
                    self.out.push((self.path.join("."), values(g)));
                }
            }
        }
        let y = net.forward(x.clone()).unwrap();
        let grads = (y * r.clone()).sum().backward();
        let mut c = Collect {
            grads: &grads,
            out: Vec::new(),
            path: Vec::new(),
        };
        burn::module::Module::visit(net, &mut c);
        c.out
    }

    #[test]
    fn whole_backbone_gradients_match_the_reference_path() {
        use crate::{EfficientNetConfig, NormKind};
        let d = device();
        for (width, depth, size, norm) in [
            (1.0, 1.0, 64, NormKind::Batch),
            (0.5, 0.5, 40, NormKind::Batch),
            (0.5, 0.5, 40, NormKind::Group),
        ] {
            let config = EfficientNetConfig {
                in_channels: 6,
                width_mult: width,
                depth_mult: depth,
                norm,
                stochastic_depth: 0.0,
                seed: 3,
            };
            let net = config.init(&d).unwrap();
            d.seed(9);
            let x = Tensor::<4>::random([3, 6, size, size], Distribution::Normal(0.0, 1.0), &d);
            let r = Tensor::<2>::random(
                [3, config.feature_dim()],
                Distribution::Normal(0.0, 1.0),
                &d,
            );
            let want = with_burn_ops(|| backbone_grads(&net, &x, &r));
            let got = backbone_grads(&net, &x, &r);
            assert_eq!(got.len(), want.len());
            assert!(want.len() > 50, "{} parameters with gradients", want.len());
            // Gradients that are zero in exact arithmetic (the beta of a BatchNorm whose output
            // only reaches later BatchNorms, which remove per-channel shifts) are float noise on
            // both paths: measure each tensor against at least a thousandth of the largest.
            let largest = want
                .iter()
                .flat_map(|(_, w)| w.iter())
                .fold(0.0f32, |m, v| m.max(v.abs()));
            for ((name, g), (_, w)) in got.iter().zip(&want) {
                let scale = w.iter().fold(1e-3 * largest, |m, v| m.max(v.abs()));
                let e = g
                    .iter()
                    .zip(w)
                    .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()))
                    / scale;
                assert!(
                    e < 2e-3,
                    "{width}/{depth} {norm:?} {name}: relative error {e}"
                );
            }
        }
    }

    /// Each op's output and gradients, bit for bit the same with one thread and with two:
    /// every value is summed by one thread in a fixed order.
    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let d = device();
        d.seed(21);
        let x0 = Tensor::<4>::random([5, 24, 9, 9], Distribution::Normal(0.0, 1.0), &d);
        let dw0 = Tensor::<4>::random([24, 1, 5, 5], Distribution::Normal(0.0, 1.0), &d);
        let pw0 = Tensor::<4>::random([40, 24, 1, 1], Distribution::Normal(0.0, 1.0), &d);
        // Large enough for the weight gradient's GEMM to share its rows between threads.
        let big0 = Tensor::<4>::random([2, 64, 32, 32], Distribution::Normal(0.0, 1.0), &d);
        let bigw0 = Tensor::<4>::random([64, 64, 1, 1], Distribution::Normal(0.0, 1.0), &d);
        let run = || {
            let x = Tensor::<4>::from_data(x0.to_data(), &d).require_grad();
            let dw = Tensor::<4>::from_data(dw0.to_data(), &d).require_grad();
            let pw = Tensor::<4>::from_data(pw0.to_data(), &d).require_grad();
            let bn = BatchNormConfig::new(24).init(&d);
            let y = depthwise_conv2d(x.clone(), dw.clone(), 2, 2);
            let y = batch_norm_act(&bn, y, true);
            let y = pointwise_conv2d(y, pw.clone(), None);
            let bigw = Tensor::<4>::from_data(bigw0.to_data(), &d).require_grad();
            // Large enough for the norms and squeeze-excitation to split into many tasks.
            let big_in = Tensor::<4>::from_data(big0.to_data(), &d).require_grad();
            let big_bn = BatchNormConfig::new(64).init(&d);
            let big_gn = burn::nn::GroupNormConfig::new(4, 64).init(&d);
            let big = batch_norm_act(&big_bn, big_in.clone(), true);
            let big = group_norm_act(&big_gn, big, true).unwrap();
            let big = squeeze_excite(big, burn::tensor::activation::sigmoid);
            let big = pointwise_conv2d(big, bigw.clone(), None);
            let grads = ((y.clone() * y.clone()).sum() + (big.clone() * big).sum()).backward();
            [
                values(y.detach()),
                values(x.grad(&grads).unwrap()),
                values(dw.grad(&grads).unwrap()),
                values(pw.grad(&grads).unwrap()),
                values(bn.gamma.val().grad(&grads).unwrap()),
                values(bigw.grad(&grads).unwrap()),
                values(big_in.grad(&grads).unwrap()),
                values(big_bn.gamma.val().grad(&grads).unwrap()),
                values(big_gn.gamma.as_ref().unwrap().val().grad(&grads).unwrap()),
            ]
        };
        let pool = |n| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .unwrap()
        };
        let one = pool(1).install(run);
        let two = pool(2).install(run);
        let three = pool(3).install(run);
        let again = pool(2).install(run);
        assert_eq!(one, two);
        assert_eq!(one, three);
        assert_eq!(two, again);
    }
}
