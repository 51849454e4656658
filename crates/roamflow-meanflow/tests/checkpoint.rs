//! Saving and loading weights; reproducible initialisation and training.

mod common;

use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_meanflow::util::{randn, to_vec};
use roamflow_meanflow::{
    MeanFlow, MeanFlowConfig, MeanFlowError, Trainer, TrainerConfig, UnetConfig, VelocityModel,
    load_weights, save_weights,
};

fn outputs<M: VelocityModel>(model: &M, device: &Device) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (z, c) = common::tiny_inputs(&mut rng, 3, device);
    let r = Tensor::from_floats([0.1, 0.2, 0.3], device);
    let t = Tensor::from_floats([0.5, 0.9, 0.3], device);
    to_vec(model.forward(z, r, t, c)).unwrap()
}

#[test]
fn a_save_load_round_trip_reproduces_outputs_exactly() {
    let device = Device::flex();
    let dir = std::env::temp_dir().join(format!("roamflow-meanflow-ckpt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("unet.bpk");

    // Train a few steps so the weights are not the initial ones.
    let ad = device.clone().autodiff();
    let model = UnetConfig::tiny().init(&ad).unwrap();
    let mut trainer = Trainer::new(
        model,
        MeanFlow::new(MeanFlowConfig::default()).unwrap(),
        TrainerConfig {
            learning_rate: 1e-2,
            ..TrainerConfig::default()
        },
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    for _ in 0..3 {
        let x = randn(&mut rng, [4, 8, 2], &ad);
        let c = randn(&mut rng, [4, 16], &ad);
        trainer.step(x, c).unwrap();
    }
    let trained = burn::module::Module::valid(trainer.model());
    save_weights(&trained, &path).unwrap();

    // A fresh network from another seed, loaded from the file.
    let fresh = common::tiny_unet(99, &device);
    assert_ne!(outputs(&fresh, &device), outputs(&trained, &device));
    let loaded = load_weights(fresh, &path).unwrap();
    assert_eq!(outputs(&loaded, &device), outputs(&trained, &device));

    // A checkpoint of another architecture is an error, not a panic.
    let other = UnetConfig::small().init(&device).unwrap();
    assert!(matches!(
        load_weights(other, &path),
        Err(MeanFlowError::Checkpoint { .. })
    ));
    let missing = UnetConfig::tiny().init(&device).unwrap();
    assert!(matches!(
        load_weights(missing, dir.join("missing.bpk")),
        Err(MeanFlowError::Checkpoint { .. })
    ));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn same_seed_same_network_and_same_training_curve() {
    let device = Device::flex();
    let a = UnetConfig::tiny().init(&device).unwrap();
    let b = UnetConfig::tiny().init(&device).unwrap();
    let c = common::tiny_unet(1, &device);
    assert_eq!(outputs(&a, &device), outputs(&b, &device));
    assert_ne!(outputs(&a, &device), outputs(&c, &device));

    let curve = |seed: u64| {
        let ad = device.clone().autodiff();
        let mut trainer = Trainer::new(
            UnetConfig::tiny().init(&ad).unwrap(),
            MeanFlow::new(MeanFlowConfig::default()).unwrap(),
            TrainerConfig {
                seed,
                learning_rate: 1e-3,
                ..TrainerConfig::default()
            },
        )
        .unwrap();
        let mut data = ChaCha8Rng::seed_from_u64(5);
        (0..4)
            .map(|_| {
                let x = randn(&mut data, [4, 8, 2], &ad);
                let c = randn(&mut data, [4, 16], &ad);
                trainer.step(x, c).unwrap().loss
            })
            .collect::<Vec<_>>()
    };
    let first = curve(0);
    assert_eq!(first, curve(0));
    assert_ne!(first, curve(1));
}

#[test]
fn a_trainer_refuses_a_model_without_autodiff() {
    let device = Device::flex();
    let model = UnetConfig::tiny().init(&device).unwrap();
    assert!(matches!(
        Trainer::new(
            model,
            MeanFlow::new(MeanFlowConfig::default()).unwrap(),
            TrainerConfig::default()
        ),
        Err(MeanFlowError::InvalidConfig { .. })
    ));
}
