//! The folded inference backbone against burn's own inference pass.

use burn::module::{Module, ModuleMapper, Param};
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_encoder::{EfficientNet, EfficientNetConfig, EncoderError, NormKind};

/// Gives every BatchNorm non-trivial statistics and affine parameters (fresh ones are
/// 0 / 1, which would hide a wrong fold), and the squeeze-excitation biases non-zero values.
struct RandomNorms {
    rng: ChaCha8Rng,
    path: Vec<String>,
}

impl ModuleMapper for RandomNorms {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }
    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let name = self.path.last().cloned().unwrap_or_default();
        let range = match name.as_str() {
            "gamma" => 0.5..1.5,
            "beta" | "running_mean" | "bias" => -0.3..0.3,
            "running_var" => 0.5..2.0,
            _ => return param,
        };
        let dims = param.shape().dims::<D>();
        let n: usize = dims.iter().product();
        let v: Vec<f32> = (0..n)
            .map(|_| self.rng.random_range(range.clone()))
            .collect();
        param.map(|t| Tensor::from_data(TensorData::new(v, dims), &t.device()))
    }
}

fn net(config: EfficientNetConfig, seed: u64) -> EfficientNet {
    let net = config.init(&Device::flex()).unwrap();
    net.map(&mut RandomNorms {
        rng: ChaCha8Rng::seed_from_u64(seed),
        path: Vec::new(),
    })
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

/// Largest `|got - want|` relative to the largest `|want|`.
fn relative_error(got: &[f32], want: &[f32]) -> f32 {
    assert_eq!(got.len(), want.len());
    let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    assert!(scale > 1e-3, "features too small to compare: {scale}");
    got.iter()
        .zip(want)
        .fold(0.0f32, |m, (g, w)| m.max((g - w).abs()))
        / scale
}

#[test]
fn folded_backbone_matches_burn_inference() {
    let device = Device::flex();
    // Full B0 (residual blocks, 3x3 and 5x5 kernels, both strides), the half-size one the
    // `small` policy uses, and the three input channel counts; square, odd and non-square
    // images exercise the border handling.
    // GroupNorm backbones keep their norms, computed per image.
    let (batch, group) = (NormKind::Batch, NormKind::Group);
    let cases = [
        (1.0, 1.0, 3, [96, 96], batch),
        (0.5, 0.5, 6, [64, 64], batch),
        (0.5, 0.5, 1, [37, 45], batch),
        (0.25, 0.25, 3, [9, 7], batch),
        (1.0, 1.0, 3, [96, 96], group),
        (0.5, 0.5, 6, [37, 45], group),
    ];
    for (i, (width_mult, depth_mult, in_channels, [h, w], norm)) in cases.into_iter().enumerate() {
        let backbone = net(
            EfficientNetConfig {
                in_channels,
                width_mult,
                depth_mult,
                norm,
                ..EfficientNetConfig::default()
            },
            i as u64,
        );
        let folded = backbone.fold_for_inference().unwrap();
        assert_eq!(folded.in_channels(), in_channels);
        assert_eq!(folded.feature_dim(), backbone.feature_dim);
        let x = Tensor::<4>::random(
            [2, in_channels, h, w],
            Distribution::Normal(0.0, 1.0),
            &device,
        );
        let want = to_vec(backbone.forward(x.clone()).unwrap());
        let got = to_vec(folded.forward_tensor(x.clone()).unwrap());
        let err = relative_error(&got, &want);
        assert!(err < 1e-5, "case {i}: relative error {err}");
        // Calling again reuses the buffers and gives the same numbers; one image alone (its
        // layers split between threads) gives its row of the batch, up to summation order.
        assert_eq!(to_vec(folded.forward_tensor(x.clone()).unwrap()), got);
        // (A fresh copy: its buffers hold nothing from the batch.)
        let first = to_vec(
            folded
                .clone()
                .forward_tensor(x.clone().narrow(0, 0, 1))
                .unwrap(),
        );
        let want_first = to_vec(backbone.forward(x.narrow(0, 0, 1)).unwrap());
        let err = relative_error(&first, &want_first);
        assert!(err < 1e-5, "case {i}, one image: relative error {err}");
    }
}

#[test]
fn folded_backbone_rejects_bad_input() {
    let backbone = net(
        EfficientNetConfig {
            width_mult: 0.25,
            depth_mult: 0.25,
            ..EfficientNetConfig::b0(3)
        },
        7,
    );
    let folded = backbone.fold_for_inference().unwrap();
    let image = vec![0.1f32; 3 * 16 * 16];
    assert!(folded.forward(&image, 1, 16, 16).is_ok());
    for (len, b, h, w) in [
        (image.len() - 1, 1, 16, 16),
        (image.len(), 0, 16, 16),
        (0, 1, 0, 16),
    ] {
        assert!(matches!(
            folded.forward(&image[..len], b, h, w),
            Err(EncoderError::Shape { .. })
        ));
    }
    let mut nan = image.clone();
    nan[100] = f32::NAN;
    assert!(matches!(
        folded.forward(&nan, 1, 16, 16),
        Err(EncoderError::NonFinite { .. })
    ));
    let depth = Tensor::<4>::zeros([1, 1, 16, 16], &Device::flex());
    assert!(matches!(
        folded.forward_tensor(depth),
        Err(EncoderError::Shape { .. })
    ));
}

#[test]
fn inference_encoder_matches_the_encoder() {
    use roamflow_encoder::{EncoderConfig, EncoderInput, Frame};
    let device = Device::flex();
    let config = EncoderConfig {
        image_size: [40, 40],
        ..EncoderConfig::tiny()
    };
    let encoder = config.init(&device).unwrap().map(&mut RandomNorms {
        rng: ChaCha8Rng::seed_from_u64(11),
        path: Vec::new(),
    });
    let fast = encoder.for_inference().unwrap();
    assert!(fast.is_folded());
    let img = |b, c| Tensor::<4>::random([b, c, 40, 40], Distribution::Normal(0.0, 1.0), &device);
    let input = EncoderInput::new(img(3, 3), img(3, 1), img(3, 3));
    let want = to_vec(encoder.forward(&input).unwrap().context);
    let got = to_vec(fast.forward(&input).unwrap().context);
    let err = relative_error(&got, &want);
    assert!(err < 1e-5, "forward: relative error {err}");
    // One frame against several goals.
    let current = Frame {
        rgb: input.current.rgb.clone().narrow(0, 0, 1),
        depth: input.current.depth.clone().narrow(0, 0, 1),
    };
    let want = to_vec(
        encoder
            .forward_one_to_many(&current, input.goal.clone())
            .unwrap()
            .context,
    );
    let got = to_vec(
        fast.forward_one_to_many(&current, input.goal.clone())
            .unwrap()
            .context,
    );
    let err = relative_error(&got, &want);
    assert!(err < 1e-5, "one to many: relative error {err}");
    // Errors are the encoder's: a wrong channel count.
    let bad = EncoderInput::new(img(1, 1), img(1, 1), img(1, 3));
    assert!(fast.forward(&bad).is_err());
    // GroupNorm backbones fold too (their norms computed per image).
    let group = EncoderConfig {
        norm: NormKind::Group,
        ..EncoderConfig::tiny()
    }
    .init(&device)
    .unwrap();
    let group_fast = group.for_inference().unwrap();
    assert!(group_fast.is_folded());
    let input = EncoderInput::new(
        Tensor::<4>::random([2, 3, 32, 32], Distribution::Normal(0.0, 1.0), &device),
        Tensor::<4>::random([2, 1, 32, 32], Distribution::Normal(0.5, 0.2), &device),
        Tensor::<4>::random([2, 3, 32, 32], Distribution::Normal(0.0, 1.0), &device),
    );
    let want = to_vec(group.forward(&input).unwrap().context);
    let got = to_vec(group_fast.forward(&input).unwrap().context);
    let err = relative_error(&got, &want);
    assert!(err < 1e-5, "GroupNorm encoder: relative error {err}");
    // Where folding does not apply, the same type runs burn's ops.
    let autodiff = EncoderConfig::tiny().init(&device.autodiff()).unwrap();
    assert!(!autodiff.for_inference().unwrap().is_folded());
}
