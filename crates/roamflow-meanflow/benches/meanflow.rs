//! Criterion benchmarks of roamflow-meanflow on Flex, with the default (paper-size) UNet:
//!
//! - `generate_8`: eight candidate trajectories for one condition, MeanFlow's one step
//!   against two and ten steps (the cost of a 10-step flow-matching sampler);
//! - `meanflow_1step_candidates`: one step for 1, 8 and 64 candidates;
//! - `train_step_b64`: one AdamW step of the MeanFlow objective at batch 64, with the exact
//!   JVP (the default), the finite difference, and plain flow matching (no JVP at all).
//!
//! ```sh
//! cargo bench -p roamflow-meanflow --bench meanflow
//! ```

// `criterion_group!` generates an undocumented public function.
#![allow(missing_docs)]

use std::time::Duration;

use burn::tensor::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_meanflow::util::{paper_unet_and_condition, randn, to_vec};
use roamflow_meanflow::{
    JvpMethod, MeanFlow, MeanFlowConfig, Sampler, Trainer, TrainerConfig, UnetConfig,
};

fn generate(c: &mut Criterion) {
    let device = Device::flex();
    let (model, cond) = paper_unet_and_condition(&device).expect("default config is valid");
    let mut group = c.benchmark_group("generate_8");
    group
        .sample_size(30)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    for (name, sampler) in [
        ("meanflow_1step", Sampler::MeanFlow { steps: 1 }),
        ("meanflow_2step", Sampler::MeanFlow { steps: 2 }),
        ("euler_10step", Sampler::Euler { steps: 10 }),
    ] {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        group.bench_function(name, |b| {
            b.iter(|| {
                let out = sampler
                    .generate(&model, cond.clone(), 8, &mut rng)
                    .expect("valid inputs");
                to_vec(out).expect("readable")
            })
        });
    }
    group.finish();

    // How one-step latency scales with the number of candidates.
    let mut group = c.benchmark_group("meanflow_1step_candidates");
    group
        .sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    for n in [1usize, 8, 64] {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        group.bench_function(format!("n{n}"), |b| {
            b.iter(|| {
                let out = Sampler::MeanFlow { steps: 1 }
                    .generate(&model, cond.clone(), n, &mut rng)
                    .expect("valid inputs");
                to_vec(out).expect("readable")
            })
        });
    }
    group.finish();
}

fn train_step(c: &mut Criterion) {
    let device = Device::flex().autodiff();
    let config = UnetConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let x = randn(&mut rng, [64, config.horizon, config.action_dim], &device);
    let cond = randn(&mut rng, [64, config.cond_dim], &device);
    let mut group = c.benchmark_group("train_step_b64");
    group
        .sample_size(10)
        .warm_up_time(Duration::from_secs(2))
        .measurement_time(Duration::from_secs(10));
    for (name, objective) in [
        ("meanflow_exact_jvp", MeanFlowConfig::default()),
        (
            "meanflow_finite_difference",
            MeanFlowConfig {
                jvp: JvpMethod::finite_difference(),
                ..MeanFlowConfig::default()
            },
        ),
        ("flow_matching", MeanFlowConfig::flow_matching()),
    ] {
        let model = config.init(&device).expect("default config is valid");
        let objective = MeanFlow::new(objective).expect("valid objective");
        let mut trainer =
            Trainer::new(model, objective, TrainerConfig::default()).expect("autodiff model");
        group.bench_function(name, |b| {
            b.iter(|| trainer.step(x.clone(), cond.clone()).expect("valid batch"))
        });
    }
    group.finish();
}

criterion_group!(benches, generate, train_step);
criterion_main!(benches);
