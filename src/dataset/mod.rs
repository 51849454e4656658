//! Expert demonstrations for imitation learning: collect, write, load.
//!
//! [`collect()`] draws Habitat-style episodes in generated scenes, plans each with the
//! Hybrid A* expert, replays the plan through the collision-checked robot (rejecting
//! failures and collisions) and renders an RGB-D frame at every 10 Hz pose. The result
//! is a folder per trajectory with numbered PNG frames and a `meta.json`, in the spirit
//! of NoMaD's datasets, plus the scenes and a `dataset.json` index written last
//! (`docs/dataset-format.md` specifies it). [`Dataset::load`] reads it all back,
//! checking every file; [`Dataset::load_resized`] also resamples the frames so that a
//! 96x96 collection can train a 64x64 or 32x32 network.
//!
//! The same configuration gives byte-identical files for any number of threads.
//!
//! [`nearby_goal_starts`] draws, from the states of a collected dataset, goals nearby in
//! several directions for the expert to demonstrate (`collect --nearby-goals-from`), so
//! that one view has several imitation targets that only the goal tells apart.
//!
//! ```
//! use roamflow::dataset::{CollectConfig, Dataset, collect};
//! use roamflow::progress::Silent;
//! use roamflow_world::CameraConfig;
//!
//! let out = std::env::temp_dir().join(format!("roamflow-doc-{}", std::process::id()));
//! let config = CollectConfig {
//!     episodes: 1,
//!     camera: CameraConfig { width: 16, height: 16, ..CameraConfig::default() },
//!     ..CollectConfig::default()
//! };
//! let summary = collect(&config, &out, &Silent)?;
//! assert_eq!(summary.trajectories, 1);
//!
//! let dataset = Dataset::load(&out)?;
//! let trajectory = &dataset.trajectories[0];
//! assert_eq!(trajectory.frames.len(), trajectory.poses.len());
//! assert_eq!(dataset.image_size(), [16, 16]);
//! let goal = trajectory.goal_frame().expect("a trajectory has frames");
//! assert_eq!(goal.rgb.len(), 16 * 16 * 3);
//! # std::fs::remove_dir_all(&out).ok();
//! # Ok::<(), roamflow::dataset::DatasetError>(())
//! ```

mod collect;
mod error;
mod format;
mod load;
mod nearby;
mod resize;

pub use collect::{CollectConfig, CollectSummary, StartState, collect, recovery_start, unstuck};
pub use error::DatasetError;
pub use format::{
    CREATED_BY, DEPTH_DIR, DEPTH_SCALE, DatasetInfo, FORMAT_VERSION, INDEX_FILE, META_FILE,
    RGB_DIR, SCENES_DIR, TrajectoryMeta, depth_to_mm, frame_file, mm_to_depth, scene_name,
    scene_path, trajectory_name,
};
pub use load::{Dataset, Frame, SceneRecord, Trajectory};
pub use nearby::{NearbyGoalConfig, nearby_goal_starts};
pub use resize::resize_frame;
