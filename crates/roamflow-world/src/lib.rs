//! # roamflow-world
//!
//! A fast 2-D indoor navigation simulator: RoamFlow-rs's stand-in for Habitat, and a
//! library in its own right. Everything the policy sees and everything the metrics
//! measure comes from here.
//!
//! - [`scene`]: the serde scene description (walls, obstacles, materials, rooms, doors,
//!   posters), JSON load and save with errors that say where a file is wrong.
//! - [`procgen`]: seeded `apartment` (in-domain) and `office` (cross-domain) generators
//!   with train / val / test seed splits.
//! - [`collision`]: parry2d queries for a disc robot: clearance, free-pose test, swept
//!   motion truncated at contact.
//! - [`navmesh`]: polyanya navmesh eroded by the robot radius: shortest paths, geodesic
//!   distances, uniform point sampling and Habitat-style episodes.
//! - [`distance_field`]: a grid ESDF with bilinear lookup and gradient.
//! - [`camera`]: a first-person 2.5-D raycast RGB-D camera.
//! - [`robot`]: the unicycle at 10 Hz with Habitat's collision rule (sliding optional).
//! - [`tracker`]: NoMaD's proportional waypoint controller.
//! - [`expert`]: the Hybrid A* expert that produces demonstrations.
//! - [`raster`]: top-down pictures with overlays; [`preview`] puts it all in one call.
//!
//! Units are metres and radians; x right and y up seen from above; yaw counter-clockwise
//! from +x. Points are [`Vec2`] (glam's, which parry2d uses too).
//!
//! ## Quick start
//!
//! ```
//! use rand::SeedableRng;
//! use roamflow_world::*;
//!
//! let scene = generate(SceneFamily::Apartment, 7)?;
//! let world = World::new(scene, WorldConfig::default())?;
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
//! let episode = world.sample_episode(&EpisodeConfig::default(), &mut rng)?;
//!
//! // Plan it with the expert and drive the plan through the robot model.
//! let plan = HybridAStar::new(ExpertConfig::default())?.plan(&world, episode.start, episode.goal)?;
//! let mut pose = episode.start;
//! for &(v, omega) in &plan.commands {
//!     let step = world.step(pose, v, omega)?;
//!     assert!(!step.collided);
//!     pose = step.pose;
//! }
//! assert!(pose.distance(&episode.goal) < 0.2);
//!
//! // What the robot sees there.
//! let camera = Camera::new(world.scene(), CameraConfig::default())?;
//! let frame = camera.render(pose)?;
//! assert_eq!(frame.rgb().len(), 96 * 96 * 3);
//! # Ok::<(), WorldError>(())
//! ```
//!
//! ## Determinism
//!
//! Every random choice takes a seed: the same family and seed give the same scene, the
//! same sampler seed the same episodes, and the same noise seed the same camera noise.

pub mod builder;
pub mod camera;
pub mod collision;
pub mod distance_field;
pub mod error;
pub mod expert;
pub mod math;
pub mod navmesh;
pub mod preview;
pub mod procgen;
pub mod raster;
pub mod robot;
pub mod scene;
pub mod tracker;
pub mod world;

pub use builder::SceneBuilder;
pub use camera::{Camera, CameraConfig, CameraNoise, RgbdFrame};
pub use collision::CollisionWorld;
pub use distance_field::DistanceField;
pub use error::{Result, WorldError};
pub use expert::{ExpertConfig, ExpertPlan, HybridAStar};
pub use math::{Pose2, Vec2, wrap_angle};
pub use navmesh::{Episode, EpisodeConfig, NavMesh};
pub use procgen::{SceneFamily, Split, generate};
pub use raster::TopDown;
pub use robot::{RobotConfig, StepOutcome};
pub use scene::*;
pub use tracker::{TrackerConfig, WaypointTracker};
pub use world::{World, WorldConfig};
