//! A waypoint tracker in NoMaD's manner: a proportional controller that turns a
//! robot-frame waypoint into a `(v, ω)` command within the robot's limits.
//!
//! NoMaD's `pd_controller.py` (despite the name it is proportional only) reads the
//! waypoint `(dx, dy)` (x forward, y left, metres), sets `v = dx / DT` and
//! `ω = atan(dy / dx) / DT`, and clips `v` to `[0, max_v]` (no reversing) and `ω` to
//! `±max_w`. When `|dx|` is tiny it turns in place at `sign(dy)·π / (2·DT)`, and when the
//! waypoint carries a heading and its position is (near) zero it turns in place toward
//! that heading, `ω = atan2(hy, hx) / DT`.
//!
//! This tracker follows that rule with one change: the heading error is
//! `atan2(dy, dx)` instead of `atan(dy / dx)`. The two agree for waypoints ahead
//! (`dx > 0`), and NoMaD's `|dx| < ε` special case is `atan2`'s value at `dx = 0`; for a
//! waypoint *behind* the robot `atan` points the turn away from the waypoint (it folds
//! the angle into (-π/2, π/2)), while `atan2` turns toward it. Behind the robot `dx < 0`,
//! so `v` clips to 0 and the robot rotates in place, as in NoMaD.

use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError};
use crate::math::{Vec2, wrap_angle};
use crate::robot::RobotConfig;

/// Settings of the [`WaypointTracker`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TrackerConfig {
    /// Time in seconds in which the controller aims to reach the waypoint: `v = dx / T`,
    /// `ω = heading error / T` before clipping. Default 0.25 s, NoMaD's
    /// `DT = 1 / frame_rate` at its 4 Hz frame rate; smaller values steer harder.
    pub horizon: f32,
    /// A waypoint closer than this (metres) counts as reached: the robot stops, or turns
    /// in place toward the goal heading. Default 0.02 m (NoMaD uses 1e-8: exactly zero).
    pub arrival_radius: f32,
    /// Heading errors below this (radians) need no in-place turn at arrival.
    /// Default 0.01 rad (about 0.6°).
    pub heading_tolerance: f32,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            horizon: 0.25,
            arrival_radius: 0.02,
            heading_tolerance: 0.01,
        }
    }
}

impl TrackerConfig {
    /// Checks that the settings make sense.
    pub fn validate(&self) -> Result<()> {
        if !(self.horizon.is_finite() && self.horizon > 0.0) {
            return Err(WorldError::InvalidConfig {
                field: "tracker.horizon",
                reason: format!("must be positive, got {}", self.horizon),
            });
        }
        if !(self.arrival_radius.is_finite() && self.arrival_radius >= 0.0) {
            return Err(WorldError::InvalidConfig {
                field: "tracker.arrival_radius",
                reason: format!("must be non-negative, got {}", self.arrival_radius),
            });
        }
        if !(self.heading_tolerance.is_finite() && self.heading_tolerance >= 0.0) {
            return Err(WorldError::InvalidConfig {
                field: "tracker.heading_tolerance",
                reason: format!("must be non-negative, got {}", self.heading_tolerance),
            });
        }
        Ok(())
    }
}

/// NoMaD's proportional waypoint-to-velocity controller (see the [module](self) docs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WaypointTracker {
    config: TrackerConfig,
}

impl WaypointTracker {
    /// A tracker with validated settings.
    pub fn new(config: TrackerConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The settings.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The command `(v, ω)` that steers toward `waypoint` (robot frame: x forward, y
    /// left, metres), within `robot`'s limits. A reached waypoint (closer than
    /// [`TrackerConfig::arrival_radius`]) gives a stop. A non-finite waypoint is an error.
    pub fn command(&self, waypoint: Vec2, robot: &RobotConfig) -> Result<(f32, f32)> {
        check_waypoint(waypoint)?;
        if waypoint.length() < self.config.arrival_radius {
            return Ok(robot.clamp(0.0, 0.0));
        }
        Ok(self.steer(waypoint, robot))
    }

    /// Like [`WaypointTracker::command`], but at a reached waypoint the robot turns in
    /// place toward `heading`: the goal heading in the robot frame (radians,
    /// counter-clockwise from the robot's forward axis), NoMaD's 4-D waypoint case.
    pub fn command_with_heading(
        &self,
        waypoint: Vec2,
        heading: f32,
        robot: &RobotConfig,
    ) -> Result<(f32, f32)> {
        check_waypoint(waypoint)?;
        if !heading.is_finite() {
            return Err(WorldError::NonFinite {
                what: "waypoint heading",
                value: format!("{heading}"),
            });
        }
        if waypoint.length() < self.config.arrival_radius {
            return self.turn_in_place(heading, robot);
        }
        Ok(self.steer(waypoint, robot))
    }

    /// The in-place turn toward `heading` (robot frame, radians) of
    /// [`WaypointTracker::command_with_heading`] at a reached waypoint: `v = 0`, and
    /// `ω = heading / horizon` within the limits, 0 within the heading tolerance. A
    /// non-finite heading is an error.
    pub fn turn_in_place(&self, heading: f32, robot: &RobotConfig) -> Result<(f32, f32)> {
        if !heading.is_finite() {
            return Err(WorldError::NonFinite {
                what: "waypoint heading",
                value: format!("{heading}"),
            });
        }
        let error = wrap_angle(heading);
        let omega = if error.abs() <= self.config.heading_tolerance {
            0.0
        } else {
            error / self.config.horizon
        };
        Ok(robot.clamp(0.0, omega))
    }

    fn steer(&self, waypoint: Vec2, robot: &RobotConfig) -> (f32, f32) {
        let t = self.config.horizon;
        let v = (waypoint.x / t).clamp(0.0, robot.v_max.max(0.0));
        let omega = waypoint.y.atan2(waypoint.x) / t;
        robot.clamp(v, omega)
    }
}

fn check_waypoint(waypoint: Vec2) -> Result<()> {
    if waypoint.is_finite() {
        Ok(())
    } else {
        Err(WorldError::NonFinite {
            what: "waypoint",
            value: format!("({}, {})", waypoint.x, waypoint.y),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn within_limits(robot: &RobotConfig, (v, omega): (f32, f32)) -> bool {
        v >= robot.v_min && v <= robot.v_max && omega.abs() <= robot.omega_max
    }

    #[test]
    fn straight_ahead_drives_without_turning() {
        let tracker = WaypointTracker::default();
        let robot = RobotConfig::default();
        let (v, omega) = tracker.command(Vec2::new(0.1, 0.0), &robot).unwrap();
        assert!(v > 0.0 && omega == 0.0, "({v}, {omega})");
        // Far ahead saturates at v_max.
        let (v, omega) = tracker.command(Vec2::new(2.0, 0.0), &robot).unwrap();
        assert_eq!((v, omega), (robot.v_max, 0.0));
    }

    #[test]
    fn left_turns_left_and_right_turns_right() {
        let tracker = WaypointTracker::default();
        let robot = RobotConfig::default();
        let (v, omega) = tracker.command(Vec2::new(0.3, 0.1), &robot).unwrap();
        assert!(v > 0.0 && omega > 0.0, "({v}, {omega})");
        let (_, omega) = tracker.command(Vec2::new(0.3, -0.1), &robot).unwrap();
        assert!(omega < 0.0);
        // Straight left: NoMaD's |dx| < eps case, a turn in place.
        let (v, omega) = tracker.command(Vec2::new(0.0, 0.5), &robot).unwrap();
        assert!(v == 0.0 && omega > 0.0);
    }

    #[test]
    fn waypoint_behind_rotates_in_place_toward_it() {
        let tracker = WaypointTracker::default();
        let robot = RobotConfig::default();
        let (v, omega) = tracker.command(Vec2::new(-0.5, 0.05), &robot).unwrap();
        assert_eq!(v, 0.0);
        assert!(
            omega > 0.0,
            "turns toward the waypoint behind-left: {omega}"
        );
        let (v, omega) = tracker.command(Vec2::new(-0.5, -0.05), &robot).unwrap();
        assert!(v == 0.0 && omega < 0.0);
    }

    #[test]
    fn reached_waypoint_stops_or_turns_to_the_goal_heading() {
        let tracker = WaypointTracker::default();
        let robot = RobotConfig::default();
        assert_eq!(tracker.command(Vec2::ZERO, &robot).unwrap(), (0.0, 0.0));
        let (v, omega) = tracker
            .command_with_heading(Vec2::new(0.005, 0.0), 1.0, &robot)
            .unwrap();
        assert!(v == 0.0 && omega > 0.0);
        let (v, omega) = tracker
            .command_with_heading(Vec2::ZERO, -0.1, &robot)
            .unwrap();
        assert!(v == 0.0 && omega < 0.0 && omega >= -robot.omega_max);
        // Aligned: nothing to do.
        assert_eq!(
            tracker
                .command_with_heading(Vec2::ZERO, 0.001, &robot)
                .unwrap(),
            (0.0, 0.0)
        );
        // Away from the waypoint the heading is ignored.
        let (v, omega) = tracker
            .command_with_heading(Vec2::new(1.0, 0.0), 2.0, &robot)
            .unwrap();
        assert!(v > 0.0 && omega == 0.0);
    }

    #[test]
    fn commands_stay_within_limits() {
        let tracker = WaypointTracker::default();
        let robots = [
            RobotConfig::default(),
            RobotConfig {
                v_max: 0.25,
                omega_max: 0.17,
                ..RobotConfig::default()
            },
            RobotConfig {
                v_min: 0.05,
                ..RobotConfig::default()
            },
        ];
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        for robot in &robots {
            for _ in 0..2_000 {
                let w = Vec2::new(rng.random_range(-3.0..3.0), rng.random_range(-3.0..3.0))
                    * rng.random::<f32>().powi(3);
                let h = rng.random_range(-10.0..10.0);
                let c = tracker.command(w, robot).unwrap();
                assert!(within_limits(robot, c), "{w} -> {c:?}");
                let c = tracker.command_with_heading(w, h, robot).unwrap();
                assert!(within_limits(robot, c), "{w}, {h} -> {c:?}");
            }
        }
    }

    #[test]
    fn non_finite_input_is_an_error() {
        let tracker = WaypointTracker::default();
        let robot = RobotConfig::default();
        assert!(tracker.command(Vec2::new(f32::NAN, 0.0), &robot).is_err());
        assert!(
            tracker
                .command(Vec2::new(0.0, f32::INFINITY), &robot)
                .is_err()
        );
        assert!(
            tracker
                .command_with_heading(Vec2::ZERO, f32::NAN, &robot)
                .is_err()
        );
        assert!(
            WaypointTracker::new(TrackerConfig {
                horizon: 0.0,
                ..TrackerConfig::default()
            })
            .is_err()
        );
    }
}
