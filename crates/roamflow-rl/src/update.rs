//! The epochs of one PPO update over a finished [`Rollout`]: seeded minibatches, advantages
//! normalized per batch, early stopping when an epoch's mean approximate KL passes the
//! target, and critic-only iterations while the critic warms up.
//!
//! The policy's own work (re-evaluating its chains, the losses, the optimizer steps) is a
//! closure, so the loop serves any policy and any backend.

use serde::{Deserialize, Serialize};

use crate::error::{Result, RlError};
use crate::ppo::normalize_advantages;
use crate::rollout::Rollout;

/// Settings of one update.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct UpdateConfig {
    /// Passes over the rollout. Default 10 (ReinFlow, DPPO).
    pub epochs: usize,
    /// Transitions per minibatch. Default 64.
    pub minibatch_size: usize,
    /// Stop after an epoch whose mean approximate KL exceeds this. Default 0.01 (ReinFlow's
    /// `target_kl`); `None` never stops early.
    pub target_kl: Option<f32>,
    /// Normalize the advantages over the whole rollout before the epochs. Default true.
    pub normalize_advantages: bool,
}

impl Default for UpdateConfig {
    fn default() -> Self {
        Self {
            epochs: 10,
            minibatch_size: 64,
            target_kl: Some(0.01),
            normalize_advantages: true,
        }
    }
}

/// One minibatch handed to the policy's closure.
#[derive(Clone, Debug)]
pub struct Minibatch<'a> {
    /// Indices into the rollout's transitions.
    pub indices: &'a [usize],
    /// Their advantages (normalized when the config says so).
    pub advantages: Vec<f32>,
    /// Their returns, the critic's targets.
    pub returns: Vec<f32>,
    /// Whether the actor steps on this minibatch (false while the critic warms up).
    pub actor: bool,
}

/// What the closure reports for a minibatch.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MinibatchReport {
    /// The approximate KL of the actor's new policy from the rollout's (0 when the actor
    /// did not step).
    pub approx_kl: f32,
}

/// What an update did.
#[derive(Clone, Debug, PartialEq)]
pub struct UpdateReport {
    /// Epochs run (fewer than configured when the KL stopped it).
    pub epochs: usize,
    /// Mean approximate KL of each epoch run.
    pub epoch_kl: Vec<f32>,
    /// Whether the KL target stopped the update early.
    pub stopped_early: bool,
}

/// Runs the epochs of one update over `rollout`: each epoch shuffles the transitions with
/// `seed + epoch` into minibatches and calls `step` on each. With `actor` false (critic
/// warm-up) the KL target does not apply.
pub fn run_update<T>(
    rollout: &Rollout<T>,
    config: &UpdateConfig,
    seed: u64,
    actor: bool,
    mut step: impl FnMut(Minibatch<'_>) -> Result<MinibatchReport>,
) -> Result<UpdateReport> {
    if config.epochs == 0 || config.minibatch_size == 0 {
        return Err(RlError::InvalidConfig {
            field: "update.epochs / update.minibatch_size",
            reason: "must be positive".into(),
        });
    }
    if let Some(kl) = config.target_kl
        && !(kl.is_finite() && kl > 0.0)
    {
        return Err(RlError::InvalidConfig {
            field: "update.target_kl",
            reason: format!("must be positive, got {kl}"),
        });
    }
    let advantages = if config.normalize_advantages {
        normalize_advantages(&rollout.advantages.advantages)?
    } else {
        rollout.advantages.advantages.clone()
    };
    let returns = &rollout.advantages.returns;
    let mut report = UpdateReport {
        epochs: 0,
        epoch_kl: Vec::new(),
        stopped_early: false,
    };
    for epoch in 0..config.epochs {
        let batches =
            rollout.minibatches(config.minibatch_size, seed.wrapping_add(epoch as u64))?;
        let mut kl_sum = 0.0f32;
        for indices in &batches {
            let r = step(Minibatch {
                indices,
                advantages: indices.iter().map(|&i| advantages[i]).collect(),
                returns: indices.iter().map(|&i| returns[i]).collect(),
                actor,
            })?;
            kl_sum += r.approx_kl;
        }
        let kl = kl_sum / batches.len().max(1) as f32;
        report.epochs += 1;
        report.epoch_kl.push(kl);
        if actor && config.target_kl.is_some_and(|target| kl > target) {
            report.stopped_early = true;
            break;
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::advantage::{EpisodeEnd, GaeConfig};
    use crate::rollout::{RolloutBuffer, Transition};

    fn rollout(n: usize) -> Rollout<usize> {
        let mut buffer = RolloutBuffer::new();
        for i in 0..n {
            buffer
                .push(Transition {
                    payload: i,
                    old_log_prob: -1.0,
                    reward: i as f32,
                    value: 0.0,
                    end: if i % 5 == 4 {
                        EpisodeEnd::Terminated
                    } else {
                        EpisodeEnd::Continues
                    },
                })
                .unwrap();
        }
        buffer.finish(0.0, &GaeConfig::default()).unwrap()
    }

    #[test]
    fn every_epoch_visits_every_transition_once() {
        let r = rollout(23);
        let config = UpdateConfig {
            epochs: 3,
            minibatch_size: 8,
            target_kl: None,
            ..UpdateConfig::default()
        };
        let mut seen = [0usize; 23];
        let report = run_update(&r, &config, 1, true, |mb| {
            assert_eq!(mb.indices.len(), mb.advantages.len());
            for &i in mb.indices {
                seen[i] += 1;
            }
            Ok(MinibatchReport::default())
        })
        .unwrap();
        assert_eq!(report.epochs, 3);
        assert!(!report.stopped_early);
        assert!(seen.iter().all(|&n| n == 3));
    }

    #[test]
    fn advantages_are_normalized_over_the_rollout() {
        let r = rollout(20);
        let mut all = Vec::new();
        let config = UpdateConfig {
            epochs: 1,
            minibatch_size: 7,
            ..UpdateConfig::default()
        };
        run_update(&r, &config, 0, true, |mb| {
            all.extend(mb.advantages);
            Ok(MinibatchReport::default())
        })
        .unwrap();
        let mean = all.iter().sum::<f32>() / all.len() as f32;
        let var = all.iter().map(|a| (a - mean).powi(2)).sum::<f32>() / all.len() as f32;
        assert!(
            mean.abs() < 1e-5 && (var - 1.0).abs() < 1e-4,
            "{mean} {var}"
        );
    }

    #[test]
    fn the_kl_target_stops_the_actor_but_not_the_critic_warm_up() {
        let r = rollout(16);
        let config = UpdateConfig {
            epochs: 10,
            minibatch_size: 4,
            target_kl: Some(0.01),
            ..UpdateConfig::default()
        };
        // The KL grows with every minibatch the actor steps on: 0.001, 0.002, ...
        let mut calls = 0;
        let report = run_update(&r, &config, 0, true, |mb| {
            calls += 1;
            Ok(MinibatchReport {
                approx_kl: if mb.actor { 0.001 * calls as f32 } else { 0.0 },
            })
        })
        .unwrap();
        // Epoch means: 0.0025, 0.0065, 0.0105 > 0.01: three epochs.
        assert_eq!(report.epochs, 3);
        assert!(report.stopped_early);
        let warmup = run_update(&r, &config, 0, false, |_| {
            Ok(MinibatchReport { approx_kl: 1.0 })
        })
        .unwrap();
        assert_eq!(warmup.epochs, 10);
        assert!(!warmup.stopped_early);
    }

    #[test]
    fn errors_from_the_closure_and_bad_settings_come_back() {
        let r = rollout(4);
        let bad = UpdateConfig {
            epochs: 0,
            ..UpdateConfig::default()
        };
        assert!(run_update(&r, &bad, 0, true, |_| Ok(MinibatchReport::default())).is_err());
        let bad_kl = UpdateConfig {
            target_kl: Some(-1.0),
            ..UpdateConfig::default()
        };
        assert!(run_update(&r, &bad_kl, 0, true, |_| Ok(MinibatchReport::default())).is_err());
        let failing = run_update(&r, &UpdateConfig::default(), 0, true, |_| {
            Err(RlError::InvalidConfig {
                field: "test",
                reason: "the policy failed".into(),
            })
        });
        assert!(failing.is_err());
    }
}
