//! EfficientNet topology and parameter counts, checked against counts derived by hand.

use burn::tensor::{Device, Tensor};
use roamflow_encoder::efficientnet::group_count;
use roamflow_encoder::{EfficientNetConfig, NormKind};

/// torchvision's `_make_divisible`, restated.
fn div8(v: f64) -> usize {
    let mut n = ((((v + 4.0) as usize) / 8) * 8).max(8);
    if (n as f64) < 0.9 * v {
        n += 8;
    }
    n
}

/// (stem, per-stage, head) parameter counts of EfficientNet from the B0 table, counting
/// conv weights, conv biases (SE only) and two affine parameters per norm channel.
fn hand_count(c_in: usize, width: f64, depth: f64) -> (usize, Vec<usize>, usize) {
    let table = [
        (1, 3, 32, 16, 1),
        (6, 3, 16, 24, 2),
        (6, 5, 24, 40, 2),
        (6, 3, 40, 80, 3),
        (6, 5, 80, 112, 3),
        (6, 5, 112, 192, 4),
        (6, 3, 192, 320, 1),
    ];
    let conv_bn = |ci: usize, co: usize, k: usize, groups: usize| ci / groups * co * k * k + 2 * co;
    let stem_c = div8(32.0 * width);
    let stem = conv_bn(c_in, stem_c, 3, 1);
    let mut stages = Vec::new();
    for (e, k, ci, co, n) in table {
        let (ci, co) = (div8(ci as f64 * width), div8(co as f64 * width));
        let reps = ((n as f64) * depth).ceil() as usize;
        let mut total = 0;
        for j in 0..reps {
            let bi = if j == 0 { ci } else { co };
            let ex = div8((bi * e) as f64);
            let se = (bi / 4).max(1);
            if ex != bi {
                total += conv_bn(bi, ex, 1, 1);
            }
            total += conv_bn(ex, ex, k, ex);
            total += ex * se + se + se * ex + ex;
            total += conv_bn(ex, co, 1, 1);
        }
        stages.push(total);
    }
    let last = div8(320.0 * width);
    let head = conv_bn(last, 4 * last, 1, 1);
    (stem, stages, head)
}

#[test]
fn b0_has_torchvision_parameter_count() {
    let net = EfficientNetConfig::b0(3).init(&Device::flex()).unwrap();
    let counts = net.param_counts();
    // torchvision efficientnet_b0: 5,288,548 minus the 1280x1000 classifier and its bias.
    assert_eq!(counts.total, 5_288_548 - (1280 * 1000 + 1000));
    let (stem, stages, head) = hand_count(3, 1.0, 1.0);
    assert_eq!(counts.stem, stem);
    assert_eq!(counts.stages, stages);
    assert_eq!(counts.head, head);
    assert_eq!(net.feature_dim, 1280);
    // burn's num_params also counts the BatchNorm running mean and variance, two values
    // per norm channel: stem 32 + per block (expanded (if expanding) + expanded + out) + head
    // 1280 = 21,008 channels in B0.
    assert_eq!(
        burn::module::Module::num_params(&net),
        counts.total + 2 * 21_008
    );
}

#[test]
fn scaled_variants_match_hand_counts() {
    for (c_in, w, d, norm) in [
        (1, 0.25, 0.25, NormKind::Batch),
        (6, 0.5, 0.5, NormKind::Group),
        (3, 0.75, 0.34, NormKind::Batch),
    ] {
        let config = EfficientNetConfig {
            in_channels: c_in,
            width_mult: w,
            depth_mult: d,
            norm,
            ..Default::default()
        };
        let net = config.init(&Device::flex()).unwrap();
        let counts = net.param_counts();
        if norm == NormKind::Group {
            assert_eq!(burn::module::Module::num_params(&net), counts.total);
        }
        let (stem, stages, head) = hand_count(c_in, w, d);
        assert_eq!(
            (counts.stem, &counts.stages, counts.head),
            (stem, &stages, head),
            "{config:?}"
        );
        assert_eq!(counts.total, stem + head + stages.iter().sum::<usize>());
    }
}

#[test]
fn forward_shapes_and_errors() {
    let device = Device::flex();
    for norm in [NormKind::Batch, NormKind::Group] {
        let config = EfficientNetConfig {
            in_channels: 1,
            width_mult: 0.25,
            depth_mult: 0.25,
            norm,
            ..Default::default()
        };
        let net = config.init(&device).unwrap();
        let x = Tensor::<4>::ones([2, 1, 32, 32], &device);
        let y = net.forward(x).unwrap();
        assert_eq!(y.dims(), [2, config.feature_dim()]);
        let values: Vec<f32> = y.into_data().try_to_vec::<f32>().unwrap();
        assert!(values.iter().all(|v| v.is_finite()));
        assert!(
            net.forward(Tensor::<4>::ones([2, 3, 32, 32], &device))
                .is_err()
        );
    }
}

#[test]
fn invalid_configs_are_errors() {
    let device = Device::flex();
    for config in [
        EfficientNetConfig {
            in_channels: 0,
            ..Default::default()
        },
        EfficientNetConfig {
            width_mult: 0.0,
            ..Default::default()
        },
        EfficientNetConfig {
            depth_mult: f64::NAN,
            ..Default::default()
        },
        EfficientNetConfig {
            stochastic_depth: 1.0,
            ..Default::default()
        },
    ] {
        assert!(config.init(&device).is_err(), "{config:?}");
    }
}

#[test]
fn group_counts_divide_channels() {
    assert_eq!(group_count(32), 2);
    assert_eq!(group_count(1280), 80);
    assert_eq!(group_count(8), 1);
    assert_eq!(group_count(56), 2); // 56 / 16 = 3 does not divide 56
    for c in (8..2000).step_by(8) {
        assert_eq!(c % group_count(c), 0);
    }
}

#[test]
fn same_seed_same_weights() {
    let device = Device::flex();
    let config = EfficientNetConfig {
        width_mult: 0.25,
        depth_mult: 0.25,
        ..Default::default()
    };
    let x = Tensor::<4>::ones([1, 3, 32, 32], &device);
    let a: Vec<f32> = config
        .init(&device)
        .unwrap()
        .forward(x.clone())
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let b: Vec<f32> = config
        .init(&device)
        .unwrap()
        .forward(x.clone())
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let other = EfficientNetConfig { seed: 1, ..config };
    let c: Vec<f32> = other
        .init(&device)
        .unwrap()
        .forward(x)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert_eq!(a, b);
    assert_ne!(a, c);
}

/// The fused inference path (plain Flex device) agrees with burn's own ops (taken on an
/// autodiff device, with BatchNorm frozen so that it uses its running statistics).
#[test]
fn fused_inference_matches_reference_ops() {
    use burn::module::Module;
    let plain = Device::flex();
    let ad = Device::flex().autodiff();
    for norm in [NormKind::Group, NormKind::Batch] {
        let config = EfficientNetConfig {
            width_mult: 0.25,
            depth_mult: 0.25,
            norm,
            stochastic_depth: 0.0,
            ..Default::default()
        };
        let net = config.init(&plain).unwrap();
        plain.seed(4);
        let x = Tensor::<4>::random(
            [2, 3, 32, 32],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &plain,
        );
        let fast: Vec<f32> = net
            .forward(x.clone())
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let reference_net = net.fork(&ad).freeze();
        let reference: Vec<f32> = reference_net
            .forward(x.to_device(&ad))
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let scale = reference.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        assert!(scale > 0.0);
        for (a, b) in fast.iter().zip(&reference) {
            assert!((a - b).abs() <= 1e-4 * scale, "{norm:?}: {a} vs {b}");
        }
    }
}
