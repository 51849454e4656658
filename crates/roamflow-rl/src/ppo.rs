//! The clipped PPO objective (Schulman et al., 2017) for policies whose action is a whole
//! sampled chain, with the chain's log-probability normalized as ReinFlow does.
//!
//! A MeanFlow action is 8 waypoints x 2 coordinates drawn through K transport steps: its
//! log-probability is a sum over 16 K Gaussian dimensions, and the ratio of two such sums
//! explodes. ReinFlow divides the chain's log-probability by the number of steps and of
//! action dimensions ([`normalized_log_prob`]) and clamps the log-ratio before the
//! exponent ([`PpoConfig::log_ratio_clamp`]); one ratio then covers the whole chain.
//! Advantages are normalized per batch ([`normalize_advantages`]).

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use crate::error::{Result, RlError, check_finite};

/// Settings of the clipped objective.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// The clip ε: ratios outside `[1 - ε, 1 + ε]` stop pulling. Default 0.01 (ReinFlow's
    /// `clip_ploss_coef`; the 0.2 of PPO on Gym is far too loose for a fine-tune).
    pub clip: f32,
    /// The normalized log-ratio is clamped to `±log_ratio_clamp` before the exponent.
    /// Default 1 (ReinFlow).
    pub log_ratio_clamp: f32,
    /// Weight of an entropy bonus (subtracted from the loss). Default 0 (ReinFlow's advice
    /// for visual tasks).
    pub entropy_coef: f32,
}

impl Default for PpoConfig {
    fn default() -> Self {
        Self {
            clip: 0.01,
            log_ratio_clamp: 1.0,
            entropy_coef: 0.0,
        }
    }
}

impl PpoConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        if !(self.clip > 0.0 && self.clip < 1.0) {
            return Err(RlError::InvalidConfig {
                field: "ppo.clip",
                reason: format!("must be in (0, 1), got {}", self.clip),
            });
        }
        if !(self.log_ratio_clamp.is_finite() && self.log_ratio_clamp > 0.0) {
            return Err(RlError::InvalidConfig {
                field: "ppo.log_ratio_clamp",
                reason: format!("must be positive, got {}", self.log_ratio_clamp),
            });
        }
        if !self.entropy_coef.is_finite() {
            return Err(RlError::InvalidConfig {
                field: "ppo.entropy_coef",
                reason: format!("must be finite, got {}", self.entropy_coef),
            });
        }
        Ok(())
    }
}

/// A chain's log-probability per dimension and step: `sum / (steps * action_dims)`.
pub fn normalized_log_prob(sum: Tensor<1>, steps: usize, action_dims: usize) -> Result<Tensor<1>> {
    if steps == 0 || action_dims == 0 {
        return Err(RlError::InvalidConfig {
            field: "normalized_log_prob",
            reason: format!(
                "steps ({steps}) and action dimensions ({action_dims}) must be positive"
            ),
        });
    }
    Ok(sum.div_scalar((steps * action_dims) as f32))
}

/// Advantages with zero mean and unit deviation over the batch (unchanged when the batch
/// has one value or no spread).
pub fn normalize_advantages(advantages: &[f32]) -> Result<Vec<f32>> {
    check_finite("advantage", advantages)?;
    let n = advantages.len() as f32;
    if advantages.len() < 2 {
        return Ok(advantages.to_vec());
    }
    let mean = advantages.iter().sum::<f32>() / n;
    let var = advantages
        .iter()
        .map(|a| (a - mean) * (a - mean))
        .sum::<f32>()
        / n;
    let std = var.sqrt();
    if std < 1e-8 {
        return Ok(advantages.iter().map(|a| a - mean).collect());
    }
    Ok(advantages.iter().map(|a| (a - mean) / std).collect())
}

/// The objective's value and what it says about the update.
#[derive(Clone, Debug)]
pub struct PpoLoss {
    /// The loss to minimize, `[1]`: `-mean(min(r A, clip(r, 1 - ε, 1 + ε) A)) - c_H H`.
    pub loss: Tensor<1>,
    /// Mean ratio over the batch.
    pub ratio_mean: f32,
    /// Share of samples whose ratio lies outside `[1 - ε, 1 + ε]`.
    pub clip_fraction: f32,
    /// `mean((r - 1) - log r)`, an estimate of `KL(old || new)` that is never negative
    /// (for early stopping per epoch).
    pub approx_kl: f32,
}

/// The clipped PPO loss of a batch: `new_log_prob` from the policy being trained (tracked),
/// `old_log_prob` recorded at rollout time, both normalized ([`normalized_log_prob`]),
/// `advantages` (normalized or not, the caller's choice), all `[n]`; `entropy`, `[n]`, when
/// the entropy bonus is on.
pub fn clipped_objective(
    new_log_prob: Tensor<1>,
    old_log_prob: Tensor<1>,
    advantages: Tensor<1>,
    entropy: Option<Tensor<1>>,
    config: &PpoConfig,
) -> Result<PpoLoss> {
    config.validate()?;
    let [n] = new_log_prob.dims();
    for (what, got) in [
        ("old log-probabilities", old_log_prob.dims()[0]),
        ("advantages", advantages.dims()[0]),
    ] {
        if got != n {
            return Err(RlError::LengthMismatch { what, got, want: n });
        }
    }
    if n == 0 {
        return Err(RlError::LengthMismatch {
            what: "batch",
            got: 0,
            want: 1,
        });
    }
    let c = config.log_ratio_clamp;
    let log_ratio = (new_log_prob - old_log_prob.detach()).clamp(-c, c);
    let ratio = log_ratio.clone().exp();
    let advantages = advantages.detach();
    let unclipped = ratio.clone() * advantages.clone();
    let clipped = ratio.clone().clamp(1.0 - config.clip, 1.0 + config.clip) * advantages;
    let mut loss = unclipped.min_pair(clipped).mean().neg();
    if let Some(h) = entropy
        && config.entropy_coef != 0.0
    {
        loss = loss - h.mean().mul_scalar(config.entropy_coef);
    }
    let r: Vec<f32> = ratio
        .detach()
        .into_data()
        .convert::<f32>()
        .try_to_vec::<f32>()
        .unwrap_or_default();
    check_finite("ratio", &r)?;
    let ratio_mean = r.iter().sum::<f32>() / n as f32;
    let clip_fraction =
        r.iter().filter(|v| (**v - 1.0).abs() > config.clip).count() as f32 / n as f32;
    let approx_kl = r.iter().map(|v| (v - 1.0) - v.ln()).sum::<f32>() / n as f32;
    Ok(PpoLoss {
        loss,
        ratio_mean,
        clip_fraction,
        approx_kl,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Device;

    fn device() -> Device {
        Device::flex().autodiff()
    }

    fn scalar(t: Tensor<1>) -> f32 {
        t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()[0]
    }

    fn values(t: Tensor<1>) -> Vec<f32> {
        t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
    }

    /// Equal old and new policies: every ratio is exactly 1, nothing is clipped, the loss is
    /// the unclipped one, `-mean(A)`, and its gradient is `-A / n`.
    #[test]
    fn equal_policies_give_ratio_one_and_the_unclipped_loss() {
        let d = device();
        let logp = [-1.3f32, 0.2, -0.7, -2.0];
        let adv = [1.0f32, -2.0, 0.5, 3.0];
        let new = Tensor::<1>::from_floats(logp, &d).require_grad();
        let old = Tensor::<1>::from_floats(logp, &d);
        let out = clipped_objective(
            new.clone(),
            old,
            Tensor::from_floats(adv, &d),
            None,
            &PpoConfig::default(),
        )
        .unwrap();
        assert_eq!(out.ratio_mean, 1.0);
        assert_eq!(out.clip_fraction, 0.0);
        assert_eq!(out.approx_kl, 0.0);
        let mean_adv = adv.iter().sum::<f32>() / 4.0;
        assert!((scalar(out.loss.clone()) + mean_adv).abs() < 1e-6);
        let grads = out.loss.backward();
        let g = values(new.grad(&grads).unwrap());
        for (g, a) in g.iter().zip(adv) {
            assert!((g + a / 4.0).abs() < 1e-6, "{g} against {}", -a / 4.0);
        }
    }

    /// A ratio of 1.5 with ε = 0.2: for a positive advantage the clipped term (1.2 A) wins
    /// and passes no gradient; for a negative one the unclipped term (1.5 A) is the smaller
    /// and keeps pulling.
    #[test]
    fn the_clip_bites_at_one_plus_epsilon() {
        let d = device();
        let config = PpoConfig {
            clip: 0.2,
            ..PpoConfig::default()
        };
        let shift = 1.5f32.ln();
        let new = Tensor::<1>::from_floats([shift, shift], &d).require_grad();
        let old = Tensor::<1>::from_floats([0.0, 0.0], &d);
        let adv = Tensor::<1>::from_floats([2.0, -2.0], &d);
        let out = clipped_objective(new.clone(), old, adv, None, &config).unwrap();
        assert!((out.ratio_mean - 1.5).abs() < 1e-5);
        assert_eq!(out.clip_fraction, 1.0);
        // -(1.2 * 2 + 1.5 * -2) / 2 = 0.3
        assert!((scalar(out.loss.clone()) - 0.3).abs() < 1e-5);
        let g = values(new.grad(&out.loss.backward()).unwrap());
        assert_eq!(g[0], 0.0);
        // d/dlogp of -(r * -2) / 2 = r = 1.5
        assert!((g[1] - 1.5).abs() < 1e-5, "{g:?}");
        // And at 1 - ε from below: a ratio of 0.5 with a negative advantage is clipped.
        let new = Tensor::<1>::from_floats([0.5f32.ln()], &d).require_grad();
        let out = clipped_objective(
            new.clone(),
            Tensor::from_floats([0.0], &d),
            Tensor::from_floats([-1.0], &d),
            None,
            &config,
        )
        .unwrap();
        assert!((scalar(out.loss.clone()) - 0.8).abs() < 1e-5);
        assert_eq!(values(new.grad(&out.loss.backward()).unwrap())[0], 0.0);
    }

    #[test]
    fn the_entropy_bonus_lowers_the_loss_by_its_weight() {
        let d = device();
        let t = |v: &[f32]| Tensor::<1>::from_floats(v, &d);
        let config = PpoConfig {
            entropy_coef: 0.5,
            ..PpoConfig::default()
        };
        let without = clipped_objective(
            t(&[0.0, 0.0]),
            t(&[0.0, 0.0]),
            t(&[1.0, 3.0]),
            None,
            &config,
        )
        .unwrap();
        let with = clipped_objective(
            t(&[0.0, 0.0]),
            t(&[0.0, 0.0]),
            t(&[1.0, 3.0]),
            Some(t(&[2.0, 4.0])),
            &config,
        )
        .unwrap();
        assert!((scalar(without.loss) - scalar(with.loss) - 0.5 * 3.0).abs() < 1e-6);
    }

    #[test]
    fn the_log_ratio_is_clamped_before_the_exponent() {
        let d = device();
        let out = clipped_objective(
            Tensor::from_floats([5.0], &d),
            Tensor::from_floats([0.0], &d),
            Tensor::from_floats([1.0], &d),
            None,
            &PpoConfig::default(),
        )
        .unwrap();
        assert!((out.ratio_mean - std::f32::consts::E).abs() < 1e-5);
        assert!(out.approx_kl > 0.0);
    }

    #[test]
    fn normalizing_helpers() {
        let d = Device::flex();
        let n = normalized_log_prob(Tensor::from_floats([-32.0], &d), 1, 16).unwrap();
        assert_eq!(scalar(n), -2.0);
        assert!(normalized_log_prob(Tensor::from_floats([-1.0], &d), 0, 16).is_err());
        let a = normalize_advantages(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert!(a.iter().sum::<f32>().abs() < 1e-6);
        let var = a.iter().map(|v| v * v).sum::<f32>() / 4.0;
        assert!((var - 1.0).abs() < 1e-5);
        assert_eq!(normalize_advantages(&[3.0, 3.0]).unwrap(), vec![0.0, 0.0]);
        assert!(normalize_advantages(&[f32::NAN, 1.0]).is_err());
    }

    #[test]
    fn bad_inputs_are_errors() {
        let d = device();
        let t = |v: &[f32]| Tensor::<1>::from_floats(v, &d);
        let c = PpoConfig::default();
        assert!(clipped_objective(t(&[0.0, 1.0]), t(&[0.0]), t(&[1.0, 1.0]), None, &c).is_err());
        assert!(clipped_objective(t(&[]), t(&[]), t(&[]), None, &c).is_err());
        let bad = PpoConfig {
            clip: 0.0,
            ..PpoConfig::default()
        };
        assert!(clipped_objective(t(&[0.0]), t(&[0.0]), t(&[1.0]), None, &bad).is_err());
    }
}
