//! The expert's settings ([`ExpertConfig`]), their defaults and validation.

use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError};

/// Settings of the [`HybridAStar`](super::HybridAStar) expert.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ExpertConfig {
    /// Size in metres of the search's xy cells (one kept state per cell and yaw bin).
    /// Default 0.1 m. Resolutions and heuristic cells must be at least 0.02 m.
    pub xy_resolution: f32,
    /// Number of yaw bins over 2π. Default 24 (15°).
    pub yaw_bins: usize,
    /// Length of a forward primitive in 10 Hz control steps (at least; see the module
    /// docs). Default 5 (0.5 s, 0.25 m at the default `v_max`).
    pub primitive_steps: usize,
    /// Turn rates of the forward primitives as fractions of `ω_max`, each in [-1, 1]; all
    /// run at `v_max`. Default `[-1, -0.5, 0, 0.5, 1]`.
    pub forward_omegas: Vec<f32>,
    /// Length of an in-place turn primitive (`v = 0`, `ω = ±ω_max`) in control steps (at
    /// least). Default 3 (0.3 rad at the default `ω_max`, more than one 15° bin).
    pub turn_steps: usize,
    /// Extra clearance in metres over the robot radius that every checked pose keeps on
    /// the distance field (which is within a few millimetres of the exact clearance). It
    /// also bounds the spacing of the collision checks. At least 0.002 m. Default 0.05 m.
    pub safety_margin: f32,
    /// Smaller margins tried in turn when no plan keeps `safety_margin` (a passage
    /// narrower than that, which the radius-eroded navmesh still counts as open). Each at
    /// least 0.002 m; the collision checks get denser with the margin. Default
    /// `[0.02, 0.005]`.
    pub fallback_margins: Vec<f32>,
    /// The fallback attempts search finer: xy cells of this size (metres). Default 0.05.
    pub fallback_xy_resolution: f32,
    /// Yaw bins of the fallback attempts. Default 36 (10°).
    pub fallback_yaw_bins: usize,
    /// Heuristic grid cell of the fallback attempts (metres); their grid opens every cell
    /// that can hold a valid pose. Default 0.05.
    pub fallback_heuristic_cell: f32,
    /// Cost in metres per radian of any rotation. Default 0.05.
    pub rotation_cost: f32,
    /// Additional cost in metres per radian of rotation in place. Default 0.5: the
    /// distance the default robot covers at `v_max` in the time it turns one radian at
    /// `ω_max`, which makes the cost proportional to time for in-place turns.
    pub turn_in_place_cost: f32,
    /// Weight `w` of the heuristic (`f = g + w·h`); above 1 trades optimality for speed.
    /// Default 1.2.
    pub heuristic_weight: f32,
    /// Cell size in metres of the heuristic's grid. Default 0.1 m.
    pub heuristic_cell: f32,
    /// A heuristic grid cell is open when the clearance at its centre is at least
    /// `radius + safety_margin - heuristic_leniency`. Larger values keep passages open on
    /// the grid that the search can just fit through, but also lure the search into gaps
    /// it cannot pass; 0 (the default) follows the search's own clearance rule, and the
    /// fallback attempts cover what that misses.
    pub heuristic_leniency: f32,
    /// Search budget: the most states expanded before giving up. Default 40,000.
    pub max_expansions: usize,
    /// Search budget of each fallback attempt. Default 10,000.
    pub fallback_max_expansions: usize,
    /// Analytic expansion (rotate–straight–rotate to the goal) is tried from every popped
    /// state within this distance of the goal, in metres. Default 3 m.
    pub shot_distance: f32,
    /// Farther away it is tried every this many expansions (0 = never). Default 10.
    pub shot_interval: usize,
    /// A popped state this close to the goal position (metres) ends the search when no
    /// shot lands exactly. Default 0.1 m.
    pub goal_position_tolerance: f32,
    /// Final heading errors up to this (radians) need no final in-place rotation.
    /// Default 0.01 rad.
    pub goal_heading_tolerance: f32,
    /// Whether to smooth the raw search result. Default true.
    pub smooth: bool,
    /// Largest fillet radius in metres tried at the smoothed path's corners. Default 2 m.
    pub fillet_max_radius: f32,
    /// Smallest fillet radius in metres; below it a corner is an in-place turn.
    /// Default 0.05 m.
    pub fillet_min_radius: f32,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            xy_resolution: 0.1,
            yaw_bins: 24,
            primitive_steps: 5,
            forward_omegas: vec![-1.0, -0.5, 0.0, 0.5, 1.0],
            turn_steps: 3,
            safety_margin: 0.05,
            fallback_margins: vec![0.02, 0.005],
            fallback_xy_resolution: 0.05,
            fallback_yaw_bins: 36,
            fallback_heuristic_cell: 0.05,
            rotation_cost: 0.05,
            turn_in_place_cost: 0.5,
            heuristic_weight: 1.2,
            heuristic_cell: 0.1,
            heuristic_leniency: 0.0,
            max_expansions: 40_000,
            fallback_max_expansions: 10_000,
            shot_distance: 3.0,
            shot_interval: 10,
            goal_position_tolerance: 0.1,
            goal_heading_tolerance: 0.01,
            smooth: true,
            fillet_max_radius: 2.0,
            fillet_min_radius: 0.05,
        }
    }
}

impl ExpertConfig {
    /// Checks that the settings make sense.
    pub fn validate(&self) -> Result<()> {
        fn bad(field: &'static str, reason: String) -> Result<()> {
            Err(WorldError::InvalidConfig { field, reason })
        }
        let positive = |x: f32| x.is_finite() && x > 0.0;
        let non_negative = |x: f32| x.is_finite() && x >= 0.0;
        for (field, value) in [
            ("expert.xy_resolution", self.xy_resolution),
            ("expert.fallback_xy_resolution", self.fallback_xy_resolution),
            ("expert.heuristic_cell", self.heuristic_cell),
            (
                "expert.fallback_heuristic_cell",
                self.fallback_heuristic_cell,
            ),
        ] {
            if !(value.is_finite() && value >= 0.02) {
                return bad(field, format!("must be at least 0.02 m, got {value}"));
            }
        }
        for (field, value) in [
            ("expert.yaw_bins", self.yaw_bins),
            ("expert.fallback_yaw_bins", self.fallback_yaw_bins),
        ] {
            if !(1..=1024).contains(&value) {
                return bad(field, format!("must be in 1..=1024, got {value}"));
            }
        }
        if self.primitive_steps == 0 || self.turn_steps == 0 {
            return bad(
                "expert.primitive_steps",
                "primitive_steps and turn_steps must be at least 1".into(),
            );
        }
        if self.forward_omegas.is_empty()
            || self.forward_omegas.len() > 64
            || self
                .forward_omegas
                .iter()
                .any(|f| !(f.is_finite() && f.abs() <= 1.0))
        {
            return bad(
                "expert.forward_omegas",
                format!(
                    "need 1 to 64 fractions in [-1, 1], got {:?}",
                    self.forward_omegas
                ),
            );
        }
        if !(self.safety_margin.is_finite() && self.safety_margin >= 0.002) {
            return bad(
                "expert.safety_margin",
                format!("must be at least 0.002 m, got {}", self.safety_margin),
            );
        }
        if self.fallback_margins.len() > 8
            || self
                .fallback_margins
                .iter()
                .any(|m| !(m.is_finite() && *m >= 0.002))
        {
            return bad(
                "expert.fallback_margins",
                format!(
                    "need at most 8 margins of at least 0.002 m, got {:?}",
                    self.fallback_margins
                ),
            );
        }
        for (field, value) in [
            ("expert.rotation_cost", self.rotation_cost),
            ("expert.turn_in_place_cost", self.turn_in_place_cost),
            ("expert.heuristic_leniency", self.heuristic_leniency),
            ("expert.shot_distance", self.shot_distance),
            (
                "expert.goal_position_tolerance",
                self.goal_position_tolerance,
            ),
            ("expert.goal_heading_tolerance", self.goal_heading_tolerance),
        ] {
            if !non_negative(value) {
                return bad(field, format!("must be non-negative, got {value}"));
            }
        }
        if !(self.heuristic_weight.is_finite() && self.heuristic_weight >= 1.0) {
            return bad(
                "expert.heuristic_weight",
                format!("must be at least 1, got {}", self.heuristic_weight),
            );
        }
        if self.max_expansions == 0 || self.fallback_max_expansions == 0 {
            return bad(
                "expert.max_expansions",
                "max_expansions and fallback_max_expansions must be at least 1".into(),
            );
        }
        if !(positive(self.fillet_min_radius)
            && self.fillet_max_radius.is_finite()
            && self.fillet_max_radius >= self.fillet_min_radius)
        {
            return bad(
                "expert.fillet_max_radius",
                format!(
                    "need 0 < fillet_min_radius <= fillet_max_radius, got [{}, {}]",
                    self.fillet_min_radius, self.fillet_max_radius
                ),
            );
        }
        Ok(())
    }
}
