//! Criterion benchmark of every generator's sampling on Flex, with the paper-size UNet
//! (`down_dims [64, 128, 256]`, `C_t` 256, T = 8, D = 2): eight candidate trajectories for
//! one condition, as a policy step asks for them. The generator alone; the whole policy
//! step (encoder and evaluator included) is the root package's to measure.
//!
//! ```sh
//! cargo bench -p roamflow-baselines --bench generators
//! ```

// `criterion_group!` generates an undocumented public function.
#![allow(missing_docs)]

use std::time::Duration;

use burn::tensor::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_baselines::{DdpmConfig, DdpmSampler, FlowMatchingConfig, Generator, GeneratorConfig};
use roamflow_meanflow::util::{paper_unet_and_condition, to_vec};

fn generate_8(c: &mut Criterion) {
    let device = Device::flex();
    let (model, cond) = paper_unet_and_condition(&device).expect("default config is valid");
    let mut group = c.benchmark_group("generate_8");
    group
        .sample_size(30)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(4));
    let ddpm = |sampler| {
        GeneratorConfig::Ddpm(DdpmConfig {
            sampler,
            ..DdpmConfig::default()
        })
    };
    for (name, generator) in [
        ("meanflow_1step", GeneratorConfig::default()),
        ("ddpm_ancestral_10step", ddpm(DdpmSampler::Ancestral)),
        ("ddpm_ddim_1step", ddpm(DdpmSampler::Ddim { steps: 1 })),
        (
            "flow_matching_9step",
            GeneratorConfig::FlowMatching(FlowMatchingConfig::default()),
        ),
        (
            "flow_matching_1step",
            GeneratorConfig::FlowMatching(FlowMatchingConfig { steps: 1 }),
        ),
    ] {
        let generator = generator.build().expect("valid settings");
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        group.bench_function(name, |b| {
            b.iter(|| {
                let out = generator
                    .generate(&model, cond.clone(), 8, &mut rng)
                    .expect("valid inputs");
                to_vec(out).expect("readable")
            })
        });
    }
    group.finish();
}

criterion_group!(benches, generate_8);
criterion_main!(benches);
