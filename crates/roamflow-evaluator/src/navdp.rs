//! NavDP's critic labels (arXiv 2505.08712; InternNav's `navdp_dataset.py`), for the
//! NavDP baseline: a critic trained on these instead of the paper's target scores.
//!
//! For a trajectory `w_1 .. w_T` from the robot at `w_0` (the origin of its frame), with
//! `d_i` the clearance at `w_i` (NavDP: the smallest distance to the scene's obstacle
//! points, privileged at training time):
//!
//! `label = -penalty · mean_{i=1..T}(d_i < collision_distance) + gain · Σ_{i=0}^{T-1} (d_{i+1} - d_i)`
//!
//! a collision fraction plus a clearance gain that telescopes to `gain · (d_T - d_0)`
//! (NavDP's penalty 5 and gain 0.5). NavDP counts a waypoint within 0.1 m of an obstacle
//! point as a collision; our clearance is the distance from the robot's centre, so the
//! default threshold adds our robot's radius (0.18 m). NavDP trains its critic on two
//! trajectories per sample: the expert's and a negative, the expert's rotated about the
//! start by a yaw drawn from `U(-π/3, π/3)` ([`rotate_about_start`]).
//!
//! ```
//! use roamflow_evaluator::{NavDpLabelConfig, navdp_labels};
//!
//! // A wall along y = 1: driving along x keeps the clearance (label 0), turning into the
//! // wall loses it and ends in collision.
//! let wall = |p: [f32; 2]| 1.0 - p[1];
//! let along: Vec<f32> = (1..=4).flat_map(|k| [0.25 * k as f32, 0.0]).collect();
//! let into: Vec<f32> = (1..=4).flat_map(|k| [0.0, 0.25 * k as f32]).collect();
//! let labels = navdp_labels(&[along, into].concat(), 4, &wall, &NavDpLabelConfig::default())?;
//! assert_eq!(labels[0], 0.0);
//! assert!(labels[1] < -1.0);
//! # Ok::<(), roamflow_evaluator::EvaluatorError>(())
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{EvaluatorError, Result};
use crate::target::{ClearanceField, check_trajectories};

/// NavDP's label weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NavDpLabelConfig {
    /// A waypoint with less clearance than this is a collision, metres. Default 0.28:
    /// NavDP's 0.1 m plus our robot's radius.
    pub collision_distance_m: f32,
    /// Weight of the collision fraction. Default 5 (NavDP's).
    pub collision_penalty: f32,
    /// Weight of the clearance gain. Default 0.5 (NavDP's).
    pub clearance_gain: f32,
}

impl Default for NavDpLabelConfig {
    fn default() -> Self {
        Self {
            collision_distance_m: 0.28,
            collision_penalty: 5.0,
            clearance_gain: 0.5,
        }
    }
}

impl NavDpLabelConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        let ok = |v: f32| v.is_finite() && v >= 0.0;
        if !(ok(self.collision_distance_m) && ok(self.collision_penalty) && ok(self.clearance_gain))
        {
            return Err(EvaluatorError::Config {
                field: "navdp labels",
                reason: format!("weights must be finite and >= 0, got {self:?}"),
            });
        }
        Ok(())
    }
}

/// NavDP's label of each trajectory (each `horizon` waypoints, flattened `[x0, y0, ...]`,
/// in the robot frame) against `clearance` (see the [module docs](self)).
pub fn navdp_labels(
    flat: &[f32],
    horizon: usize,
    clearance: &impl ClearanceField,
    config: &NavDpLabelConfig,
) -> Result<Vec<f32>> {
    config.validate()?;
    let stride = check_trajectories(flat, horizon)?;
    let start = clearance.clearance([0.0, 0.0]);
    Ok(flat
        .chunks(stride)
        .map(|traj| {
            let d: Vec<f32> = traj
                .chunks(2)
                .map(|p| clearance.clearance([p[0], p[1]]))
                .collect();
            let collided = d
                .iter()
                .filter(|&&v| v < config.collision_distance_m)
                .count();
            let fraction = collided as f32 / horizon as f32;
            let gain = d[horizon - 1] - start;
            -config.collision_penalty * fraction + config.clearance_gain * gain
        })
        .collect())
}

/// `waypoints` rotated about the robot (the origin) by `yaw` radians: NavDP's negative.
pub fn rotate_about_start(waypoints: &[[f32; 2]], yaw: f32) -> Vec<[f32; 2]> {
    let (s, c) = yaw.sin_cos();
    waypoints
        .iter()
        .map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1]])
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_match_a_hand_computation() {
        // Clearance 1 - y (a wall along y = 1), threshold 0.28.
        let wall = |p: [f32; 2]| 1.0 - p[1];
        // Waypoints at y = 0.2, 0.5, 0.8: clearances 0.8, 0.5, 0.2 (one collision).
        let t: Vec<f32> = vec![0.1, 0.2, 0.2, 0.5, 0.3, 0.8];
        let labels = navdp_labels(&t, 3, &wall, &NavDpLabelConfig::default()).unwrap();
        // -5 · 1/3 + 0.5 · (0.2 - 1.0)
        assert!((labels[0] - (-5.0 / 3.0 - 0.4)).abs() < 1e-5, "{labels:?}");
        assert!(navdp_labels(&t[..5], 3, &wall, &NavDpLabelConfig::default()).is_err());
        let bad = NavDpLabelConfig {
            collision_penalty: f32::NAN,
            ..NavDpLabelConfig::default()
        };
        assert!(navdp_labels(&t, 3, &wall, &bad).is_err());
    }

    #[test]
    fn rotation_about_the_start_keeps_distances() {
        let w = vec![[1.0f32, 0.0], [2.0, 0.5]];
        let r = rotate_about_start(&w, std::f32::consts::FRAC_PI_2);
        assert!((r[0][0]).abs() < 1e-6 && (r[0][1] - 1.0).abs() < 1e-6);
        assert!((r[1][0] + 0.5).abs() < 1e-6 && (r[1][1] - 2.0).abs() < 1e-6);
    }
}
