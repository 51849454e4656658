//! The stochastic transport: chain sampling, log-probability, entropy, PPO ratio.

use std::f64::consts::PI;

use burn::module::Param;
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_meanflow::util::{randn, to_vec};
use roamflow_meanflow::{
    ConditionalUnet1D, Exploration, MeanFlowError, ModelShape, NoiseHeadConfig, Sampler,
    StochasticPolicy, TransportConfig, UnetConfig, VelocityModel,
};

const T: usize = 8;
const D: usize = 2;
const C: usize = 16;

/// A policy whose noise head has random (not zero) output weights, so σ varies with the
/// condition and the step.
fn policy(steps: usize, use_state: bool, device: &Device) -> StochasticPolicy<ConditionalUnet1D> {
    let velocity = UnetConfig::tiny().init(device).unwrap();
    let mut noise = NoiseHeadConfig {
        use_state,
        ..NoiseHeadConfig::default()
    }
    .init(velocity.shape(), device)
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let [a, b] = noise.net.output.weight.dims();
    noise.net.output.weight = Param::from_tensor(randn(&mut rng, [a, b], device));
    let config = TransportConfig {
        steps,
        ..TransportConfig::default()
    };
    StochasticPolicy::new(velocity, noise, config).unwrap()
}

fn state(states: &Tensor<4>, k: usize) -> Tensor<3> {
    let [b, _, h, d] = states.dims();
    states
        .clone()
        .slice([0..b, k..k + 1, 0..h, 0..d])
        .reshape([b, h, d])
}

/// `log π` of stored chains, summed in f64 from the network's means and σ.
fn reference_log_prob(
    policy: &StochasticPolicy<ConditionalUnet1D>,
    states: &Tensor<4>,
    cond: &Tensor<2>,
) -> (Vec<f64>, Vec<f64>) {
    let [b, k1, _, _] = states.dims();
    let device = states.device();
    let grid = policy.time_grid();
    let n = T * D;
    let gauss = |x: f64, mu: f64, log_sigma: f64| {
        let z = (x - mu) / log_sigma.exp();
        -0.5 * z * z - log_sigma - 0.5 * (2.0 * PI).ln()
    };
    let x0 = to_vec(state(states, 0)).unwrap();
    let mut lp: Vec<f64> = (0..b)
        .map(|i| {
            x0[i * n..(i + 1) * n]
                .iter()
                .map(|x| gauss(*x as f64, 0.0, 0.0))
                .sum()
        })
        .collect();
    let mut ent = vec![n as f64 * (0.5 + 0.5 * (2.0 * PI).ln()); b];
    for k in 0..k1 - 1 {
        let (t, r) = (grid[k], grid[k + 1]);
        let x = state(states, k);
        let u = policy.velocity.forward(
            x.clone(),
            Tensor::full([b], r, &device),
            Tensor::full([b], t, &device),
            cond.clone(),
        );
        let mean = to_vec(x.clone() - u.mul_scalar(t - r)).unwrap();
        let log_sigma = to_vec(policy.noise.log_sigma(x, cond.clone(), t, r)).unwrap();
        let next = to_vec(state(states, k + 1)).unwrap();
        for i in 0..b {
            for j in i * n..(i + 1) * n {
                lp[i] += gauss(next[j] as f64, mean[j] as f64, log_sigma[j] as f64);
                ent[i] += 0.5 + 0.5 * (2.0 * PI).ln() + log_sigma[j] as f64;
            }
        }
    }
    let norm = (k1 * n) as f64;
    (
        lp.into_iter().map(|x| x / norm).collect(),
        ent.into_iter().map(|x| x / norm).collect(),
    )
}

fn close(a: &[f32], b: &[f64], rel: f64) {
    for (x, y) in a.iter().zip(b) {
        let err = (*x as f64 - y).abs() / y.abs().max(1e-3);
        assert!(err < rel, "{x} vs {y} (rel. error {err:.2e})");
    }
}

#[test]
fn chain_log_prob_equals_an_independent_f64_sum() {
    let device = Device::flex();
    for (steps, use_state) in [(1, false), (3, false), (3, true)] {
        let policy = policy(steps, use_state, &device);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let cond = randn(&mut rng, [5, C], &device);
        let chain = policy
            .sample(cond.clone(), Exploration::Stochastic, &mut rng)
            .unwrap();
        assert_eq!(chain.states.dims(), [5, steps + 1, T, D]);
        let (lp_ref, ent_ref) = reference_log_prob(&policy, &chain.states, &cond);

        let sampled = to_vec(chain.log_prob.clone().unwrap()).unwrap();
        close(&sampled, &lp_ref, 1e-5);
        let recomputed = policy.log_prob(chain.states.clone(), cond.clone()).unwrap();
        close(&to_vec(recomputed.log_prob).unwrap(), &lp_ref, 1e-5);
        close(&to_vec(recomputed.entropy).unwrap(), &ent_ref, 1e-5);
        // σ varies (the reference is not a constant-σ special case).
        let ls = to_vec(
            policy
                .noise
                .log_sigma(state(&chain.states, 0), cond, 1.0, 0.0),
        )
        .unwrap();
        assert!(ls.iter().any(|x| (x - ls[0]).abs() > 1e-3));
    }
}

#[test]
fn a_tuples_log_prob_is_the_mean_of_its_chains_under_its_own_condition() {
    let device = Device::flex();
    let policy = policy(1, false, &device);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (tuples, chains) = (3, 4);
    // Conditions far apart, so that a chain scored under another tuple's condition shows.
    let cond = randn(&mut rng, [tuples, C], &device).mul_scalar(5.0);
    let mut states = Vec::new();
    let mut expected = Vec::new();
    for b in 0..tuples {
        let own = cond.clone().slice([b..b + 1, 0..C]).expand([chains, C]);
        let chain = policy
            .sample(own.clone(), Exploration::Stochastic, &mut rng)
            .unwrap();
        let each = to_vec(policy.log_prob(chain.states.clone(), own).unwrap().log_prob).unwrap();
        expected.push(each.iter().map(|&v| v as f64).sum::<f64>() / chains as f64);
        states.push(chain.states);
    }
    let states = Tensor::cat(states, 0);
    let tuple = policy
        .tuple_log_prob(states.clone(), cond.clone(), chains)
        .unwrap();
    close(&to_vec(tuple.log_prob).unwrap(), &expected, 1e-5);
    assert_eq!(tuple.entropy.dims(), [tuples]);
    // The rows as one flat batch under the wrong conditions give other figures.
    let wrong = cond
        .clone()
        .reshape([1, tuples, C])
        .expand([chains, tuples, C])
        .reshape([tuples * chains, C]);
    let flat = to_vec(policy.log_prob(states.clone(), wrong).unwrap().log_prob).unwrap();
    let wrong_mean: Vec<f64> = flat
        .chunks(chains)
        .map(|c| c.iter().map(|&v| v as f64).sum::<f64>() / chains as f64)
        .collect();
    assert!(
        wrong_mean
            .iter()
            .zip(&expected)
            .any(|(a, b)| (a - b).abs() > 1e-3),
        "the conditions do not matter: the test cannot see a misplaced one"
    );
    // A row count that is not tuples x chains is an error.
    assert!(policy.tuple_log_prob(states, cond, 5).is_err());
}

#[test]
fn unnormalized_log_prob_is_the_plain_sum() {
    let device = Device::flex();
    let mut p = policy(2, false, &device);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let cond = randn(&mut rng, [3, C], &device);
    let chain = p
        .sample(cond.clone(), Exploration::Stochastic, &mut rng)
        .unwrap();
    let normalized = to_vec(
        p.log_prob(chain.states.clone(), cond.clone())
            .unwrap()
            .log_prob,
    )
    .unwrap();
    p = StochasticPolicy::new(
        p.velocity,
        p.noise,
        TransportConfig {
            steps: 2,
            normalize_log_prob: false,
            ..TransportConfig::default()
        },
    )
    .unwrap();
    let raw = to_vec(p.log_prob(chain.states, cond).unwrap().log_prob).unwrap();
    for (n, r) in normalized.iter().zip(&raw) {
        let expected = *n as f64 * (3 * T * D) as f64;
        assert!(
            (*r as f64 - expected).abs() < 1e-4 * expected.abs(),
            "{r} vs {expected}"
        );
    }
}

#[test]
fn ppo_ratio_under_the_same_parameters_is_exactly_one() {
    let device = Device::flex();
    let ad = device.clone().autodiff();
    for steps in [1, 4] {
        // The learner lives on the autodiff device; rollouts use its `valid()` copy.
        let learner = policy(steps, true, &ad);
        let actor = burn::module::Module::valid(&learner);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let cond = randn(&mut rng, [7, C], &device);
        let chain = actor
            .sample(cond.clone(), Exploration::Stochastic, &mut rng)
            .unwrap();
        let old = chain.log_prob.clone().unwrap();

        let new = learner
            .log_prob(chain.states.clone(), cond.clone())
            .unwrap()
            .log_prob;
        let ratio = to_vec((new.clone() - old.clone().autodiff()).exp()).unwrap();
        assert!(
            ratio.iter().all(|r| *r == 1.0),
            "K = {steps}: ratios {ratio:?}"
        );
        assert_eq!(to_vec(new.clone()).unwrap(), to_vec(old).unwrap());

        // The recomputation carries gradients into both the velocity net and the noise head.
        let grads = new.sum().backward();
        let g_noise = learner.noise.net.output.weight.val().grad(&grads).unwrap();
        let g_vel = learner
            .velocity
            .final_conv
            .weight
            .val()
            .grad(&grads)
            .unwrap();
        assert!(to_vec(g_noise.abs().sum()).unwrap()[0] > 0.0);
        assert!(to_vec(g_vel.abs().sum()).unwrap()[0] > 0.0);
    }
}

#[test]
fn noise_off_is_the_deterministic_sampler_exactly() {
    let device = Device::flex();
    for steps in [1, 3] {
        let policy = policy(steps, false, &device);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let cond = randn(&mut rng, [4, C], &device);
        let x0 = randn(&mut rng, [4, T, D], &device);
        let chain = policy
            .sample_from(
                x0.clone(),
                cond.clone(),
                Exploration::Deterministic,
                &mut rng,
            )
            .unwrap();
        assert!(chain.log_prob.is_none());
        let sampled = Sampler::MeanFlow { steps }
            .run(&policy.velocity, x0.clone(), cond.clone())
            .unwrap();
        assert_eq!(to_vec(chain.action()).unwrap(), to_vec(sampled).unwrap());
        assert_eq!(
            to_vec(state(&chain.states, 0)).unwrap(),
            to_vec(x0.clone()).unwrap()
        );

        // With noise on, the same start gives another trajectory.
        let noisy = policy
            .sample_from(x0, cond, Exploration::Stochastic, &mut rng)
            .unwrap();
        assert_ne!(
            to_vec(noisy.action()).unwrap(),
            to_vec(chain.action()).unwrap()
        );
    }
}

#[test]
fn sigma_stays_in_its_range_and_noise_is_clipped() {
    let device = Device::flex();
    let velocity = UnetConfig::tiny().init(&device).unwrap();
    let config = NoiseHeadConfig::default();
    let mut noise = config.init(velocity.shape(), &device).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let cond = randn(&mut rng, [64, C], &device).mul_scalar(3.0);
    let x = randn(&mut rng, [64, T, D], &device);

    // A fresh head (zero output layer) gives the geometric mean of the bounds.
    let s0 = to_vec(noise.log_sigma(x.clone(), cond.clone(), 1.0, 0.0).exp()).unwrap();
    let mid = (config.sigma_min * config.sigma_max).sqrt();
    assert!(
        s0.iter().all(|s| (s - mid).abs() < 1e-6),
        "{} vs {mid}",
        s0[0]
    );

    // Large random output weights saturate the squashing at both ends, never beyond.
    let [a, b] = noise.net.output.weight.dims();
    noise.net.output.weight = Param::from_tensor(randn(&mut rng, [a, b], &device).mul_scalar(50.0));
    let s = to_vec(noise.log_sigma(x, cond.clone(), 0.5, 0.25).exp()).unwrap();
    let (lo, hi) = s
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, h), x| (l.min(*x), h.max(*x)));
    assert!(
        lo >= config.sigma_min * (1.0 - 1e-6) && hi <= config.sigma_max * (1.0 + 1e-6),
        "[{lo}, {hi}]"
    );
    assert!(lo < 0.081 && hi > 0.139, "the range is used: [{lo}, {hi}]");
    assert_eq!(noise.sigma_range().0, config.sigma_min.ln().exp());

    // noise_clip bounds |x_1 - μ_0| by clip · σ.
    let clip = 0.5;
    let policy = StochasticPolicy::new(
        velocity,
        noise,
        TransportConfig {
            steps: 1,
            noise_clip: Some(clip),
            ..TransportConfig::default()
        },
    )
    .unwrap();
    let x0 = randn(&mut rng, [64, T, D], &device);
    let det = policy
        .sample_from(
            x0.clone(),
            cond.clone(),
            Exploration::Deterministic,
            &mut rng,
        )
        .unwrap();
    let sto = policy
        .sample_from(x0, cond, Exploration::Stochastic, &mut rng)
        .unwrap();
    let diff = to_vec((sto.action() - det.action()).abs()).unwrap();
    let max = diff.iter().cloned().fold(0.0f32, f32::max);
    assert!(
        max <= clip * config.sigma_max * 1.0001,
        "max deviation {max}"
    );
    assert!(max > 0.5 * clip * config.sigma_min);
}

#[test]
fn same_seed_same_chain() {
    let device = Device::flex();
    let policy = policy(2, false, &device);
    let cond = randn(&mut ChaCha8Rng::seed_from_u64(1), [3, C], &device);
    let a = policy
        .sample(
            cond.clone(),
            Exploration::Stochastic,
            &mut ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
    let b = policy
        .sample(
            cond.clone(),
            Exploration::Stochastic,
            &mut ChaCha8Rng::seed_from_u64(2),
        )
        .unwrap();
    let c = policy
        .sample(
            cond,
            Exploration::Stochastic,
            &mut ChaCha8Rng::seed_from_u64(3),
        )
        .unwrap();
    assert_eq!(to_vec(a.states.clone()).unwrap(), to_vec(b.states).unwrap());
    assert_ne!(to_vec(a.states).unwrap(), to_vec(c.states).unwrap());
}

#[test]
fn mismatched_parts_and_chains_are_errors() {
    let device = Device::flex();
    let velocity = UnetConfig::tiny().init(&device).unwrap();
    let other = ModelShape {
        horizon: 8,
        action_dim: 2,
        cond_dim: 32,
    };
    let noise = NoiseHeadConfig::default().init(other, &device).unwrap();
    assert!(matches!(
        StochasticPolicy::new(velocity, noise, TransportConfig::default()),
        Err(MeanFlowError::InvalidConfig { .. })
    ));
    assert!(
        NoiseHeadConfig {
            sigma_min: 0.2,
            sigma_max: 0.1,
            ..NoiseHeadConfig::default()
        }
        .init(other, &device)
        .is_err()
    );

    let policy = policy(2, false, &device);
    let cond = Tensor::<2>::zeros([2, C], &device);
    let wrong_k = Tensor::<4>::zeros([2, 4, T, D], &device);
    assert!(matches!(
        policy.log_prob(wrong_k, cond.clone()),
        Err(MeanFlowError::Shape { .. })
    ));
    let nan = Tensor::<4>::full([2, 3, T, D], f32::NAN, &device);
    assert!(matches!(
        policy.log_prob(nan, cond),
        Err(MeanFlowError::NonFinite { .. })
    ));
    let v = UnetConfig::tiny().init(&device).unwrap();
    let n = NoiseHeadConfig::default().init(v.shape(), &device).unwrap();
    assert!(
        StochasticPolicy::new(
            v,
            n,
            TransportConfig {
                steps: 0,
                ..TransportConfig::default()
            }
        )
        .is_err()
    );
}
