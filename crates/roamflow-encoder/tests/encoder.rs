//! The fusion encoder: parameter counts, shapes, errors, goal masking, checkpoints.

use burn::tensor::{Device, Distribution, Tensor};
use roamflow_encoder::{
    EncoderConfig, EncoderError, EncoderInput, Frame, load_weights, save_weights,
};

/// The Flex device's generator is one per process, and the tests of this file run on
/// parallel threads: a test that seeds it and then draws (weights, inputs, stochastic-depth
/// masks) must not see another test's draws in between. Every test takes its turn.
fn device_turn() -> std::sync::MutexGuard<'static, ()> {
    static DEVICE_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());
    DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner())
}

fn random_input(config: &EncoderConfig, b: usize, seed: u64, device: &Device) -> EncoderInput {
    device.seed(seed);
    let [h, w] = config.image_size;
    let img = |c| Tensor::<4>::random([b, c, h, w], Distribution::Normal(0.0, 1.0), device);
    let mut input = EncoderInput::new(img(3), img(1).abs().clamp(0.0, 1.0), img(3));
    input.past = (0..config.context_frames)
        .map(|_| Frame {
            rgb: img(3),
            depth: img(1).abs().clamp(0.0, 1.0),
        })
        .collect();
    input
}

fn values(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn component_counts_match_hand_derivation() {
    let _turn = device_turn();
    let config = EncoderConfig::tiny();
    let enc = config.init(&Device::flex()).unwrap();
    let p = enc.param_counts();
    let f = enc.rgb.feature_dim;
    let (d, ff, l) = (config.d_model, config.d_ff, config.n_layers);
    let linear = |i: usize, o: usize| i * o + o;
    assert_eq!(p.obs_projection, linear(2 * f, d));
    assert_eq!(p.goal_projection, linear(f, d));
    // Per pre-norm layer: Q, K, V, O projections, the two feed-forward layers, two LayerNorms.
    assert_eq!(
        p.transformer,
        l * (4 * linear(d, d) + linear(d, ff) + linear(ff, d) + 2 * 2 * d)
    );
    // d = 32: hidden widths max(32 / 4, 16) = 16 and max(32 / 16, 8) = 8.
    assert_eq!(d, 32);
    assert_eq!(
        p.distance_head,
        linear(d, 16) + linear(16, 8) + linear(8, 1)
    );
    assert_eq!(roamflow_encoder::DistanceHead::widths(256), (64, 16));
    // The three backbones differ only in their stems (3, 1 and 6 input channels).
    let stem_c = 8; // make_divisible(32 * 0.25, 8)
    assert_eq!(p.depth_backbone + 2 * 27 * stem_c / 3, p.rgb_backbone);
    assert_eq!(p.goal_backbone, p.rgb_backbone + 3 * 9 * stem_c);
    assert_eq!(
        p.total,
        p.rgb_backbone
            + p.depth_backbone
            + p.goal_backbone
            + p.obs_projection
            + p.goal_projection
            + p.transformer
            + p.distance_head
    );
    let gn = EncoderConfig {
        norm: roamflow_encoder::NormKind::Group,
        ..config
    }
    .init(&Device::flex())
    .unwrap();
    assert_eq!(gn.param_counts(), p);
    assert_eq!(p.total, burn::module::Module::num_params(&gn));
}

#[test]
fn paper_config_is_b0_with_nomad_transformer() {
    let _turn = device_turn();
    let c = EncoderConfig::paper();
    assert_eq!(
        (c.width_mult, c.depth_mult, c.image_size),
        (1.0, 1.0, [96, 96])
    );
    assert_eq!(
        (c.d_model, c.n_layers, c.n_heads, c.d_ff, c.context_frames),
        (256, 4, 4, 1024, 0)
    );
    let json = serde_json::to_string(&EncoderConfig::small()).unwrap();
    let back: EncoderConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back, EncoderConfig::small());
    let partial: EncoderConfig = serde_json::from_str(r#"{"d_model": 64}"#).unwrap();
    assert_eq!(partial.d_model, 64);
    assert_eq!(partial.n_layers, 4);
}

#[test]
fn output_shapes_with_context_frames() {
    let _turn = device_turn();
    let device = Device::flex();
    let config = EncoderConfig {
        context_frames: 2,
        ..EncoderConfig::tiny()
    };
    let enc = config.init(&device).unwrap();
    let out = enc.forward(&random_input(&config, 3, 1, &device)).unwrap();
    assert_eq!(out.context.dims(), [3, config.d_model]);
    assert_eq!(out.tokens.dims(), [3, 4, config.d_model]);
    assert_eq!(enc.distance(out.context).unwrap().dims(), [3]);
}

#[test]
fn bad_inputs_are_errors() {
    let _turn = device_turn();
    let device = Device::flex();
    let config = EncoderConfig::tiny();
    let enc = config.init(&device).unwrap();
    let good = random_input(&config, 2, 2, &device);
    assert!(enc.forward(&good).is_ok());

    let mut wrong_channels = good.clone();
    wrong_channels.current.depth = Tensor::zeros([2, 3, 32, 32], &device);
    let mut wrong_size = good.clone();
    wrong_size.goal = Tensor::zeros([2, 3, 32, 40], &device);
    let mut wrong_batch = good.clone();
    wrong_batch.goal = Tensor::zeros([1, 3, 32, 32], &device);
    let mut extra_past = good.clone();
    extra_past.past.push(good.current.clone());
    let mut bad_mask = good.clone();
    bad_mask.goal_mask = Some(vec![true]);
    for (name, input) in [
        ("channels", wrong_channels),
        ("size", wrong_size),
        ("batch", wrong_batch),
        ("past", extra_past),
        ("mask", bad_mask),
    ] {
        assert!(
            matches!(enc.forward(&input), Err(EncoderError::Shape { .. })),
            "{name}"
        );
    }
    let mut nan = good.clone();
    nan.current.rgb = nan.current.rgb.mul_scalar(f32::NAN);
    assert!(matches!(
        enc.forward(&nan),
        Err(EncoderError::NonFinite { .. })
    ));
    let mut inf = good;
    inf.current.depth = inf.current.depth.add_scalar(f32::INFINITY);
    assert!(matches!(
        enc.forward(&inf),
        Err(EncoderError::NonFinite { .. })
    ));
    assert!(enc.distance(Tensor::zeros([2, 5], &device)).is_err());
    assert!(
        EncoderConfig {
            n_heads: 3,
            ..EncoderConfig::tiny()
        }
        .init(&device)
        .is_err()
    );
}

#[test]
fn goal_masking_hides_the_goal() {
    let _turn = device_turn();
    let device = Device::flex();
    let config = EncoderConfig {
        context_frames: 1,
        ..EncoderConfig::tiny()
    };
    let enc = config.init(&device).unwrap();
    let a = random_input(&config, 2, 3, &device);
    let mut b = a.clone();
    b.goal = random_input(&config, 2, 4, &device).goal;
    let visible = (
        values(enc.forward(&a).unwrap().context),
        values(enc.forward(&b).unwrap().context),
    );
    assert_ne!(visible.0, visible.1, "a visible goal must change C_t");
    let (mut am, mut bm) = (a.clone(), b.clone());
    am.goal_mask = Some(vec![true, false]);
    bm.goal_mask = Some(vec![true, false]);
    let (ca, cb) = (
        values(enc.forward(&am).unwrap().context),
        values(enc.forward(&bm).unwrap().context),
    );
    let d = config.d_model;
    for i in 0..d {
        assert!(
            (ca[i] - cb[i]).abs() < 1e-5,
            "masked sample depends on the goal"
        );
    }
    assert_ne!(ca[d..], cb[d..], "the unmasked sample still sees its goal");
    assert_eq!(
        ca[d..],
        visible.0[d..],
        "masking one sample leaves the other unchanged"
    );
}

#[test]
fn checkpoint_round_trip_is_exact_and_truncation_is_an_error() {
    let _turn = device_turn();
    let device = Device::flex();
    let config = EncoderConfig::tiny();
    let enc = config.init(&device).unwrap();
    let input = random_input(&config, 2, 5, &device);
    let before = values(enc.forward(&input).unwrap().context);
    let dir = std::env::temp_dir().join(format!("roamflow-encoder-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("enc.bpk");
    save_weights(&enc, &path).unwrap();
    let other = EncoderConfig {
        seed: 99,
        ..config.clone()
    }
    .init(&device)
    .unwrap();
    assert_ne!(values(other.forward(&input).unwrap().context), before);
    let loaded = load_weights(other, &path).unwrap();
    assert_eq!(values(loaded.forward(&input).unwrap().context), before);

    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("cut.bpk");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let fresh = config.init(&device).unwrap();
    assert!(matches!(
        load_weights(fresh, &cut),
        Err(EncoderError::Checkpoint { .. })
    ));
    let fresh = config.init(&device).unwrap();
    assert!(load_weights(fresh, dir.join("absent.bpk")).is_err());
    let wider = EncoderConfig {
        d_model: 64,
        ..config
    }
    .init(&device)
    .unwrap();
    assert!(load_weights(wider, &path).is_err());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn one_to_many_equals_the_repeated_batch() {
    let _turn = device_turn();
    use burn::module::Module;
    let device = Device::flex();
    let config = EncoderConfig {
        norm: roamflow_encoder::NormKind::Group,
        ..EncoderConfig::tiny()
    };
    let encoder = config.init(&device).unwrap().valid();
    let one = random_input(&config, 1, 21, &device);
    let goals = random_input(&config, 5, 22, &device).goal;
    let shared = encoder
        .forward_one_to_many(&one.current, goals.clone())
        .unwrap()
        .context;
    let repeated = EncoderInput::new(
        one.current.rgb.clone().repeat_dim(0, 5),
        one.current.depth.clone().repeat_dim(0, 5),
        goals,
    );
    let full = encoder.forward(&repeated).unwrap().context;
    for (a, b) in values(shared).iter().zip(values(full)) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
    // A batch of two current frames is an error, not a silent broadcast.
    let two = random_input(&config, 2, 23, &device);
    assert!(encoder.forward_one_to_many(&two.current, two.goal).is_err());
}

#[test]
fn goal_pose_head_is_optional_and_added_without_touching_other_weights() {
    let _turn = device_turn();
    let device = Device::flex();
    let config = EncoderConfig::tiny();
    let plain = config.init(&device).unwrap();
    let input = random_input(&config, 3, 7, &device);
    let context = plain.forward(&input).unwrap().context;
    // Without the head: a clear error, no parameters counted.
    assert!(matches!(
        plain.goal_pose(context.clone()),
        Err(EncoderError::InvalidConfig(_))
    ));
    assert_eq!(plain.param_counts().goal_pose_head, 0);

    let with = plain.clone().with_goal_pose_head();
    assert!(with.config.goal_pose_head);
    // d = 32: hidden width max(32 / 2, 16) = 16, four outputs.
    let p = with.param_counts();
    assert_eq!(p.goal_pose_head, (32 * 16 + 16) + (16 * 4 + 4));
    assert_eq!(p.total, plain.param_counts().total + p.goal_pose_head);
    // (`num_params` also counts BatchNorm's running statistics: compare differences.)
    assert_eq!(
        burn::module::Module::num_params(&with) - burn::module::Module::num_params(&plain),
        p.goal_pose_head
    );
    // Every other output is unchanged.
    let again = with.forward(&input).unwrap().context;
    assert_eq!(values(again.clone()), values(context));
    let pose = with.goal_pose(again.clone()).unwrap();
    assert_eq!(pose.dims(), [3, 4]);
    // Building with the flag gives the same head as adding it later (one seed).
    let built = EncoderConfig {
        goal_pose_head: true,
        ..config
    }
    .init(&device)
    .unwrap();
    assert_eq!(
        values(built.goal_pose(again.clone()).unwrap()),
        values(pose)
    );
    // A context of the wrong width is an error.
    assert!(with.goal_pose(Tensor::<2>::zeros([2, 5], &device)).is_err());
}

/// `tokens` then `fuse` is `forward`, and in training a `drop_path_seed` makes the
/// backbones' stochastic depth a function of the seed alone (not of the device's
/// generator), while the default keeps drawing from the device's.
#[test]
fn tokens_then_fuse_is_forward_and_drop_path_seeds_fix_stochastic_depth() {
    let _turn = device_turn();
    let device = Device::flex().autodiff();
    // Full depth: the tiny encoder's one block per stage has no residual to drop.
    let config = EncoderConfig {
        depth_mult: 1.0,
        stochastic_depth: 0.5,
        dropout: 0.0,
        ..EncoderConfig::tiny()
    };
    let enc = config.init(&device).unwrap();
    let mut input = random_input(&config, 4, 3, &device);
    device.seed(11);
    let whole = values(enc.forward(&input).unwrap().context);
    device.seed(11);
    let split = values(enc.fuse(enc.tokens(&input).unwrap()).context);
    assert_eq!(whole, split);

    // The device's generator decides the default masks: reseeding changes them.
    device.seed(12);
    let other = values(enc.forward(&input).unwrap().context);
    assert_ne!(
        whole, other,
        "stochastic depth 0.5 on a tiny batch draws no new mask"
    );

    let seeded = |seed: u64, device_seed: u64, input: &mut EncoderInput| {
        input.drop_path_seed = Some(seed);
        device.seed(device_seed);
        values(enc.forward(input).unwrap().context)
    };
    let a = seeded(5, 1, &mut input);
    assert_eq!(a, seeded(5, 2, &mut input), "the device's seed leaked in");
    assert_ne!(a, seeded(6, 1, &mut input));
}
