//! One whole policy step for every method the policy can hold, on Flex, batch 1: encode
//! the observation and the goal (folded backbones, as the navigation loop runs them),
//! generate the method's candidate trajectories (8; NavDP's 16, NaviBridger's one, as
//! `navigate` runs them), score them with the evaluator and pick one. The
//! `small` and `paper` sizes, freshly initialised weights (the cost does not depend on
//! their values).
//!
//! ```sh
//! cargo bench --bench policy_step
//! ```
//!
//! `generate_8` in `roamflow-baselines`' bench is the generator alone.

#![allow(missing_docs)] // criterion_group! generates an undocumented function

use std::time::Duration;

use burn::tensor::Device;
use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow::navigation::run::{NAVDP_CANDIDATES, NAVIBRIDGER_CANDIDATES};
use roamflow::{GeneratorMethod, Observation, PolicyConfig};

fn policy_step(c: &mut Criterion) {
    let device = Device::flex();
    let mut group = c.benchmark_group("policy_step");
    group
        .sample_size(20)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(5));
    for (scale, base) in [
        ("small", PolicyConfig::small()),
        ("paper", PolicyConfig::paper()),
    ] {
        let [h, w] = base.image_size();
        let rgb = vec![128u8; h * w * 3];
        let depth = vec![2.0f32; h * w];
        let goal = vec![96u8; h * w * 3];
        for name in GeneratorMethod::NAMES {
            // Each method with its own encoder (NoMaD without depth) and evaluator.
            let config = base
                .clone()
                .with_method(name.parse().expect("a known method"));
            let policy = config.init(&device).expect("a valid configuration");
            let inference = policy.for_inference().expect("foldable");
            let observation = Observation {
                rgb: &rgb,
                depth: &depth,
            };
            let candidates = match *name {
                "navdp" => NAVDP_CANDIDATES,
                "navibridger" => NAVIBRIDGER_CANDIDATES,
                _ => 8,
            };
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            group.bench_function(format!("{scale}/{name}"), |b| {
                b.iter(|| {
                    inference
                        .act(&observation, &goal, candidates, &mut rng)
                        .expect("valid inputs")
                })
            });
        }
    }
    group.finish();
}

criterion_group!(benches, policy_step);
criterion_main!(benches);
