//! Encoding one observation (batch 1) and a batch of 8 at 96x96, `paper` and `small`
//! scales, on Flex, through burn's ops and with the backbones folded (`for_inference`); one
//! backbone alone for comparison with torchvision's B0; and one training step of a B0 at
//! batch 16.
//!
//! ```sh
//! cargo bench -p roamflow-encoder --bench encoder
//! ```

#![allow(missing_docs)] // criterion_group! generates an undocumented function

use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Device, Distribution, Tensor};
use criterion::{Criterion, criterion_group, criterion_main};
use roamflow_encoder::{EfficientNetConfig, EncoderConfig, EncoderInput, NormKind};

fn bench(c: &mut Criterion) {
    let device = Device::flex();
    let mut group = c.benchmark_group("encoder");
    group.sample_size(10);
    for (name, config) in [
        ("paper", EncoderConfig::paper()),
        (
            "small",
            EncoderConfig {
                image_size: [96, 96],
                ..EncoderConfig::small()
            },
        ),
    ] {
        let enc = config.init(&device).unwrap();
        let folded = enc.for_inference().unwrap();
        for b in [1usize, 8] {
            let img =
                |c| Tensor::<4>::random([b, c, 96, 96], Distribution::Normal(0.0, 1.0), &device);
            let input = EncoderInput::new(img(3), img(1), img(3));
            group.bench_function(format!("{name}/96x96/batch{b}"), |bench| {
                bench.iter(|| {
                    let out = enc.forward(&input).unwrap();
                    let _ = out.context.into_data();
                })
            });
            // The same encoder with its backbones folded (`for_inference`).
            group.bench_function(format!("{name}-folded/96x96/batch{b}"), |bench| {
                bench.iter(|| {
                    let out = folded.forward(&input).unwrap();
                    let _ = out.context.into_data();
                })
            });
        }
    }
    for norm in [NormKind::Batch, NormKind::Group] {
        let net = EfficientNetConfig {
            norm,
            ..EfficientNetConfig::b0(3)
        }
        .init(&device)
        .unwrap();
        let x = Tensor::<4>::random([1, 3, 96, 96], Distribution::Normal(0.0, 1.0), &device);
        group.bench_function(format!("b0-backbone-{norm:?}/96x96/batch1"), |bench| {
            bench.iter(|| {
                let _ = net.forward(x.clone()).unwrap().into_data();
            })
        });
        {
            // The same network folded, on host buffers (a GroupNorm is computed per image).
            let folded = net.fold_for_inference().unwrap();
            let sizes: &[usize] = if norm == NormKind::Batch {
                &[1, 8]
            } else {
                &[1]
            };
            for &b in sizes {
                let images: Vec<f32> =
                    Tensor::<4>::random([b, 3, 96, 96], Distribution::Normal(0.0, 1.0), &device)
                        .into_data()
                        .try_to_vec()
                        .unwrap();
                let name = match norm {
                    NormKind::Batch => format!("b0-backbone-folded/96x96/batch{b}"),
                    NormKind::Group => format!("b0-backbone-folded-{norm:?}/96x96/batch{b}"),
                };
                group.bench_function(name, |bench| {
                    bench.iter(|| folded.forward(&images, b, 96, 96).unwrap())
                });
            }
        }
    }
    group.finish();
}

/// One AdamW training step of a B0 backbone at batch 16, 96x96, on Flex with autodiff
/// (forward, a mean-square loss on the pooled features, backward, optimizer step), on the
/// encoder's training kernels and on burn's own ops. PyTorch eager beside it:
/// `docs/results.md` (session 9).
fn train_step(c: &mut Criterion) {
    let device = Device::flex().autodiff();
    let mut group = c.benchmark_group("train_step");
    group.sample_size(10);
    for norm in [NormKind::Batch, NormKind::Group] {
        let mut net = Some(
            EfficientNetConfig {
                norm,
                ..EfficientNetConfig::b0(3)
            }
            .init(&device)
            .unwrap(),
        );
        let mut optim = AdamWConfig::new().init();
        let x = Tensor::<4>::random([16, 3, 96, 96], Distribution::Normal(0.0, 1.0), &device);
        let mut step = || {
            let model = net.take().unwrap();
            let loss = model.forward(x.clone()).unwrap().powi_scalar(2).mean();
            let grads = GradientsParams::from_grads(loss.backward(), &model);
            net = Some(optim.step(1e-4, model, grads));
        };
        group.bench_function(format!("b0-{norm:?}/96x96/batch16"), |bench| {
            bench.iter(&mut step)
        });
        // The same step on burn's own depthwise convolution and BatchNorm + SiLU (the
        // reference path of `training_ops`), side by side.
        group.bench_function(format!("b0-{norm:?}-burn-ops/96x96/batch16"), |bench| {
            bench.iter(|| roamflow_encoder::training_ops::with_burn_ops(&mut step))
        });
    }
    group.finish();
}

criterion_group!(benches, bench, train_step);
criterion_main!(benches);
