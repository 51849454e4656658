//! One control step of the learned agent: a turn in place in progress, the decision at
//! its schedule (localization, the subgoal, candidates), and tracking the chosen
//! trajectory.

use roamflow_world::{Pose2, Vec2};

use super::decide::Decision;
use super::localize::Localize;
use super::state::{LearnedAgent, Target};
use crate::actions::{to_robot_frame, to_world_frame};
use crate::error::{Error, Result};
use crate::navigation::agent::stop::{InPlaceLook, LookStep};
use crate::navigation::agent::{Command, Sensors, Task, Truth};
use crate::policy::Observation;

#[allow(private_bounds)]
impl<'p, L: Localize> LearnedAgent<'p, L> {
    pub(super) fn step_with(
        &mut self,
        task: &Task<'_>,
        sensors: &Sensors<'_>,
        truth: Option<&Truth<'_>>,
    ) -> Result<Command> {
        let (replan_every, localize_every, track_index, track_beyond) = (
            self.config.replan_every,
            self.config.localize_every,
            self.config.track_index,
            self.config.track_beyond_m,
        );
        let stop_distance = self.config.stop.stop_distance;
        let robot = task.robot;
        let state = self
            .state
            .as_mut()
            .ok_or_else(|| Error::config("agent", "step before begin"))?;
        let step = sensors.step();
        let odometry = sensors.odometry();
        // A turn in place in progress.
        if let Some((look, then_stop)) = &mut state.look {
            let mut looked = None;
            loop {
                match look.next(odometry.yaw, robot.omega_max, robot.dt, looked) {
                    LookStep::Look => {
                        let frame = sensors.frame()?;
                        looked = Some(
                            self.policy
                                .distances(&[Observation::from(&frame)], &[task.goal_rgb])?[0],
                        );
                    }
                    LookStep::Turn(omega) => return Ok(Command::Drive { v: 0.0, omega }),
                    LookStep::Done(best) => {
                        let stop = *then_stop || best < stop_distance;
                        state.look = None;
                        if stop {
                            return Ok(Command::Stop);
                        }
                        state.plan = None;
                        state.decide_now = true;
                        break;
                    }
                }
            }
        }
        if state.decide_now || step.is_multiple_of(replan_every) {
            state.decide_now = false;
            let frame = sensors.frame()?;
            let localize = step.is_multiple_of(localize_every);
            let first = state.subgoal.is_none();
            if first {
                let goal =
                    self.localization
                        .goal_node(self.policy, &state.navigator, task, truth)?;
                state.subgoal = Some(self.localization.locate(
                    self.policy,
                    &mut state.navigator,
                    task,
                    &frame,
                    Some(goal),
                    truth,
                )?);
            } else if localize {
                state.subgoal = Some(self.localization.locate(
                    self.policy,
                    &mut state.navigator,
                    task,
                    &frame,
                    None,
                    truth,
                )?);
            }
            let subgoal = state.subgoal.as_ref().expect("localized above");
            if localize || first {
                state.log.localizations.push((step, subgoal.current));
            }
            state.approaching |= subgoal.reached_goal;
            let target = if state.approaching {
                Target::Goal
            } else {
                let i = subgoal
                    .path
                    .iter()
                    .position(|&n| n == subgoal.node)
                    .ok_or_else(|| Error::config("navigator", "subgoal off its path"))?;
                Target::Node {
                    i,
                    hops: subgoal.path.len().saturating_sub(1),
                }
            };
            match self.decide(task, &frame, step, target, truth)? {
                Decision::Stop => {
                    return self.begin_look_or_stop(task, sensors, truth, true);
                }
                Decision::LookAround => {
                    let state = self.state.as_mut().expect("begun");
                    state.log.look_arounds += 1;
                    state.last_look_around = Some(step);
                    state.stop_streak = 0;
                    return self.begin_look_or_stop(task, sensors, truth, false);
                }
                Decision::Follow(waypoints) => {
                    self.state.as_mut().expect("begun").plan = Some((odometry, waypoints));
                }
            }
        }
        let state = self.state.as_ref().expect("begun");
        let (v, omega) = match &state.plan {
            Some((origin, waypoints)) => {
                let local =
                    tracked_waypoint(*origin, waypoints, odometry, track_index, track_beyond);
                self.tracker
                    .command(Vec2::new(local[0], local[1]), &robot)?
            }
            None => (0.0, 0.0),
        };
        Ok(Command::Drive { v, omega })
    }

    /// Starts a turn in place (and takes its first step), or stops at once when a Stop
    /// needs no turn (or the robot cannot turn).
    fn begin_look_or_stop(
        &mut self,
        task: &Task<'_>,
        sensors: &Sensors<'_>,
        truth: Option<&Truth<'_>>,
        stopping: bool,
    ) -> Result<Command> {
        let turn = task.robot.omega_max * task.robot.dt;
        let wanted = !stopping || self.config.stop.align_before_stop;
        let look = InPlaceLook::new(turn).filter(|_| wanted);
        let state = self.state.as_mut().expect("begun");
        match look {
            Some(look) => {
                state.look = Some((look, stopping));
                state.plan = None;
                self.step_with(task, sensors, truth)
            }
            None if stopping => Ok(Command::Stop),
            // A robot that cannot turn cannot look around: it goes on.
            None => Ok(Command::Drive { v: 0.0, omega: 0.0 }),
        }
    }
}

/// The waypoint of `waypoints` (planned from `origin`) that the controller steers at, in
/// the robot frame of `odometry`: index `track_index` (clamped to the last), or with
/// `beyond > 0` the first from there on that lies at least `beyond` metres from the plan's
/// origin (the last if none does; see
/// [`LearnedConfig::track_beyond_m`](super::LearnedConfig::track_beyond_m)). Measured from
/// the origin, not from the robot, so the choice holds for the plan's life and never
/// falls on a waypoint the robot has left behind.
pub(super) fn tracked_waypoint(
    origin: Pose2,
    waypoints: &[[f32; 2]],
    odometry: Pose2,
    track_index: usize,
    beyond: f32,
) -> [f32; 2] {
    // No waypoints: stand still.
    let Some(last) = waypoints.len().checked_sub(1) else {
        return [0.0, 0.0];
    };
    let first = track_index.min(last);
    let w = if beyond > 0.0 {
        waypoints[first..]
            .iter()
            .find(|w| w[0].hypot(w[1]) >= beyond)
            .copied()
            .unwrap_or(waypoints[last])
    } else {
        waypoints[first]
    };
    let target = to_world_frame(origin, w);
    to_robot_frame(odometry, Pose2::new(target[0], target[1], 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tracked_waypoint_skips_those_at_the_robot_only_when_asked() {
        // A turn in place, then a drive to the left: the first two waypoints sit at the
        // robot (the plan's origin, which is where the robot still is).
        let origin = Pose2::new(1.0, 2.0, 0.5);
        let plan = [[0.0, 0.01], [0.01, 0.0], [0.0, 0.25], [0.0, 0.5]];
        let at = |w: [f32; 2], want: [f32; 2]| {
            (w[0] - want[0]).abs() < 1e-5 && (w[1] - want[1]).abs() < 1e-5
        };
        // The fixed index (NoMaD's): the second waypoint, a centimetre ahead.
        assert!(at(
            tracked_waypoint(origin, &plan, origin, 1, 0.0),
            [0.01, 0.0]
        ));
        // Beyond 0.2 m: the first waypoint of the drive.
        assert!(at(
            tracked_waypoint(origin, &plan, origin, 1, 0.2),
            [0.0, 0.25]
        ));
        // Nothing that far: the last one.
        assert!(at(
            tracked_waypoint(origin, &plan, origin, 1, 5.0),
            [0.0, 0.5]
        ));
        // The distance is from the plan's origin: 0.2 m up the drive, the third waypoint
        // is still the one (5 cm to the left of a robot that drove without turning), not the
        // turn's waypoints now behind it.
        let moved = Pose2::new(
            origin.x - 0.2 * origin.yaw.sin(),
            origin.y + 0.2 * origin.yaw.cos(),
            origin.yaw,
        );
        let w = tracked_waypoint(origin, &plan, moved, 1, 0.2);
        assert!(at(w, [0.0, 0.05]), "{w:?}");
        // An index past the end is the last waypoint; no waypoints, stand still.
        assert!(at(
            tracked_waypoint(origin, &plan, origin, 9, 0.0),
            [0.0, 0.5]
        ));
        assert_eq!(tracked_waypoint(origin, &[], origin, 1, 0.2), [0.0, 0.0]);
    }
}
