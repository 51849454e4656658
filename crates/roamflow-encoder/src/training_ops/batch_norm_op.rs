//! BatchNorm with batch statistics (+ SiLU) as a training op: its Flex forward (the kernels
//! are in `batch_norm`), its backward step on `Autodiff<Flex>`, and [`batch_norm_act`],
//! the entry point the backbone calls, which also updates the running averages.

use burn::backend::autodiff::NodeId;
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::{Autodiff, AutodiffBackend, Dispatch, Flex, TensorMetadata};
use burn::nn::BatchNorm;
use burn::tensor::{DType, Tensor};

use super::TrainingOps;
use super::batch_norm;
use super::tensors::{AutodiffFloat, assert_affine, flex_tensor, planes, values};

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

/// [`TrainingOps::batch_norm_act_train`] on Flex.
pub(super) fn flex_batch_norm_act_train(
    x: FlexTensor,
    gamma: FlexTensor,
    beta: FlexTensor,
    epsilon: f64,
    act: bool,
) -> (FlexTensor, FlexTensor, FlexTensor) {
    batch_norm_forward(&x, &gamma, &beta, epsilon, act)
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
        let parents = ops.parents.map(|n| n.map(|n| n.id));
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
        b.register(grads, parents, x.shape(), p.channels);
    }
}

/// [`TrainingOps::batch_norm_act_train`] on `Autodiff<Flex>`: the Flex forward, with a
/// [`BatchNormActBackward`] step when the graph tracks an input.
pub(super) fn autodiff_batch_norm_act_train<C: CheckpointStrategy>(
    x: AutodiffFloat<C>,
    gamma: AutodiffFloat<C>,
    beta: AutodiffFloat<C>,
    epsilon: f64,
    act: bool,
) -> (AutodiffFloat<C>, AutodiffFloat<C>, AutodiffFloat<C>) {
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
    (
        output,
        Autodiff::<Flex, C>::from_inner(mean),
        Autodiff::<Flex, C>::from_inner(variance),
    )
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
///
/// [`applies`]: super::applies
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

    use crate::training_ops::tests::{device, rel_err, values};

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
}
