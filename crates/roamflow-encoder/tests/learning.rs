//! The encoder learns a small synthetic goal-recognition task.
//!
//! Each sample's current view is a striped texture (horizontal or vertical stripes, random
//! phase, period and colour, plus noise); the goal image shows either the same kind of
//! texture (a different random draw) or the other kind. The temporal-distance head is
//! trained to output 0 for a matching goal and 4 for the other texture, through all three
//! backbones, the projections and the Transformer. Held-out accuracy (the prediction is
//! nearer the right target) must exceed 90 %; chance is 50 %.

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_encoder::{EncoderConfig, EncoderInput, ObservationEncoder};

const S: usize = 32;

fn texture(vertical: bool, rng: &mut ChaCha8Rng) -> Vec<f32> {
    let period = rng.random_range(4.0f32..8.0);
    let phase = rng.random_range(0.0f32..std::f32::consts::TAU);
    let colour: [f32; 3] = [
        rng.random_range(0.3..1.0),
        rng.random_range(0.3..1.0),
        rng.random_range(0.3..1.0),
    ];
    let mut v = vec![0.0; 3 * S * S];
    for c in 0..3 {
        for y in 0..S {
            for x in 0..S {
                let t = if vertical { x } else { y } as f32;
                let s = (std::f32::consts::TAU * t / period + phase).sin();
                v[(c * S + y) * S + x] = colour[c] * s + rng.random_range(-0.2..0.2);
            }
        }
    }
    v
}

fn batch(n: usize, rng: &mut ChaCha8Rng, device: &Device) -> (EncoderInput, Tensor<1>, Vec<bool>) {
    let (mut rgb, mut depth, mut goal, mut target, mut same) =
        (vec![], vec![], vec![], vec![], vec![]);
    for _ in 0..n {
        let vertical = rng.random_bool(0.5);
        let matches = rng.random_bool(0.5);
        rgb.extend(texture(vertical, rng));
        goal.extend(texture(vertical == matches, rng));
        depth.extend((0..S * S).map(|_| rng.random_range(0.0f32..1.0)));
        target.push(if matches { 0.0f32 } else { 4.0 });
        same.push(matches);
    }
    let t4 =
        |v: Vec<f32>, c: usize| Tensor::<4>::from_data(TensorData::new(v, [n, c, S, S]), device);
    let input = EncoderInput::new(t4(rgb, 3), t4(depth, 1), t4(goal, 3));
    (
        input,
        Tensor::from_data(TensorData::new(target, [n]), device),
        same,
    )
}

fn accuracy(enc: &ObservationEncoder, rng: &mut ChaCha8Rng, device: &Device) -> f32 {
    let (input, _, same) = batch(64, rng, device);
    let out = enc.forward(&input).unwrap();
    let pred: Vec<f32> = enc
        .distance(out.context)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let right = pred
        .iter()
        .zip(&same)
        .filter(|(p, s)| (**p < 2.0) == **s)
        .count();
    right as f32 / same.len() as f32
}

#[test]
fn encoder_learns_to_recognise_the_goal_texture() {
    let device = Device::flex().autodiff();
    let config = EncoderConfig {
        seed: 3,
        ..EncoderConfig::tiny()
    };
    let mut enc = config.init(&device).unwrap();
    let mut optim = AdamWConfig::new().with_weight_decay(0.0).init();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let eval_rng = ChaCha8Rng::seed_from_u64(12);
    let before = accuracy(&enc.valid(), &mut eval_rng.clone(), &Device::flex());
    let mut acc = 0.0;
    for step in 1..=400 {
        let (input, target, _) = batch(16, &mut rng, &device);
        let out = enc.forward(&input).unwrap();
        let pred = enc.distance(out.context).unwrap();
        let loss = (pred - target).powi_scalar(2).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &enc);
        enc = optim.step(2e-3, enc, grads);
        if step % 100 == 0 {
            acc = accuracy(&enc.valid(), &mut eval_rng.clone(), &Device::flex());
            eprintln!("step {step}: held-out accuracy {acc}");
            if acc >= 0.95 {
                break;
            }
        }
    }
    assert!(
        before < 0.8,
        "untrained accuracy {before} should be near chance"
    );
    assert!(acc > 0.9, "accuracy after training {acc}");
}
