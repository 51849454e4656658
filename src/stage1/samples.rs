//! Training samples from expert demonstrations.
//!
//! A sample is frame `i` of a trajectory: its RGB-D observation, a goal image, the
//! expert's next `T` waypoints in the robot frame (normalized, see
//! [`ActionSpace`]) and the temporal distance to the goal. The goal is the episode's final
//! frame with probability [`SampleConfig::final_goal_prob`], otherwise a frame a uniform
//! number of waypoint strides ahead (NoMaD's subgoal training: at deployment the
//! topological graph hands the policy nearby subgoal images). The distance label is the
//! number of waypoint strides to the goal, capped at [`SampleConfig::max_distance`]
//! (NoMaD's `max_dist_cat`).
//!
//! Augmentation (optional, seeded): per-image brightness and contrast jitter on the RGB
//! observation and goal, and Gaussian noise on the depth.

use rand::Rng;
use rand_distr::{Distribution, Normal};
use roamflow_world::Pose2;
use serde::{Deserialize, Serialize};

use crate::actions::ActionSpace;
use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::policy::Observation;

/// How samples are drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SampleConfig {
    /// Probability that the goal is the episode's final frame. Default 0.5.
    pub final_goal_prob: f64,
    /// A subgoal lies 1 to this many waypoint strides ahead. Default 20 (10 s).
    pub max_goal_strides: usize,
    /// Distance labels are capped here (strides). Default 20.
    pub max_distance: f32,
    /// Photometric and depth augmentation.
    pub augment: Augmentation,
}

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            final_goal_prob: 0.5,
            max_goal_strides: 20,
            max_distance: 20.0,
            augment: Augmentation::default(),
        }
    }
}

/// Image augmentation applied to training batches (never to validation).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Augmentation {
    /// Whether to augment at all. Default true.
    pub enabled: bool,
    /// Brightness offset drawn uniformly from `±brightness` (fraction of 255). Default 0.1.
    pub brightness: f32,
    /// Contrast factor drawn uniformly from `1 ± contrast`. Default 0.15.
    pub contrast: f32,
    /// Standard deviation of additive depth noise, metres. Default 0.02.
    pub depth_noise_m: f32,
}

impl Default for Augmentation {
    fn default() -> Self {
        Self {
            enabled: true,
            brightness: 0.1,
            contrast: 0.15,
            depth_noise_m: 0.02,
        }
    }
}

impl SampleConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.final_goal_prob) {
            return Err(Error::config(
                "samples.final_goal_prob",
                "must be in [0, 1]",
            ));
        }
        if self.max_goal_strides == 0 {
            return Err(Error::config("samples.max_goal_strides", "must be >= 1"));
        }
        if !(self.max_distance.is_finite() && self.max_distance > 0.0) {
            return Err(Error::config("samples.max_distance", "must be positive"));
        }
        let a = &self.augment;
        if !(a.brightness >= 0.0 && a.contrast >= 0.0 && a.depth_noise_m >= 0.0) {
            return Err(Error::config("samples.augment", "amplitudes must be >= 0"));
        }
        Ok(())
    }
}

/// Where a sample comes from: trajectory and frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SampleIndex {
    /// Index into `Dataset::trajectories`.
    pub trajectory: usize,
    /// Frame of the observation.
    pub frame: usize,
}

/// Every usable sample of a dataset: all frames but the last of each trajectory.
pub fn sample_indices(dataset: &Dataset) -> Vec<SampleIndex> {
    dataset
        .trajectories
        .iter()
        .enumerate()
        .flat_map(|(t, traj)| {
            (0..traj.frames.len().saturating_sub(1)).map(move |frame| SampleIndex {
                trajectory: t,
                frame,
            })
        })
        .collect()
}

/// A drawn sample: indices and labels (the images stay in the dataset).
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// The observation.
    pub index: SampleIndex,
    /// Frame of the goal image in the same trajectory.
    pub goal_frame: usize,
    /// The robot's pose at the observation (world frame).
    pub pose: Pose2,
    /// The expert's next waypoints in metres, robot frame.
    pub waypoints: Vec<[f32; 2]>,
    /// The same, as normalized deltas (`T * 2` values).
    pub normalized: Vec<f32>,
    /// Waypoint strides to the goal, capped.
    pub distance: f32,
}

/// Draws the goal of `index` and computes its labels.
pub fn draw_sample(
    dataset: &Dataset,
    actions: &ActionSpace,
    config: &SampleConfig,
    index: SampleIndex,
    rng: &mut impl Rng,
) -> Result<Sample> {
    let traj = dataset
        .trajectories
        .get(index.trajectory)
        .ok_or_else(|| Error::Input {
            what: "sample index",
            reason: format!("no trajectory {}", index.trajectory),
        })?;
    let last = traj.poses.len().saturating_sub(1);
    if index.frame >= last {
        return Err(Error::Input {
            what: "sample index",
            reason: format!("frame {} of {} has no future", index.frame, traj.name),
        });
    }
    let stride = actions.waypoint_stride;
    let goal_frame = if rng.random_bool(config.final_goal_prob) {
        last
    } else {
        let k = rng.random_range(1..=config.max_goal_strides);
        (index.frame + k * stride).min(last)
    };
    let waypoints = actions.future_waypoints(&traj.poses, index.frame)?;
    let normalized = actions.encode(&waypoints)?;
    let distance = (((goal_frame - index.frame) as f32) / stride as f32).min(config.max_distance);
    Ok(Sample {
        index,
        goal_frame,
        pose: traj.poses[index.frame],
        waypoints,
        normalized,
        distance,
    })
}

/// Host-side images of a batch, augmented or not, ready for the encoder.
#[derive(Clone, Debug, Default)]
pub struct BatchImages {
    /// Observation RGB, one `Vec` per sample.
    pub rgb: Vec<Vec<u8>>,
    /// Observation depth in metres.
    pub depth: Vec<Vec<f32>>,
    /// Goal RGB.
    pub goal: Vec<Vec<u8>>,
}

impl BatchImages {
    /// The observations and goals as the policy takes them.
    pub fn views(&self) -> (Vec<Observation<'_>>, Vec<&[u8]>) {
        let observations = self
            .rgb
            .iter()
            .zip(&self.depth)
            .map(|(rgb, depth)| Observation { rgb, depth })
            .collect();
        let goals = self.goal.iter().map(|g| g.as_slice()).collect();
        (observations, goals)
    }
}

/// Copies (and, if enabled, augments) the images of `samples`.
pub fn batch_images(
    dataset: &Dataset,
    samples: &[Sample],
    augment: Option<&Augmentation>,
    rng: &mut impl Rng,
) -> BatchImages {
    let mut out = BatchImages::default();
    for s in samples {
        let traj = &dataset.trajectories[s.index.trajectory];
        let frame = &traj.frames[s.index.frame];
        let goal = &traj.frames[s.goal_frame];
        let mut rgb = frame.rgb.clone();
        let mut depth = frame.depth.clone();
        let mut goal_rgb = goal.rgb.clone();
        if let Some(a) = augment.filter(|a| a.enabled) {
            jitter(&mut rgb, a, rng);
            jitter(&mut goal_rgb, a, rng);
            if a.depth_noise_m > 0.0 {
                let noise = Normal::new(0.0f32, a.depth_noise_m).expect("checked sigma");
                for d in depth.iter_mut() {
                    *d = (*d + noise.sample(rng)).max(0.0);
                }
            }
        }
        out.rgb.push(rgb);
        out.depth.push(depth);
        out.goal.push(goal_rgb);
    }
    out
}

fn jitter(rgb: &mut [u8], a: &Augmentation, rng: &mut impl Rng) {
    let b = if a.brightness > 0.0 {
        rng.random_range(-a.brightness..=a.brightness) * 255.0
    } else {
        0.0
    };
    let c = if a.contrast > 0.0 {
        rng.random_range(1.0 - a.contrast..=1.0 + a.contrast)
    } else {
        1.0
    };
    for v in rgb.iter_mut() {
        *v = ((*v as f32 - 128.0) * c + 128.0 + b)
            .round()
            .clamp(0.0, 255.0) as u8;
    }
}
