//! Stage I: imitation of the Hybrid A* expert (the paper's Section III-B and Algorithm 1).
//!
//! - [`Stage1Config`]: the run's settings, with the `tiny`, `small` and `paper` scales;
//! - [`samples`]: training samples (observation, goal, waypoints, distance) and
//!   augmentation;
//! - [`Stage1Trainer`]: the training loop with resumable checkpoints, curves (CSV, PNG) and
//!   validation on held-out scenes;
//! - [`clip`]: gradient clipping by the global norm;
//! - [`metrics`]: offline metrics (waypoint errors, the evaluator's rank correlation, close
//!   calls).
//!
//! ```no_run
//! use burn::tensor::Device;
//! use roamflow::dataset::Dataset;
//! use roamflow::progress::Bar;
//! use roamflow::stage1::{Stage1Config, Stage1Trainer};
//!
//! let config = Stage1Config::small();
//! let size = config.policy.image_size();
//! let train = Dataset::load_resized("data/train", size)?;
//! let val = Dataset::load_resized("data/val", size)?;
//! let mut trainer = Stage1Trainer::new(config, &train, Some(&val), &Device::flex().autodiff())?;
//! let summary = trainer.run("runs/small", &Bar::new("steps").log_every(50))?;
//! println!("{summary:?}");
//! # Ok::<(), roamflow::Error>(())
//! ```

pub mod clip;
pub mod config;
pub mod distill;
pub mod localization;
pub mod metrics;
pub mod samples;
pub mod trainer;

pub use config::Stage1Config;
pub use distill::{DistillConfig, DistillRecord, distill, student_method};
pub use localization::{LocalizationConfig, LocalizationMetrics, route_localization};
pub use metrics::{BranchGoalUse, OfflineMetrics, branch_goal_use, evaluate};
pub use samples::{
    Augmentation, DistanceLabel, GoalKind, Sample, SampleConfig, SampleIndex, SceneGeodesic,
    draw_sample, pose_distance_strides, relative_goal_pose, sample_indices,
};
pub use trainer::{
    EpochRecord, History, RunSummary, Stage1Trainer, StepRecord, ValRow, distance_fields,
    scene_worlds, snapshot_path, validation_samples, write_curves,
};
