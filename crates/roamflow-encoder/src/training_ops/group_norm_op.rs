//! GroupNorm (+ SiLU) as a training op: its shape checks and Flex forward (the kernels are
//! in `group_norm`), its backward step on `Autodiff<Flex>`, and [`group_norm_act`], the
//! entry point the backbone calls.

use burn::backend::TensorMetadata;
use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Dispatch, Flex};
use burn::nn::GroupNorm;
use burn::tensor::{DType, Tensor};

use super::TrainingOps;
use super::group_norm::{self, Groups};
use super::tensors::{AutodiffFloat, assert_affine, flex_tensor, planes, values};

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

/// [`TrainingOps::group_norm_act`] on Flex.
pub(super) fn flex_group_norm_act(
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
        let parents = ops.parents.map(|n| n.map(|n| n.id));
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
        b.register(grads, parents, x.shape(), g.channels);
    }
}

/// [`TrainingOps::group_norm_act`] on `Autodiff<Flex>`: the Flex forward, with a
/// [`GroupNormActBackward`] step when the graph tracks an input.
pub(super) fn autodiff_group_norm_act<C: CheckpointStrategy>(
    x: AutodiffFloat<C>,
    gamma: AutodiffFloat<C>,
    beta: AutodiffFloat<C>,
    groups: usize,
    epsilon: f64,
    act: bool,
) -> AutodiffFloat<C> {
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

/// `act(gn(x))` through [`TrainingOps`] for an affine GroupNorm whose group count divides
/// the channels; `None` (the caller uses burn's) otherwise. The caller checks [`applies`] and
/// that values are `f32`.
///
/// [`applies`]: super::applies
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

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;
    use burn::tensor::activation::silu;

    use crate::training_ops::tests::{device, rel_err, values};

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
}
