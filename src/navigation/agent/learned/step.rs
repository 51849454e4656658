//! One control step of the learned agent: a turn in place in progress, the decision at
//! its schedule (localization, the subgoal, candidates), and tracking the chosen
//! trajectory.

use roamflow_world::tracker::WaypointTracker;
use roamflow_world::{Pose2, RobotConfig, Vec2, wrap_angle};

use super::decide::Decision;
use super::localize::Localize;
use super::state::{LearnedAgent, Plan, Target};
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
        let (replan_every, localize_every, track_index) = (
            self.config.replan_every,
            self.config.localize_every,
            self.config.track_index,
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
            match self.decide(task, &frame, step, odometry, target, truth)? {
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
                Decision::Follow(plan) => {
                    self.state.as_mut().expect("begun").plan = Some((odometry, plan));
                }
            }
        }
        let state = self.state.as_mut().expect("begun");
        let (v, omega) = match &state.plan {
            Some((origin, plan)) => {
                let (command, toward_heading) = track(
                    plan,
                    *origin,
                    odometry,
                    track_index,
                    self.config.turn_radius_m,
                    &self.tracker,
                    &robot,
                )?;
                state.log.heading_turn_steps += usize::from(toward_heading);
                command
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

/// The command that follows waypoint `track_index` of `plan`, made at `origin` and seen
/// from `odometry` now, and whether it turns in place toward the waypoint's heading.
fn track(
    plan: &Plan,
    origin: Pose2,
    odometry: Pose2,
    track_index: usize,
    turn_radius_m: f32,
    tracker: &WaypointTracker,
    robot: &RobotConfig,
) -> Result<((f32, f32), bool)> {
    let k = track_index.min(plan.waypoints.len() - 1);
    let planned = Vec2::new(plan.waypoints[k][0], plan.waypoints[k][1]);
    Ok(match &plan.headings {
        // A plan that keeps the robot (nearly) where it planned: an in-place turn, toward
        // the waypoint's heading (NoMaD's rule for 4-D waypoints, with a radius instead of
        // an exact zero since predicted positions never are 0). The test is on the plan,
        // not on the robot's distance to the waypoint now, which shrinks as the robot
        // drives toward it.
        Some(headings) if planned.length() < turn_radius_m => {
            let heading = wrap_angle(origin.yaw + headings[k] - odometry.yaw);
            (tracker.turn_in_place(heading, robot)?, true)
        }
        _ => {
            let target = to_world_frame(origin, plan.waypoints[k]);
            let local = to_robot_frame(odometry, Pose2::new(target[0], target[1], 0.0));
            (
                tracker.command(Vec2::new(local[0], local[1]), robot)?,
                false,
            )
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_plan_with_headings_turns_in_place_where_positions_alone_stop() {
        let tracker = WaypointTracker::default();
        let robot = RobotConfig::default();
        let origin = Pose2::new(1.0, 2.0, 0.3);
        // An in-place turn to the right: positions a centimetre off the origin.
        let waypoints = vec![[0.01, 0.0]; 8];
        let turning = Plan {
            waypoints: waypoints.clone(),
            headings: Some((1..=8).map(|k| -0.5 * k as f32).collect()),
        };
        let ((v, omega), toward_heading) =
            track(&turning, origin, origin, 1, 0.1, &tracker, &robot).unwrap();
        assert!(toward_heading);
        assert_eq!(v, 0.0);
        assert!(omega < -0.5, "turns right, got {omega}");
        // Halfway through the turn, the heading is relative to the plan's origin.
        let turned = Pose2::new(1.0, 2.0, 0.3 - 1.2);
        let ((_, omega), _) = track(&turning, origin, turned, 1, 0.1, &tracker, &robot).unwrap();
        assert!(
            omega > 0.0 && omega < 1.0,
            "0.2 rad past its target: {omega}"
        );
        // Without headings the same positions stop the robot.
        let plain = Plan {
            waypoints,
            headings: None,
        };
        assert_eq!(
            track(&plain, origin, origin, 1, 0.1, &tracker, &robot).unwrap(),
            ((0.0, 0.0), false)
        );
        // A robot that has nearly caught up with a waypoint it planned far away drives on
        // to it: the turn rule looks at the plan, not at the distance left.
        let forward = Plan {
            waypoints: vec![[0.5, 0.0]; 8],
            headings: Some(vec![0.0; 8]),
        };
        let near = Pose2::new(1.0 + 0.45 * 0.3f32.cos(), 2.0 + 0.45 * 0.3f32.sin(), 0.3);
        let ((v, _), toward_heading) =
            track(&forward, origin, near, 1, 0.1, &tracker, &robot).unwrap();
        assert!(!toward_heading && v > 0.0, "stalled at {v}");
        // A waypoint beyond the radius is steered to by position, headings or not.
        let ahead = Plan {
            waypoints: vec![[0.5, 0.2]; 8],
            headings: Some(vec![-2.0; 8]),
        };
        let ((v, omega), toward_heading) =
            track(&ahead, origin, origin, 1, 0.1, &tracker, &robot).unwrap();
        assert!(!toward_heading);
        assert!(v > 0.0 && omega > 0.0, "left toward the point: {v} {omega}");
    }
}
