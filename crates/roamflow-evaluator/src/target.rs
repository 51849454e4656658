//! The target score of a trajectory (the paper's Eqs. 5–7), computed from clearances.
//!
//! ```text
//! s̃(τ)      = s_safe(τ) − λ · s_smooth(τ)
//! s_safe(τ)  = −Σ_{k=0..T} ψ(d_safe − d_k) + α · Σ_{k=0..T−1} (d_{k+1} − d_k)
//! s_smooth(τ)= Σ_{k=1..T−1} ‖a_{k+1} − 2 a_k + a_{k−1}‖²
//! ```
//!
//! `a_0` is the robot's current position (the origin of the trajectory's frame) and
//! `a_1..a_T` are the waypoints; `d_k` is the clearance at `a_k`. The barrier is a scaled
//! softplus, `ψ(x) = β · softplus(κ x) / κ`: about zero while the clearance exceeds
//! `d_safe`, growing linearly (slope β) once it falls below, and still growing inside an
//! obstacle, where clearances are negative.

use serde::{Deserialize, Serialize};

use crate::error::{EvaluatorError, Result};

/// Obstacle clearance at a point of the trajectory's frame (metres, negative inside).
///
/// The evaluator does not know the world; the caller supplies this, for example a
/// distance field looked up through the robot's pose. Closures implement it.
pub trait ClearanceField {
    /// Clearance at `p` = `[x, y]`.
    fn clearance(&self, p: [f32; 2]) -> f32;
}

impl<F: Fn([f32; 2]) -> f32> ClearanceField for F {
    fn clearance(&self, p: [f32; 2]) -> f32 {
        self(p)
    }
}

/// The constants of the target score, with defaults for a 0.18 m disc robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TargetConfig {
    /// Clearance below which the barrier engages, metres. Default 0.40: the robot radius
    /// (0.18) plus 0.22 m, so that the centre of a 0.8–1.0 m doorway (clearance 0.40–0.50)
    /// is not penalised while brushing a wall is.
    pub d_safe: f32,
    /// Sharpness κ of the softplus barrier, 1/m. Default 20: the barrier turns on over
    /// about 5 cm, smooth enough to regress, sharp enough to rank.
    pub sharpness: f32,
    /// Slope β of the barrier below `d_safe`, per metre of missing clearance and per
    /// waypoint. Default 10: one waypoint touching an obstacle (d = 0) costs about 4.
    pub barrier_weight: f32,
    /// Weight α of the clearance-gain term. Default 1: a path that ends 0.1 m farther from
    /// obstacles than it started gains 0.1, a tie-breaker next to the barrier.
    pub alpha: f32,
    /// Weight λ of the smoothness penalty, per m² of squared second difference. Default
    /// 10: a gentle 1 m-radius curve at 0.2 m spacing costs about 0.1, a ±0.1 m zig-zag
    /// about 10, as much as two waypoints grazing a wall.
    pub lambda: f32,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            d_safe: 0.40,
            sharpness: 20.0,
            barrier_weight: 10.0,
            alpha: 1.0,
            lambda: 10.0,
        }
    }
}

impl TargetConfig {
    /// Checks that the constants are finite and have the right signs.
    pub fn validate(&self) -> Result<()> {
        let check = |field, v: f32, positive: bool| {
            if !v.is_finite() || v < 0.0 || (positive && v == 0.0) {
                Err(EvaluatorError::Config {
                    field,
                    reason: format!(
                        "must be a finite {} number, got {v}",
                        if positive { "positive" } else { "non-negative" }
                    ),
                })
            } else {
                Ok(())
            }
        };
        check("d_safe", self.d_safe, false)?;
        check("sharpness", self.sharpness, true)?;
        check("barrier_weight", self.barrier_weight, false)?;
        check("alpha", self.alpha, false)?;
        check("lambda", self.lambda, false)
    }

    /// The barrier ψ(x), x = d_safe − d.
    pub fn barrier(&self, x: f32) -> f32 {
        let z = self.sharpness * x;
        // Numerically stable softplus.
        let softplus = if z > 20.0 { z } else { z.exp().ln_1p() };
        self.barrier_weight * softplus / self.sharpness
    }
}

/// The two parts of a target score, for diagnostics.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScoreParts {
    /// s_safe.
    pub safety: f32,
    /// s_smooth (before the λ weight).
    pub smoothness: f32,
    /// s̃ = s_safe − λ s_smooth.
    pub total: f32,
}

/// The target score of one trajectory of waypoints in the robot's frame (the origin is
/// the robot's current position and is not part of `waypoints`).
pub fn target_score(
    waypoints: &[[f32; 2]],
    clearance: &impl ClearanceField,
    config: &TargetConfig,
) -> Result<ScoreParts> {
    if waypoints.is_empty() {
        return Err(EvaluatorError::Shape {
            what: "trajectory",
            expected: "at least one waypoint".into(),
            got: "0 waypoints".into(),
        });
    }
    if waypoints.iter().flatten().any(|v| !v.is_finite()) {
        return Err(EvaluatorError::NonFinite { what: "trajectory" });
    }
    let points = std::iter::once([0.0f32, 0.0]).chain(waypoints.iter().copied());
    let mut safety = 0.0f32;
    let mut previous_d: Option<f32> = None;
    for p in points.clone() {
        let d = clearance.clearance(p);
        if !d.is_finite() {
            return Err(EvaluatorError::NonFinite { what: "clearance" });
        }
        safety -= config.barrier(config.d_safe - d);
        if let Some(prev) = previous_d {
            safety += config.alpha * (d - prev);
        }
        previous_d = Some(d);
    }
    let all: Vec<[f32; 2]> = points.collect();
    let smoothness: f32 = all
        .windows(3)
        .map(|w| {
            let dx = w[2][0] - 2.0 * w[1][0] + w[0][0];
            let dy = w[2][1] - 2.0 * w[1][1] + w[0][1];
            dx * dx + dy * dy
        })
        .sum();
    Ok(ScoreParts {
        safety,
        smoothness,
        total: safety - config.lambda * smoothness,
    })
}

/// Checks that `flat` holds whole trajectories of `horizon` waypoints `(x, y)`; returns the
/// values per trajectory.
pub(crate) fn check_trajectories(flat: &[f32], horizon: usize) -> Result<usize> {
    let stride = horizon * 2;
    if horizon == 0 || !flat.len().is_multiple_of(stride) {
        return Err(EvaluatorError::Shape {
            what: "trajectories",
            expected: format!("a multiple of {stride} values ({horizon} waypoints x 2)"),
            got: format!("{} values", flat.len()),
        });
    }
    Ok(stride)
}

/// Target scores of many trajectories (each a slice of `horizon` waypoints, flattened
/// as `[x0, y0, x1, y1, ...]` per trajectory) against one clearance field.
pub fn target_scores(
    flat: &[f32],
    horizon: usize,
    clearance: &impl ClearanceField,
    config: &TargetConfig,
) -> Result<Vec<f32>> {
    config.validate()?;
    let stride = check_trajectories(flat, horizon)?;
    flat.chunks(stride)
        .map(|traj| {
            let waypoints: Vec<[f32; 2]> = traj.chunks(2).map(|p| [p[0], p[1]]).collect();
            target_score(&waypoints, clearance, config).map(|s| s.total)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A corridor along +x between y = -half_width and y = +half_width.
    fn corridor(half_width: f32) -> impl Fn([f32; 2]) -> f32 {
        move |p: [f32; 2]| half_width - p[1].abs()
    }

    fn straight(offset: f32) -> Vec<[f32; 2]> {
        (1..=8).map(|k| [0.25 * k as f32, offset]).collect()
    }

    #[test]
    fn barrier_is_smooth_and_monotone() {
        let c = TargetConfig::default();
        // 0.3 m clear of d_safe costs about a thousandth of a point.
        assert!(c.barrier(-0.3) < 2e-3);
        assert!(c.barrier(0.0) > 0.0);
        assert!((c.barrier(0.4) - 10.0 * 0.4).abs() < 0.01);
        let mut previous = f32::NEG_INFINITY;
        for i in -100..100 {
            let v = c.barrier(i as f32 * 0.01);
            assert!(v >= previous);
            previous = v;
        }
    }

    #[test]
    fn middle_of_corridor_beats_hugging_a_wall() {
        let c = TargetConfig::default();
        // The same straight path, once down the middle of a 1.2 m corridor and once with the
        // corridor shifted so that the path runs 0.15 m from its left wall.
        let path = straight(0.0);
        let middle = target_score(&path, &corridor(0.6), &c).unwrap().total;
        let shifted = |p: [f32; 2]| 0.6 - (p[1] + 0.45).abs();
        let hugging = target_score(&path, &shifted, &c).unwrap().total;
        assert!(middle > hugging, "middle {middle} vs hugging {hugging}");
    }

    #[test]
    fn straight_beats_zigzag_and_obstacle_is_lowest() {
        let c = TargetConfig::default();
        let field = corridor(1.0);
        let line = target_score(&straight(0.0), &field, &c).unwrap().total;
        let zig: Vec<[f32; 2]> = (1..=8)
            .map(|k| [0.25 * k as f32, if k % 2 == 0 { 0.1 } else { -0.1 }])
            .collect();
        let zigzag = target_score(&zig, &field, &c).unwrap().total;
        assert!(line > zigzag, "line {line} vs zigzag {zigzag}");
        // A box obstacle across x in [0.9, 1.3]: clearance negative inside.
        let with_box = |p: [f32; 2]| {
            let walls = 1.0 - p[1].abs();
            let dx = (p[0] - 1.1).abs() - 0.2;
            let dy = p[1].abs() - 0.3;
            let box_d = if dx > 0.0 || dy > 0.0 {
                dx.max(0.0).hypot(dy.max(0.0))
            } else {
                dx.max(dy)
            };
            walls.min(box_d)
        };
        let through = target_score(&straight(0.0), &with_box, &c).unwrap().total;
        assert!(
            through < zigzag && through < line,
            "through {through}, zigzag {zigzag}, line {line}"
        );
    }

    #[test]
    fn bad_inputs_are_errors() {
        let c = TargetConfig::default();
        let field = corridor(1.0);
        assert!(matches!(
            target_score(&[], &field, &c),
            Err(EvaluatorError::Shape { .. })
        ));
        assert!(matches!(
            target_score(&[[f32::NAN, 0.0]], &field, &c),
            Err(EvaluatorError::NonFinite { .. })
        ));
        assert!(matches!(
            target_score(&[[1.0, 0.0]], &|_: [f32; 2]| f32::NAN, &c),
            Err(EvaluatorError::NonFinite { .. })
        ));
        assert!(target_scores(&[0.0; 5], 2, &field, &c).is_err());
        let bad = TargetConfig {
            sharpness: 0.0,
            ..c
        };
        assert!(target_scores(&[0.0; 4], 2, &field, &bad).is_err());
        assert_eq!(
            target_scores(&[0.1, 0.0, 0.2, 0.0, 0.1, 0.0, 0.2, 0.05], 2, &field, &c)
                .unwrap()
                .len(),
            2
        );
    }
}
