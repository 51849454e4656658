//! The MeanFlow objective: times, target, weight, flow-matching limit, input checks.

use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_meanflow::util::{randn, to_vec};
use roamflow_meanflow::{
    AdaptiveWeight, ErrorReduction, JvpMethod, MeanFlow, MeanFlowConfig, MeanFlowError,
    TimeDistribution, TimeSamples, UnetConfig, VelocityModel,
};

/// The flow-matching loss written out independently: `u(z_t, t, t)` against `v = e - x`,
/// per-row mean squared error, MeanFlow's adaptive weight.
fn flow_matching_per_row<M: VelocityModel>(
    model: &M,
    x: &Tensor<3>,
    cond: &Tensor<2>,
    e: &Tensor<3>,
    t: &[f32],
) -> Vec<f64> {
    let [b, h, d] = x.dims();
    let device = x.device();
    let tt = Tensor::<1>::from_floats(t, &device);
    let t3 = tt.clone().reshape([b, 1, 1]);
    let z = x.clone() * (t3.clone().neg() + 1.0) + e.clone() * t3;
    let u = model.forward(z, tt.clone(), tt, cond.clone());
    let v = e.clone() - x.clone();
    let sq = to_vec((u - v).square()).unwrap();
    sq.chunks(h * d)
        .map(|c| c.iter().map(|x| *x as f64).sum::<f64>() / (h * d) as f64)
        .collect()
}

fn weighted_mean(err: &[f64], w: AdaptiveWeight) -> f64 {
    err.iter()
        .map(|e| e / (e + w.eps).powf(w.power))
        .sum::<f64>()
        / err.len() as f64
}

#[test]
fn with_r_equal_t_the_meanflow_loss_is_the_flow_matching_loss() {
    let device = Device::flex();
    let model = UnetConfig::tiny().init(&device).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let b = 8;
    let x = randn(&mut rng, [b, 8, 2], &device);
    let cond = randn(&mut rng, [b, 16], &device);
    let e = randn(&mut rng, [b, 8, 2], &device);

    for jvp in [
        JvpMethod::Exact,
        JvpMethod::finite_difference(),
        JvpMethod::AlphaFlow { alpha: 0.5 },
    ] {
        let objective = MeanFlow::new(MeanFlowConfig {
            jvp,
            ..MeanFlowConfig::default()
        })
        .unwrap();
        // A mixed batch: rows 0..4 have r < t, rows 4..8 have r = t.
        let t = vec![0.9, 0.7, 0.5, 0.3, 0.8, 0.6, 0.4, 0.2];
        let r = vec![0.1, 0.2, 0.3, 0.05, 0.8, 0.6, 0.4, 0.2];
        let times = TimeSamples { r, t: t.clone() };
        let loss = objective
            .loss_with(&model, x.clone(), cond.clone(), e.clone(), &times)
            .unwrap();
        // The split by target kind: rows 4..8 are the fixed-target (flow-matching) ones.
        assert_eq!(
            loss.model_dependent_target,
            [true, true, true, true, false, false, false, false]
        );
        let ((fixed, fixed_n), (dependent, dependent_n)) = loss.error_by_target_kind().unwrap();
        assert_eq!((fixed_n, dependent_n), (4, 4));
        let fm_rows = flow_matching_per_row(&model, &x, &cond, &e, &t);
        let fm_fixed: f64 = fm_rows[4..].iter().sum();
        assert!(
            (fixed - fm_fixed).abs() / fm_fixed < 1e-5,
            "{fixed} vs {fm_fixed}"
        );
        let all: f64 = to_vec(loss.per_sample_error.clone())
            .unwrap()
            .iter()
            .map(|&v| v as f64)
            .sum();
        assert!((fixed + dependent - all).abs() / all < 1e-5);
        let mf_rows: Vec<f64> = to_vec(loss.per_sample_error)
            .unwrap()
            .into_iter()
            .map(f64::from)
            .collect();
        for row in 4..8 {
            let rel = (mf_rows[row] - fm_rows[row]).abs() / fm_rows[row];
            assert!(
                rel < 1e-6,
                "{jvp:?} row {row}: {} vs {}",
                mf_rows[row],
                fm_rows[row]
            );
        }
        // The r < t rows really use a different target.
        for row in 0..4 {
            let rel = (mf_rows[row] - fm_rows[row]).abs() / fm_rows[row];
            assert!(rel > 1e-3, "{jvp:?} row {row} did not change: {rel}");
        }

        // An all r = t batch: the whole loss is the flow-matching loss.
        let times = TimeSamples {
            r: t.clone(),
            t: t.clone(),
        };
        let loss = objective
            .loss_with(&model, x.clone(), cond.clone(), e.clone(), &times)
            .unwrap();
        // No row depends on the model: every error is a fixed-target one.
        assert_eq!(loss.model_dependent_target, [false; 8]);
        assert_eq!(loss.share_r_neq_t(), 0.0);
        let ((_, fixed_n), (_, dependent_n)) = loss.error_by_target_kind().unwrap();
        assert_eq!((fixed_n, dependent_n), (8, 0));
        let d = loss.diagnostics().unwrap();
        let expected = weighted_mean(&fm_rows, objective.config().adaptive_weight);
        assert!(
            (d.loss - expected).abs() / expected < 1e-5,
            "{jvp:?}: {} vs {expected}",
            d.loss
        );
        assert_eq!(d.share_r_neq_t, 0.0);
    }
}

#[test]
fn adaptive_weight_and_reductions_follow_their_formulas() {
    let device = Device::flex();
    let model = UnetConfig::tiny().init(&device).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let b = 6;
    let x = randn(&mut rng, [b, 8, 2], &device);
    let cond = randn(&mut rng, [b, 16], &device);
    let e = randn(&mut rng, [b, 8, 2], &device);
    let t = vec![0.9, 0.7, 0.5, 0.3, 0.8, 0.6];
    let times = TimeSamples {
        r: t.clone(),
        t: t.clone(),
    };
    let fm_rows = flow_matching_per_row(&model, &x, &cond, &e, &t);
    for (power, eps) in [(0.0, 1e-3), (0.5, 1e-3), (1.0, 1e-2)] {
        let w = AdaptiveWeight { power, eps };
        for reduction in [ErrorReduction::Mean, ErrorReduction::Sum] {
            let config = MeanFlowConfig {
                adaptive_weight: w,
                reduction,
                ..MeanFlowConfig::default()
            };
            let loss = MeanFlow::new(config)
                .unwrap()
                .loss_with(&model, x.clone(), cond.clone(), e.clone(), &times)
                .unwrap();
            let scale = if reduction == ErrorReduction::Sum {
                16.0
            } else {
                1.0
            };
            let rows: Vec<f64> = fm_rows.iter().map(|r| r * scale).collect();
            let d = loss.diagnostics().unwrap();
            let expected = weighted_mean(&rows, w);
            assert!(
                (d.loss - expected).abs() / expected < 1e-5,
                "p={power} {reduction:?}: {} vs {expected}",
                d.loss
            );
            let mse = rows.iter().sum::<f64>() / b as f64;
            assert!((d.mse - mse).abs() / mse < 1e-5);
        }
    }
}

#[test]
fn the_time_sampler_honours_the_share_and_the_order() {
    let objective = MeanFlow::new(MeanFlowConfig {
        ratio_r_neq_t: 0.25,
        ..MeanFlowConfig::default()
    })
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let s = objective.sample_times(4000, &mut rng);
    assert_eq!(s.count_r_neq_t(), 1000);
    assert!(
        s.r.iter()
            .zip(&s.t)
            .all(|(r, t)| 0.0 < *r && r <= t && *t < 1.0)
    );
    // t is the larger of two logit-normal(-0.4, 1) draws: its median is the logistic of the
    // normal's 70.7 % quantile, -0.4 + 0.545 = 0.145 -> 0.536.
    let mut t = s.t.clone();
    t.sort_by(f32::total_cmp);
    let median = t[2000];
    assert!((median - 0.536).abs() < 0.02, "median of t = {median}");
    // Same seed, same times.
    let again = objective.sample_times(4000, &mut ChaCha8Rng::seed_from_u64(4));
    assert_eq!(again, s);

    let uniform = MeanFlow::new(MeanFlowConfig {
        time_distribution: TimeDistribution::Uniform,
        ratio_r_neq_t: 1.0,
        ..MeanFlowConfig::default()
    })
    .unwrap();
    let s = uniform.sample_times(20000, &mut rng);
    let mean_t = s.t.iter().map(|x| *x as f64).sum::<f64>() / 20000.0;
    let mean_r = s.r.iter().map(|x| *x as f64).sum::<f64>() / 20000.0;
    // max and min of two uniforms: means 2/3 and 1/3.
    assert!((mean_t - 2.0 / 3.0).abs() < 0.01, "{mean_t}");
    assert!((mean_r - 1.0 / 3.0).abs() < 0.01, "{mean_r}");
    assert_eq!(s.count_r_neq_t(), 20000);
}

#[test]
fn diagnostics_report_the_target_and_share() {
    let device = Device::flex();
    let model = UnetConfig::tiny().init(&device).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let x = randn(&mut rng, [10, 8, 2], &device);
    let cond = randn(&mut rng, [10, 16], &device);
    let e = randn(&mut rng, [10, 8, 2], &device);
    let t: Vec<f32> = (0..10).map(|i| 0.1 + 0.08 * i as f32).collect();
    let times = TimeSamples { r: t.clone(), t };
    let loss = MeanFlow::new(MeanFlowConfig::default())
        .unwrap()
        .loss_with(&model, x.clone(), cond, e.clone(), &times)
        .unwrap();
    let d = loss.diagnostics().unwrap();
    // All rows r = t: the target is v = e - x.
    let v = to_vec(e - x).unwrap();
    let mean_abs = v.iter().map(|x| x.abs() as f64).sum::<f64>() / v.len() as f64;
    assert!((d.mean_abs_target - mean_abs).abs() < 1e-5);
    assert_eq!(d.share_r_neq_t, 0.0);

    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let objective = MeanFlow::new(MeanFlowConfig {
        ratio_r_neq_t: 0.5,
        ..MeanFlowConfig::default()
    })
    .unwrap();
    let x = randn(&mut rng, [10, 8, 2], &device);
    let cond = randn(&mut rng, [10, 16], &device);
    let d = objective
        .loss(&model, x, cond, &mut rng)
        .unwrap()
        .diagnostics()
        .unwrap();
    assert_eq!(d.share_r_neq_t, 0.5);
    assert!(d.loss.is_finite() && d.loss > 0.0);
}

#[test]
fn bad_inputs_and_configs_are_errors() {
    let device = Device::flex();
    let model = UnetConfig::tiny().init(&device).unwrap();
    let objective = MeanFlow::new(MeanFlowConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let x = Tensor::<3>::zeros([2, 8, 2], &device);
    let cond = Tensor::<2>::zeros([2, 16], &device);

    let wrong_t = Tensor::<3>::zeros([2, 6, 2], &device);
    assert!(matches!(
        objective.loss(&model, wrong_t, cond.clone(), &mut rng),
        Err(MeanFlowError::Shape { .. })
    ));
    let wrong_c = Tensor::<2>::zeros([2, 15], &device);
    assert!(matches!(
        objective.loss(&model, x.clone(), wrong_c, &mut rng),
        Err(MeanFlowError::Shape { .. })
    ));
    let nan_c = Tensor::<2>::from_floats([[f32::NAN; 16], [0.0; 16]], &device);
    assert!(matches!(
        objective.loss(&model, x.clone(), nan_c, &mut rng),
        Err(MeanFlowError::NonFinite { .. })
    ));
    let bad_times = TimeSamples {
        r: vec![0.5, 0.2],
        t: vec![0.4, 0.3],
    };
    assert!(
        objective
            .loss_with(&model, x.clone(), cond.clone(), x.clone(), &bad_times)
            .is_err()
    );
    let short = TimeSamples {
        r: vec![0.1],
        t: vec![0.3],
    };
    assert!(
        objective
            .loss_with(&model, x.clone(), cond, x, &short)
            .is_err()
    );

    for bad in [
        MeanFlowConfig {
            ratio_r_neq_t: 1.5,
            ..MeanFlowConfig::default()
        },
        MeanFlowConfig {
            adaptive_weight: AdaptiveWeight {
                power: -1.0,
                eps: 1e-3,
            },
            ..MeanFlowConfig::default()
        },
        MeanFlowConfig {
            adaptive_weight: AdaptiveWeight {
                power: 0.5,
                eps: 0.0,
            },
            ..MeanFlowConfig::default()
        },
        MeanFlowConfig {
            time_distribution: TimeDistribution::LogitNormal {
                mean: 0.0,
                std: 0.0,
            },
            ..MeanFlowConfig::default()
        },
        MeanFlowConfig {
            jvp: JvpMethod::AlphaFlow { alpha: 0.0 },
            ..MeanFlowConfig::default()
        },
    ] {
        assert!(matches!(
            MeanFlow::new(bad),
            Err(MeanFlowError::InvalidConfig { .. })
        ));
    }
}

#[test]
fn configs_round_trip_through_json() {
    let config = MeanFlowConfig {
        jvp: JvpMethod::AlphaFlow { alpha: 0.3 },
        ..MeanFlowConfig::default()
    };
    let json = serde_json::to_string(&config).unwrap();
    assert_eq!(
        serde_json::from_str::<MeanFlowConfig>(&json).unwrap(),
        config
    );
    // Missing fields take their documented defaults.
    let partial: MeanFlowConfig = serde_json::from_str(r#"{"ratio_r_neq_t": 0.25}"#).unwrap();
    assert_eq!(
        partial,
        MeanFlowConfig {
            ratio_r_neq_t: 0.25,
            ..MeanFlowConfig::default()
        }
    );
    let unet = UnetConfig::small();
    let json = serde_json::to_string(&unet).unwrap();
    assert_eq!(serde_json::from_str::<UnetConfig>(&json).unwrap(), unet);
}
