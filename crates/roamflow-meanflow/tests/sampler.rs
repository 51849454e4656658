//! The deterministic samplers.

use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_meanflow::util::{randn, repeat_rows, to_vec};
use roamflow_meanflow::{MeanFlowError, Sampler, UnetConfig, VelocityModel, time_grid};

#[test]
fn one_step_is_noise_minus_u_at_r0_t1() {
    let device = Device::flex();
    let model = UnetConfig::tiny().init(&device).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let e = randn(&mut rng, [5, 8, 2], &device);
    let c = randn(&mut rng, [5, 16], &device);
    let out = Sampler::MeanFlow { steps: 1 }
        .run(&model, e.clone(), c.clone())
        .unwrap();
    let u = model.forward(
        e.clone(),
        Tensor::zeros([5], &device),
        Tensor::ones([5], &device),
        c,
    );
    assert_eq!(to_vec(out).unwrap(), to_vec(e - u).unwrap());
}

#[test]
fn k_steps_follow_the_grid() {
    assert_eq!(time_grid(1), vec![1.0, 0.0]);
    assert_eq!(time_grid(4), vec![1.0, 0.75, 0.5, 0.25, 0.0]);

    let device = Device::flex();
    let model = UnetConfig::tiny().init(&device).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let e = randn(&mut rng, [3, 8, 2], &device);
    let c = randn(&mut rng, [3, 16], &device);
    let full = |v: f32| Tensor::<1>::full([3], v, &device);

    // MeanFlow: z <- z - (t - r) u(z, r, t) with r the next grid point.
    let mut z = e.clone();
    for (t, r) in [(1.0f32, 0.5f32), (0.5, 0.0)] {
        let u = model.forward(z.clone(), full(r), full(t), c.clone());
        z = z - u.mul_scalar(t - r);
    }
    let out = Sampler::MeanFlow { steps: 2 }
        .run(&model, e.clone(), c.clone())
        .unwrap();
    assert_eq!(to_vec(out).unwrap(), to_vec(z).unwrap());

    // Euler: the instantaneous velocity u(z, t, t).
    let mut z = e.clone();
    let grid = time_grid(3);
    for w in grid.windows(2) {
        let u = model.forward(z.clone(), full(w[0]), full(w[0]), c.clone());
        z = z - u.mul_scalar(w[0] - w[1]);
    }
    let out = Sampler::Euler { steps: 3 }
        .run(&model, e.clone(), c.clone())
        .unwrap();
    assert_eq!(to_vec(out).unwrap(), to_vec(z).unwrap());

    // One MeanFlow step and one Euler step differ (u(e, 0, 1) is not u(e, 1, 1)).
    let a = to_vec(
        Sampler::MeanFlow { steps: 1 }
            .run(&model, e.clone(), c.clone())
            .unwrap(),
    )
    .unwrap();
    let b = to_vec(Sampler::Euler { steps: 1 }.run(&model, e, c).unwrap()).unwrap();
    assert_ne!(a, b);
}

#[test]
fn candidates_come_from_one_batched_pass_and_repeat_with_the_seed() {
    let device = Device::flex();
    let model = UnetConfig::tiny().init(&device).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let cond = randn(&mut rng, [2, 16], &device);
    let sampler = Sampler::MeanFlow { steps: 1 };
    let out = sampler
        .generate(&model, cond.clone(), 8, &mut ChaCha8Rng::seed_from_u64(9))
        .unwrap();
    assert_eq!(out.dims(), [2, 8, 8, 2]);
    let again = sampler
        .generate(&model, cond.clone(), 8, &mut ChaCha8Rng::seed_from_u64(9))
        .unwrap();
    let values = to_vec(out).unwrap();
    assert_eq!(values, to_vec(again).unwrap());

    // The same as running the sampler on the repeated condition with the same noise draw.
    let noise = randn(&mut ChaCha8Rng::seed_from_u64(9), [16, 8, 2], &device);
    let direct = sampler.run(&model, noise, repeat_rows(cond, 8)).unwrap();
    assert_eq!(values, to_vec(direct).unwrap());

    // Candidates of one condition differ from each other.
    let per = 8 * 2;
    assert_ne!(values[0..per], values[per..2 * per]);
}

#[test]
fn forward_candidates_equals_forward_on_repeated_inputs() {
    let device = Device::flex();
    let unet = UnetConfig::tiny().init(&device).unwrap();
    let mlp = roamflow_meanflow::MlpVelocityConfig {
        horizon: 8,
        cond_dim: 16,
        ..Default::default()
    }
    .init(&device)
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let z = randn(&mut rng, [6, 8, 2], &device);
    let cond = randn(&mut rng, [2, 16], &device);
    let r = Tensor::<1>::from_floats([0.2, 0.0], &device);
    let t = Tensor::<1>::from_floats([0.7, 1.0], &device);
    let r3 = Tensor::<1>::from_floats([0.2, 0.2, 0.2, 0.0, 0.0, 0.0], &device);
    let t3 = Tensor::<1>::from_floats([0.7, 0.7, 0.7, 1.0, 1.0, 1.0], &device);
    let check = |a: Tensor<3>, b: Tensor<3>| {
        for (x, y) in to_vec(a).unwrap().iter().zip(to_vec(b).unwrap()) {
            assert!((x - y).abs() <= 1e-6 * (1.0 + y.abs()), "{x} vs {y}");
        }
    };
    check(
        unet.forward_candidates(z.clone(), r.clone(), t.clone(), cond.clone(), 3),
        unet.forward(
            z.clone(),
            r3.clone(),
            t3.clone(),
            repeat_rows(cond.clone(), 3),
        ),
    );
    check(
        mlp.forward_candidates(z.clone(), r, t, cond.clone(), 3),
        mlp.forward(z, r3, t3, repeat_rows(cond, 3)),
    );
}

#[test]
fn repeat_rows_keeps_copies_together() {
    let device = Device::flex();
    let c = Tensor::<2>::from_floats([[1.0, 2.0], [3.0, 4.0]], &device);
    let r = repeat_rows(c, 3);
    assert_eq!(r.dims(), [6, 2]);
    assert_eq!(
        to_vec(r).unwrap(),
        vec![1.0, 2.0, 1.0, 2.0, 1.0, 2.0, 3.0, 4.0, 3.0, 4.0, 3.0, 4.0]
    );
}

#[test]
fn bad_sampler_inputs_are_errors() {
    let device = Device::flex();
    let model = UnetConfig::tiny().init(&device).unwrap();
    let e = Tensor::<3>::zeros([2, 8, 2], &device);
    let c = Tensor::<2>::zeros([2, 16], &device);
    assert!(matches!(
        Sampler::MeanFlow { steps: 0 }.run(&model, e.clone(), c.clone()),
        Err(MeanFlowError::InvalidConfig { .. })
    ));
    assert!(matches!(
        Sampler::MeanFlow { steps: 1 }.run(&model, e.clone(), Tensor::zeros([3, 16], &device)),
        Err(MeanFlowError::Shape { .. })
    ));
    assert!(matches!(
        Sampler::MeanFlow { steps: 1 }.run(&model, Tensor::zeros([2, 8, 3], &device), c.clone()),
        Err(MeanFlowError::Shape { .. })
    ));
    let nan = Tensor::<2>::full([2, 16], f32::NAN, &device);
    assert!(matches!(
        Sampler::MeanFlow { steps: 1 }.run(&model, e, nan),
        Err(MeanFlowError::NonFinite { .. })
    ));
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    assert!(
        Sampler::MeanFlow { steps: 1 }
            .generate(&model, c, 0, &mut rng)
            .is_err()
    );
}
