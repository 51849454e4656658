//! The unicycle robot: a disc driven by forward speed `v` and turn rate `ω`, stepped at
//! a fixed rate, with Habitat's collision rule.
//!
//! A step integrates the unicycle exactly over `dt` (an arc of constant curvature), then
//! sweeps the disc along that arc and truncates it at the first contact. A collision is
//! any step the world shortened, as in Habitat's step filter. With `allow_sliding` the
//! part of the motion cut off is projected onto the contact's tangent and tried again,
//! so the robot slides along walls (Habitat's default; off here, as in newer Habitat
//! benchmarks). Rotation is never blocked: the robot is a disc.

use serde::{Deserialize, Serialize};

use crate::collision::CollisionWorld;
use crate::error::{Result, WorldError};
use crate::math::{Pose2, wrap_angle};

/// Physical limits and step rate of the robot.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RobotConfig {
    /// Disc radius in metres.
    pub radius: f32,
    /// Smallest forward speed (m/s); 0 means no reversing.
    pub v_min: f32,
    /// Largest forward speed (m/s).
    pub v_max: f32,
    /// Largest turn rate magnitude (rad/s).
    pub omega_max: f32,
    /// Control period in seconds (0.1 s is 10 Hz).
    pub dt: f32,
    /// Slide along obstacles instead of stopping at contact.
    pub allow_sliding: bool,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            radius: 0.18,
            v_min: 0.0,
            v_max: 0.5,
            omega_max: 1.0,
            dt: 0.1,
            allow_sliding: false,
        }
    }
}

/// The result of one robot step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutcome {
    /// Pose after the step.
    pub pose: Pose2,
    /// Whether the world shortened the motion (Habitat's collision rule).
    pub collided: bool,
    /// Distance the commanded motion would have covered, in metres.
    pub commanded_distance: f32,
    /// Straight-line distance actually moved, in metres.
    pub moved_distance: f32,
}

impl RobotConfig {
    /// Checks that the limits make sense.
    pub fn validate(&self) -> Result<()> {
        let bad = |field, reason: String| Err(WorldError::InvalidConfig { field, reason });
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return bad(
                "robot.radius",
                format!("must be positive, got {}", self.radius),
            );
        }
        if !(self.v_max.is_finite() && self.v_min.is_finite() && self.v_max >= self.v_min) {
            return bad(
                "robot.v_max",
                format!("need v_min <= v_max, got [{}, {}]", self.v_min, self.v_max),
            );
        }
        if !(self.omega_max.is_finite() && self.omega_max >= 0.0) {
            return bad(
                "robot.omega_max",
                format!("must be non-negative, got {}", self.omega_max),
            );
        }
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return bad("robot.dt", format!("must be positive, got {}", self.dt));
        }
        Ok(())
    }

    /// Clamps a command to the limits.
    pub fn clamp(&self, v: f32, omega: f32) -> (f32, f32) {
        (
            v.clamp(self.v_min, self.v_max),
            omega.clamp(-self.omega_max, self.omega_max),
        )
    }

    /// Where the unicycle goes in free space: exact integration of `(v, ω)` over
    /// `s * dt`, for `s` in [0, 1].
    pub fn integrate(&self, pose: Pose2, v: f32, omega: f32, s: f32) -> Pose2 {
        let t = self.dt * s;
        let yaw = pose.yaw + omega * t;
        let (x, y) = if (omega * t).abs() < 1e-6 {
            (
                pose.x + v * t * pose.yaw.cos(),
                pose.y + v * t * pose.yaw.sin(),
            )
        } else {
            let r = v / omega;
            (
                pose.x + r * (yaw.sin() - pose.yaw.sin()),
                pose.y - r * (yaw.cos() - pose.yaw.cos()),
            )
        };
        Pose2::new(x, y, wrap_angle(yaw))
    }

    /// One control step from `pose` under the command `(v, ω)` (clamped to the limits).
    pub fn step(
        &self,
        world: &CollisionWorld,
        pose: Pose2,
        v: f32,
        omega: f32,
    ) -> Result<StepOutcome> {
        pose.check_finite()?;
        if !(v.is_finite() && omega.is_finite()) {
            return Err(WorldError::NonFinite {
                what: "velocity command",
                value: format!("v = {v}, omega = {omega}"),
            });
        }
        let (v, omega) = self.clamp(v, omega);
        let commanded = v.abs() * self.dt;
        let target = self.integrate(pose, v, omega, 1.0);
        let sweep = world.sweep(
            |s| self.integrate(pose, v, omega, s).position(),
            commanded,
            self.radius,
        );
        let mut position = self.integrate(pose, v, omega, sweep.fraction).position();

        if sweep.blocked && self.allow_sliding {
            // Slide: project what is left of the motion onto the contact's tangent.
            let remaining = target.position() - position;
            let (nearest, _) = world.nearest(position);
            let normal = (position - nearest).normalize_or_zero();
            let tangential = remaining - normal * remaining.dot(normal).min(0.0);
            let length = tangential.length();
            if length > 1e-6 {
                let start = position;
                let slide = world.sweep(|s| start + tangential * s, length, self.radius);
                position = start + tangential * slide.fraction;
            }
        }

        let moved = position.distance(pose.position());
        let straight = target.position().distance(pose.position());
        // Habitat: (|Δp_after|² + 1e-5) < |Δp_before|² flags a collision.
        let collided = sweep.blocked && moved * moved + 1e-5 < straight * straight;
        Ok(StepOutcome {
            pose: Pose2::new(position.x, position.y, target.yaw),
            collided,
            commanded_distance: commanded,
            moved_distance: moved,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec2;
    use crate::scene::{Solid, SolidShape, SolidSource};

    fn world_with_wall() -> CollisionWorld {
        CollisionWorld::new(vec![Solid {
            shape: SolidShape::Rect {
                center: Vec2::new(1.05, 0.0),
                half: Vec2::new(0.05, 3.0),
                yaw: 0.0,
            },
            height: 2.5,
            material: 0,
            cap_material: None,
            source: SolidSource::Wall(0),
        }])
    }

    #[test]
    fn integrates_straight_and_arcs_exactly() {
        let cfg = RobotConfig::default();
        let p = cfg.integrate(Pose2::new(0.0, 0.0, 0.0), 0.5, 0.0, 1.0);
        assert!((p.x - 0.05).abs() < 1e-6 && p.y.abs() < 1e-6);
        // A full circle of radius 0.5 at ω = 1 returns to the start after 2π seconds.
        let cfg = RobotConfig {
            dt: std::f32::consts::TAU,
            ..cfg
        };
        let p = cfg.integrate(Pose2::new(1.0, 2.0, 0.3), 0.5, 1.0, 1.0);
        assert!(
            (p.x - 1.0).abs() < 1e-4 && (p.y - 2.0).abs() < 1e-4,
            "{p:?}"
        );
    }

    #[test]
    fn free_step_moves_fully_and_blocked_step_collides() {
        let cfg = RobotConfig::default();
        let world = world_with_wall();
        let free = cfg
            .step(&world, Pose2::new(0.0, 0.0, 0.0), 0.5, 0.0)
            .unwrap();
        assert!(!free.collided && (free.pose.x - 0.05).abs() < 1e-5);

        // 0.04 m short of contact: the 0.05 m step is cut to 0.04 m and flagged.
        let near = Pose2::new(1.0 - 0.18 - 0.04, 0.0, 0.0);
        let blocked = cfg.step(&world, near, 0.5, 0.0).unwrap();
        assert!(blocked.collided);
        assert!(
            (blocked.pose.x - (1.0 - 0.18)).abs() < 2e-3,
            "{:?}",
            blocked.pose
        );
        assert!(world.is_free(blocked.pose.position(), cfg.radius));

        // Turning in place at the wall is never blocked.
        let turn = cfg.step(&world, blocked.pose, 0.0, 1.0).unwrap();
        assert!(!turn.collided && (turn.pose.yaw - 0.1).abs() < 1e-5);
    }

    #[test]
    fn sliding_moves_along_the_wall() {
        let cfg = RobotConfig {
            allow_sliding: true,
            ..RobotConfig::default()
        };
        let world = world_with_wall();
        let at_wall = Pose2::new(1.0 - 0.18 - 0.001, 0.0, std::f32::consts::FRAC_PI_4);
        let out = cfg.step(&world, at_wall, 0.5, 0.0).unwrap();
        assert!(out.collided);
        assert!(out.pose.y > 0.02, "slid to {:?}", out.pose);
        assert!(world.is_free(out.pose.position(), cfg.radius));
    }

    #[test]
    fn non_finite_input_is_an_error() {
        let cfg = RobotConfig::default();
        let world = world_with_wall();
        assert!(
            cfg.step(&world, Pose2::new(f32::NAN, 0.0, 0.0), 0.1, 0.0)
                .is_err()
        );
        assert!(
            cfg.step(&world, Pose2::default(), f32::INFINITY, 0.0)
                .is_err()
        );
    }
}
