//! Goal-dependent demonstrations: from states of recorded trajectories, the expert plans
//! to goal poses drawn nearby in several directions.
//!
//! A recorded trajectory pairs each view with one future, so every goal of that view asks
//! for the same imitation target and the generator can ignore its goal wherever the view
//! alone says where the demonstrator went. Demonstrations from the same state to goals in
//! other directions give the same view several targets that only the goal image tells
//! apart. [`nearby_goal_starts`] draws those `(state, goal)` pairs; `collect --starts`
//! ([`CollectConfig::starts`](super::CollectConfig::starts)) plans, replays and renders
//! them, and the training mixes them with the recorded trajectories (`train_il
//! --extra-data`). Not in the paper, whose data are the expert's own episodes.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_world::{Pose2, Vec2, wrap_angle};
use serde::{Deserialize, Serialize};

use super::DatasetError;
use super::collect::StartState;
use super::load::Dataset;

/// How nearby goals are drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NearbyGoalConfig {
    /// Take a state every this many frames of each trajectory (10 Hz frames). Default 40.
    pub frame_every: usize,
    /// Goals per state, in evenly spread directions (each jittered within its sector).
    /// Default 3.
    pub goals_per_state: usize,
    /// Nearest goal, in waypoint strides of `stride_m`. Default 2.
    pub min_strides: f32,
    /// Farthest goal (straight line), in strides. Default 10 (the graph's node spacing is
    /// 4 strides, the action horizon 8).
    pub max_strides: f32,
    /// Metres per stride (the action space's). Default 0.25.
    pub stride_m: f32,
    /// The goal's heading is the direction from the state to it, turned by at most this
    /// (degrees), as a subgoal image recorded along a route faces. Default 30.
    pub heading_spread_deg: f32,
    /// Goals whose geodesic from the state exceeds this many times the straight line are
    /// dropped (behind a wall: the plan would be a long detour). Default 1.5.
    pub max_detour: f32,
    /// Seeds every draw.
    pub seed: u64,
}

impl Default for NearbyGoalConfig {
    fn default() -> Self {
        Self {
            frame_every: 40,
            goals_per_state: 3,
            min_strides: 2.0,
            max_strides: 10.0,
            stride_m: 0.25,
            heading_spread_deg: 30.0,
            max_detour: 1.5,
            seed: 0,
        }
    }
}

impl NearbyGoalConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), DatasetError> {
        let bad = |field: &str, reason: &str| DatasetError::Config {
            field: format!("nearby_goals.{field}"),
            reason: reason.into(),
        };
        if self.frame_every == 0 || self.goals_per_state == 0 {
            return Err(bad("frame_every / goals_per_state", "must be >= 1"));
        }
        if !(self.min_strides > 0.0
            && self.max_strides >= self.min_strides
            && self.stride_m > 0.0
            && self.max_detour >= 1.0
            && self.heading_spread_deg >= 0.0)
        {
            return Err(bad(
                "min_strides / max_strides / stride_m / max_detour / heading_spread_deg",
                "need 0 < min <= max, a positive stride, a detour >= 1 and a spread >= 0",
            ));
        }
        Ok(())
    }
}

/// Draws `(state, goal)` pairs from the frames of `dataset` (see the module docs):
/// each goal is a free place (the robot fits with the expert's margin) on the state's
/// navmesh piece, `min_strides..max_strides` away in its direction sector, reachable
/// without a long detour. Deterministic in the seed. A state where no goal of a sector can
/// be placed in 8 draws simply has fewer goals.
pub fn nearby_goal_starts(
    dataset: &Dataset,
    config: &NearbyGoalConfig,
) -> Result<Vec<StartState>, DatasetError> {
    config.validate()?;
    let mut starts = Vec::new();
    for (scene_index, record) in dataset.scenes.iter().enumerate() {
        let scene_seed = record.scene.seed.ok_or_else(|| DatasetError::Config {
            field: "scenes".into(),
            reason: format!("scene {} has no generator seed", record.name),
        })?;
        let world = dataset.world(scene_index)?;
        let navmesh = world.navmesh();
        let margin = world.robot().radius + 0.05;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        rng.set_stream(scene_seed);
        for t in dataset
            .trajectories
            .iter()
            .filter(|t| t.scene == scene_index)
        {
            for &state in t.poses.iter().step_by(config.frame_every) {
                let p = state.position();
                let piece = navmesh.piece_of(p);
                let sector = std::f32::consts::TAU / config.goals_per_state as f32;
                let base: f32 = rng.random_range(0.0..std::f32::consts::TAU);
                for k in 0..config.goals_per_state {
                    for _ in 0..8 {
                        let a = base + sector * (k as f32 + rng.random::<f32>());
                        let strides = rng.random_range(config.min_strides..=config.max_strides);
                        let d = strides * config.stride_m;
                        let q = p + Vec2::new(a.cos(), a.sin()) * d;
                        if world.clearance(q) < margin || navmesh.piece_of(q) != piece {
                            continue;
                        }
                        let Some(g) = world.geodesic_distance(p, q) else {
                            continue;
                        };
                        if g > config.max_detour * d {
                            continue;
                        }
                        let spread = config.heading_spread_deg.to_radians();
                        let yaw = wrap_angle(a + rng.random_range(-spread..=spread));
                        starts.push(StartState {
                            scene_seed,
                            start: state,
                            goal: Pose2::new(q.x, q.y, yaw),
                        });
                        break;
                    }
                }
            }
        }
    }
    Ok(starts)
}
