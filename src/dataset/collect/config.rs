//! What to collect ([`CollectConfig`]) and its checks, and the states a collection may
//! demonstrate from ([`StartState`]).

use roamflow_world::{
    CameraConfig, EpisodeConfig, ExpertConfig, Pose2, SceneFamily, Split, WorldConfig, WorldError,
};
use serde::{Deserialize, Serialize};

use crate::dataset::error::DatasetError;

/// What to collect. Serialized into `dataset.json` (without `threads`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CollectConfig {
    /// Scene family. Default `apartment`.
    pub family: SceneFamily,
    /// Seed split the scenes come from. Default `train`.
    pub split: Split,
    /// Total number of trajectories. Default 100.
    pub episodes: usize,
    /// Trajectories taken from each scene. Default 2.
    pub episodes_per_scene: usize,
    /// A scene gives up after `episodes_per_scene * attempts_per_episode` episode draws
    /// (failed plans and collisions included) and the collection moves on. Default 5.
    pub attempts_per_episode: usize,
    /// Seeds the choice of scenes and every episode draw. Default 0.
    pub seed: u64,
    /// The camera. Default [`CameraConfig::default`] (96x96, 90° field of view).
    pub camera: CameraConfig,
    /// Start/goal sampling.
    pub episode: EpisodeConfig,
    /// The Hybrid A* expert.
    pub expert: ExpertConfig,
    /// The robot and the world built from each scene.
    pub world: WorldConfig,
    /// Share of episodes whose start is moved next to the nearest obstacle and turned
    /// toward it (see [`recovery_start`](super::recovery_start)), so that the
    /// demonstrations show how to get away from a wall, a state the expert's own paths
    /// never visit. In `[0, 1]`. Default 0 (not in the paper).
    pub recovery_starts: f32,
    /// Demonstrate from these states instead of drawing episodes: one trajectory per
    /// state whose plan replays without collision (see [`StartState`]). `episodes`,
    /// `episodes_per_scene`, `attempts_per_episode`, `episode` and `recovery_starts` are
    /// then unused, and a state that fails is counted as rejected, not an error. Default
    /// empty.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub starts: Vec<StartState>,
    /// Worker threads; 0 uses [`std::thread::available_parallelism`]. Does not change the
    /// output.
    #[serde(skip)]
    pub threads: usize,
}

impl Default for CollectConfig {
    fn default() -> Self {
        Self {
            family: SceneFamily::Apartment,
            split: Split::Train,
            episodes: 100,
            episodes_per_scene: 2,
            attempts_per_episode: 5,
            seed: 0,
            camera: CameraConfig::default(),
            episode: EpisodeConfig::default(),
            expert: ExpertConfig::default(),
            world: WorldConfig::default(),
            recovery_starts: 0.0,
            starts: Vec::new(),
            threads: 0,
        }
    }
}

pub(super) fn config_error(source: WorldError) -> DatasetError {
    match source {
        WorldError::InvalidConfig { field, reason } => DatasetError::Config {
            field: field.to_string(),
            reason,
        },
        other => DatasetError::Config {
            field: "config".into(),
            reason: other.to_string(),
        },
    }
}

impl CollectConfig {
    /// Checks every range that does not depend on a scene: positive counts, a split with
    /// enough scenes, and the camera, expert, robot and episode settings.
    pub fn validate(&self) -> Result<(), DatasetError> {
        let bad = |field: &str, reason: String| {
            Err(DatasetError::Config {
                field: field.into(),
                reason,
            })
        };
        for (field, v) in [
            ("episodes", self.episodes),
            ("episodes_per_scene", self.episodes_per_scene),
            ("attempts_per_episode", self.attempts_per_episode),
        ] {
            if v == 0 {
                return bad(field, "must be at least 1".into());
            }
        }
        let range = self.split.seeds();
        for (i, s) in self.starts.iter().enumerate() {
            if !(s.start.is_finite() && s.goal.is_finite()) {
                return bad("starts", format!("state {i} is not finite"));
            }
            if !range.contains(&s.scene_seed) {
                return bad(
                    "starts",
                    format!(
                        "state {i} is in scene seed {}, outside the {} split ({range:?})",
                        s.scene_seed,
                        self.split.name()
                    ),
                );
            }
        }
        let capacity = (range.end - range.start) as u128 * self.episodes_per_scene as u128;
        if self.starts.is_empty() && self.episodes as u128 > capacity {
            return bad(
                "episodes",
                format!(
                    "the {} split has {} scenes, at most {capacity} trajectories at {} per scene",
                    self.split.name(),
                    range.end - range.start,
                    self.episodes_per_scene
                ),
            );
        }
        self.camera.validate().map_err(config_error)?;
        self.expert.validate().map_err(config_error)?;
        self.world.robot.validate().map_err(config_error)?;
        if !(self.world.distance_cell.is_finite() && self.world.distance_cell > 0.0) {
            return bad(
                "world.distance_cell",
                format!("must be positive, got {}", self.world.distance_cell),
            );
        }
        let e = &self.episode;
        if !(e.min_geodesic.is_finite()
            && e.max_geodesic.is_finite()
            && 0.0 <= e.min_geodesic
            && e.min_geodesic <= e.max_geodesic)
        {
            return bad(
                "episode.min_geodesic/max_geodesic",
                format!(
                    "need 0 <= min <= max, got [{}, {}]",
                    e.min_geodesic, e.max_geodesic
                ),
            );
        }
        if !(e.straight_ratio.is_finite() && e.clearance_margin.is_finite()) {
            return bad(
                "episode",
                "straight_ratio and clearance_margin must be finite".into(),
            );
        }
        if e.max_attempts == 0 {
            return bad("episode.max_attempts", "must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.recovery_starts) {
            return bad(
                "recovery_starts",
                format!("must be in [0, 1], got {}", self.recovery_starts),
            );
        }
        Ok(())
    }

    /// Trajectories a scene contributes at most.
    pub(super) fn per_scene(&self) -> usize {
        self.episodes_per_scene.min(self.episodes)
    }

    /// Trajectories the collection writes at most.
    pub(super) fn target(&self) -> usize {
        if self.starts.is_empty() {
            self.episodes
        } else {
            self.starts.len()
        }
    }
}

/// A state to demonstrate from ([`CollectConfig::starts`]): a pose in a scene, usually one
/// a policy visited in closed loop (`navigate --visit-every`), and its episode's goal.
/// The expert plans from there, so the dataset shows what to do in the states the policy
/// gets itself into (DAgger-style relabelling; not in the paper).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct StartState {
    /// Generator seed of the scene (of the configuration's family and split).
    pub scene_seed: u64,
    /// Where the demonstration starts (moved out of contact first if it touches an
    /// obstacle, see [`unstuck`](super::unstuck)).
    pub start: Pose2,
    /// Where it ends.
    pub goal: Pose2,
}
