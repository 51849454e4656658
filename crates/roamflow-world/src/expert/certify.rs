//! Driving commands through [`World::step`], the real collision-checked robot: the
//! public [`replay`] and the certification every plan passes before it is returned.

use crate::error::Result;
use crate::math::Pose2;
use crate::world::World;

/// Drives `commands` through [`World::step`], the real collision-checked robot, from
/// `start`; returns the poses (starting with `start`) and how many steps collided.
pub fn replay(world: &World, start: Pose2, commands: &[(f32, f32)]) -> Result<(Vec<Pose2>, usize)> {
    start.check_finite()?;
    let mut poses = Vec::with_capacity(commands.len() + 1);
    poses.push(start);
    let mut pose = start;
    let mut collisions = 0;
    for &(v, omega) in commands {
        let out = world.step(pose, v, omega)?;
        collisions += usize::from(out.collided);
        pose = out.pose;
        poses.push(pose);
    }
    Ok((poses, collisions))
}

/// Drives `commands` through [`World::step`] from `start`; the poses if no step collides,
/// every step lands exactly where [`RobotConfig::integrate`] puts it, and every pose the
/// robot moved to keeps exact clearance of at least the radius.
///
/// [`RobotConfig::integrate`]: crate::robot::RobotConfig::integrate
pub(super) fn certify(world: &World, start: Pose2, commands: &[(f32, f32)]) -> Option<Vec<Pose2>> {
    let robot = world.robot();
    let mut poses = Vec::with_capacity(commands.len() + 1);
    poses.push(start);
    let mut pose = start;
    for &(v, omega) in commands {
        let expected = robot.integrate(pose, v, omega, 1.0);
        let out = world.step(pose, v, omega).ok()?;
        if out.collided || out.pose != expected {
            return None;
        }
        // The field is within a few millimetres of the exact clearance.
        if v != 0.0
            && world.distance_field().distance(expected.position()) < robot.radius + 0.03
            && world.clearance(expected.position()) < robot.radius
        {
            return None;
        }
        pose = expected;
        poses.push(pose);
    }
    Some(poses)
}
