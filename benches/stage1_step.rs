//! One Stage I training step of the shipped checkpoint with its last run's settings (the
//! `small` scale: batch 32, 64x64, three width-0.5 backbones with BatchNorm, the depth-scan
//! evaluator and the goal pose head; since session 19 also a heading at every waypoint, two
//! more of the generator's channels): the figure the Stage I issue's speed target is about.
//!
//! ```sh
//! cargo bench --bench stage1_step
//! ```
//!
//! Four functions: the step as training runs it (the batch cut into two shards, a thread
//! each), the same step on one thread, the one-thread step on burn's own ops for the layers
//! `roamflow_encoder::training_ops` replaces (the reference path), and the observation
//! encoder's forward and backward alone (its share of the step).
//!
//! The data are a small collection made in a temporary folder at start-up (24 episodes).

#![allow(missing_docs)] // criterion_group! generates an undocumented function

use burn::tensor::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use roamflow::RoamFlowPolicy;
use roamflow::dataset::{CollectConfig, Dataset, collect};
use roamflow::progress::Silent;
use roamflow::stage1::{Stage1Config, Stage1Trainer};
use roamflow_world::CameraConfig;

fn stage1_step(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("roamflow-bench-stage1-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let collection = CollectConfig {
        episodes: 24,
        episodes_per_scene: 4,
        camera: CameraConfig {
            width: 64,
            height: 64,
            ..CameraConfig::default()
        },
        ..CollectConfig::default()
    };
    collect(&collection, &dir, &Silent).expect("collect the bench data");
    let data = Dataset::load(&dir).expect("load the bench data");
    // The shipped checkpoint and its last run's settings (checkpoints/README.md): the
    // depth-scan evaluator, the goal pose head, nearer goals.
    let device = Device::flex().autodiff();
    // Loaded once per trainer: clones of a module share its BatchNorm running state. At
    // 64x64 whatever size the file was trained at (its backbones pool globally), so that the
    // bench measures the same step as before.
    let load = || {
        RoamFlowPolicy::load("checkpoints/roamflow-small-il.rfp", &device.clone().inner())
            .expect("the shipped checkpoint")
            .with_image_size([64, 64])
            .expect("the shipped weights at 64x64")
    };
    let policy = load();
    let mut config = Stage1Config::small();
    config.policy = policy.config.clone();
    config.goal_pose_weight = 1.0;
    config.samples.final_goal_prob = 0.1;
    config.samples.max_goal_strides = 12;
    config.epochs = 1_000;
    assert_eq!(config.shards, 2, "the default the bench is named for");
    let one_shard = Stage1Config {
        shards: 1,
        ..config.clone()
    };
    let mut trainer =
        Stage1Trainer::from_policy(config, policy, &data, None, &device).expect("a trainer");
    let mut single =
        Stage1Trainer::from_policy(one_shard, load(), &data, None, &device).expect("a trainer");
    let mut group = c.benchmark_group("stage1");
    group.sample_size(10);
    group.bench_function("small_step_batch32_64px", |b| {
        b.iter(|| trainer.step().expect("a step"))
    });
    group.bench_function("small_step_batch32_64px_one_shard", |b| {
        b.iter(|| single.step().expect("a step"))
    });
    // The one-thread step with burn's own depthwise convolution and BatchNorm + SiLU in
    // place of the encoder's training kernels (`roamflow_encoder::training_ops`).
    group.bench_function("small_step_batch32_64px_burn_ops", |b| {
        b.iter(|| roamflow_encoder::training_ops::with_burn_ops(|| single.step().expect("a step")))
    });
    // The observation encoder alone (three backbones and the Transformer, forward and
    // backward at the same batch and size, no optimizer): its share of the step.
    let encoder = trainer.policy().encoder.clone();
    let [h, w] = encoder.config.image_size;
    let image = |c: usize| {
        burn::tensor::Tensor::<4>::random(
            [32, c, h, w],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        )
    };
    let input = roamflow_encoder::EncoderInput::new(image(3), image(1), image(3));
    group.bench_function("encoder_forward_backward_batch32_64px", |b| {
        b.iter(|| {
            let out = encoder.forward(&input).expect("an encoding");
            out.context.sum().backward()
        })
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, stage1_step);
criterion_main!(benches);
