//! The generators' objectives and samplers against closed forms: on a point mass the exact
//! noise (or velocity) predictor has zero loss and every sampler lands on the point (which
//! pins the time inputs, the clean estimate and the last step; the intermediate ancestral
//! steps and the distillation targets are checked against hand-computed numbers in the
//! crate's unit tests).

use burn::module::Module;
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_baselines::{
    BaselineError, Ddpm, DdpmConfig, DdpmSampler, FlowMatching, FlowMatchingConfig, Generator,
    GeneratorConfig, GeneratorKind, NoiseSchedule, OneStepDistillation, ProgressiveDistillation,
    halve_levels, progressive_rounds,
};
use roamflow_meanflow::util::to_vec;
use roamflow_meanflow::{
    MeanFlowError, MlpVelocityConfig, ModelShape, Objective, Trainer, TrainerConfig, VelocityModel,
};

const POINT: f32 = 0.4;
const HORIZON: usize = 3;
const DIM: usize = 2;

/// The exact predictor for data that is always `POINT` in every element: DDPM's noise
/// `(z - √ᾱ x*) / √(1 - ᾱ)` at the level of time input `t`, or flow matching's velocity
/// `(z - x*) / t`.
#[derive(Module, Debug)]
struct PointOracle {
    /// 0 for the flow-matching velocity, else DDPM's `K`.
    ddpm_steps: usize,
}

impl VelocityModel for PointOracle {
    fn shape(&self) -> ModelShape {
        ModelShape {
            horizon: HORIZON,
            action_dim: DIM,
            cond_dim: 1,
        }
    }

    fn forward(&self, z: Tensor<3>, _r: Tensor<1>, t: Tensor<1>, _cond: Tensor<2>) -> Tensor<3> {
        let b = z.dims()[0];
        let times = to_vec(t.clone()).unwrap();
        let (scale, shift): (Vec<f32>, Vec<f32>) = if self.ddpm_steps == 0 {
            times.iter().map(|&t| (1.0 / t, POINT / t)).unzip()
        } else {
            let s = NoiseSchedule::squared_cosine(self.ddpm_steps).unwrap();
            times
                .iter()
                .map(|&t| {
                    let k = (t * self.ddpm_steps as f32).round() as usize;
                    let a = s.alpha_bars()[k];
                    let n = (1.0 - a).sqrt();
                    ((1.0 / n) as f32, (a.sqrt() * POINT as f64 / n) as f32)
                })
                .unzip()
        };
        let device = z.device();
        let col = |v: Vec<f32>| {
            Tensor::<1>::from_data(burn::tensor::TensorData::new(v, [b]), &device)
                .reshape([b, 1, 1])
        };
        z * col(scale) - col(shift)
    }
}

fn point_batch(b: usize) -> (Tensor<3>, Tensor<2>) {
    let device = Device::flex();
    (
        Tensor::<3>::full([b, HORIZON, DIM], POINT, &device),
        Tensor::<2>::zeros([b, 1], &device),
    )
}

fn max_error_from_point(samples: Tensor<4>) -> f32 {
    to_vec(samples)
        .unwrap()
        .iter()
        .map(|v| (v - POINT).abs())
        .fold(0.0, f32::max)
}

#[test]
fn the_exact_predictor_has_zero_loss() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (x, cond) = point_batch(64);
    let ddpm = Ddpm::new(DdpmConfig::default()).unwrap();
    let loss = ddpm
        .loss(
            &PointOracle { ddpm_steps: 10 },
            x.clone(),
            cond.clone(),
            &mut rng,
        )
        .unwrap()
        .diagnostics()
        .unwrap();
    assert!(loss.mse < 1e-9, "DDPM oracle loss {}", loss.mse);
    assert!(loss.mean_abs_target > 0.5, "the target is the noise");
    let fm = FlowMatching::new(FlowMatchingConfig::default()).unwrap();
    let loss = fm
        .loss(&PointOracle { ddpm_steps: 0 }, x, cond, &mut rng)
        .unwrap()
        .diagnostics()
        .unwrap();
    assert!(loss.mse < 1e-6, "flow-matching oracle loss {}", loss.mse);
}

#[test]
fn every_sampler_lands_on_the_point() {
    let cond = Tensor::<2>::zeros([2, 1], &Device::flex());
    let oracle = PointOracle { ddpm_steps: 10 };
    for sampler in [
        DdpmSampler::Ancestral,
        DdpmSampler::Ddim { steps: 10 },
        DdpmSampler::Ddim { steps: 3 },
        DdpmSampler::Ddim { steps: 1 },
    ] {
        let ddpm = Ddpm::new(DdpmConfig {
            sampler: sampler.clone(),
            ..DdpmConfig::default()
        })
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let out = ddpm.generate(&oracle, cond.clone(), 5, &mut rng).unwrap();
        assert_eq!(out.dims(), [2, 5, HORIZON, DIM]);
        let err = max_error_from_point(out);
        assert!(err < 1e-4, "{sampler:?}: {err}");
    }
    for steps in [1, 9] {
        let fm = FlowMatching::new(FlowMatchingConfig { steps }).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let out = fm
            .generate(&PointOracle { ddpm_steps: 0 }, cond.clone(), 5, &mut rng)
            .unwrap();
        let err = max_error_from_point(out);
        assert!(err < 1e-4, "Euler {steps}: {err}");
    }
}

#[test]
fn clipping_bounds_the_clean_estimate() {
    // The oracle of a point at 0.4 clipped at 0.25 can only reach 0.25.
    let ddpm = Ddpm::new(DdpmConfig {
        clip_range: 0.25,
        sampler: DdpmSampler::Ddim { steps: 1 },
        ..DdpmConfig::default()
    })
    .unwrap();
    let cond = Tensor::<2>::zeros([1, 1], &Device::flex());
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let out = ddpm
        .generate(&PointOracle { ddpm_steps: 10 }, cond, 4, &mut rng)
        .unwrap();
    let values = to_vec(out).unwrap();
    assert!(values.iter().all(|v| (v - 0.25).abs() < 1e-6), "{values:?}");
}

#[test]
fn bad_settings_and_inputs_are_errors() {
    for config in [
        DdpmConfig {
            train_steps: 0,
            ..DdpmConfig::default()
        },
        DdpmConfig {
            clip_range: f32::NAN,
            ..DdpmConfig::default()
        },
        DdpmConfig {
            sampler: DdpmSampler::Ddim { steps: 11 },
            ..DdpmConfig::default()
        },
    ] {
        assert!(matches!(
            Ddpm::new(config),
            Err(BaselineError::InvalidConfig { .. })
        ));
    }
    assert!(FlowMatching::new(FlowMatchingConfig { steps: 0 }).is_err());

    let ddpm = Ddpm::new(DdpmConfig::default()).unwrap();
    let oracle = PointOracle { ddpm_steps: 10 };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let device = Device::flex();
    // Wrong horizon, NaN condition, zero candidates.
    let wrong = Tensor::<3>::zeros([2, HORIZON + 1, DIM], &device);
    let err = ddpm
        .loss(&oracle, wrong, Tensor::zeros([2, 1], &device), &mut rng)
        .unwrap_err();
    assert!(matches!(err, MeanFlowError::Shape { .. }), "{err}");
    let (x, _) = point_batch(2);
    let nan = Tensor::<2>::full([2, 1], f32::NAN, &device);
    assert!(matches!(
        ddpm.loss(&oracle, x, nan.clone(), &mut rng),
        Err(MeanFlowError::NonFinite { .. })
    ));
    assert!(ddpm.generate(&oracle, nan, 2, &mut rng).is_err());
    let cond = Tensor::<2>::zeros([2, 1], &device);
    assert!(ddpm.generate(&oracle, cond, 0, &mut rng).is_err());
}

#[test]
fn configs_build_the_generator_they_name_and_round_trip() {
    for (config, kind, passes) in [
        (GeneratorConfig::default(), GeneratorKind::MeanFlow, 1),
        (
            GeneratorConfig::Ddpm(DdpmConfig::default()),
            GeneratorKind::Ddpm,
            10,
        ),
        (
            GeneratorConfig::FlowMatching(FlowMatchingConfig::default()),
            GeneratorKind::FlowMatching,
            9,
        ),
    ] {
        let g = config.build().unwrap();
        assert_eq!((g.kind(), g.network_passes()), (kind, passes));
        assert_eq!(config.kind(), kind);
        let json = serde_json::to_string(&config).unwrap();
        assert!(
            json.contains(&format!("\"kind\":\"{}\"", kind.name())),
            "{json}"
        );
        let back: GeneratorConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, config);
    }
    // Missing fields take their defaults.
    let ddpm: GeneratorConfig = serde_json::from_str(r#"{"kind":"ddpm"}"#).unwrap();
    assert_eq!(ddpm, GeneratorConfig::Ddpm(DdpmConfig::default()));
    // One method's checkpoint loaded as another names both.
    let err = GeneratorKind::Ddpm
        .expect(GeneratorKind::FlowMatching)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("ddpm") && err.contains("flow-matching"),
        "{err}"
    );
}

#[test]
fn training_is_deterministic_by_seed() {
    let run = || {
        let device = Device::flex().autodiff();
        let model = MlpVelocityConfig {
            horizon: HORIZON,
            action_dim: DIM,
            cond_dim: 1,
            hidden: vec![16, 16],
            ..MlpVelocityConfig::default()
        }
        .init(&device)
        .unwrap();
        let ddpm = Ddpm::new(DdpmConfig::default()).unwrap();
        let mut trainer = Trainer::new(model, ddpm.clone(), TrainerConfig::default()).unwrap();
        let x = Tensor::<3>::full([8, HORIZON, DIM], 0.3, &device);
        let cond = Tensor::<2>::ones([8, 1], &device);
        let losses: Vec<f64> = (0..3)
            .map(|_| trainer.step(x.clone(), cond.clone()).unwrap().loss)
            .collect();
        let model = trainer.into_model().valid();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let samples = ddpm
            .generate(&model, Tensor::ones([1, 1], &Device::flex()), 4, &mut rng)
            .unwrap();
        (losses, to_vec(samples).unwrap())
    };
    assert_eq!(run(), run());
}

#[test]
fn distillation_targets_are_exact_for_an_exact_teacher() {
    // The point mass's exact predictor is its own perfect student: every round's target
    // is what it already predicts.
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let (x, cond) = point_batch(48);
    let ddpm = Ddpm::new(DdpmConfig::default()).unwrap();
    let oracle = PointOracle { ddpm_steps: 10 };
    for teacher_levels in progressive_rounds(ddpm.schedule(), 10, 1)
        .unwrap()
        .into_iter()
        .take(3)
        .chain(std::iter::once((0..=10).rev().collect()))
    {
        let round = ProgressiveDistillation::new(
            &ddpm,
            PointOracle { ddpm_steps: 10 },
            teacher_levels.clone(),
        )
        .unwrap();
        let loss = round
            .loss(&oracle, x.clone(), cond.clone(), &mut rng)
            .unwrap()
            .diagnostics()
            .unwrap();
        assert!(loss.mse < 1e-6, "{teacher_levels:?}: {}", loss.mse);
        assert_eq!(round.student_levels(), halve_levels(&teacher_levels));
    }
    let fm = FlowMatching::new(FlowMatchingConfig::default()).unwrap();
    let one_step = OneStepDistillation::new(&fm, PointOracle { ddpm_steps: 0 }).unwrap();
    let loss = one_step
        .loss(&PointOracle { ddpm_steps: 0 }, x, cond, &mut rng)
        .unwrap()
        .diagnostics()
        .unwrap();
    assert!(loss.mse < 1e-8, "one-step: {}", loss.mse);
    // A one-step teacher has nothing to teach.
    assert!(
        ProgressiveDistillation::new(&ddpm, PointOracle { ddpm_steps: 10 }, vec![10, 0]).is_err()
    );
    assert!(
        OneStepDistillation::new(
            &OneStepDistillation::<PointOracle>::student(),
            PointOracle { ddpm_steps: 0 }
        )
        .is_err()
    );
}

#[test]
fn progressive_grids_nest() {
    let s = NoiseSchedule::squared_cosine(10).unwrap();
    let rounds = progressive_rounds(&s, 10, 1).unwrap();
    assert_eq!(
        rounds,
        vec![
            vec![10, 8, 6, 4, 2, 0],
            vec![10, 6, 2, 0],
            vec![10, 2, 0],
            vec![10, 0]
        ]
    );
    // Each student's levels are a subset of its teacher's.
    let mut teacher: Vec<usize> = (0..=10).rev().collect();
    for student in &rounds {
        assert!(student.iter().all(|l| teacher.contains(l)));
        teacher = student.clone();
    }
    assert_eq!(
        progressive_rounds(&s, 10, 5).unwrap(),
        vec![vec![10, 8, 6, 4, 2, 0]]
    );
    assert!(progressive_rounds(&s, 10, 10).is_err() && progressive_rounds(&s, 10, 0).is_err());
    // A grid that does not fall from K to 0 is refused.
    for bad in [vec![9, 0], vec![10, 5], vec![10, 10, 0], vec![10]] {
        assert!(
            DdpmSampler::DdimLevels(bad.clone()).levels(&s).is_err(),
            "{bad:?}"
        );
    }
}

/// `Σ (x - target)²` per sample, and its gradient; `rows` changes the answer's length to
/// test the shape check.
struct Quadratic {
    target: f32,
    rows: Option<usize>,
}

impl roamflow_baselines::SampleCost for Quadratic {
    fn cost_and_gradient(&self, x: Tensor<3>) -> roamflow_baselines::Result<(Vec<f32>, Tensor<3>)> {
        let [n, _, _] = x.dims();
        let diff = x.sub_scalar(self.target);
        let costs = to_vec(diff.clone().powi_scalar(2).sum_dim(2).sum_dim(1)).unwrap();
        let grad = diff.mul_scalar(2.0);
        Ok((costs[..self.rows.unwrap_or(n).min(n)].to_vec(), grad))
    }
}

#[test]
fn cost_guidance_moves_samples_down_the_cost_and_leaves_a_flat_cost_alone() {
    use roamflow_baselines::{Guidance, GuidanceConfig, SampleCost};
    let (_, cond) = point_batch(2);
    let model = PointOracle { ddpm_steps: 10 };
    let pull = Quadratic {
        target: -0.2,
        rows: None,
    };
    let flat = Quadratic {
        target: 0.0,
        rows: None,
    };
    let cost_of = |samples: Tensor<4>| {
        let [b, n, t, d] = samples.dims();
        let (costs, _) = pull
            .cost_and_gradient(samples.reshape([b * n, t, d]))
            .unwrap();
        costs.iter().sum::<f32>() / costs.len() as f32
    };
    for sampler in [DdpmSampler::Ancestral, DdpmSampler::Ddim { steps: 5 }] {
        let ddpm = Ddpm::new(DdpmConfig {
            sampler: sampler.clone(),
            ..DdpmConfig::default()
        })
        .unwrap();
        let plain = ddpm
            .generate(&model, cond.clone(), 4, &mut ChaCha8Rng::seed_from_u64(5))
            .unwrap();
        // Unguided samples land on the point (cost 6 · 0.6² = 2.16). The oracle knows the
        // point, so each step's guided estimate is replaced by the point at the next step
        // and only the last step's guidance survives: `steps` moves of `scale` along the
        // unit gradient, `steps · 0.1 / √6` per element toward -0.2.
        assert!((cost_of(plain.clone()) - 2.16).abs() < 1e-3, "{sampler:?}");
        for steps in [1usize, 3] {
            let config = GuidanceConfig {
                scale: 0.1,
                steps_per_level: steps,
            };
            let guided = ddpm
                .generate_guided(
                    &model,
                    cond.clone(),
                    4,
                    &Guidance {
                        cost: &pull,
                        config: &config,
                    },
                    &mut ChaCha8Rng::seed_from_u64(5),
                )
                .unwrap();
            let expected = 6.0 * (0.6 - steps as f32 * 0.1 / 6f32.sqrt()).powi(2);
            let after = cost_of(guided);
            assert!(
                (after - expected).abs() < 1e-3,
                "{sampler:?}, {steps} steps: {after} against {expected}"
            );
        }
        // A cost whose gradient is zero leaves every sample as it was.
        let zero = GuidanceConfig {
            scale: 0.0,
            ..GuidanceConfig::default()
        };
        let same = ddpm
            .generate_guided(
                &model,
                cond.clone(),
                4,
                &Guidance {
                    cost: &flat,
                    config: &zero,
                },
                &mut ChaCha8Rng::seed_from_u64(5),
            )
            .unwrap();
        // (Up to rounding: the DDIM path re-derives the noise from the guided estimate.)
        let gap = to_vec(same)
            .unwrap()
            .iter()
            .zip(to_vec(plain).unwrap())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(gap < 1e-5, "{sampler:?}: {gap}");
    }
    // A cost that answers with the wrong length is an error, and so is a negative scale.
    let ddpm = Ddpm::new(DdpmConfig::default()).unwrap();
    let short = Quadratic {
        target: 0.0,
        rows: Some(1),
    };
    let config = GuidanceConfig::default();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let err = ddpm
        .generate_guided(
            &model,
            cond.clone(),
            4,
            &Guidance {
                cost: &short,
                config: &config,
            },
            &mut rng,
        )
        .unwrap_err();
    assert!(matches!(err, BaselineError::Cost { .. }), "{err}");
    let bad = GuidanceConfig {
        scale: -1.0,
        ..GuidanceConfig::default()
    };
    let err = ddpm
        .generate_guided(
            &model,
            cond,
            4,
            &Guidance {
                cost: &pull,
                config: &bad,
            },
            &mut rng,
        )
        .unwrap_err();
    assert!(err.to_string().contains("guidance.scale"), "{err}");
}
