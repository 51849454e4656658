//! Squeeze-excitation as training ops: the plane means and the plane scaling (the kernels
//! are in `channels`), their backward steps on `Autodiff<Flex>`, and [`squeeze_excite`],
//! which puts the excite layers between the two.

use burn::backend::TensorMetadata;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Dispatch, Flex};
use burn::tensor::{Shape, Tensor};

use super::TrainingOps;
use super::channels;
use super::tensors::{AutodiffFloat, flex_tensor, values};

/// [`TrainingOps::plane_mean`] on Flex.
pub(super) fn flex_plane_mean(x: FlexTensor) -> FlexTensor {
    let s = x.shape();
    let means = channels::plane_means(&values(&x), s[2] * s[3]);
    flex_tensor(means, [s[0], s[1], 1, 1])
}

/// [`TrainingOps::scale_planes`] on Flex.
pub(super) fn flex_scale_planes(x: FlexTensor, gate: FlexTensor) -> FlexTensor {
    let s = x.shape();
    assert_eq!(
        gate.shape(),
        Shape::new([s[0], s[1], 1, 1]),
        "scale_planes: gate shape for x {s:?}"
    );
    let y = channels::scale_planes(&values(&x), &values(&gate), s[2] * s[3]);
    flex_tensor(y, s)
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

/// [`TrainingOps::plane_mean`] on `Autodiff<Flex>`: the Flex forward, with a
/// [`PlaneMeanBackward`] step when the graph tracks the input.
pub(super) fn autodiff_plane_mean<C: CheckpointStrategy>(x: AutodiffFloat<C>) -> AutodiffFloat<C> {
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

/// [`TrainingOps::scale_planes`] on `Autodiff<Flex>`: the Flex forward, with a
/// [`ScalePlanesBackward`] step when the graph tracks an input.
pub(super) fn autodiff_scale_planes<C: CheckpointStrategy>(
    x: AutodiffFloat<C>,
    gate: AutodiffFloat<C>,
) -> AutodiffFloat<C> {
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

/// Squeeze-excitation around `excite` (the two 1x1 layers with their activations, from
/// the plane means to the gate) through [`TrainingOps`]: `x * excite(mean_hw(x))`. The
/// caller checks [`applies`] and that values are `f32`.
///
/// [`applies`]: super::applies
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

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    use crate::training_ops::tests::{device, rel_err, values};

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
}
