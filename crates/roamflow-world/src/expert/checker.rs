//! Pose validity on the distance field ([`Checker`]): the required clearance (relaxed
//! near a tight start or goal), single control steps, command runs and straight
//! segments.

use crate::distance_field::DistanceField;
use crate::math::{Pose2, Vec2};
use crate::robot::RobotConfig;

/// How fast (metres of clearance per metre of distance) the relaxed requirement around
/// a tight start or goal rises to the full one.
const RELAX_SLOPE: f32 = 0.5;
/// Spacing in metres of the samples of the smoother's straight-line checks, and the
/// extra clearance they demand (covering the bilinear field's dip between samples).
const LINE_SPACING: f32 = 0.02;
const LINE_BONUS: f32 = 0.015;

/// Pose validity on the distance field.
pub(super) struct Checker<'a> {
    pub(super) field: &'a DistanceField,
    pub(super) robot: RobotConfig,
    pub(super) threshold: f32,
    pub(super) relax: [Option<(Vec2, f32)>; 2],
    pub(super) spacing: f32,
}

impl Checker<'_> {
    /// The clearance a position must keep.
    pub(super) fn required(&self, p: Vec2) -> f32 {
        let mut r = self.threshold;
        for (centre, base) in self.relax.iter().flatten() {
            r = r.min(base + RELAX_SLOPE * p.distance(*centre));
        }
        r
    }

    fn point_ok(&self, p: Vec2, bonus: f32) -> bool {
        self.field.distance(p) >= self.required(p) + bonus
    }

    /// One control step from `pose`; the next pose if every checked point is free.
    pub(super) fn step(&self, pose: Pose2, v: f32, omega: f32, bonus: f32) -> Option<Pose2> {
        let next = self.robot.integrate(pose, v, omega, 1.0);
        let moved = v.abs() * self.robot.dt;
        if moved > 0.0 {
            let n = (moved / self.spacing).ceil().max(1.0) as u32;
            for k in 1..n {
                let p = self.robot.integrate(pose, v, omega, k as f32 / n as f32);
                if !self.point_ok(p.position(), bonus) {
                    return None;
                }
            }
            if !self.point_ok(next.position(), bonus) {
                return None;
            }
        }
        Some(next)
    }

    /// Runs `commands` from `pose`: the final pose, or `None` at the first blocked step.
    pub(super) fn run(
        &self,
        mut pose: Pose2,
        commands: &[(f32, f32)],
        bonus: f32,
    ) -> Option<Pose2> {
        for &(v, omega) in commands {
            pose = self.step(pose, v, omega, bonus)?;
        }
        Some(pose)
    }

    /// Whether the straight segment a–b keeps the required clearance (sampled).
    pub(super) fn segment_ok(&self, a: Vec2, b: Vec2) -> bool {
        let n = (a.distance(b) / LINE_SPACING).ceil().max(1.0) as u32;
        (0..=n).all(|k| self.point_ok(a.lerp(b, k as f32 / n as f32), LINE_BONUS))
    }
}
