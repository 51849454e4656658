//! The 1x1 convolution as a training op: its shape checks and Flex forward (the GEMMs are
//! in `pointwise`), its backward step on `Autodiff<Flex>`, and the tensor-level entry
//! points the backbone calls.

use burn::backend::TensorMetadata;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Dispatch, Flex};
use burn::tensor::{DType, Shape, Tensor};

use super::TrainingOps;
use super::pointwise::{self, Pointwise};
use super::selection::applies;
use super::tensors::{AutodiffFloat, flex_tensor, values};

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

/// [`TrainingOps::pointwise_conv2d`] on Flex.
pub(super) fn flex_pointwise_conv2d(
    x: FlexTensor,
    weight: FlexTensor,
    bias: FlexTensor,
) -> FlexTensor {
    let g = pointwise_geometry(&x, &weight);
    pointwise_forward(&x, &weight, &bias, g, &x.shape())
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

/// [`TrainingOps::pointwise_conv2d`] on `Autodiff<Flex>`: the Flex forward, with a
/// [`PointwiseBackward`] step when the graph tracks an input.
pub(super) fn autodiff_pointwise_conv2d<C: CheckpointStrategy>(
    x: AutodiffFloat<C>,
    weight: AutodiffFloat<C>,
    bias: AutodiffFloat<C>,
) -> AutodiffFloat<C> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;
    use burn::tensor::module::conv2d;
    use burn::tensor::ops::ConvOptions;

    use crate::training_ops::tests::{device, rel_err, values};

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
}
