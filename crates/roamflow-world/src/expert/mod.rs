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
//!
//! [`RobotConfig::integrate`]: crate::robot::RobotConfig::integrate
//! [`World::step`]: crate::world::World::step

mod certify;
mod checker;
mod config;
#[cfg(test)]
mod fixtures;
mod heuristic;
mod lattice;
mod motion;
mod plan;
mod search;
mod smoothing;

pub use certify::replay;
pub use config::ExpertConfig;
pub use plan::{ExpertPlan, HybridAStar};
