//! Generalized advantage estimation (Schulman et al., 2016) over a rollout that may hold
//! several episodes, the paper's `γ = 0.99`, `λ = 0.95` by default.
//!
//! With `δ_t = r_t + γ V(s_{t+1}) - V(s_t)` and `A_t = δ_t + γλ A_{t+1}`, an episode's end
//! cuts the recursion, and what `V(s_{t+1})` is depends on how it ended:
//!
//! - **terminated** (the agent stopped, succeeded or not): there is no next state, `V = 0`;
//! - **truncated** (the step limit): the episode would have gone on, so the value of the
//!   state it was cut in bootstraps the return ([`EpisodeEnd::Truncated`] carries it);
//! - a rollout that ends mid-episode bootstraps from the value of the state after its last
//!   step (`last_value`).
//!
//! Treating truncation as termination would teach the critic that the step limit is a
//! cliff; treating it as a continuation into the next episode would leak that episode's
//! start into this one's returns.

use serde::{Deserialize, Serialize};

use crate::error::{Result, RlError, check_finite};

/// GAE's two discounts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaeConfig {
    /// Discount factor γ, in (0, 1]. Default 0.99 (the paper).
    pub gamma: f32,
    /// GAE's λ, in [0, 1]. Default 0.95 (the paper).
    pub lambda: f32,
}

impl Default for GaeConfig {
    fn default() -> Self {
        Self {
            gamma: 0.99,
            lambda: 0.95,
        }
    }
}

impl GaeConfig {
    /// Checks the ranges.
    pub fn validate(&self) -> Result<()> {
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return Err(RlError::InvalidConfig {
                field: "gae.gamma",
                reason: format!("must be in (0, 1], got {}", self.gamma),
            });
        }
        if !(0.0..=1.0).contains(&self.lambda) {
            return Err(RlError::InvalidConfig {
                field: "gae.lambda",
                reason: format!("must be in [0, 1], got {}", self.lambda),
            });
        }
        Ok(())
    }
}

/// How a step leaves its episode.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum EpisodeEnd {
    /// The episode goes on at the next step.
    Continues,
    /// The episode ended here for good (a Stop): no value after it.
    Terminated,
    /// The episode was cut here (the step limit); `next_value` is the critic's value of the
    /// state it was cut in, which bootstraps the return.
    Truncated {
        /// `V(s_{t+1})` of the cut-off state.
        next_value: f32,
    },
}

/// GAE's outputs, one per step.
#[derive(Clone, Debug, PartialEq)]
pub struct Advantages {
    /// `A_t`.
    pub advantages: Vec<f32>,
    /// The critic's targets, `A_t + V(s_t)`.
    pub returns: Vec<f32>,
}

impl Advantages {
    /// How much of the returns' variance the critic's values explain, `1 - Var(R - V) /
    /// Var(R)` with `R - V` the advantages (the usual PPO diagnostic): 1 for a perfect
    /// critic, 0 for one no better than a constant, below 0 for one worse than that.
    /// `None` when there are fewer than two steps or the returns do not vary.
    pub fn explained_variance(&self) -> Option<f64> {
        let variance = |x: &[f32]| {
            let n = x.len() as f64;
            let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
            x.iter()
                .map(|&v| (f64::from(v) - mean).powi(2))
                .sum::<f64>()
                / n
        };
        if self.returns.len() != self.advantages.len() {
            return None;
        }
        // No steps give a NaN variance and one step a zero one: both `None` here.
        let returns = variance(&self.returns);
        (returns > 0.0).then(|| 1.0 - variance(&self.advantages) / returns)
    }
}

/// Advantages and returns of a rollout: `rewards`, `values` (`V(s_t)`) and `ends`, one per
/// step in time order (several episodes back to back), and `last_value`, the value of the
/// state after the last step when that step [`Continues`](EpisodeEnd::Continues) (ignored
/// otherwise). Lengths must agree and every value be finite.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    ends: &[EpisodeEnd],
    last_value: f32,
    config: &GaeConfig,
) -> Result<Advantages> {
    config.validate()?;
    let n = rewards.len();
    for (what, len) in [("values", values.len()), ("ends", ends.len())] {
        if len != n {
            return Err(RlError::LengthMismatch {
                what,
                got: len,
                want: n,
            });
        }
    }
    check_finite("reward", rewards)?;
    check_finite("value", values)?;
    check_finite("last value", &[last_value])?;
    let bootstraps: Vec<f32> = ends
        .iter()
        .map(|e| match e {
            EpisodeEnd::Truncated { next_value } => *next_value,
            _ => 0.0,
        })
        .collect();
    check_finite("truncated next value", &bootstraps)?;

    let (gamma, gl) = (config.gamma, config.gamma * config.lambda);
    let mut advantages = vec![0.0f32; n];
    let mut next_advantage = 0.0f32;
    for t in (0..n).rev() {
        let (next_value, carry) = match ends[t] {
            EpisodeEnd::Continues if t + 1 == n => (last_value, 0.0),
            EpisodeEnd::Continues => (values[t + 1], next_advantage),
            EpisodeEnd::Terminated => (0.0, 0.0),
            EpisodeEnd::Truncated { next_value } => (next_value, 0.0),
        };
        let delta = rewards[t] + gamma * next_value - values[t];
        advantages[t] = delta + gl * carry;
        next_advantage = advantages[t];
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    Ok(Advantages {
        advantages,
        returns,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn explained_variance_is_one_for_a_perfect_critic_zero_for_a_constant_and_none_without_spread()
    {
        let returns = vec![1.0f32, 2.0, 4.0, 7.0];
        let with = |values: &[f32]| Advantages {
            advantages: returns.iter().zip(values).map(|(r, v)| r - v).collect(),
            returns: returns.clone(),
        };
        let perfect = with(&returns).explained_variance().unwrap();
        assert!((perfect - 1.0).abs() < 1e-12, "{perfect}");
        let constant = with(&[3.0; 4]).explained_variance().unwrap();
        assert!(constant.abs() < 1e-12, "{constant}");
        // Values that get the returns backwards explain less than nothing: with V = 8 - R,
        // R - V = 2R - 8 has 4 Var(R), so 1 - 4 = -3.
        let backwards: Vec<f32> = returns.iter().map(|r| 8.0 - r).collect();
        let ev = with(&backwards).explained_variance().unwrap();
        assert!((ev + 3.0).abs() < 1e-9, "{ev}");
        // Half the spread explained: V = R / 2 + c leaves R - V = R / 2 - c, a quarter of
        // the variance, so 0.75.
        let half: Vec<f32> = returns.iter().map(|r| r / 2.0 + 1.0).collect();
        let ev = with(&half).explained_variance().unwrap();
        assert!((ev - 0.75).abs() < 1e-9, "{ev}");
        assert_eq!(
            Advantages {
                advantages: vec![0.5; 3],
                returns: vec![2.0; 3],
            }
            .explained_variance(),
            None
        );
        assert_eq!(
            Advantages {
                advantages: vec![0.5],
                returns: vec![2.0],
            }
            .explained_variance(),
            None
        );
    }

    fn close(got: &[f32], want: &[f32]) {
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() < 1e-5, "{got:?} against {want:?}");
        }
    }

    /// Worked by hand with γ = 0.5, λ = 0.5 (γλ = 0.25): a truncated episode (steps 0–1,
    /// cut with V = 4), a terminated one (steps 2–3), and a third the rollout stops in
    /// (step 4, V after it 2).
    ///
    /// δ0 = 1 + 0.5·1.0 − 0.5 = 1.0   δ1 = 2 + 0.5·4 − 1 = 3.0   δ2 = 3 + 0.5·2 − 1.5 = 2.5
    /// δ3 = 4 + 0 − 2 = 2.0           δ4 = 5 + 0.5·2 − 1 = 5.0
    /// A4 = 5.0, A3 = 2.0, A2 = 2.5 + 0.25·2.0 = 3.0, A1 = 3.0, A0 = 1.0 + 0.25·3.0 = 1.75.
    #[test]
    fn a_worked_example_with_truncation_and_termination() {
        let config = GaeConfig {
            gamma: 0.5,
            lambda: 0.5,
        };
        let rewards = [1.0, 2.0, 3.0, 4.0, 5.0];
        let values = [0.5, 1.0, 1.5, 2.0, 1.0];
        let ends = [
            EpisodeEnd::Continues,
            EpisodeEnd::Truncated { next_value: 4.0 },
            EpisodeEnd::Continues,
            EpisodeEnd::Terminated,
            EpisodeEnd::Continues,
        ];
        let out = gae(&rewards, &values, &ends, 2.0, &config).unwrap();
        close(&out.advantages, &[1.75, 3.0, 3.0, 2.0, 5.0]);
        close(&out.returns, &[2.25, 4.0, 4.5, 4.0, 6.0]);
    }

    /// With λ = 1 and a zero critic, the return is the discounted sum of rewards to the end
    /// of the episode (plus the bootstrap when truncated).
    #[test]
    fn lambda_one_gives_discounted_returns() {
        let config = GaeConfig {
            gamma: 0.9,
            lambda: 1.0,
        };
        let rewards = [1.0, 1.0, 1.0];
        let values = [0.0; 3];
        let terminated = [
            EpisodeEnd::Continues,
            EpisodeEnd::Continues,
            EpisodeEnd::Terminated,
        ];
        let out = gae(&rewards, &values, &terminated, 99.0, &config).unwrap();
        close(&out.returns, &[1.0 + 0.9 + 0.81, 1.0 + 0.9, 1.0]);
        let truncated = [
            EpisodeEnd::Continues,
            EpisodeEnd::Continues,
            EpisodeEnd::Truncated { next_value: 10.0 },
        ];
        let out = gae(&rewards, &values, &truncated, 99.0, &config).unwrap();
        close(
            &out.returns,
            &[2.71 + 0.729 * 10.0, 1.9 + 0.81 * 10.0, 1.0 + 9.0],
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        let c = GaeConfig::default();
        let end = [EpisodeEnd::Terminated];
        assert!(matches!(
            gae(&[1.0, 2.0], &[0.0], &end, 0.0, &c),
            Err(RlError::LengthMismatch { .. })
        ));
        assert!(matches!(
            gae(&[f32::NAN], &[0.0], &end, 0.0, &c),
            Err(RlError::NonFinite { .. })
        ));
        let nan_bootstrap = [EpisodeEnd::Truncated {
            next_value: f32::NAN,
        }];
        assert!(gae(&[1.0], &[0.0], &nan_bootstrap, 0.0, &c).is_err());
        let bad = GaeConfig {
            gamma: 0.0,
            lambda: 0.95,
        };
        assert!(gae(&[1.0], &[0.0], &end, 0.0, &bad).is_err());
        let empty = gae(&[], &[], &[], 0.0, &c).unwrap();
        assert!(empty.advantages.is_empty());
    }
}
