//! Tests across the ops (a whole backbone against the reference path, results
//! independent of the thread count), and the helpers every op's tests use.

use super::*;
use burn::nn::BatchNormConfig;
use burn::tensor::{Device, Distribution, Tensor};

pub(super) fn device() -> Device {
    Device::flex().autodiff()
}

pub(super) fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

/// `max |got - want| / max |want|`.
pub(super) fn rel_err(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs())).max(1e-12);
    got.iter()
        .zip(want)
        .fold(0.0f32, |m, (a, b)| m.max((a - b).abs()))
        / scale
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
