//! The navigation reward of the paper's Eq. 12, one decision (one PPO transition) at a time.
//!
//! `r = r_success + r_slack + r_progress + r_collision`, with the paper's values (Section
//! IV): success 5, slack -0.01 per step, collision -0.1. The paper writes the progress term
//! as the change of the distance to the goal between two steps; here it is the decrease of
//! the *geodesic* distance (metres) since the previous decision, positive when the robot
//! gets closer. A decision spans several control steps (the tracker runs at 10 Hz between
//! decisions at 2 Hz); the collision penalty counts every control step in contact.

use serde::{Deserialize, Serialize};

use crate::error::{Result, RlError, check_finite};

/// Weights of the reward terms.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Reward for a Stop within the success radius of the goal. Default 5 (the paper).
    pub success: f32,
    /// Added at every decision. Default -0.01 (the paper).
    pub slack: f32,
    /// Multiplies the geodesic progress in metres. Default 1.
    pub progress: f32,
    /// Added for every control step in contact with an obstacle. Default -0.1 (the paper).
    pub collision: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            success: 5.0,
            slack: -0.01,
            progress: 1.0,
            collision: -0.1,
        }
    }
}

/// What happened during one decision, as the reward needs it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// Geodesic distance to the goal when the decision was taken, metres.
    pub geodesic_before_m: f32,
    /// Geodesic distance to the goal at the next decision (or at the episode's end), metres.
    pub geodesic_after_m: f32,
    /// Control steps of this decision that ended in contact (the world shortened the motion).
    pub contact_steps: usize,
    /// Whether the policy stopped here and the stop is a success.
    pub stopped_at_goal: bool,
}

/// One decision's reward, term by term.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// The success term.
    pub success: f32,
    /// The slack term.
    pub slack: f32,
    /// The progress term.
    pub progress: f32,
    /// The collision term.
    pub collision: f32,
}

impl RewardTerms {
    /// The reward: the sum of the terms.
    pub fn total(&self) -> f32 {
        self.success + self.slack + self.progress + self.collision
    }
}

impl std::ops::AddAssign for RewardTerms {
    fn add_assign(&mut self, other: Self) {
        self.success += other.success;
        self.slack += other.slack;
        self.progress += other.progress;
        self.collision += other.collision;
    }
}

impl RewardConfig {
    /// Checks that every weight is finite.
    pub fn validate(&self) -> Result<()> {
        for (field, v) in [
            ("reward.success", self.success),
            ("reward.slack", self.slack),
            ("reward.progress", self.progress),
            ("reward.collision", self.collision),
        ] {
            if !v.is_finite() {
                return Err(RlError::InvalidConfig {
                    field,
                    reason: format!("must be finite, got {v}"),
                });
            }
        }
        Ok(())
    }

    /// The reward of one decision. Distances must be finite and non-negative (an
    /// unreachable goal has no geodesic distance and no progress to reward).
    pub fn decision(&self, d: &Decision) -> Result<RewardTerms> {
        self.validate()?;
        check_finite(
            "geodesic distance",
            &[d.geodesic_before_m, d.geodesic_after_m],
        )?;
        if d.geodesic_before_m < 0.0 || d.geodesic_after_m < 0.0 {
            return Err(RlError::InvalidConfig {
                field: "decision.geodesic",
                reason: format!(
                    "distances must be non-negative, got {} and {}",
                    d.geodesic_before_m, d.geodesic_after_m
                ),
            });
        }
        Ok(RewardTerms {
            success: if d.stopped_at_goal { self.success } else { 0.0 },
            slack: self.slack,
            progress: self.progress * (d.geodesic_before_m - d.geodesic_after_m),
            collision: self.collision * d.contact_steps as f32,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decision(before: f32, after: f32, contact: usize, success: bool) -> Decision {
        Decision {
            geodesic_before_m: before,
            geodesic_after_m: after,
            contact_steps: contact,
            stopped_at_goal: success,
        }
    }

    #[test]
    fn the_papers_terms_by_hand() {
        let r = RewardConfig::default();
        // 0.5 m closer, two control steps in contact.
        let t = r.decision(&decision(4.0, 3.5, 2, false)).unwrap();
        assert_eq!(t.success, 0.0);
        assert_eq!(t.slack, -0.01);
        assert!((t.progress - 0.5).abs() < 1e-6);
        assert!((t.collision + 0.2).abs() < 1e-6);
        assert!((t.total() - (0.5 - 0.01 - 0.2)).abs() < 1e-6);
        // Moving away is negative progress; a successful Stop adds 5.
        let t = r.decision(&decision(0.8, 0.9, 0, true)).unwrap();
        assert!((t.progress + 0.1).abs() < 1e-6);
        assert!((t.total() - (5.0 - 0.01 - 0.1)).abs() < 1e-5);
    }

    #[test]
    fn terms_add_up_over_an_episode() {
        let r = RewardConfig::default();
        let mut sum = RewardTerms::default();
        for (b, a) in [(3.0, 2.0), (2.0, 1.2), (1.2, 0.5)] {
            sum += r.decision(&decision(b, a, 0, false)).unwrap();
        }
        // Progress telescopes to the total decrease.
        assert!((sum.progress - 2.5).abs() < 1e-5);
        assert!((sum.slack + 0.03).abs() < 1e-6);
    }

    #[test]
    fn bad_inputs_are_errors() {
        let r = RewardConfig::default();
        assert!(r.decision(&decision(f32::NAN, 1.0, 0, false)).is_err());
        assert!(r.decision(&decision(1.0, f32::INFINITY, 0, false)).is_err());
        assert!(r.decision(&decision(-1.0, 1.0, 0, false)).is_err());
        let bad = RewardConfig {
            slack: f32::NAN,
            ..RewardConfig::default()
        };
        assert!(bad.decision(&decision(1.0, 1.0, 0, false)).is_err());
    }

    #[test]
    fn config_round_trips_and_rejects_unknown_fields() {
        let r = RewardConfig::default();
        let json = serde_json::to_string(&r).unwrap();
        assert_eq!(serde_json::from_str::<RewardConfig>(&json).unwrap(), r);
        assert!(serde_json::from_str::<RewardConfig>(r#"{"sucess": 1}"#).is_err());
        // Missing fields take the paper's values.
        let partial: RewardConfig = serde_json::from_str(r#"{"collision": -0.5}"#).unwrap();
        assert_eq!(partial.success, 5.0);
        assert_eq!(partial.collision, -0.5);
    }
}
