//! The navigation reward of the paper's Eq. 12, one decision (one PPO transition) at a time.
//!
//! `r = r_success + r_slack + r_progress + r_collision`, with the paper's values (Section
//! IV): success 5, slack -0.01 per step, collision -0.1. The paper writes the progress term
//! as the change of the distance to the goal between two steps; here it is the decrease of
//! the *geodesic* distance (metres) since the previous decision, positive when the robot
//! gets closer. A decision spans several control steps (the tracker runs at 10 Hz between
//! decisions at 2 Hz); the collision penalty counts every control step in contact.
//!
//! One term is not in the paper and is off by default: [`RewardConfig::arrival_heading`]
//! rewards turning toward the goal's heading once the robot is near the goal. A success
//! needs the goal pose's heading as well as its position, and without it nothing before the
//! success reward says which way to face at the goal.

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
    /// Not in the paper. Multiplies the decrease of the heading error to the goal's heading
    /// (radians) over a decision, each error counted only while the geodesic distance is
    /// within [`arrival_radius_m`](Self::arrival_radius_m) and as 0 beyond it: the
    /// difference `Φ(after) − Φ(before)` of the potential `Φ = −error` inside the radius.
    /// Arriving facing away costs the error, and turning to face the goal's way earns it
    /// back. So does leaving the radius. The difference is not discounted and the potential
    /// at the episode's end is not 0. So this is not policy-invariant shaping: summed over an
    /// episode that starts outside the radius it is minus the final heading error if the
    /// episode ends inside (0 if it ends outside), a penalty on arriving facing the wrong way.
    /// Default 0 (off: the paper's reward).
    pub arrival_heading: f32,
    /// The radius of [`arrival_heading`](Self::arrival_heading), metres of geodesic
    /// distance. Default 1, the success criterion's distance (which is measured in a
    /// straight line).
    pub arrival_radius_m: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            success: 5.0,
            slack: -0.01,
            progress: 1.0,
            collision: -0.1,
            arrival_heading: 0.0,
            arrival_radius_m: 1.0,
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
    /// The robot's heading error to the goal's heading when the decision was taken,
    /// radians in `[0, π]`.
    pub heading_error_before_rad: f32,
    /// The same at the next decision (or at the episode's end).
    pub heading_error_after_rad: f32,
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
    /// The arrival-heading term (not in the paper; 0 unless
    /// [`RewardConfig::arrival_heading`] is set).
    #[serde(default)]
    pub arrival_heading: f32,
}

impl RewardTerms {
    /// The reward: the sum of the terms.
    pub fn total(&self) -> f32 {
        self.success + self.slack + self.progress + self.collision + self.arrival_heading
    }
}

impl std::ops::AddAssign for RewardTerms {
    fn add_assign(&mut self, other: Self) {
        self.success += other.success;
        self.slack += other.slack;
        self.progress += other.progress;
        self.collision += other.collision;
        self.arrival_heading += other.arrival_heading;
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
            ("reward.arrival_heading", self.arrival_heading),
            ("reward.arrival_radius_m", self.arrival_radius_m),
        ] {
            if !v.is_finite() {
                return Err(RlError::InvalidConfig {
                    field,
                    reason: format!("must be finite, got {v}"),
                });
            }
        }
        if self.arrival_radius_m < 0.0 {
            return Err(RlError::InvalidConfig {
                field: "reward.arrival_radius_m",
                reason: format!("must be non-negative, got {}", self.arrival_radius_m),
            });
        }
        Ok(())
    }

    /// The reward of one decision. Distances must be finite and non-negative (an
    /// unreachable goal has no geodesic distance and no progress to reward), heading
    /// errors within `[0, π]`.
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
        check_finite(
            "heading error",
            &[d.heading_error_before_rad, d.heading_error_after_rad],
        )?;
        // A little slack for errors computed in f32 from wrapped angles.
        let max_error = std::f32::consts::PI + 1e-4;
        for e in [d.heading_error_before_rad, d.heading_error_after_rad] {
            if !(0.0..=max_error).contains(&e) {
                return Err(RlError::InvalidConfig {
                    field: "decision.heading_error",
                    reason: format!("must lie in [0, π] radians, got {e}"),
                });
            }
        }
        // The shaping potential: minus the heading error within the radius, 0 beyond.
        let potential = |geodesic_m: f32, error: f32| {
            if geodesic_m <= self.arrival_radius_m {
                -error
            } else {
                0.0
            }
        };
        let shaping = potential(d.geodesic_after_m, d.heading_error_after_rad)
            - potential(d.geodesic_before_m, d.heading_error_before_rad);
        Ok(RewardTerms {
            success: if d.stopped_at_goal { self.success } else { 0.0 },
            slack: self.slack,
            progress: self.progress * (d.geodesic_before_m - d.geodesic_after_m),
            collision: self.collision * d.contact_steps as f32,
            arrival_heading: self.arrival_heading * shaping,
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
            heading_error_before_rad: 1.0,
            heading_error_after_rad: 0.5,
        }
    }

    fn turning(before_m: f32, after_m: f32, error_before: f32, error_after: f32) -> Decision {
        Decision {
            heading_error_before_rad: error_before,
            heading_error_after_rad: error_after,
            ..decision(before_m, after_m, 0, false)
        }
    }

    #[test]
    fn the_arrival_heading_term_is_off_by_default_and_shapes_only_near_the_goal() {
        // Off: the decision turns toward the goal's heading near the goal, and earns nothing.
        let paper = RewardConfig::default();
        let t = paper.decision(&turning(0.5, 0.4, 2.0, 0.5)).unwrap();
        assert_eq!(t.arrival_heading, 0.0);
        let on = RewardConfig {
            arrival_heading: 2.0,
            ..RewardConfig::default()
        };
        // Within the radius both times: twice the decrease of the error.
        let t = on.decision(&turning(0.5, 0.4, 2.0, 0.5)).unwrap();
        assert!((t.arrival_heading - 3.0).abs() < 1e-6);
        assert!((t.total() - (3.0 - 0.01 + 0.1)).abs() < 1e-5);
        // Turning away costs as much.
        let t = on.decision(&turning(0.5, 0.4, 0.5, 2.0)).unwrap();
        assert!((t.arrival_heading + 3.0).abs() < 1e-6);
        // Far from the goal the heading is free.
        let t = on.decision(&turning(5.0, 4.0, 3.0, 0.0)).unwrap();
        assert_eq!(t.arrival_heading, 0.0);
        // Entering the radius facing away costs the error there; leaving gives it back.
        let t = on.decision(&turning(1.5, 0.8, 0.0, 1.5)).unwrap();
        assert!((t.arrival_heading + 3.0).abs() < 1e-6);
        let t = on.decision(&turning(0.8, 1.5, 1.5, 0.0)).unwrap();
        assert!((t.arrival_heading - 3.0).abs() < 1e-6);
        // Over an episode it telescopes: entering at 2.5 rad off costs 2.5, turning to 0.2
        // earns 2.3 back, and what is left is minus the error at the end.
        let path = [(3.0, 2.0), (0.9, 2.5), (0.6, 1.0), (0.3, 0.2)];
        let mut sum = RewardTerms::default();
        for w in path.windows(2) {
            sum += on
                .decision(&turning(w[0].0, w[1].0, w[0].1, w[1].1))
                .unwrap();
        }
        assert!((sum.arrival_heading - 2.0 * -0.2).abs() < 1e-5);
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
        assert!(r.decision(&turning(1.0, 1.0, f32::NAN, 0.0)).is_err());
        assert!(r.decision(&turning(1.0, 1.0, 0.0, -0.1)).is_err());
        assert!(r.decision(&turning(1.0, 1.0, 4.0, 0.0)).is_err());
        let negative_radius = RewardConfig {
            arrival_radius_m: -1.0,
            ..RewardConfig::default()
        };
        assert!(
            negative_radius
                .decision(&decision(1.0, 1.0, 0, false))
                .is_err()
        );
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
