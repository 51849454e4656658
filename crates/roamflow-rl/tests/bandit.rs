//! The PPO pieces on a task small enough to know the answer: a one-dimensional Gaussian
//! policy `a ~ N(μ, 0.5²)` with reward `-(a - 2)²`, starting at `μ = 0`. Rounds of 64
//! samples into a rollout buffer, GAE, then an update of four epochs of the clipped
//! objective with Adam on `μ`: the return must rise and `μ` reach the optimum.

use burn::module::{Module, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use roamflow_rl::{
    EpisodeEnd, GaeConfig, MinibatchReport, PpoConfig, RolloutBuffer, Transition, UpdateConfig,
    clipped_objective, run_update,
};

#[derive(Module, Debug)]
struct Gaussian {
    mean: Param<Tensor<1>>,
}

const SIGMA: f32 = 0.5;
const TARGET: f32 = 2.0;

fn reward(a: f32) -> f32 {
    -(a - TARGET).powi(2)
}

/// `log N(a; mean, σ²)` up to a constant, for every action.
fn log_prob(mean: Tensor<1>, actions: &Tensor<1>) -> Tensor<1> {
    let n = actions.dims()[0];
    let z = (actions.clone() - mean.expand([n])).div_scalar(SIGMA);
    z.powi_scalar(2).mul_scalar(-0.5)
}

#[test]
fn ppo_raises_the_return_of_a_gaussian_bandit() {
    let device = Device::flex().autodiff();
    let mut policy = Gaussian {
        mean: Param::from_tensor(Tensor::<1>::from_floats([0.0], &device)),
    };
    let mut optim = AdamConfig::new().init();
    let config = PpoConfig {
        clip: 0.2,
        ..PpoConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let noise = Normal::new(0.0f32, 1.0).unwrap();
    let current_mean = |p: &Gaussian| -> f32 {
        p.mean
            .val()
            .into_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .unwrap()[0]
    };
    let mut returns = Vec::new();
    let mut clip_fractions = Vec::new();
    let update = UpdateConfig {
        epochs: 4,
        minibatch_size: 64,
        target_kl: None,
        normalize_advantages: true,
    };
    for round in 0..60 {
        let mu = current_mean(&policy);
        // One-step episodes: every transition terminates, and with a zero critic GAE's
        // advantage is the reward, normalized over the rollout by the update.
        let mut buffer = RolloutBuffer::new();
        let mut total = 0.0;
        for _ in 0..64 {
            let a = mu + SIGMA * noise.sample(&mut rng);
            let old_log_prob = -0.5 * ((a - mu) / SIGMA).powi(2);
            total += reward(a);
            buffer
                .push(Transition {
                    payload: a,
                    old_log_prob,
                    reward: reward(a),
                    value: 0.0,
                    end: EpisodeEnd::Terminated,
                })
                .unwrap();
        }
        returns.push(total / 64.0);
        let rollout = buffer.finish(0.0, &GaeConfig::default()).unwrap();
        run_update(&rollout, &update, round, true, |mb| {
            let pick = |f: fn(&Transition<f32>) -> f32| -> Vec<f32> {
                mb.indices
                    .iter()
                    .map(|&i| f(&rollout.transitions[i]))
                    .collect()
            };
            let actions = Tensor::<1>::from_floats(pick(|t| t.payload).as_slice(), &device);
            let old = Tensor::<1>::from_floats(pick(|t| t.old_log_prob).as_slice(), &device);
            let advantages = Tensor::<1>::from_floats(mb.advantages.as_slice(), &device);
            let new = log_prob(policy.mean.val(), &actions);
            let out = clipped_objective(new, old, advantages, None, &config)?;
            clip_fractions.push(out.clip_fraction);
            let grads = GradientsParams::from_grads(out.loss.backward(), &policy);
            policy = optim.step(0.05, policy.clone(), grads);
            Ok(MinibatchReport {
                approx_kl: out.approx_kl,
            })
        })
        .unwrap();
    }
    let mu = current_mean(&policy);
    let first = returns[0];
    let last = returns[returns.len() - 5..].iter().sum::<f32>() / 5.0;
    eprintln!("return {first} -> {last}, mean {mu}");
    // From μ = 0 the expected return is -(4 + σ²) = -4.25; at the optimum -σ² = -0.25.
    assert!(first < -3.0, "first round's return {first}");
    assert!(last > -0.6, "last rounds' return {last} (first {first})");
    assert!((mu - TARGET).abs() < 0.25, "μ = {mu}");
    // The clip took part: some later epochs of a round pushed ratios out of 1 ± ε.
    assert!(clip_fractions.iter().any(|&c| c > 0.0));
}
