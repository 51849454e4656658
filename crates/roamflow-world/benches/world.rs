#![allow(missing_docs)] // criterion_group! generates an undocumented function
//! Criterion benchmarks of the simulator's hot paths, on one core, in a typical
//! apartment (seed 0 of the train split) unless said otherwise.
//!
//! Run: `cargo bench -p roamflow-world --bench world`. Figures go in `docs/results.md`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_world::*;

fn apartment() -> World {
    World::new(
        generate(SceneFamily::Apartment, 0).expect("scene"),
        WorldConfig::default(),
    )
    .expect("world")
}

/// Episodes of the default Habitat-style sampler, fixed by seed.
fn episodes(world: &World, n: usize) -> Vec<Episode> {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    (0..n)
        .map(|_| {
            world
                .sample_episode(&EpisodeConfig::default(), &mut rng)
                .expect("episode")
        })
        .collect()
}

fn robot_step(c: &mut Criterion) {
    let world = apartment();
    let eps = episodes(&world, 16);
    let mut k = 0;
    c.bench_function("robot_step", |b| {
        b.iter(|| {
            k = (k + 1) % eps.len();
            black_box(world.step(black_box(eps[k].start), 0.5, 0.3).expect("step"))
        })
    });
}

fn geodesic_query(c: &mut Criterion) {
    let world = apartment();
    let eps = episodes(&world, 32);
    let mut k = 0;
    c.bench_function("geodesic_query", |b| {
        b.iter(|| {
            k = (k + 1) % eps.len();
            black_box(world.geodesic_distance(eps[k].start.position(), eps[k].goal.position()))
        })
    });
}

fn camera_frame(c: &mut Criterion) {
    let world = apartment();
    let eps = episodes(&world, 32);
    let camera = Camera::new(world.scene(), CameraConfig::default()).expect("camera");
    let mut frame = camera.new_frame();
    let mut k = 0;
    c.bench_function("camera_frame_96x96", |b| {
        b.iter(|| {
            k = (k + 1) % eps.len();
            camera
                .render_into(black_box(eps[k].start), &mut frame)
                .expect("render");
            black_box(frame.depth()[0])
        })
    });
}

fn expert_plan(c: &mut Criterion) {
    let world = apartment();
    // Episodes of about 10 m geodesic distance.
    let config = EpisodeConfig {
        min_geodesic: 8.0,
        max_geodesic: 12.0,
        ..EpisodeConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let eps: Vec<Episode> = (0..16)
        .map(|_| world.sample_episode(&config, &mut rng).expect("episode"))
        .collect();
    let expert = HybridAStar::new(ExpertConfig::default()).expect("expert");
    let mut k = 0;
    let mut group = c.benchmark_group("expert_plan");
    group.sample_size(30);
    group.bench_function("apartment_10m", |b| {
        b.iter(|| {
            k = (k + 1) % eps.len();
            black_box(
                expert
                    .plan(&world, eps[k].start, eps[k].goal)
                    .expect("plan"),
            )
        })
    });
    group.finish();
}

fn world_build(c: &mut Criterion) {
    let scene = generate(SceneFamily::Apartment, 0).expect("scene");
    let mut group = c.benchmark_group("world_build");
    group.sample_size(10);
    group.bench_function("apartment", |b| {
        b.iter(|| black_box(World::new(scene.clone(), WorldConfig::default()).expect("world")))
    });
    group.finish();
}

criterion_group!(
    benches,
    camera_frame,
    robot_step,
    geodesic_query,
    expert_plan,
    world_build
);
criterion_main!(benches);
