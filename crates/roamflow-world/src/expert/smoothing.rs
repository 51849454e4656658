//! Smoothing: string pulling of the raw path, then driving the polyline with circular
//! fillet arcs (or in-place turns) at its corners.

use super::checker::Checker;
use super::motion::{MIN_STRAIGHT, MIN_TURN, angle_of, arc_commands, push_rotation, push_straight};
use super::plan::HybridAStar;
use super::search::RawPath;
use crate::math::{Pose2, Vec2, wrap_angle};

/// Extra clearance demanded of fillet arcs when they are chosen (the arc later starts
/// from a pose a few micrometres away).
const ARC_BONUS: f32 = 1e-3;

/// A corner's fillet: its tangent length and the arc's commands.
type Fillet = (f32, Vec<(f32, f32)>);

impl HybridAStar {
    /// String-pulls the raw path and drives the polyline with fillet arcs; `None` when
    /// the result fails the final check.
    pub(super) fn smooth(
        &self,
        checker: &Checker,
        raw: &RawPath,
        start: Pose2,
        goal: Pose2,
    ) -> Option<Vec<(f32, f32)>> {
        let robot = &checker.robot;
        // Every raw pose where the robot has moved, as candidate vertices.
        let mut points = vec![start.position()];
        let mut pose = start;
        for &(v, omega) in &raw.commands {
            pose = robot.integrate(pose, v, omega, 1.0);
            if pose.position().distance(*points.last()?) > MIN_STRAIGHT {
                points.push(pose.position());
            }
        }
        let polyline = self.string_pull(checker, &points);
        let with_fillets = self.drive(checker, start, &polyline, goal, true);
        if let Some(commands) = with_fillets.filter(|c| checker.run(start, c, 0.0).is_some()) {
            return Some(commands);
        }
        let plain = self.drive(checker, start, &polyline, goal, false)?;
        checker.run(start, &plain, 0.0).map(|_| plain)
    }

    /// Greedy string pulling: from each vertex, the farthest later point reachable in a
    /// straight line (found by doubling, then bisection).
    fn string_pull(&self, checker: &Checker, points: &[Vec2]) -> Vec<Vec2> {
        let m = points.len() - 1;
        let mut polyline = vec![points[0]];
        let mut i = 0;
        while i < m {
            let next = if checker.segment_ok(points[i], points[m]) {
                m
            } else {
                let mut good = i + 1;
                let mut step = 1;
                let mut bad = m;
                loop {
                    let j = i + 2 * step;
                    if j >= m {
                        break;
                    }
                    if checker.segment_ok(points[i], points[j]) {
                        good = j;
                        step *= 2;
                    } else {
                        bad = j;
                        break;
                    }
                }
                while bad - good > 1 {
                    let mid = (good + bad) / 2;
                    if checker.segment_ok(points[i], points[mid]) {
                        good = mid;
                    } else {
                        bad = mid;
                    }
                }
                good
            };
            polyline.push(points[next]);
            i = next;
        }
        polyline
    }

    /// Commands that drive the polyline from `start` and turn to the goal heading.
    fn drive(
        &self,
        checker: &Checker,
        start: Pose2,
        polyline: &[Vec2],
        goal: Pose2,
        fillets: bool,
    ) -> Option<Vec<(f32, f32)>> {
        let robot = &checker.robot;
        let k_last = polyline.len() - 1;
        // Tangent length and arc commands of each interior vertex's fillet.
        let mut fillet: Vec<Option<Fillet>> = vec![None; polyline.len()];
        if fillets {
            for k in 1..k_last {
                let (a, p, b) = (polyline[k - 1], polyline[k], polyline[k + 1]);
                let (len_in, len_out) = (a.distance(p), p.distance(b));
                if len_in < MIN_STRAIGHT || len_out < MIN_STRAIGHT {
                    continue;
                }
                let (u_in, u_out) = ((p - a) / len_in, (b - p) / len_out);
                let turn = u_in.angle_to(u_out);
                if turn.abs() < MIN_TURN {
                    continue;
                }
                let half = (turn.abs() * 0.5).tan();
                let budget_in = if k == 1 { len_in } else { 0.5 * len_in };
                let budget_out = if k + 1 == k_last {
                    len_out
                } else {
                    0.5 * len_out
                };
                let mut radius =
                    (budget_in.min(budget_out) / half).min(self.config.fillet_max_radius);
                while radius >= self.config.fillet_min_radius {
                    let t = radius * half;
                    let from = p - u_in * t;
                    let arc = arc_commands(robot, radius, turn);
                    let pose = Pose2::new(from.x, from.y, angle_of(u_in));
                    if checker.run(pose, &arc, ARC_BONUS).is_some() {
                        fillet[k] = Some((t, arc));
                        break;
                    }
                    radius *= 0.6;
                }
            }
        }

        let mut commands = Vec::new();
        let mut pose = start;
        let advance = |pose: Pose2, from: usize, commands: &[(f32, f32)]| -> Pose2 {
            commands[from..]
                .iter()
                .fold(pose, |p, &(v, w)| robot.integrate(p, v, w, 1.0))
        };
        for k in 1..=k_last {
            let target = polyline[k];
            // Face the vertex unless a fillet already did.
            let d = target - pose.position();
            if d.length() >= MIN_STRAIGHT {
                let mark = commands.len();
                push_rotation(robot, wrap_angle(angle_of(d) - pose.yaw), &mut commands);
                pose = advance(pose, mark, &commands);
            }
            let tangent = fillet[k].as_ref().map_or(0.0, |(t, _)| *t);
            let end = if k < k_last && tangent > 0.0 {
                let u_in = (target - polyline[k - 1]).normalize_or_zero();
                target - u_in * tangent
            } else {
                target
            };
            let length = (end - pose.position()).dot(pose.heading());
            let mark = commands.len();
            push_straight(robot, length, &mut commands);
            pose = advance(pose, mark, &commands);
            if let Some((_, arc)) = &fillet[k] {
                let mark = commands.len();
                commands.extend_from_slice(arc);
                pose = advance(pose, mark, &commands);
            }
        }
        self.push_final_rotation(robot, pose.yaw, goal.yaw, &mut commands);
        Some(commands)
    }
}
