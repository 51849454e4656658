//! Hybrid A* proper: the search over `(x, y, yaw)` cells with analytic expansion
//! (rotate → straight → rotate) to the goal, and the raw path it reconstructs.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::hash::{BuildHasherDefault, Hasher};

use super::checker::Checker;
use super::heuristic::Heuristic;
use super::lattice::{Lattice, Primitive};
use super::motion::{MIN_STRAIGHT, angle_of, push_rotation, push_straight};
use super::plan::HybridAStar;
use crate::math::{Pose2, Vec2, wrap_angle};
use crate::robot::RobotConfig;
use crate::scene::Bounds;

/// A node index that means "none".
const NONE: u32 = u32::MAX;

/// A multiplicative hash for search-cell indices (std's SipHash is needlessly slow).
#[derive(Clone, Copy, Default)]
struct CellHasher(u64);

impl Hasher for CellHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(8) ^ b as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }

    fn write_u32(&mut self, x: u32) {
        self.0 = (x as u64 ^ self.0).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }

    fn finish(&self) -> u64 {
        self.0 ^ (self.0 >> 29)
    }
}

type BuildCellHasher = BuildHasherDefault<CellHasher>;

/// A search state.
#[derive(Clone, Copy, Debug)]
struct Node {
    pose: Pose2,
    g: f32,
    parent: u32,
    primitive: u16,
    closed: bool,
}

/// The search's result before smoothing.
pub(super) struct RawPath {
    /// Commands from the start to the goal.
    pub(super) commands: Vec<(f32, f32)>,
    pub(super) expansions: usize,
}

impl HybridAStar {
    /// Rotate → straight → rotate from `from` to `goal`, if collision-free.
    fn shot(&self, checker: &Checker, from: Pose2, goal: Pose2) -> Option<Vec<(f32, f32)>> {
        let robot = &checker.robot;
        let d = goal.position() - from.position();
        let length = d.length();
        let mut commands = Vec::new();
        let mut yaw = from.yaw;
        if length >= MIN_STRAIGHT {
            let heading = angle_of(d);
            push_rotation(robot, wrap_angle(heading - from.yaw), &mut commands);
            let turned = commands.len();
            push_straight(robot, length, &mut commands);
            // Only the straight part moves; check it from the rotated pose.
            let rotated = checker.run(from, &commands[..turned], 0.0)?;
            let end = checker.run(rotated, &commands[turned..], 0.0)?;
            yaw = end.yaw;
        }
        self.push_final_rotation(robot, yaw, goal.yaw, &mut commands);
        Some(commands)
    }

    pub(super) fn push_final_rotation(
        &self,
        robot: &RobotConfig,
        yaw: f32,
        goal_yaw: f32,
        out: &mut Vec<(f32, f32)>,
    ) {
        let error = wrap_angle(goal_yaw - yaw);
        if error.abs() > self.config.goal_heading_tolerance {
            push_rotation(robot, error, out);
        }
    }

    /// Hybrid A*; the error is the reason for failing.
    pub(super) fn search(
        &self,
        checker: &Checker,
        heuristic: &Heuristic,
        lattice: &Lattice,
        bounds: Bounds,
        start: Pose2,
        goal: Pose2,
    ) -> std::result::Result<RawPath, String> {
        let config = &self.config;
        let robot = checker.robot;
        let primitives = self.primitives(&robot, lattice);
        let res = lattice.xy_resolution;
        let bins = lattice.yaw_bins;
        let bin = std::f32::consts::TAU / bins as f32;
        let origin = bounds.min - Vec2::splat(res);
        let nx = ((bounds.size().x + 2.0 * res) / res).ceil() as usize + 1;
        let ny = ((bounds.size().y + 2.0 * res) / res).ceil() as usize + 1;
        nx.checked_mul(ny)
            .and_then(|n| n.checked_mul(bins))
            .filter(|&n| n < u32::MAX as usize)
            .ok_or_else(|| format!("search grid too large ({nx} x {ny} x {bins})"))?;
        let cell_of = |p: Pose2| -> Option<u32> {
            let gx = ((p.x - origin.x) / res).floor();
            let gy = ((p.y - origin.y) / res).floor();
            if !(gx >= 0.0 && gy >= 0.0 && (gx as usize) < nx && (gy as usize) < ny) {
                return None;
            }
            let yaw = ((p.yaw / bin).round() as i64).rem_euclid(bins as i64) as usize;
            Some((((gy as usize * nx) + gx as usize) * bins + yaw) as u32)
        };
        let goal_p = goal.position();
        let h = |p: Pose2| -> f32 {
            let d = heuristic
                .at(p.position())
                .max(p.position().distance(goal_p));
            config.heuristic_weight
                * (d + config.rotation_cost * wrap_angle(goal.yaw - p.yaw).abs())
        };

        // The state kept in each visited cell.
        let mut cells: HashMap<u32, u32, BuildCellHasher> = HashMap::default();
        let mut nodes: Vec<Node> = Vec::with_capacity(4096);
        let mut heap: BinaryHeap<Reverse<u64>> = BinaryHeap::with_capacity(4096);
        let key = |f: f32, idx: u32| Reverse(((f.max(0.0).to_bits() as u64) << 32) | idx as u64);

        nodes.push(Node {
            pose: start,
            g: 0.0,
            parent: NONE,
            primitive: u16::MAX,
            closed: false,
        });
        if let Some(c) = cell_of(start) {
            cells.insert(c, 0);
        }
        heap.push(key(h(start), 0));

        let mut expansions = 0usize;
        while let Some(Reverse(entry)) = heap.pop() {
            let idx = (entry & 0xFFFF_FFFF) as u32;
            let node = nodes[idx as usize];
            if node.closed {
                continue;
            }
            if cell_of(node.pose).is_some_and(|c| cells.get(&c) != Some(&idx)) {
                continue;
            }
            nodes[idx as usize].closed = true;
            expansions += 1;

            let distance = node.pose.position().distance(goal_p);
            let try_shot = distance <= config.shot_distance
                || (config.shot_interval > 0
                    && (expansions - 1).is_multiple_of(config.shot_interval));
            let tail = if try_shot {
                self.shot(checker, node.pose, goal)
            } else {
                None
            };
            let tail = tail.or_else(|| {
                (distance <= config.goal_position_tolerance).then(|| {
                    let mut out = Vec::new();
                    self.push_final_rotation(&robot, node.pose.yaw, goal.yaw, &mut out);
                    out
                })
            });
            if let Some(tail) = tail {
                return Ok(self.reconstruct(&nodes, &primitives, idx, tail, expansions));
            }
            if expansions >= lattice.max_expansions {
                return Err(format!(
                    "search budget of {} expansions exhausted",
                    lattice.max_expansions
                ));
            }

            'primitives: for (k, p) in primitives.iter().enumerate() {
                let mut pose = node.pose;
                for _ in 0..p.steps {
                    match checker.step(pose, p.v, p.omega, 0.0) {
                        Some(next) => pose = next,
                        None => continue 'primitives,
                    }
                }
                let Some(c) = cell_of(pose) else { continue };
                let g = node.g + p.cost;
                if let Some(&existing) = cells.get(&c) {
                    let other = &nodes[existing as usize];
                    if other.closed || other.g <= g + 1e-4 {
                        continue;
                    }
                }
                let hv = h(pose);
                if !hv.is_finite() {
                    continue;
                }
                let new = nodes.len() as u32;
                if new == NONE {
                    return Err("too many search states".into());
                }
                nodes.push(Node {
                    pose,
                    g,
                    parent: idx,
                    primitive: k as u16,
                    closed: false,
                });
                cells.insert(c, new);
                heap.push(key(g + hv, new));
            }
        }
        Err(format!(
            "no path keeps {threshold:.2} m of clearance (search space exhausted after {expansions} expansions)",
            threshold = checker.threshold
        ))
    }

    fn reconstruct(
        &self,
        nodes: &[Node],
        primitives: &[Primitive],
        last: u32,
        tail: Vec<(f32, f32)>,
        expansions: usize,
    ) -> RawPath {
        let mut chain = Vec::new();
        let mut idx = last;
        while idx != NONE {
            chain.push(idx);
            idx = nodes[idx as usize].parent;
        }
        chain.reverse();
        let mut commands = Vec::new();
        for &i in &chain {
            let node = &nodes[i as usize];
            if let Some(p) = primitives.get(node.primitive as usize) {
                commands.extend(std::iter::repeat_n((p.v, p.omega), p.steps as usize));
            }
        }
        commands.extend_from_slice(&tail);
        RawPath {
            commands,
            expansions,
        }
    }
}
