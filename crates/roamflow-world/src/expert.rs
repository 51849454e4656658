//! The Hybrid A* expert: collision-free, kinematically exact 10 Hz demonstrations for a
//! unicycle that turns in place.
//!
//! # Search
//!
//! Hybrid A* (Dolgov et al.) over continuous `(x, y, yaw)` states, keeping one state per
//! discrete cell of [`ExpertConfig::xy_resolution`] x [`ExpertConfig::yaw_bins`] (a
//! state reaching a cell replaces the one there only if it is cheaper; expanded cells are
//! final). A state's successors are motion primitives, each a run of 10 Hz steps of one
//! constant command integrated with [`RobotConfig::integrate`], the same exact unicycle
//! integration [`World::step`] uses:
//!
//! - forward arcs at `v = v_max` with `ω = f·ω_max` for each `f` in
//!   [`ExpertConfig::forward_omegas`], [`ExpertConfig::primitive_steps`] steps long;
//! - in-place turns `v = 0`, `ω = ±ω_max`, [`ExpertConfig::turn_steps`] steps long.
//!
//! Both are lengthened when needed so that a forward primitive crosses at least 1.5 xy
//! cells and a turn at least 1.05 yaw bins (a slow robot still leaves its cell). There
//! is no reversing (Habitat's velocity range is `v ≥ 0`). A primitive costs its length
//! plus [`ExpertConfig::rotation_cost`] per radian turned, plus
//! [`ExpertConfig::turn_in_place_cost`] per radian turned in place.
//!
//! **Collision check.** The robot is a disc, so a pose is free when the world's distance
//! field at its position is at least `radius + safety_margin`; every 10 Hz pose is
//! checked, and sub-steps spaced at most the margin apart when a step moves more than
//! that. Near a start or goal that is itself closer than that to an obstacle (but not in
//! collision) the requirement relaxes to the clearance there, rising by 0.5 m per metre
//! of distance from that point, so the robot can leave or reach a tight spot.
//!
//! **Heuristic.** `h = w · (max(D(p), |p - goal|) + rotation_cost · |heading error to the
//! goal heading|)`. `D` is the 16-connected grid distance to the goal over the cells of
//! an [`ExpertConfig::heuristic_cell`] grid whose centre keeps at least
//! `radius + margin - heuristic_leniency` on the distance field, read bilinearly between
//! cell centres. It is computed per plan by an A* from the goal toward the start (with
//! the Euclidean distance to the start as its consistent heuristic), which settles every
//! cell whose key is below `1.2 · D(start) + 1 m` exactly, and reports the lower bound
//! `max(|c - goal|, cutoff - |c - start|)` for cells it did not settle: about 1 ms for a
//! 10 x 12 m flat. Cells that are not open, or unreachable from the goal, are pruned.
//! `D` is a shortest-path distance through (nearly) the space the search moves in, so it
//! is no weaker than the navmesh geodesic (which only erodes by the radius). It is *not*
//! strictly admissible: grid paths overestimate any-angle paths by up to about 3 %
//! (16-connected), the open-cell test is approximate, and the default `w` is 1.2, so the
//! search is near-optimal rather than optimal for its cost. The rotation term alone is
//! admissible and consistent: every path must turn through at least the wrapped heading
//! error, and every primitive pays `rotation_cost` for what it turns.
//!
//! **Analytic expansion.** From popped states within [`ExpertConfig::shot_distance`] of
//! the goal (and every [`ExpertConfig::shot_interval`]-th state otherwise) the search
//! tries rotate → straight → rotate to the exact goal pose, the optimal manoeuvre for a
//! zero turning radius, with the straight part checked like a primitive. The first
//! collision-free shot ends the search (as in PythonRobotics). A popped state within
//! [`ExpertConfig::goal_position_tolerance`] of the goal also ends it. The goal heading
//! is always honoured by a final in-place rotation with a fractional `ω`, so a plan ends
//! on the goal heading to within [`ExpertConfig::goal_heading_tolerance`].
//!
//! **Fallbacks.** When no plan keeps `safety_margin` (a passage narrower than
//! `2 (radius + margin)`, which the radius-eroded navmesh still counts as open), the
//! search is repeated with each of [`ExpertConfig::fallback_margins`] in turn, on a finer
//! lattice whose heuristic grid opens every cell that could hold a valid pose.
//!
//! # Smoothing
//!
//! The raw path is string-pulled: from each vertex the farthest later raw pose reachable
//! along a straight line that keeps the required clearance (sampled on the distance field
//! with 1.5 cm to spare) becomes the next vertex. The polyline is then driven as: rotate
//! in place toward the first vertex, straight runs at `v_max`, and at each interior vertex
//! a circular fillet arc (`v / ω = R`, the largest radius up to
//! [`ExpertConfig::fillet_max_radius`] whose arc keeps the clearance) or, failing that, an
//! in-place turn; then the final rotation to the goal heading. Straight runs, arcs and
//! rotations use whole 10 Hz steps with a slightly reduced speed so that they end exactly
//! where they should. The smoothed plan is re-checked pose by pose and replaces the raw
//! plan only if it passes and is cheaper.
//!
//! # Certification
//!
//! Whatever comes out is driven through [`World::step`] (exact parry sweeps) before it is
//! returned: every step must be collision-free, land bit-for-bit where
//! [`RobotConfig::integrate`] puts it, and keep exact clearance of at least the radius.
//! The output is a list of 10 Hz commands within the robot's limits and the poses they
//! integrate to, so it replays exactly (see [`replay`]).

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};
use std::hash::{BuildHasherDefault, Hasher};

use serde::{Deserialize, Serialize};

use crate::collision::CONTACT_TOLERANCE;
use crate::distance_field::DistanceField;
use crate::error::{Result, WorldError};
use crate::math::{Pose2, Vec2, wrap_angle};
use crate::robot::RobotConfig;
use crate::scene::Bounds;
use crate::world::World;

/// Settings of the [`HybridAStar`] expert.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ExpertConfig {
    /// Size in metres of the search's xy cells (one kept state per cell and yaw bin).
    /// Default 0.1 m. Resolutions and heuristic cells must be at least 0.02 m.
    pub xy_resolution: f32,
    /// Number of yaw bins over 2π. Default 24 (15°).
    pub yaw_bins: usize,
    /// Length of a forward primitive in 10 Hz control steps (at least; see the module
    /// docs). Default 5 (0.5 s, 0.25 m at the default `v_max`).
    pub primitive_steps: usize,
    /// Turn rates of the forward primitives as fractions of `ω_max`, each in [-1, 1]; all
    /// run at `v_max`. Default `[-1, -0.5, 0, 0.5, 1]`.
    pub forward_omegas: Vec<f32>,
    /// Length of an in-place turn primitive (`v = 0`, `ω = ±ω_max`) in control steps (at
    /// least). Default 3 (0.3 rad at the default `ω_max`, more than one 15° bin).
    pub turn_steps: usize,
    /// Extra clearance in metres over the robot radius that every checked pose keeps on
    /// the distance field (which is within a few millimetres of the exact clearance). It
    /// also bounds the spacing of the collision checks. At least 0.002 m. Default 0.05 m.
    pub safety_margin: f32,
    /// Smaller margins tried in turn when no plan keeps `safety_margin` (a passage
    /// narrower than that, which the radius-eroded navmesh still counts as open). Each at
    /// least 0.002 m; the collision checks get denser with the margin. Default
    /// `[0.02, 0.005]`.
    pub fallback_margins: Vec<f32>,
    /// The fallback attempts search finer: xy cells of this size (metres). Default 0.05.
    pub fallback_xy_resolution: f32,
    /// Yaw bins of the fallback attempts. Default 36 (10°).
    pub fallback_yaw_bins: usize,
    /// Heuristic grid cell of the fallback attempts (metres); their grid opens every cell
    /// that can hold a valid pose. Default 0.05.
    pub fallback_heuristic_cell: f32,
    /// Cost in metres per radian of any rotation. Default 0.05.
    pub rotation_cost: f32,
    /// Additional cost in metres per radian of rotation in place. Default 0.5: the
    /// distance the default robot covers at `v_max` in the time it turns one radian at
    /// `ω_max`, which makes the cost proportional to time for in-place turns.
    pub turn_in_place_cost: f32,
    /// Weight `w` of the heuristic (`f = g + w·h`); above 1 trades optimality for speed.
    /// Default 1.2.
    pub heuristic_weight: f32,
    /// Cell size in metres of the heuristic's grid. Default 0.1 m.
    pub heuristic_cell: f32,
    /// A heuristic grid cell is open when the clearance at its centre is at least
    /// `radius + safety_margin - heuristic_leniency`. Larger values keep passages open on
    /// the grid that the search can just fit through, but also lure the search into gaps
    /// it cannot pass; 0 (the default) follows the search's own clearance rule, and the
    /// fallback attempts cover what that misses.
    pub heuristic_leniency: f32,
    /// Search budget: the most states expanded before giving up. Default 40,000.
    pub max_expansions: usize,
    /// Search budget of each fallback attempt. Default 10,000.
    pub fallback_max_expansions: usize,
    /// Analytic expansion (rotate–straight–rotate to the goal) is tried from every popped
    /// state within this distance of the goal, in metres. Default 3 m.
    pub shot_distance: f32,
    /// Farther away it is tried every this many expansions (0 = never). Default 10.
    pub shot_interval: usize,
    /// A popped state this close to the goal position (metres) ends the search when no
    /// shot lands exactly. Default 0.1 m.
    pub goal_position_tolerance: f32,
    /// Final heading errors up to this (radians) need no final in-place rotation.
    /// Default 0.01 rad.
    pub goal_heading_tolerance: f32,
    /// Whether to smooth the raw search result. Default true.
    pub smooth: bool,
    /// Largest fillet radius in metres tried at the smoothed path's corners. Default 2 m.
    pub fillet_max_radius: f32,
    /// Smallest fillet radius in metres; below it a corner is an in-place turn.
    /// Default 0.05 m.
    pub fillet_min_radius: f32,
}

impl Default for ExpertConfig {
    fn default() -> Self {
        Self {
            xy_resolution: 0.1,
            yaw_bins: 24,
            primitive_steps: 5,
            forward_omegas: vec![-1.0, -0.5, 0.0, 0.5, 1.0],
            turn_steps: 3,
            safety_margin: 0.05,
            fallback_margins: vec![0.02, 0.005],
            fallback_xy_resolution: 0.05,
            fallback_yaw_bins: 36,
            fallback_heuristic_cell: 0.05,
            rotation_cost: 0.05,
            turn_in_place_cost: 0.5,
            heuristic_weight: 1.2,
            heuristic_cell: 0.1,
            heuristic_leniency: 0.0,
            max_expansions: 40_000,
            fallback_max_expansions: 10_000,
            shot_distance: 3.0,
            shot_interval: 10,
            goal_position_tolerance: 0.1,
            goal_heading_tolerance: 0.01,
            smooth: true,
            fillet_max_radius: 2.0,
            fillet_min_radius: 0.05,
        }
    }
}

impl ExpertConfig {
    /// Checks that the settings make sense.
    pub fn validate(&self) -> Result<()> {
        fn bad(field: &'static str, reason: String) -> Result<()> {
            Err(WorldError::InvalidConfig { field, reason })
        }
        let positive = |x: f32| x.is_finite() && x > 0.0;
        let non_negative = |x: f32| x.is_finite() && x >= 0.0;
        for (field, value) in [
            ("expert.xy_resolution", self.xy_resolution),
            ("expert.fallback_xy_resolution", self.fallback_xy_resolution),
            ("expert.heuristic_cell", self.heuristic_cell),
            (
                "expert.fallback_heuristic_cell",
                self.fallback_heuristic_cell,
            ),
        ] {
            if !(value.is_finite() && value >= 0.02) {
                return bad(field, format!("must be at least 0.02 m, got {value}"));
            }
        }
        for (field, value) in [
            ("expert.yaw_bins", self.yaw_bins),
            ("expert.fallback_yaw_bins", self.fallback_yaw_bins),
        ] {
            if !(1..=1024).contains(&value) {
                return bad(field, format!("must be in 1..=1024, got {value}"));
            }
        }
        if self.primitive_steps == 0 || self.turn_steps == 0 {
            return bad(
                "expert.primitive_steps",
                "primitive_steps and turn_steps must be at least 1".into(),
            );
        }
        if self.forward_omegas.is_empty()
            || self.forward_omegas.len() > 64
            || self
                .forward_omegas
                .iter()
                .any(|f| !(f.is_finite() && f.abs() <= 1.0))
        {
            return bad(
                "expert.forward_omegas",
                format!(
                    "need 1 to 64 fractions in [-1, 1], got {:?}",
                    self.forward_omegas
                ),
            );
        }
        if !(self.safety_margin.is_finite() && self.safety_margin >= 0.002) {
            return bad(
                "expert.safety_margin",
                format!("must be at least 0.002 m, got {}", self.safety_margin),
            );
        }
        if self.fallback_margins.len() > 8
            || self
                .fallback_margins
                .iter()
                .any(|m| !(m.is_finite() && *m >= 0.002))
        {
            return bad(
                "expert.fallback_margins",
                format!(
                    "need at most 8 margins of at least 0.002 m, got {:?}",
                    self.fallback_margins
                ),
            );
        }
        for (field, value) in [
            ("expert.rotation_cost", self.rotation_cost),
            ("expert.turn_in_place_cost", self.turn_in_place_cost),
            ("expert.heuristic_leniency", self.heuristic_leniency),
            ("expert.shot_distance", self.shot_distance),
            (
                "expert.goal_position_tolerance",
                self.goal_position_tolerance,
            ),
            ("expert.goal_heading_tolerance", self.goal_heading_tolerance),
        ] {
            if !non_negative(value) {
                return bad(field, format!("must be non-negative, got {value}"));
            }
        }
        if !(self.heuristic_weight.is_finite() && self.heuristic_weight >= 1.0) {
            return bad(
                "expert.heuristic_weight",
                format!("must be at least 1, got {}", self.heuristic_weight),
            );
        }
        if self.max_expansions == 0 || self.fallback_max_expansions == 0 {
            return bad(
                "expert.max_expansions",
                "max_expansions and fallback_max_expansions must be at least 1".into(),
            );
        }
        if !(positive(self.fillet_min_radius)
            && self.fillet_max_radius.is_finite()
            && self.fillet_max_radius >= self.fillet_min_radius)
        {
            return bad(
                "expert.fillet_max_radius",
                format!(
                    "need 0 < fillet_min_radius <= fillet_max_radius, got [{}, {}]",
                    self.fillet_min_radius, self.fillet_max_radius
                ),
            );
        }
        Ok(())
    }
}

/// An expert demonstration: 10 Hz commands and the poses they drive the robot through.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ExpertPlan {
    /// Poses at 10 Hz, starting with the start pose: `poses[k + 1]` is
    /// [`RobotConfig::integrate`] of `poses[k]` under `commands[k]` over one step.
    pub poses: Vec<Pose2>,
    /// One `(v, ω)` command per control step, within the robot's limits.
    pub commands: Vec<(f32, f32)>,
    /// Metres travelled.
    pub length: f32,
    /// States the search expanded.
    pub expansions: usize,
}

impl ExpertPlan {
    /// The last pose.
    pub fn final_pose(&self) -> Pose2 {
        self.poses.last().copied().unwrap_or_default()
    }

    /// Duration in seconds for a control period of `dt` seconds.
    pub fn duration(&self, dt: f32) -> f32 {
        self.commands.len() as f32 * dt
    }
}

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

/// The Hybrid A* expert (see the [module](self) docs).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HybridAStar {
    config: ExpertConfig,
}

/// A node index that means "none".
const NONE: u32 = u32::MAX;
/// Rotations smaller than this (radians) are skipped.
const MIN_TURN: f32 = 1e-3;
/// Straight runs shorter than this (metres) are skipped.
const MIN_STRAIGHT: f32 = 1e-4;
/// How fast (metres of clearance per metre of distance) the relaxed requirement around
/// a tight start or goal rises to the full one.
const RELAX_SLOPE: f32 = 0.5;
/// Spacing in metres of the samples of the smoother's straight-line checks, and the
/// extra clearance they demand (covering the bilinear field's dip between samples).
const LINE_SPACING: f32 = 0.02;
const LINE_BONUS: f32 = 0.015;
/// Extra clearance demanded of fillet arcs when they are chosen (the arc later starts
/// from a pose a few micrometres away).
const ARC_BONUS: f32 = 1e-3;

/// The resolution of one search attempt.
#[derive(Clone, Copy, Debug)]
struct Lattice {
    xy_resolution: f32,
    yaw_bins: usize,
    heuristic_cell: f32,
    leniency: f32,
    max_expansions: usize,
}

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

/// One motion primitive: `steps` control steps of `(v, ω)`.
#[derive(Clone, Copy, Debug)]
struct Primitive {
    v: f32,
    omega: f32,
    steps: u32,
    cost: f32,
}

/// A search state.
#[derive(Clone, Copy, Debug)]
struct Node {
    pose: Pose2,
    g: f32,
    parent: u32,
    primitive: u16,
    closed: bool,
}

/// Pose validity on the distance field.
struct Checker<'a> {
    field: &'a DistanceField,
    robot: RobotConfig,
    threshold: f32,
    relax: [Option<(Vec2, f32)>; 2],
    spacing: f32,
}

impl Checker<'_> {
    /// The clearance a position must keep.
    fn required(&self, p: Vec2) -> f32 {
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
    fn step(&self, pose: Pose2, v: f32, omega: f32, bonus: f32) -> Option<Pose2> {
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
    fn run(&self, mut pose: Pose2, commands: &[(f32, f32)], bonus: f32) -> Option<Pose2> {
        for &(v, omega) in commands {
            pose = self.step(pose, v, omega, bonus)?;
        }
        Some(pose)
    }

    /// Whether the straight segment a–b keeps the required clearance (sampled).
    fn segment_ok(&self, a: Vec2, b: Vec2) -> bool {
        let n = (a.distance(b) / LINE_SPACING).ceil().max(1.0) as u32;
        (0..=n).all(|k| self.point_ok(a.lerp(b, k as f32 / n as f32), LINE_BONUS))
    }
}

/// The holonomic-with-obstacles heuristic: 16-connected grid distances to the goal.
///
/// They come from an A* that starts at the goal and heads for the start (with the
/// Euclidean distance to the start as its own, consistent, heuristic), so every cell it
/// settles has its exact grid distance. It stops once its keys exceed
/// `cutoff = 1.2 · D(start) + 1 m`; a cell it did not settle has grid distance at least
/// `cutoff - |cell - start|`, which is what it reports there. Cells that are not open
/// (and, when the A* ran out of cells, cells it never reached) are infinitely far.
struct Heuristic {
    /// Bottom-left corner of the unpadded grid.
    origin: Vec2,
    cell: f32,
    /// Padded grid width (a border of `PAD` blocked cells all round).
    stride: usize,
    rows: usize,
    /// Grid distance of settled cells.
    distance: Vec<f32>,
    /// Per cell: 0 untested, 1 open, 2 blocked; `SETTLED` is or-ed in once settled.
    state: Vec<u8>,
    start: Vec2,
    goal: Vec2,
    /// Settled cells are those up to this key; infinite when the A* ran out of cells.
    cutoff: f32,
}

const PAD: usize = 2;
const UNTESTED: u8 = 0;
const OPEN: u8 = 1;
const BLOCKED: u8 = 2;
const SETTLED: u8 = 4;

impl Heuristic {
    fn build(
        checker: &Checker,
        bounds: Bounds,
        cell: f32,
        leniency: f32,
        start: Vec2,
        goal: Vec2,
    ) -> Self {
        let origin = bounds.min;
        let size = bounds.size();
        let width = ((size.x / cell).ceil() as usize).max(1);
        let height = ((size.y / cell).ceil() as usize).max(1);
        let stride = width + 2 * PAD;
        let rows = height + 2 * PAD;
        let mut grid = Self {
            origin,
            cell,
            stride,
            rows,
            distance: vec![f32::INFINITY; stride * rows],
            state: vec![UNTESTED; stride * rows],
            start,
            goal,
            cutoff: f32::INFINITY,
        };
        for j in 0..rows {
            for i in 0..stride {
                if i < PAD || j < PAD || i >= stride - PAD || j >= rows - PAD {
                    grid.state[j * stride + i] = BLOCKED;
                }
            }
        }
        let goal_k = grid.index_of(goal);
        let start_k = grid.index_of(start);
        grid.state[goal_k] = OPEN;
        grid.state[start_k] = OPEN;

        let s = stride as isize;
        // 16-connected: the 8 neighbours and the 8 knight moves, which need the two
        // cells they pass through open.
        let moves: [(isize, isize); 16] = [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
            (2, 1),
            (2, -1),
            (-2, 1),
            (-2, -1),
            (1, 2),
            (-1, 2),
            (1, -2),
            (-1, -2),
        ];
        let mut steps = [(0isize, 0f32, [0isize; 2]); 16];
        for (m, &(di, dj)) in moves.iter().enumerate() {
            let through = if di.abs() == 2 {
                [di.signum(), di.signum() + dj * s]
            } else if dj.abs() == 2 {
                [dj.signum() * s, di + dj.signum() * s]
            } else {
                [0, 0]
            };
            let cost = ((di * di + dj * dj) as f32).sqrt() * cell;
            steps[m] = (di + dj * s, cost, through);
        }

        let open = |grid: &mut Self, k: usize| -> bool {
            match grid.state[k] & 3 {
                OPEN => true,
                BLOCKED => false,
                _ => {
                    let c = grid.centre(k);
                    let ok = checker.field.distance(c) + leniency >= checker.required(c);
                    grid.state[k] = if ok { OPEN } else { BLOCKED };
                    ok
                }
            }
        };
        let mut heap: BinaryHeap<Reverse<u64>> = BinaryHeap::new();
        let push = |heap: &mut BinaryHeap<Reverse<u64>>, key: f32, k: usize| {
            heap.push(Reverse(((key.to_bits() as u64) << 32) | k as u64));
        };
        let (gi, gj) = (goal_k % stride, goal_k / stride);
        for j in gj - 1..=gj + 1 {
            for i in gi - 1..=gi + 1 {
                let k = j * stride + i;
                if open(&mut grid, k) {
                    let c = grid.centre(k);
                    grid.distance[k] = c.distance(goal);
                    push(&mut heap, grid.distance[k] + c.distance(start), k);
                }
            }
        }
        let mut cutoff = f32::INFINITY;
        let mut exhausted = true;
        while let Some(Reverse(entry)) = heap.pop() {
            let key = f32::from_bits((entry >> 32) as u32);
            let k = (entry & 0xFFFF_FFFF) as usize;
            if grid.state[k] & SETTLED != 0 {
                continue;
            }
            if key > cutoff {
                exhausted = false;
                break;
            }
            grid.state[k] |= SETTLED;
            let d = grid.distance[k];
            if k == start_k {
                cutoff = 1.2 * d + 1.0;
            }
            for &(delta, cost, through) in &steps {
                let n = (k as isize + delta) as usize;
                if grid.state[n] & SETTLED != 0 || !open(&mut grid, n) {
                    continue;
                }
                if through[0] != 0
                    && !(open(&mut grid, (k as isize + through[0]) as usize)
                        && open(&mut grid, (k as isize + through[1]) as usize))
                {
                    continue;
                }
                let nd = d + cost;
                if nd < grid.distance[n] {
                    grid.distance[n] = nd;
                    push(&mut heap, nd + grid.centre(n).distance(start), n);
                }
            }
        }
        grid.cutoff = if exhausted { f32::INFINITY } else { cutoff };
        grid
    }

    /// Padded index of the cell holding `p`, clamped to the unpadded grid.
    fn index_of(&self, p: Vec2) -> usize {
        let g = (p - self.origin) / self.cell;
        let (width, height) = (self.stride - 2 * PAD, self.rows - 2 * PAD);
        let i = (g.x.floor().max(0.0) as usize).min(width - 1) + PAD;
        let j = (g.y.floor().max(0.0) as usize).min(height - 1) + PAD;
        j * self.stride + i
    }

    fn centre(&self, k: usize) -> Vec2 {
        let (i, j) = (k % self.stride, k / self.stride);
        self.origin
            + Vec2::new(
                (i as f32 - PAD as f32 + 0.5) * self.cell,
                (j as f32 - PAD as f32 + 0.5) * self.cell,
            )
    }

    /// Lower bound (or exact value) of cell `k`'s grid distance.
    fn value(&self, k: usize) -> f32 {
        let state = self.state[k];
        if state & SETTLED != 0 {
            self.distance[k]
        } else if state & 3 == BLOCKED || self.cutoff.is_infinite() {
            f32::INFINITY
        } else {
            let c = self.centre(k);
            (self.cutoff - c.distance(self.start)).max(c.distance(self.goal))
        }
    }

    /// Grid distance to the goal at `p`: bilinear between cell centres, or the smallest
    /// of the four when some are infinite.
    fn at(&self, p: Vec2) -> f32 {
        let g = (p - self.origin) / self.cell - Vec2::splat(0.5) + Vec2::splat(PAD as f32);
        let gx = g.x.clamp(0.0, (self.stride - 2) as f32);
        let gy = g.y.clamp(0.0, (self.rows - 2) as f32);
        let (i, j) = (gx.floor() as usize, gy.floor() as usize);
        let (fx, fy) = (gx - i as f32, gy - j as f32);
        let k = j * self.stride + i;
        let v00 = self.value(k);
        let v10 = self.value(k + 1);
        let v01 = self.value(k + self.stride);
        let v11 = self.value(k + self.stride + 1);
        if v00.is_finite() && v10.is_finite() && v01.is_finite() && v11.is_finite() {
            let bottom = v00 + (v10 - v00) * fx;
            let top = v01 + (v11 - v01) * fx;
            bottom + (top - bottom) * fy
        } else {
            v00.min(v10).min(v01).min(v11)
        }
    }
}

/// The search's result before smoothing.
struct RawPath {
    /// Commands from the start to the goal.
    commands: Vec<(f32, f32)>,
    expansions: usize,
}

/// A corner's fillet: its tangent length and the arc's commands.
type Fillet = (f32, Vec<(f32, f32)>);

/// Pushes an in-place rotation by `angle` in whole steps (fractional `ω`).
fn push_rotation(robot: &RobotConfig, angle: f32, out: &mut Vec<(f32, f32)>) {
    if angle.abs() < MIN_TURN {
        return;
    }
    let n = (angle.abs() / (robot.omega_max * robot.dt)).ceil().max(1.0) as usize;
    let omega = angle / (n as f32 * robot.dt);
    let command = robot.clamp(0.0, omega);
    out.extend(std::iter::repeat_n(command, n));
}

/// Pushes a straight run of `length` metres at (up to) `v_max` in whole steps.
fn push_straight(robot: &RobotConfig, length: f32, out: &mut Vec<(f32, f32)>) {
    if length < MIN_STRAIGHT {
        return;
    }
    let n = (length / (robot.v_max * robot.dt)).ceil().max(1.0) as usize;
    let v = length / (n as f32 * robot.dt);
    out.extend(std::iter::repeat_n(robot.clamp(v, 0.0), n));
}

/// Pushes an arc of `radius` turning through `angle` in whole steps.
fn arc_commands(robot: &RobotConfig, radius: f32, angle: f32) -> Vec<(f32, f32)> {
    let length = radius * angle.abs();
    let n = (length / (robot.v_max * robot.dt))
        .ceil()
        .max((angle.abs() / (robot.omega_max * robot.dt)).ceil())
        .max(1.0) as usize;
    let t = n as f32 * robot.dt;
    vec![robot.clamp(length / t, angle / t); n]
}

/// Direction angle of `d`.
fn angle_of(d: Vec2) -> f32 {
    d.y.atan2(d.x)
}

impl HybridAStar {
    /// An expert with validated settings.
    pub fn new(config: ExpertConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The settings.
    pub fn config(&self) -> &ExpertConfig {
        &self.config
    }

    /// Cost of a run of commands: metres travelled, plus the rotation costs.
    fn cost(&self, robot: &RobotConfig, commands: &[(f32, f32)]) -> f32 {
        commands
            .iter()
            .map(|&(v, omega)| self.step_cost(robot, v, omega))
            .sum()
    }

    fn step_cost(&self, robot: &RobotConfig, v: f32, omega: f32) -> f32 {
        let turn = omega.abs() * robot.dt;
        let in_place = if v.abs() < 1e-6 {
            self.config.turn_in_place_cost * turn
        } else {
            0.0
        };
        v.abs() * robot.dt + self.config.rotation_cost * turn + in_place
    }

    /// The primitives for one search lattice: long enough that a forward primitive moves
    /// at least 1.5 xy cells and an in-place turn at least 1.05 yaw bins.
    fn primitives(&self, robot: &RobotConfig, lattice: &Lattice) -> Vec<Primitive> {
        let c = &self.config;
        let bin = std::f32::consts::TAU / lattice.yaw_bins as f32;
        let forward_steps = c
            .primitive_steps
            .max((1.5 * lattice.xy_resolution / (robot.v_max * robot.dt)).ceil() as usize);
        let turn_steps = c
            .turn_steps
            .max((1.05 * bin / (robot.omega_max * robot.dt)).ceil() as usize);
        let mut out = Vec::new();
        let mut add = |v: f32, omega: f32, steps: usize| {
            let (v, omega) = robot.clamp(v, omega);
            out.push(Primitive {
                v,
                omega,
                steps: steps as u32,
                cost: steps as f32 * self.step_cost(robot, v, omega),
            });
        };
        for &f in &c.forward_omegas {
            add(robot.v_max, f * robot.omega_max, forward_steps);
        }
        add(0.0, robot.omega_max, turn_steps);
        add(0.0, -robot.omega_max, turn_steps);
        out
    }

    /// Plans from `start` to `goal` (position and heading) in `world`.
    ///
    /// Errors: a non-finite pose ([`WorldError::NonFinite`]); a robot that cannot turn in
    /// place or move forward ([`WorldError::InvalidConfig`]); a start or goal in
    /// collision, a goal disconnected from the start, or an exhausted search budget
    /// ([`WorldError::Unreachable`], with the reason).
    pub fn plan(&self, world: &World, start: Pose2, goal: Pose2) -> Result<ExpertPlan> {
        start.check_finite()?;
        goal.check_finite()?;
        let robot = *world.robot();
        if robot.v_min > 0.0 || robot.v_max <= 0.0 || robot.omega_max <= 0.0 {
            return Err(WorldError::InvalidConfig {
                field: "robot",
                reason: format!(
                    "the expert needs v_min <= 0 < v_max and omega_max > 0, got v in [{}, {}], omega_max {}",
                    robot.v_min, robot.v_max, robot.omega_max
                ),
            });
        }
        let unreachable = |reason: String| WorldError::Unreachable {
            from_x: start.x,
            from_y: start.y,
            to_x: goal.x,
            to_y: goal.y,
            reason,
        };
        for (what, pose) in [("start", start), ("goal", goal)] {
            if !world.scene().bounds.contains(pose.position()) {
                return Err(unreachable(format!(
                    "the {what} is outside the scene bounds"
                )));
            }
            let c = world.clearance(pose.position());
            if c < robot.radius - CONTACT_TOLERANCE {
                return Err(unreachable(format!(
                    "the {what} is in collision (clearance {c:.3} m < radius {} m)",
                    robot.radius
                )));
            }
        }
        let config = &self.config;
        let field = world.distance_field();
        let bounds = world.scene().bounds;
        let mut margins = vec![config.safety_margin];
        margins.extend(
            config
                .fallback_margins
                .iter()
                .copied()
                .filter(|&m| m < config.safety_margin),
        );
        let mut failures = Vec::new();
        for (attempt, &margin) in margins.iter().enumerate() {
            let threshold = robot.radius + margin;
            let relax = |p: Vec2| {
                let c = field.distance(p);
                (c < threshold).then_some((p, c - 1e-3))
            };
            let checker = Checker {
                field,
                robot,
                threshold,
                relax: [relax(start.position()), relax(goal.position())],
                spacing: margin,
            };
            let lattice = if attempt == 0 {
                Lattice {
                    xy_resolution: config.xy_resolution,
                    yaw_bins: config.yaw_bins,
                    heuristic_cell: config.heuristic_cell,
                    leniency: config.heuristic_leniency,
                    max_expansions: config.max_expansions,
                }
            } else {
                // Finer, and a heuristic grid that opens every cell that can hold a valid
                // pose (a cell's centre is within cell/√2 of all its points, and the
                // field is within a few millimetres of the exact, 1-Lipschitz clearance).
                Lattice {
                    xy_resolution: config.fallback_xy_resolution,
                    yaw_bins: config.fallback_yaw_bins,
                    heuristic_cell: config.fallback_heuristic_cell,
                    leniency: config.fallback_heuristic_cell,
                    max_expansions: config.fallback_max_expansions,
                }
            };
            let heuristic = Heuristic::build(
                &checker,
                bounds,
                lattice.heuristic_cell,
                lattice.leniency,
                start.position(),
                goal.position(),
            );
            if !heuristic.at(start.position()).is_finite() {
                failures.push(format!(
                    "margin {margin} m: no path on the {} m clearance grid",
                    lattice.heuristic_cell
                ));
                continue;
            }
            let raw = match self.search(&checker, &heuristic, &lattice, bounds, start, goal) {
                Ok(raw) => raw,
                Err(reason) => {
                    failures.push(format!("margin {margin} m: {reason}"));
                    continue;
                }
            };
            let mut candidates = Vec::with_capacity(2);
            if let Some(smoothed) = config
                .smooth
                .then(|| self.smooth(&checker, &raw, start, goal))
                .flatten()
                .filter(|c| self.cost(&robot, c) <= self.cost(&robot, &raw.commands))
            {
                candidates.push(smoothed);
            }
            candidates.push(raw.commands);
            for commands in candidates {
                // Certify on the real robot: exact sweeps, no contact, exact replay.
                if let Some(poses) = certify(world, start, &commands) {
                    let length = commands.iter().map(|&(v, _)| v.abs() * robot.dt).sum();
                    return Ok(ExpertPlan {
                        poses,
                        commands,
                        length,
                        expansions: raw.expansions,
                    });
                }
            }
            failures.push(format!(
                "margin {margin} m: the plan failed certification by World::step"
            ));
        }
        Err(unreachable(format!(
            "{}; {}",
            navmesh_reason(world, start, goal),
            failures.join("; ")
        )))
    }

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

    fn push_final_rotation(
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
    fn search(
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

    /// String-pulls the raw path and drives the polyline with fillet arcs; `None` when
    /// the result fails the final check.
    fn smooth(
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

/// Drives `commands` through [`World::step`] from `start`; the poses if no step collides,
/// every step lands exactly where [`RobotConfig::integrate`] puts it, and every pose the
/// robot moved to keeps exact clearance of at least the radius.
fn certify(world: &World, start: Pose2, commands: &[(f32, f32)]) -> Option<Vec<Pose2>> {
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

/// Why the navmesh thinks the goal is (un)reachable, for error messages.
fn navmesh_reason(world: &World, start: Pose2, goal: Pose2) -> String {
    let navmesh = world.navmesh();
    let (a, b) = (start.position(), goal.position());
    if !navmesh.contains(a) || !navmesh.contains(b) {
        "start or goal off the navmesh".into()
    } else if world.geodesic_distance(a, b).is_none() {
        "disconnected per navmesh".into()
    } else {
        "connected per navmesh".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navmesh::EpisodeConfig;
    use crate::scene::Scene;
    use crate::world::WorldConfig;
    use rand::SeedableRng;

    /// A wall's centre line, end to end.
    type WallLine = ((f32, f32), (f32, f32));
    /// A box: centre, half extents, yaw.
    type BoxSpec = ((f32, f32), (f32, f32), f32);

    /// A scene of walls and boxes through the public builder.
    fn scene(name: &str, size: (f32, f32), walls: Vec<WallLine>, boxes: Vec<BoxSpec>) -> Scene {
        let with_walls = walls
            .into_iter()
            .fold(Scene::builder(name, size), |b, (p, q)| b.wall(p, q));
        boxes
            .into_iter()
            .fold(with_walls, |b, (c, h, yaw)| b.boxed(c, h, yaw))
            .build()
            .expect("a valid fixture")
    }

    /// The L-shaped corridor of `tests/navmesh.rs`; the square above the L is closed off.
    fn l_corridor() -> World {
        let walls = vec![
            ((0.0, 0.0), (6.0, 0.0)),
            ((6.0, 0.0), (6.0, 6.0)),
            ((6.0, 6.0), (4.8, 6.0)),
            ((4.8, 6.0), (4.8, 1.2)),
            ((4.8, 1.2), (0.0, 1.2)),
            ((0.0, 1.2), (0.0, 0.0)),
        ];
        World::new(
            scene("l", (6.0, 6.0), walls, vec![]),
            WorldConfig::default(),
        )
        .unwrap()
    }

    /// Two 4 x 4 m rooms side by side, joined by a 0.8 m doorway, with furniture.
    fn two_rooms() -> World {
        let walls = vec![
            ((0.0, 0.0), (8.0, 0.0)),
            ((8.0, 0.0), (8.0, 4.0)),
            ((8.0, 4.0), (0.0, 4.0)),
            ((0.0, 4.0), (0.0, 0.0)),
            // The dividing wall with a door at y in [1.0, 1.8].
            ((4.0, 0.0), (4.0, 0.95)),
            ((4.0, 1.85), (4.0, 4.0)),
        ];
        let obstacles = vec![
            ((2.0, 2.0), (0.5, 0.3), 0.3),
            ((1.0, 3.3), (0.6, 0.3), 0.0),
            ((6.0, 1.0), (0.4, 0.4), 0.0),
            ((6.2, 3.0), (0.8, 0.25), -0.2),
        ];
        World::new(
            scene("two rooms", (8.0, 4.0), walls, obstacles),
            WorldConfig::default(),
        )
        .unwrap()
    }

    /// A 10 x 12 m flat: six rooms on a 3 x 2 grid of walls with doorways, plus furniture.
    fn apartment() -> World {
        let mut walls = vec![
            ((0.0, 0.0), (10.0, 0.0)),
            ((10.0, 0.0), (10.0, 12.0)),
            ((10.0, 12.0), (0.0, 12.0)),
            ((0.0, 12.0), (0.0, 0.0)),
        ];
        // Horizontal walls at y = 4 and y = 8 with doors; vertical wall at x = 5.
        for (y, doors) in [(4.0, [1.5, 7.5]), (8.0, [3.0, 8.5])] {
            let mut x = 0.0;
            for d in doors {
                walls.push(((x, y), (d - 0.45, y)));
                x = d + 0.45;
            }
            walls.push(((x, y), (10.0, y)));
        }
        for (y0, door) in [(0.0, 2.0), (4.0, 6.0), (8.0, 10.5)] {
            walls.push(((5.0, y0), (5.0, door - 0.45)));
            walls.push(((5.0, door + 0.45), (5.0, y0 + 4.0)));
        }
        let obstacles = vec![
            ((2.5, 1.5), (0.8, 0.4), 0.0),
            ((0.6, 3.2), (0.3, 0.6), 0.0),
            ((7.5, 2.0), (0.5, 0.5), 0.6),
            ((9.3, 0.8), (0.4, 0.6), 0.0),
            ((2.0, 6.0), (1.0, 0.5), 0.0),
            ((4.3, 7.2), (0.4, 0.4), 0.0),
            ((7.0, 5.5), (0.6, 0.3), 1.2),
            ((9.2, 7.0), (0.5, 0.8), 0.0),
            ((1.5, 10.0), (0.7, 0.7), 0.4),
            ((4.0, 11.3), (0.8, 0.4), 0.0),
            ((7.5, 10.0), (1.2, 0.4), 0.0),
            ((6.0, 9.0), (0.3, 0.3), 0.0),
        ];
        World::new(
            scene("flat", (10.0, 12.0), walls, obstacles),
            WorldConfig::default(),
        )
        .unwrap()
    }

    /// Checks everything the dataset relies on; returns the plan time.
    fn check_plan(world: &World, expert: &HybridAStar, start: Pose2, goal: Pose2) -> ExpertPlan {
        let plan = expert
            .plan(world, start, goal)
            .unwrap_or_else(|e| panic!("{start:?} -> {goal:?}: {e}"));
        let robot = world.robot();
        assert_eq!(plan.poses.len(), plan.commands.len() + 1);
        assert_eq!(plan.poses[0], start);
        for (k, &(v, w)) in plan.commands.iter().enumerate() {
            assert!(
                v >= robot.v_min && v <= robot.v_max && w.abs() <= robot.omega_max,
                "command {k} ({v}, {w}) out of limits"
            );
            assert_eq!(robot.clamp(v, w), (v, w));
        }
        for (k, p) in plan.poses.iter().enumerate() {
            let c = world.clearance(p.position());
            assert!(c >= robot.radius, "pose {k} {p:?} has clearance {c}");
        }
        let (replayed, collisions) = replay(world, start, &plan.commands).unwrap();
        assert_eq!(collisions, 0, "{start:?} -> {goal:?}");
        for (a, b) in replayed.iter().zip(&plan.poses) {
            assert!(
                a.distance(b) < 1e-5 && a.heading_error(b) < 1e-5,
                "{a:?} vs {b:?}"
            );
        }
        let end = plan.final_pose();
        assert!(end.distance(&goal) <= 0.2, "ends at {end:?}, goal {goal:?}");
        assert!(
            end.heading_error(&goal) <= 10f32.to_radians(),
            "ends at {end:?}, goal {goal:?}"
        );
        let travelled: f32 = plan.poses.windows(2).map(|w| w[0].distance(&w[1])).sum();
        assert!((travelled - plan.length).abs() < 0.01 * plan.length.max(1.0));
        plan
    }

    #[test]
    fn plans_through_the_l_corridor() {
        let world = l_corridor();
        let expert = HybridAStar::default();
        let start = Pose2::new(0.6, 0.6, std::f32::consts::PI);
        let goal = Pose2::new(5.4, 5.4, 0.0);
        let plan = check_plan(&world, &expert, start, goal);
        let geodesic = world
            .geodesic_distance(start.position(), goal.position())
            .unwrap();
        assert!(
            plan.length >= geodesic - 0.05,
            "{} < {geodesic}",
            plan.length
        );
        assert!(
            plan.length <= geodesic * 1.15 + 0.2,
            "{} vs {geodesic}",
            plan.length
        );
        // The raw search alone is valid too.
        let raw = HybridAStar::new(ExpertConfig {
            smooth: false,
            ..ExpertConfig::default()
        })
        .unwrap();
        let raw_plan = check_plan(&world, &raw, start, goal);
        assert!(plan.length <= raw_plan.length + 1e-3);
    }

    #[test]
    fn plans_through_a_doorway_between_two_rooms() {
        let world = two_rooms();
        let expert = HybridAStar::default();
        for (start, goal) in [
            (Pose2::new(0.8, 0.8, 0.0), Pose2::new(7.2, 3.5, 1.5)),
            (Pose2::new(3.0, 3.2, -2.0), Pose2::new(5.0, 2.2, 3.0)),
            (Pose2::new(7.4, 0.5, 1.0), Pose2::new(0.5, 2.0, -1.0)),
        ] {
            let plan = check_plan(&world, &expert, start, goal);
            // The path goes through the doorway.
            assert!(
                plan.poses
                    .iter()
                    .any(|p| (p.x - 4.0).abs() < 0.1 && p.y > 0.95 && p.y < 1.85)
            );
        }
    }

    #[test]
    fn squeezes_through_a_door_narrower_than_the_margin() {
        // A 0.42 m doorway: its centre keeps 0.21 m, under radius + margin (0.23 m), so
        // only a fallback margin gets through.
        let walls = vec![
            ((0.0, 0.0), (6.0, 0.0)),
            ((6.0, 0.0), (6.0, 3.0)),
            ((6.0, 3.0), (0.0, 3.0)),
            ((0.0, 3.0), (0.0, 0.0)),
            ((3.0, 0.0), (3.0, 1.0)),
            ((3.0, 1.52), (3.0, 3.0)),
        ];
        let world = World::new(
            scene("narrow door", (6.0, 3.0), walls, vec![]),
            WorldConfig::default(),
        )
        .unwrap();
        let (start, goal) = (Pose2::new(1.0, 2.0, 0.0), Pose2::new(5.0, 0.8, 0.0));
        let plan = check_plan(&world, &HybridAStar::default(), start, goal);
        assert!(plan.poses.iter().any(|p| (p.x - 3.0).abs() < 0.05));
        let strict = HybridAStar::new(ExpertConfig {
            fallback_margins: vec![],
            ..ExpertConfig::default()
        })
        .unwrap();
        let err = strict.plan(&world, start, goal).unwrap_err();
        assert!(err.to_string().contains("connected per navmesh"), "{err}");
    }

    #[test]
    fn unreachable_goals_are_errors() {
        let world = l_corridor();
        let expert = HybridAStar::default();
        // Inside the closed-off square above the L.
        let err = expert
            .plan(&world, Pose2::new(0.6, 0.6, 0.0), Pose2::new(2.0, 3.0, 0.0))
            .unwrap_err();
        match err {
            WorldError::Unreachable { reason, .. } => {
                assert!(reason.contains("disconnected per navmesh"), "{reason}")
            }
            other => panic!("expected Unreachable, got {other}"),
        }
        // Inside a wall.
        assert!(matches!(
            expert.plan(&world, Pose2::new(0.6, 0.6, 0.0), Pose2::new(3.0, 1.2, 0.0)),
            Err(WorldError::Unreachable { .. })
        ));
        // Outside the scene (beyond the boundary walls, where there is free space).
        assert!(matches!(
            expert.plan(
                &world,
                Pose2::new(-1.0, 0.6, 0.0),
                Pose2::new(0.6, 0.6, 0.0)
            ),
            Err(WorldError::Unreachable { .. })
        ));
        // A tiny budget runs out.
        let starved = HybridAStar::new(ExpertConfig {
            max_expansions: 5,
            fallback_margins: vec![],
            shot_interval: 0,
            ..ExpertConfig::default()
        })
        .unwrap();
        let err = starved
            .plan(&world, Pose2::new(0.6, 0.6, 0.0), Pose2::new(5.4, 5.4, 0.0))
            .unwrap_err();
        assert!(err.to_string().contains("budget"), "{err}");
    }

    #[test]
    fn non_finite_input_and_bad_config_are_errors() {
        let world = l_corridor();
        let expert = HybridAStar::default();
        let good = Pose2::new(0.6, 0.6, 0.0);
        assert!(matches!(
            expert.plan(&world, Pose2::new(f32::NAN, 0.6, 0.0), good),
            Err(WorldError::NonFinite { .. })
        ));
        assert!(matches!(
            expert.plan(&world, good, Pose2::new(1.0, 0.6, f32::INFINITY)),
            Err(WorldError::NonFinite { .. })
        ));
        for config in [
            ExpertConfig {
                yaw_bins: 0,
                ..ExpertConfig::default()
            },
            ExpertConfig {
                safety_margin: 0.0,
                ..ExpertConfig::default()
            },
            ExpertConfig {
                forward_omegas: vec![2.0],
                ..ExpertConfig::default()
            },
            ExpertConfig {
                heuristic_weight: f32::NAN,
                ..ExpertConfig::default()
            },
        ] {
            assert!(matches!(
                HybridAStar::new(config),
                Err(WorldError::InvalidConfig { .. })
            ));
        }
        assert!(replay(&world, Pose2::new(f32::NAN, 0.0, 0.0), &[]).is_err());
    }

    #[test]
    fn trivial_and_tight_episodes() {
        let world = two_rooms();
        let expert = HybridAStar::default();
        // Already there: at most a turn in place.
        let p = Pose2::new(1.0, 1.0, 0.0);
        let plan = check_plan(&world, &expert, p, Pose2::new(1.0, 1.0, 2.0));
        assert!(plan.length < 1e-6);
        assert!(check_plan(&world, &expert, p, p).commands.is_empty());
        // Start and goal closer to a wall than radius + margin (but free).
        let tight_start = Pose2::new(0.05 + 0.19, 2.0, 0.0);
        let tight_goal = Pose2::new(7.95 - 0.19, 0.7, 0.0);
        check_plan(&world, &expert, tight_start, tight_goal);
    }

    #[test]
    fn sampled_episodes_in_a_flat_are_valid() {
        let world = apartment();
        let expert = HybridAStar::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let config = EpisodeConfig {
            min_geodesic: 3.0,
            max_geodesic: 14.0,
            ..EpisodeConfig::default()
        };
        let mut times = Vec::new();
        for _ in 0..30 {
            let ep = world.sample_episode(&config, &mut rng).unwrap();
            let t0 = std::time::Instant::now();
            let plan = check_plan(&world, &expert, ep.start, ep.goal);
            times.push(t0.elapsed().as_secs_f64() * 1e3);
            assert!(plan.length >= ep.geodesic_distance - 0.05);
        }
        times.sort_by(f64::total_cmp);
        eprintln!(
            "flat: median {:.1} ms, max {:.1} ms over {} episodes",
            times[times.len() / 2],
            times[times.len() - 1],
            times.len()
        );
    }

    #[test]
    fn procedural_scenes_give_valid_plans() {
        use crate::procgen::{SceneFamily, generate};
        let expert = HybridAStar::default();
        for (family, seed, episodes) in [
            (SceneFamily::Apartment, 0, 6),
            (SceneFamily::Apartment, 1, 6),
            (SceneFamily::Apartment, 2, 6),
            (SceneFamily::Office, 0, 3),
        ] {
            let world =
                World::new(generate(family, seed).unwrap(), WorldConfig::default()).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 40);
            for _ in 0..episodes {
                let ep = world
                    .sample_episode(&EpisodeConfig::default(), &mut rng)
                    .unwrap();
                check_plan(&world, &expert, ep.start, ep.goal);
            }
        }
    }

    #[test]
    fn random_queries_give_certified_plans_or_errors() {
        use rand::Rng;
        let world = two_rooms();
        let expert = HybridAStar::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut planned = 0;
        for _ in 0..150 {
            let mut pose = || {
                Pose2::new(
                    rng.random_range(-0.2..8.2),
                    rng.random_range(-0.2..4.2),
                    rng.random_range(-4.0..4.0),
                )
            };
            let (start, goal) = (pose(), pose());
            let free = |p: Pose2| world.clearance(p.position()) >= world.robot().radius;
            match expert.plan(&world, start, goal) {
                Ok(_) if free(start) => {
                    check_plan(&world, &expert, start, goal);
                    planned += 1;
                }
                Ok(plan) => panic!("planned from a start in contact: {:?}", plan.poses[0]),
                Err(WorldError::Unreachable { .. }) => {
                    // Only when an end is blocked or the pair is disconnected.
                    assert!(
                        !free(start)
                            || !free(goal)
                            || world
                                .geodesic_distance(start.position(), goal.position())
                                .is_none(),
                        "{start:?} -> {goal:?}"
                    );
                }
                Err(e) => panic!("{e}"),
            }
        }
        assert!(planned > 20, "{planned}");
    }
}
