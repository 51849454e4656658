//! The depthwise convolution as a training op: its shape checks and Flex forward (the
//! kernels are in `depthwise`), its backward step on `Autodiff<Flex>`, and the tensor-level
//! entry points the backbone calls.

use burn::backend::TensorMetadata;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Dispatch, Flex};
use burn::tensor::{DType, Tensor};

use super::TrainingOps;
use super::depthwise::{self, Depthwise};
use super::selection::applies;
use super::tensors::{AutodiffFloat, flex_tensor, values};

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

/// [`TrainingOps::depthwise_conv2d`] on Flex.
pub(super) fn flex_depthwise_conv2d(
    x: FlexTensor,
    weight: FlexTensor,
    stride: usize,
    padding: usize,
) -> FlexTensor {
    let g = depthwise_geometry(&x, &weight, stride, padding);
    depthwise_forward(&x, &weight, g)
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

/// [`TrainingOps::depthwise_conv2d`] on `Autodiff<Flex>`: the Flex forward, with a
/// [`DepthwiseBackward`] step when the graph tracks an input.
pub(super) fn autodiff_depthwise_conv2d<C: CheckpointStrategy>(
    x: AutodiffFloat<C>,
    weight: AutodiffFloat<C>,
    stride: usize,
    padding: usize,
) -> AutodiffFloat<C> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;
    use burn::tensor::{Device, Distribution};

    use crate::training_ops::tests::{device, rel_err, values};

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
}
