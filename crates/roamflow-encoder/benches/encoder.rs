//! Encoding one observation (batch 1) and a batch of 8 at 96x96, `paper` and `small`
//! scales, on Flex; plus one backbone alone for comparison with torchvision's B0.
//!
//! ```sh
//! cargo bench -p roamflow-encoder --bench encoder
//! ```

#![allow(missing_docs)] // criterion_group! generates an undocumented function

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
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
