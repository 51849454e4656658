//! Poses and angles. Points and vectors are [`glam::Vec2`] (re-exported as [`Vec2`]),
//! the type parry2d uses too; x and y are metres, yaw is radians counter-clockwise from
//! +x.

use serde::{Deserialize, Serialize};

pub use glam::Vec2;

use crate::error::{Result, WorldError};

/// A planar pose: position in metres and heading in radians.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2 {
    /// x in metres.
    pub x: f32,
    /// y in metres.
    pub y: f32,
    /// Heading in radians, counter-clockwise from +x.
    pub yaw: f32,
}

impl Pose2 {
    /// A pose from its parts.
    pub const fn new(x: f32, y: f32, yaw: f32) -> Self {
        Self { x, y, yaw }
    }

    /// The position as a vector.
    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }

    /// The unit heading vector.
    pub fn heading(&self) -> Vec2 {
        Vec2::new(self.yaw.cos(), self.yaw.sin())
    }

    /// Whether all three components are finite.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.yaw.is_finite()
    }

    /// An error unless the pose is finite.
    pub fn check_finite(&self) -> Result<()> {
        if self.is_finite() {
            Ok(())
        } else {
            Err(WorldError::NonFinite {
                what: "pose",
                value: format!("{self:?}"),
            })
        }
    }

    /// A world point expressed in this pose's frame (x forward, y left).
    pub fn to_local(&self, world: Vec2) -> Vec2 {
        let d = world - self.position();
        let (s, c) = self.yaw.sin_cos();
        Vec2::new(c * d.x + s * d.y, -s * d.x + c * d.y)
    }

    /// A point of this pose's frame expressed in the world.
    pub fn to_world(&self, local: Vec2) -> Vec2 {
        let (s, c) = self.yaw.sin_cos();
        self.position() + Vec2::new(c * local.x - s * local.y, s * local.x + c * local.y)
    }

    /// Euclidean distance between the positions.
    pub fn distance(&self, other: &Pose2) -> f32 {
        self.position().distance(other.position())
    }

    /// Absolute heading difference in radians, in [0, π].
    pub fn heading_error(&self, other: &Pose2) -> f32 {
        wrap_angle(self.yaw - other.yaw).abs()
    }
}

/// Wraps an angle into (-π, π].
pub fn wrap_angle(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    let mut a = a % TAU;
    if a > PI {
        a -= TAU;
    } else if a <= -PI {
        a += TAU;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f32::consts::PI;

    #[test]
    fn local_and_world_are_inverse() {
        let pose = Pose2::new(1.0, -2.0, 0.7);
        let p = Vec2::new(3.0, 0.5);
        let back = pose.to_world(pose.to_local(p));
        assert!((back - p).length() < 1e-5);
        // A point straight ahead is at +x in the local frame.
        let ahead = pose.position() + pose.heading() * 2.0;
        let local = pose.to_local(ahead);
        assert!((local - Vec2::new(2.0, 0.0)).length() < 1e-5);
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        for a in [-7.0, -PI, -1.0, 0.0, 1.0, PI, 4.0, 13.0] {
            let w = wrap_angle(a);
            assert!(w > -PI - 1e-6 && w <= PI + 1e-6, "{a} -> {w}");
            assert!(
                ((a - w) / (2.0 * PI)).fract().abs() < 1e-4
                    || ((a - w) / (2.0 * PI)).fract().abs() > 1.0 - 1e-4
            );
        }
    }
}
