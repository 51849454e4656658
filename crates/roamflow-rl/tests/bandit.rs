//! The PPO pieces on a task small enough to know the answer: a one-dimensional Gaussian
//! policy `a ~ N(μ, 0.5²)` with reward `-(a - 2)²`, starting at `μ = 0`. Rounds of 64
//! samples, per-batch normalized advantages, four epochs of the clipped objective per
//! round with Adam on `μ`: the return must rise and `μ` reach the optimum.

use burn::module::{Module, Param};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use roamflow_rl::{PpoConfig, clipped_objective, normalize_advantages};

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
    for _round in 0..60 {
        let mu = current_mean(&policy);
        let actions: Vec<f32> = (0..64)
            .map(|_| mu + SIGMA * noise.sample(&mut rng))
            .collect();
        let rewards: Vec<f32> = actions.iter().map(|&a| reward(a)).collect();
        returns.push(rewards.iter().sum::<f32>() / rewards.len() as f32);
        let advantages =
            Tensor::<1>::from_floats(normalize_advantages(&rewards).unwrap().as_slice(), &device);
        let actions = Tensor::<1>::from_floats(actions.as_slice(), &device);
        let old = log_prob(Tensor::from_floats([mu], &device), &actions);
        for _epoch in 0..4 {
            let new = log_prob(policy.mean.val(), &actions);
            let out =
                clipped_objective(new, old.clone(), advantages.clone(), None, &config).unwrap();
            clip_fractions.push(out.clip_fraction);
            let grads = GradientsParams::from_grads(out.loss.backward(), &policy);
            policy = optim.step(0.05, policy, grads);
        }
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
