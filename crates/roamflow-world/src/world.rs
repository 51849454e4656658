//! [`World`]: a scene with everything built from it (collision, navmesh, distance
//! field) for one robot, the object the rest of the project passes around.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::collision::CollisionWorld;
use crate::distance_field::{DEFAULT_CELL, DistanceField};
use crate::error::{Result, WorldError};
use crate::math::{Pose2, Vec2};
use crate::navmesh::{Episode, EpisodeConfig, NavMesh, sample_episode};
use crate::robot::{RobotConfig, StepOutcome};
use crate::scene::Scene;

/// How to build a [`World`] from a [`Scene`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WorldConfig {
    /// The robot.
    pub robot: RobotConfig,
    /// Cell size of the distance field in metres.
    pub distance_cell: f32,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            robot: RobotConfig::default(),
            distance_cell: DEFAULT_CELL,
        }
    }
}

/// A scene ready for simulation: collision, navmesh and distance field for one robot.
#[derive(Debug)]
pub struct World {
    scene: Scene,
    config: WorldConfig,
    collision: CollisionWorld,
    navmesh: NavMesh,
    distance: DistanceField,
}

impl World {
    /// Validates the scene and builds everything. A scene with no free space for the
    /// robot is an error.
    pub fn new(scene: Scene, config: WorldConfig) -> Result<Self> {
        scene.validate()?;
        config.robot.validate()?;
        let solids = scene.solids();
        let navmesh = NavMesh::build(scene.bounds, &solids, config.robot.radius)?;
        if navmesh.area() < 1e-3 {
            return Err(WorldError::NoFreeSpace {
                scene: scene.name.clone(),
                radius: config.robot.radius,
            });
        }
        let collision = CollisionWorld::new(solids);
        let distance =
            DistanceField::from_collision(&collision, scene.bounds, config.distance_cell)?;
        Ok(Self {
            scene,
            config,
            collision,
            navmesh,
            distance,
        })
    }

    /// The scene.
    pub fn scene(&self) -> &Scene {
        &self.scene
    }

    /// The configuration it was built with.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The robot's limits.
    pub fn robot(&self) -> &RobotConfig {
        &self.config.robot
    }

    /// Exact collision queries.
    pub fn collision(&self) -> &CollisionWorld {
        &self.collision
    }

    /// The navmesh.
    pub fn navmesh(&self) -> &NavMesh {
        &self.navmesh
    }

    /// The distance field.
    pub fn distance_field(&self) -> &DistanceField {
        &self.distance
    }

    /// Exact signed clearance at `p`.
    pub fn clearance(&self, p: Vec2) -> f32 {
        self.collision.clearance(p)
    }

    /// Whether the robot fits at `p`.
    pub fn is_free(&self, p: Vec2) -> bool {
        self.collision.is_free(p, self.config.robot.radius)
    }

    /// One robot step under `(v, ω)`.
    pub fn step(&self, pose: Pose2, v: f32, omega: f32) -> Result<StepOutcome> {
        self.config.robot.step(&self.collision, pose, v, omega)
    }

    /// Geodesic distance for the robot between two points; `None` when disconnected.
    pub fn geodesic_distance(&self, a: Vec2, b: Vec2) -> Option<f32> {
        self.navmesh.geodesic_distance(a, b)
    }

    /// Shortest path for the robot between two points.
    pub fn shortest_path(&self, a: Vec2, b: Vec2) -> Option<Vec<Vec2>> {
        self.navmesh.path(a, b)
    }

    /// A Habitat-style episode.
    pub fn sample_episode(&self, config: &EpisodeConfig, rng: &mut impl Rng) -> Result<Episode> {
        sample_episode(&self.navmesh, |p| self.distance.distance(p), config, rng)
    }
}
