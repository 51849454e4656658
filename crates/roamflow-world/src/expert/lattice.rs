//! The search lattice: the resolution of one attempt ([`Lattice`]), the motion
//! primitives expanded from each state and what commands cost.

use super::plan::HybridAStar;
use crate::robot::RobotConfig;

/// The resolution of one search attempt.
#[derive(Clone, Copy, Debug)]
pub(super) struct Lattice {
    pub(super) xy_resolution: f32,
    pub(super) yaw_bins: usize,
    pub(super) heuristic_cell: f32,
    pub(super) leniency: f32,
    pub(super) max_expansions: usize,
}

/// One motion primitive: `steps` control steps of `(v, ω)`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Primitive {
    pub(super) v: f32,
    pub(super) omega: f32,
    pub(super) steps: u32,
    pub(super) cost: f32,
}

impl HybridAStar {
    /// Cost of a run of commands: metres travelled, plus the rotation costs.
    pub(super) fn cost(&self, robot: &RobotConfig, commands: &[(f32, f32)]) -> f32 {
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
    pub(super) fn primitives(&self, robot: &RobotConfig, lattice: &Lattice) -> Vec<Primitive> {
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
}
