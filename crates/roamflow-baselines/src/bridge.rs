//! NaviBridger's generator: a denoising diffusion bridge that transports a **prior
//! trajectory** to the expert's, instead of denoising Gaussian noise.
//!
//! NaviBridger (CVPR 2025) trains a Denoising Diffusion Bridge Model (DDBM) whose chain
//! starts at a sample of an informative prior action distribution. Its VE bridge between
//! data `x_0` and the prior sample `x_1` has the marginal
//! `N(u x_1 + (1 - u) x_0, s² u (1 - u))` in the time `u = σ² / σ_max²`, with `s = σ_max`:
//! a Brownian bridge. That process is what this module implements, written in MeanFlow's
//! convention (data at `u = 0`, the prior at `u = 1`):
//!
//! - **Training:** `u` uniform on `[0, 1]`, a prior sample `x_1`, fresh noise `ε`,
//!   `x_u = (1 - u) x_0 + u x_1 + s √(u (1 - u)) ε`; the network (queried at `r = t = u`)
//!   predicts the clean trajectory `x_0`, plain MSE.
//! - **Sampling:** start at a prior sample at `u = 1` and walk a uniform grid of `steps`
//!   levels down to 0 with the bridge's exact posterior given the clean estimate `x̂_0`
//!   (clipped as NoMaD clips): from `u` to `v < u`,
//!   `x_v = x̂_0 + (v / u) (x_u - x̂_0) + s √(v (u - v) / u) ε`; the last step lands on
//!   `x̂_0`. A bridge is Markov, so given `x_u` the prior sample no longer matters.
//!
//! Where this differs from NaviBridger's code, and why:
//! - the sampler is the ancestral posterior walk above, not DDBM's Heun sampler with
//!   churn (`churn_step_ratio 0.33`); it takes the same 10 steps (`num_diffusion_iters`);
//! - the network predicts `x_0` directly, without DDBM's `c_skip` / `c_out` / `c_in`
//!   preconditioning, and `u` is drawn uniformly rather than on a Karras grid;
//! - the noise scale `s` is a setting ([`BridgeConfig::noise_scale`], default 1).
//!   NaviBridger's `σ_max = 10` on actions normalized to `[-1, 1]` gives a mid-bridge noise
//!   of standard deviation 5, which drowns any prior; 1 keeps the prior informative.
//! - the prior is [`TrajectoryPrior`]: a fixed trajectory (one action per dimension,
//!   repeated over the horizon: in the root package, a straight line ahead at cruise
//!   speed) plus Gaussian jitter. That is NaviBridger's `handcraft` prior (a straight-ish
//!   path with angle and length noise) without its heading classifier, so always its
//!   forward class; the learned priors (`StatesPredNet`, the CVAE) are not built.

use burn::tensor::Tensor;
use rand::Rng;
use roamflow_meanflow::util::{randn, tensor_from};
use roamflow_meanflow::{MeanFlowLoss, Objective, VelocityModel};
use serde::{Deserialize, Serialize};

use crate::ddpm::{check_batch, check_condition, regression_loss};
use crate::error::{BaselineError, Result};

/// The prior the bridge starts from: `mean` (one value per action dimension, the same at
/// every waypoint) plus independent Gaussian jitter of standard deviation `std`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrajectoryPrior {
    /// The prior's action per dimension (normalized units). Empty means zero in every
    /// dimension. The root package's NaviBridger sets a straight line ahead.
    pub mean: Vec<f32>,
    /// Standard deviation of the jitter around it (normalized units). Default 0.25.
    pub std: f32,
}

impl Default for TrajectoryPrior {
    fn default() -> Self {
        Self {
            mean: Vec::new(),
            std: 0.25,
        }
    }
}

impl TrajectoryPrior {
    /// `n` prior trajectories `[n, horizon, dims]`.
    pub fn sample(
        &self,
        n: usize,
        horizon: usize,
        dims: usize,
        device: &burn::tensor::Device,
        rng: &mut impl Rng,
    ) -> Result<Tensor<3>> {
        let jitter = randn(rng, [n, horizon, dims], device).mul_scalar(self.std);
        if self.mean.is_empty() {
            return Ok(jitter);
        }
        if self.mean.len() != dims {
            return Err(BaselineError::config(
                "prior.mean",
                format!(
                    "has {} values for an action of {dims} dimensions",
                    self.mean.len()
                ),
            ));
        }
        let mean = tensor_from(self.mean.clone(), [1, 1, dims], device);
        Ok(jitter + mean)
    }
}

/// Settings of NaviBridger's bridge.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BridgeConfig {
    /// Sampling steps. Default 10 (NaviBridger's `num_diffusion_iters`).
    pub steps: usize,
    /// The bridge's noise scale `s` (see the [module docs](self)). Default 1.
    pub noise_scale: f32,
    /// The prior.
    pub prior: TrajectoryPrior,
    /// Clip every clean estimate to `[-clip_range, clip_range]`. Default true (NaviBridger
    /// keeps NoMaD's normalized actions and DDBM's `clip_denoised`).
    pub clip_sample: bool,
    /// The clip's bound. Default 1.
    pub clip_range: f32,
}

impl Default for BridgeConfig {
    fn default() -> Self {
        Self {
            steps: 10,
            noise_scale: 1.0,
            prior: TrajectoryPrior::default(),
            clip_sample: true,
            clip_range: 1.0,
        }
    }
}

impl BridgeConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.steps == 0 {
            return Err(BaselineError::config("steps", "must be >= 1"));
        }
        if !(self.noise_scale.is_finite() && self.noise_scale >= 0.0) {
            return Err(BaselineError::config(
                "noise_scale",
                format!("must be finite and >= 0, got {}", self.noise_scale),
            ));
        }
        if !(self.prior.std.is_finite() && self.prior.std >= 0.0) {
            return Err(BaselineError::config(
                "prior.std",
                format!("must be finite and >= 0, got {}", self.prior.std),
            ));
        }
        if self.prior.mean.iter().any(|m| !m.is_finite()) {
            return Err(BaselineError::config("prior.mean", "must be finite"));
        }
        let c = self.clip_range;
        if self.clip_sample && !(c.is_finite() && c > 0.0) {
            return Err(BaselineError::config(
                "clip_range",
                format!("must be positive, got {c}"),
            ));
        }
        Ok(())
    }
}

/// NaviBridger's diffusion bridge from a prior (see the [module docs](self)).
#[derive(Clone, Debug, PartialEq)]
pub struct Bridge {
    config: BridgeConfig,
}

impl Bridge {
    /// The generator, after checking the configuration.
    pub fn new(config: BridgeConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The configuration.
    pub fn config(&self) -> &BridgeConfig {
        &self.config
    }

    /// Network passes per sample.
    pub fn network_passes(&self) -> usize {
        self.config.steps
    }

    /// The sampling grid, from the prior at 1 down to the data at 0 (`steps + 1` levels).
    pub fn levels(&self) -> Vec<f32> {
        let k = self.config.steps;
        (0..=k).rev().map(|i| i as f32 / k as f32).collect()
    }

    fn clip(&self, x: Tensor<3>) -> Tensor<3> {
        if self.config.clip_sample {
            x.clamp(-self.config.clip_range, self.config.clip_range)
        } else {
            x
        }
    }

    /// `candidates` samples for each of the `B` conditions of `cond: [B, C]`:
    /// `[B, candidates, T, D]`.
    pub fn generate<M: VelocityModel>(
        &self,
        model: &M,
        cond: Tensor<2>,
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Tensor<4>> {
        let (b, shape) = check_condition(model, &cond, candidates)?;
        let device = cond.device();
        let n = b * candidates;
        let mut z = self
            .config
            .prior
            .sample(n, shape.horizon, shape.action_dim, &device, rng)?;
        let s = self.config.noise_scale;
        let levels = self.levels();
        for w in levels.windows(2) {
            let (u, v) = (w[0], w[1]);
            let t = Tensor::<1>::full([b], u, &device);
            let x0 = self.clip(model.forward_candidates(
                z.clone(),
                t.clone(),
                t,
                cond.clone(),
                candidates,
            ));
            if v <= 0.0 {
                z = x0;
                break;
            }
            let mean = x0.clone() + (z - x0).mul_scalar(v / u);
            let std = s * (v * (u - v) / u).sqrt();
            z = mean + randn(rng, [n, shape.horizon, shape.action_dim], &device).mul_scalar(std);
        }
        Ok(z.reshape([b, candidates, shape.horizon, shape.action_dim]))
    }
}

impl Objective for Bridge {
    fn loss<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        rng: &mut impl Rng,
    ) -> roamflow_meanflow::Result<MeanFlowLoss> {
        let b = check_batch(model, &x, &cond)?;
        let [_, h, d] = x.dims();
        let device = x.device();
        let times: Vec<f32> = (0..b).map(|_| rng.random::<f32>()).collect();
        let spread: Vec<f32> = times
            .iter()
            .map(|&u| self.config.noise_scale * (u * (1.0 - u)).sqrt())
            .collect();
        let prior = self
            .config
            .prior
            .sample(b, h, d, &device, rng)
            .map_err(|e| roamflow_meanflow::MeanFlowError::config("prior", e.to_string()))?;
        let e = randn(rng, [b, h, d], &device);
        let t = tensor_from(times, [b], &device);
        let u3 = t.clone().reshape([b, 1, 1]);
        let spread = tensor_from(spread, [b, 1, 1], &device);
        let z = x.clone() * (u3.clone().neg() + 1.0) + prior * u3 + e * spread;
        let pred = model.forward(z, t.clone(), t, cond);
        Ok(regression_loss(pred, x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Module;
    use burn::tensor::Device;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use roamflow_meanflow::ModelShape;
    use roamflow_meanflow::util::to_vec;

    /// Predicts the clean sample `value` everywhere (a point mass's exact predictor).
    #[derive(Module, Debug)]
    struct Constant {
        value: f32,
    }

    impl VelocityModel for Constant {
        fn shape(&self) -> ModelShape {
            ModelShape {
                horizon: 3,
                action_dim: 2,
                cond_dim: 1,
            }
        }

        fn forward(&self, z: Tensor<3>, _r: Tensor<1>, _t: Tensor<1>, _c: Tensor<2>) -> Tensor<3> {
            z.zeros_like().add_scalar(self.value)
        }
    }

    /// Returns its input: the clean estimate is the current state, so the walk only adds
    /// the bridge's noise to the prior sample.
    #[derive(Module, Debug)]
    struct Identity;

    impl VelocityModel for Identity {
        fn shape(&self) -> ModelShape {
            ModelShape {
                horizon: 3,
                action_dim: 2,
                cond_dim: 1,
            }
        }

        fn forward(&self, z: Tensor<3>, _r: Tensor<1>, _t: Tensor<1>, _c: Tensor<2>) -> Tensor<3> {
            z
        }
    }

    #[test]
    fn the_exact_predictor_of_a_point_mass_has_zero_loss_and_the_walk_lands_on_it() {
        let device = Device::flex();
        let bridge = Bridge::new(BridgeConfig {
            prior: TrajectoryPrior {
                mean: vec![0.7, 0.0],
                std: 0.3,
            },
            ..BridgeConfig::default()
        })
        .unwrap();
        let model = Constant { value: 0.4 };
        let x = Tensor::<3>::full([5, 3, 2], 0.4, &device);
        let cond = Tensor::<2>::zeros([5, 1], &device);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let loss = bridge.loss(&model, x, cond.clone(), &mut rng).unwrap();
        assert!(loss.loss.into_scalar::<f32>() < 1e-12);
        let out = to_vec(bridge.generate(&model, cond, 4, &mut rng).unwrap()).unwrap();
        assert_eq!(out.len(), 5 * 4 * 3 * 2);
        assert!(out.iter().all(|v| (v - 0.4).abs() < 1e-6), "{out:?}");
    }

    #[test]
    fn a_noiseless_bridge_keeps_the_prior_sample_under_an_identity_predictor() {
        // With s = 0 and x̂_0 = x_u every step is x_v = x_u: the sample is the prior draw,
        // so the walk starts from the prior (mean 0.5 / -0.25, std 0.1), not from noise.
        let device = Device::flex();
        let bridge = Bridge::new(BridgeConfig {
            noise_scale: 0.0,
            prior: TrajectoryPrior {
                mean: vec![0.5, -0.25],
                std: 0.1,
            },
            ..BridgeConfig::default()
        })
        .unwrap();
        let cond = Tensor::<2>::zeros([1, 1], &device);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let out = to_vec(bridge.generate(&Identity, cond, 2000, &mut rng).unwrap()).unwrap();
        let (mut mean, mut sq) = ([0.0f64; 2], [0.0f64; 2]);
        for (i, v) in out.iter().enumerate() {
            mean[i % 2] += *v as f64;
            sq[i % 2] += (*v as f64).powi(2);
        }
        let n = (out.len() / 2) as f64;
        for (k, want) in [0.5, -0.25].into_iter().enumerate() {
            let m = mean[k] / n;
            let std = (sq[k] / n - m * m).sqrt();
            assert!((m - want).abs() < 0.01, "mean {m} vs {want}");
            assert!((std - 0.1).abs() < 0.01, "std {std}");
        }
    }

    #[test]
    fn the_walk_adds_the_bridge_posterior_variance() {
        // With x̂_0 = 0 the state after the first step from a prior draw x_1 is
        // v x_1 + s √(v (1 - v)) ε: variance v² std² + s² v (1 - v), the bridge's marginal.
        // One step (steps = 2, v = 0.5) checks it.
        let device = Device::flex();
        let bridge = Bridge::new(BridgeConfig {
            steps: 2,
            noise_scale: 0.8,
            prior: TrajectoryPrior {
                mean: vec![],
                std: 0.6,
            },
            clip_sample: false,
            ..BridgeConfig::default()
        })
        .unwrap();
        // Predicts 0 at u = 1 and returns its input at u = 0.5, so the last step keeps the
        // state after the first one.
        let cond = Tensor::<2>::zeros([1, 1], &device);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let out = to_vec(
            bridge
                .generate(&ZeroAbove { threshold: 0.75 }, cond, 20_000, &mut rng)
                .unwrap(),
        )
        .unwrap();
        let (m, var) = moments(&out);
        let want = 0.25 * 0.36 + 0.64 * 0.25;
        assert!(m.abs() < 0.02, "mean {m}");
        assert!((var - want).abs() < 0.02, "variance {var} vs {want}");
    }

    /// One dimension: predicts 0 while `u > threshold`, returns its input from there on.
    #[derive(Module, Debug)]
    struct ZeroAbove {
        threshold: f32,
    }

    impl VelocityModel for ZeroAbove {
        fn shape(&self) -> ModelShape {
            ModelShape {
                horizon: 1,
                action_dim: 1,
                cond_dim: 1,
            }
        }

        fn forward(&self, z: Tensor<3>, _r: Tensor<1>, t: Tensor<1>, _c: Tensor<2>) -> Tensor<3> {
            let keep: Vec<f32> = to_vec(t)
                .unwrap()
                .iter()
                .map(|&u| if u > self.threshold { 0.0 } else { 1.0 })
                .collect();
            let n = keep.len();
            z * tensor_from(keep, [n, 1, 1], &Device::flex())
        }
    }

    /// Mean and variance of samples.
    fn moments(samples: &[f32]) -> (f64, f64) {
        let n = samples.len() as f64;
        let m = samples.iter().map(|v| *v as f64).sum::<f64>() / n;
        let var = samples.iter().map(|v| (*v as f64 - m).powi(2)).sum::<f64>() / n;
        (m, var)
    }

    #[test]
    fn several_steps_keep_the_bridge_marginal_variance() {
        // With x̂_0 = 0 the walk 1 → 0.75 → 0.5 → 0.25 is a Brownian bridge from 0 to the
        // prior draw: at v = 0.25 its variance is v² std² + s² v (1 - v). A wrong v / u or
        // (u - v) / u in any of the three steps misses it.
        let device = Device::flex();
        let (std, s, v) = (0.6f64, 0.8f64, 0.25f64);
        let bridge = Bridge::new(BridgeConfig {
            steps: 4,
            noise_scale: s as f32,
            prior: TrajectoryPrior {
                mean: vec![],
                std: std as f32,
            },
            clip_sample: false,
            ..BridgeConfig::default()
        })
        .unwrap();
        let cond = Tensor::<2>::zeros([1, 1], &device);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let out = to_vec(
            bridge
                .generate(&ZeroAbove { threshold: 0.3 }, cond, 40_000, &mut rng)
                .unwrap(),
        )
        .unwrap();
        let (m, var) = moments(&out);
        let want = v * v * std * std + s * s * v * (1.0 - v);
        assert!(m.abs() < 0.01, "mean {m}");
        assert!((var - want).abs() < 0.01, "variance {var} vs {want}");
    }

    #[test]
    fn the_training_input_is_the_bridge_marginal() {
        // An identity predictor on data x_0 = 0 has the loss E[x_u²] = E[u² std² + s² u (1 -
        // u)] = std² / 3 + s² / 6 over u uniform: it pins the interpolation and the spread.
        let device = Device::flex();
        let (std, s) = (0.6f64, 0.8f64);
        let bridge = Bridge::new(BridgeConfig {
            noise_scale: s as f32,
            prior: TrajectoryPrior {
                mean: vec![],
                std: std as f32,
            },
            ..BridgeConfig::default()
        })
        .unwrap();
        let n = 100_000;
        let x = Tensor::<3>::zeros([n, 1, 1], &device);
        let cond = Tensor::<2>::zeros([n, 1], &device);
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let loss = bridge
            .loss(&ZeroAbove { threshold: 2.0 }, x, cond, &mut rng) // u <= 1: the identity
            .unwrap()
            .loss
            .into_scalar::<f32>() as f64;
        let want = std * std / 3.0 + s * s / 6.0;
        assert!((loss - want).abs() < 0.01, "loss {loss} vs {want}");
    }

    #[test]
    fn bad_settings_and_a_prior_of_the_wrong_width_are_errors() {
        for bad in [
            BridgeConfig {
                steps: 0,
                ..BridgeConfig::default()
            },
            BridgeConfig {
                noise_scale: f32::NAN,
                ..BridgeConfig::default()
            },
            BridgeConfig {
                prior: TrajectoryPrior {
                    mean: vec![],
                    std: -1.0,
                },
                ..BridgeConfig::default()
            },
        ] {
            assert!(Bridge::new(bad).is_err());
        }
        let bridge = Bridge::new(BridgeConfig {
            prior: TrajectoryPrior {
                mean: vec![0.1, 0.2, 0.3],
                std: 0.1,
            },
            ..BridgeConfig::default()
        })
        .unwrap();
        let cond = Tensor::<2>::zeros([1, 1], &Device::flex());
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let err = bridge
            .generate(&Constant { value: 0.0 }, cond, 2, &mut rng)
            .unwrap_err();
        assert!(err.to_string().contains("3 values"), "{err}");
    }
}
