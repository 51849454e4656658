//! The privileged reference agents: they read the [`Truth`] and bound what the graph and
//! the controller allow.
//!
//! - [`ExpertAgent`]: the Hybrid A* expert replays its plan from the true start to the
//!   true goal and stops at its end (the upper bound of the simulator and the metrics).
//! - [`StraightAgent`]: localizes on the graph by its true position (the same navigator,
//!   window and close threshold as the learned agent) and drives straight along the
//!   graph's edges from there (a point [`LOOKAHEAD_M`] ahead on the chain of the planned
//!   path's node positions, then the goal), and at the goal turns to the goal heading and
//!   stops: what the graph alone gives an agent that never misreads an image. Steering at
//!   the subgoal node itself would cut corners by up to the close threshold (0.75 m) and
//!   catch door frames.

use roamflow_topomap::{Navigator, NavigatorConfig, Subgoal};
use roamflow_world::tracker::{TrackerConfig, WaypointTracker};
use roamflow_world::{ExpertConfig, HybridAStar, Vec2, wrap_angle};

use super::learned::{PoseDistance, topo};
use super::{AgentLog, Command, PrivilegedAgent, Sensors, Task, Truth};
use crate::actions::ActionSpace;
use crate::error::{Error, Result};

/// The Hybrid A* expert replaying its plan.
#[derive(Clone, Debug, Default)]
pub struct ExpertAgent {
    config: ExpertConfig,
    commands: Option<Vec<(f32, f32)>>,
}

impl ExpertAgent {
    /// An expert with these search settings.
    pub fn new(config: ExpertConfig) -> Self {
        Self {
            config,
            commands: None,
        }
    }
}

impl PrivilegedAgent for ExpertAgent {
    fn label(&self) -> String {
        "expert".into()
    }

    fn begin_episode(&mut self, _task: &Task<'_>, truth: &Truth<'_>) -> Result<()> {
        let planner = HybridAStar::new(self.config.clone())?;
        // No plan: the expert never stops, and the episode fails.
        self.commands = planner
            .plan(truth.world, truth.start, truth.goal)
            .ok()
            .map(|p| p.commands);
        Ok(())
    }

    fn control(
        &mut self,
        _task: &Task<'_>,
        sensors: &Sensors<'_>,
        _truth: &Truth<'_>,
    ) -> Result<Command> {
        Ok(match &self.commands {
            Some(commands) => match commands.get(sensors.step()) {
                Some(&(v, omega)) => Command::Drive { v, omega },
                None => Command::Stop,
            },
            None => Command::Drive { v: 0.0, omega: 0.0 },
        })
    }

    fn end_episode(&mut self) -> AgentLog {
        self.commands = None;
        AgentLog::default()
    }
}

/// Localizes by true position and steers straight at the subgoal node.
pub struct StraightAgent {
    navigator: NavigatorConfig,
    tracker: WaypointTracker,
    localize_every: usize,
    state: Option<(Navigator, Subgoal, bool)>,
    log: AgentLog,
}

impl StraightAgent {
    /// A straight-line agent with the learned agent's navigator and controller settings,
    /// localizing every `localize_every` control steps.
    pub fn new(
        navigator: NavigatorConfig,
        tracker: TrackerConfig,
        localize_every: usize,
    ) -> Result<Self> {
        if localize_every == 0 {
            return Err(Error::config("straight.localize_every", "must be >= 1"));
        }
        Ok(Self {
            navigator,
            tracker: WaypointTracker::new(tracker)?,
            localize_every,
            state: None,
            log: AgentLog::default(),
        })
    }
}

/// How far ahead along the graph's edges the straight agent steers (metres). Pure pursuit
/// cuts inside a curve of radius `r` by about `lookahead² / 2r`: 0.15 m keeps that near
/// 2 cm on the expert's tightest arcs (0.5 m), inside its 5 cm margin. Chosen on 30 val
/// episodes per family (SR apartment / office: 0.30 m 77% / 80%, 0.20 m 87% / 83%,
/// 0.15 m 97% / 87%; `docs/results.md`, session 8).
pub const LOOKAHEAD_M: f32 = 0.15;

/// The point `ahead` metres along the polyline `points` past the robot's projection onto
/// its first two segments (the last point if the polyline ends sooner).
fn lookahead_point(points: &[Vec2], robot: Vec2, ahead: f32) -> Vec2 {
    if points.len() < 2 {
        return points.first().copied().unwrap_or(robot);
    }
    let mut best = (f32::INFINITY, 0, 0.0);
    for s in 0..(points.len() - 1).min(2) {
        let (a, b) = (points[s], points[s + 1]);
        let ab = b - a;
        let len2 = ab.length_squared();
        let t = if len2 > 1e-9 {
            ((robot - a).dot(ab) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = robot.distance(a + ab * t);
        if d < best.0 {
            best = (d, s, t);
        }
    }
    let (_, mut s, mut t) = best;
    let mut left = ahead;
    loop {
        let (a, b) = (points[s], points[s + 1]);
        let len = a.distance(b);
        let remaining = len * (1.0 - t);
        if remaining >= left && len > 1e-6 {
            return a + (b - a) * (t + left / len);
        }
        if s + 2 == points.len() {
            return b;
        }
        left -= remaining;
        s += 1;
        t = 0.0;
    }
}

/// The straight agent turns in place while its target point is more than this far off its
/// heading (degrees).
const TURN_IN_PLACE_DEG: f32 = 30.0;

/// Within this distance of the goal (metres) the straight agent turns to the goal heading.
const ARRIVE_M: f32 = 0.3;
/// ...and stops once the heading is within this (degrees).
const ARRIVE_DEG: f32 = 10.0;

impl PrivilegedAgent for StraightAgent {
    fn label(&self) -> String {
        "straight".into()
    }

    fn begin_episode(&mut self, task: &Task<'_>, truth: &Truth<'_>) -> Result<()> {
        let mut navigator = Navigator::new(self.navigator).map_err(topo)?;
        let goal = match task.graph.goal_node {
            Some(node) => node,
            None => truth
                .graph
                .nearest_node(truth.world, truth.goal.position())
                .ok_or_else(|| Error::config("graph", "no node is reachable from the goal"))?,
        };
        let mut model = PoseDistance {
            truth,
            stride_m: ActionSpace::default().spacing_m,
        };
        let subgoal = navigator
            .start(&task.graph.map, &mut model, &truth.pose, goal)
            .map_err(topo)?;
        self.log = AgentLog::default();
        self.log.localizations.push((0, subgoal.current));
        let reached = subgoal.reached_goal;
        self.state = Some((navigator, subgoal, reached));
        Ok(())
    }

    fn control(
        &mut self,
        task: &Task<'_>,
        sensors: &Sensors<'_>,
        truth: &Truth<'_>,
    ) -> Result<Command> {
        let (navigator, subgoal, approaching) = self
            .state
            .as_mut()
            .ok_or_else(|| Error::config("agent", "step before begin"))?;
        let step = sensors.step();
        if step > 0 && step.is_multiple_of(self.localize_every) {
            let mut model = PoseDistance {
                truth,
                stride_m: ActionSpace::default().spacing_m,
            };
            *subgoal = navigator
                .update(&task.graph.map, &mut model, &truth.pose)
                .map_err(topo)?;
            self.log.localizations.push((step, subgoal.current));
            *approaching |= subgoal.reached_goal;
        }
        let robot = task.robot;
        if *approaching && truth.pose.distance(&truth.goal) < ARRIVE_M {
            let error = wrap_angle(truth.goal.yaw - truth.pose.yaw);
            if error.abs() < ARRIVE_DEG.to_radians() {
                return Ok(Command::Stop);
            }
            let omega = (error / robot.dt).clamp(-robot.omega_max, robot.omega_max);
            return Ok(Command::Drive { v: 0.0, omega });
        }
        // The chain of the path's node positions, then the goal itself.
        let mut chain = subgoal
            .path
            .iter()
            .map(|&id| {
                truth
                    .graph
                    .poses
                    .get(id)
                    .map(|p| p.position())
                    .ok_or_else(|| Error::config("graph", format!("node {id} has no pose")))
            })
            .collect::<Result<Vec<Vec2>>>()?;
        chain.push(truth.goal.position());
        // Nodes of an in-place turn share a position: one point each.
        chain.dedup_by(|b, a| a.distance(*b) < 0.01);
        let point = lookahead_point(&chain, truth.pose.position(), LOOKAHEAD_M);
        let local = truth.pose.to_local(point);
        let (v, omega) = self.tracker.command(local, &robot)?;
        // The controller alone cuts sharp corners (at full speed it turns on a 0.5 m
        // radius); like the expert, turn in place first when the point is far off the nose.
        let v = if local.y.atan2(local.x).abs() > TURN_IN_PLACE_DEG.to_radians() {
            0.0
        } else {
            v
        };
        Ok(Command::Drive { v, omega })
    }

    fn end_episode(&mut self) -> AgentLog {
        self.state = None;
        std::mem::take(&mut self.log)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_lookahead_point_walks_along_the_chain() {
        let chain = [
            Vec2::new(0.0, 0.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(1.0, 1.0),
        ];
        // Beside the first segment: 0.3 m past the projection.
        let p = lookahead_point(&chain, Vec2::new(0.2, 0.1), 0.3);
        assert!(p.distance(Vec2::new(0.5, 0.0)) < 1e-5, "{p:?}");
        // Near the corner: around it.
        let p = lookahead_point(&chain, Vec2::new(0.9, 0.0), 0.3);
        assert!(p.distance(Vec2::new(1.0, 0.2)) < 1e-5, "{p:?}");
        // Past the end: the end.
        let p = lookahead_point(&chain, Vec2::new(1.0, 0.9), 0.3);
        assert!(p.distance(Vec2::new(1.0, 1.0)) < 1e-5, "{p:?}");
    }
}
