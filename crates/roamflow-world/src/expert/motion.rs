//! Whole-step command runs shared by the analytic expansion and the smoother: in-place
//! rotations, straight runs and arcs, each in whole 10 Hz steps.

use crate::math::Vec2;
use crate::robot::RobotConfig;

/// Rotations smaller than this (radians) are skipped.
pub(super) const MIN_TURN: f32 = 1e-3;
/// Straight runs shorter than this (metres) are skipped.
pub(super) const MIN_STRAIGHT: f32 = 1e-4;

/// Pushes an in-place rotation by `angle` in whole steps (fractional `ω`).
pub(super) fn push_rotation(robot: &RobotConfig, angle: f32, out: &mut Vec<(f32, f32)>) {
    if angle.abs() < MIN_TURN {
        return;
    }
    let n = (angle.abs() / (robot.omega_max * robot.dt)).ceil().max(1.0) as usize;
    let omega = angle / (n as f32 * robot.dt);
    let command = robot.clamp(0.0, omega);
    out.extend(std::iter::repeat_n(command, n));
}

/// Pushes a straight run of `length` metres at (up to) `v_max` in whole steps.
pub(super) fn push_straight(robot: &RobotConfig, length: f32, out: &mut Vec<(f32, f32)>) {
    if length < MIN_STRAIGHT {
        return;
    }
    let n = (length / (robot.v_max * robot.dt)).ceil().max(1.0) as usize;
    let v = length / (n as f32 * robot.dt);
    out.extend(std::iter::repeat_n(robot.clamp(v, 0.0), n));
}

/// Pushes an arc of `radius` turning through `angle` in whole steps.
pub(super) fn arc_commands(robot: &RobotConfig, radius: f32, angle: f32) -> Vec<(f32, f32)> {
    let length = radius * angle.abs();
    let n = (length / (robot.v_max * robot.dt))
        .ceil()
        .max((angle.abs() / (robot.omega_max * robot.dt)).ceil())
        .max(1.0) as usize;
    let t = n as f32 * robot.dt;
    vec![robot.clamp(length / t, angle / t); n]
}

/// Direction angle of `d`.
pub(super) fn angle_of(d: Vec2) -> f32 {
    d.y.atan2(d.x)
}
