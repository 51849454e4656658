//! Training samples from expert demonstrations.
//!
//! A sample is frame `i` of a trajectory: its RGB-D observation, a goal image, the
//! expert's next `T` waypoints in the robot frame (normalized, see
//! [`ActionSpace`]) and the temporal distance to the goal. The goal is the episode's final
//! frame with probability [`SampleConfig::final_goal_prob`], otherwise a frame a uniform
//! number of waypoint strides ahead (NoMaD's subgoal training: at deployment the
//! topological graph hands the policy nearby subgoal images).
//!
//! Every goal that shares the observation's scene gets one distance label, the *pose
//! distance* in strides, `geodesic / spacing + |Δθ| / turn_per_stride` ([`pose_distance_strides`]):
//! the time (in strides) the robot needs at full speed to get there, capped at
//! [`SampleConfig::max_distance`] (NoMaD's `max_dist_cat`). Localization compares the
//! current view with graph nodes recorded on other traversals, where no elapsed time
//! exists, so the head must learn one scale for every pair. (Until 2026-12-19 the imitated
//! goals were labelled with the elapsed strides along the demonstration, larger than the
//! pose distance for the same geometry wherever the expert slows on its arcs;
//! [`DistanceLabel::Temporal`] reproduces those runs.)
//!
//! Two more kinds of goal train only the distance head (the imitation loss skips them,
//! as NoMaD masks the action loss for negative goals):
//! - a *nearby view* ([`SampleConfig::nearby_goal_prob`]): a frame of another trajectory
//!   of the same scene, or the observation's own frame or an earlier one, taken within
//!   [`SampleConfig::nearby_radius_m`] of the observation, labelled with the pose
//!   distance. The topological graph's nodes come from other traversals, so localization
//!   asks exactly this question.
//! - a *negative* ([`SampleConfig::other_scene_goal_prob`]): a frame of another scene,
//!   labelled with the cap.
//!
//! Augmentation (optional, seeded): brightness and contrast jitter, one draw per sample for
//! both the RGB observation and its goal, and Gaussian noise on the depth.

use rand::Rng;
use rand_distr::{Distribution, Normal};
use roamflow_world::{Pose2, Vec2, World, wrap_angle};
use serde::{Deserialize, Serialize};

use crate::actions::ActionSpace;
use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::policy::Observation;

/// How samples are drawn.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SampleConfig {
    /// Probability that the goal is the episode's final frame. Default 0.1: at deployment
    /// the graph hands the policy the next node's image, and the final goal only on the
    /// last node (0.5 until 2026-12-19).
    pub final_goal_prob: f64,
    /// A subgoal lies 1 to this many waypoint strides ahead. Default 12: route nodes are
    /// 1 m (4 strides) apart and the subgoal is the next node or the one after, with slack
    /// for a localization one node off; the action horizon is 8 strides (20 until
    /// 2026-12-19, which put most subgoals beyond the horizon).
    pub max_goal_strides: usize,
    /// The distance label of imitated goals. Default [`DistanceLabel::Pose`], the label
    /// of every other kind. Configurations written before the field existed (2026-12-19)
    /// read as `Pose` too, whatever else they set, so that a partial `[samples]` table
    /// never picks the label silently; runs before that date used
    /// [`DistanceLabel::Temporal`] (`train_il --temporal-distance-label`).
    pub distance_label: DistanceLabel,
    /// Distance labels are capped here (strides). Default 20.
    pub max_distance: f32,
    /// Probability that the goal is a nearby view from another traversal (distance head
    /// only, see the module docs). Default 0.2.
    pub nearby_goal_prob: f64,
    /// Nearby views are taken within this straight-line distance, metres. Default 3.
    pub nearby_radius_m: f32,
    /// Heading change per stride in the pose-distance label, radians (the robot's 1 rad/s
    /// over a 0.5 s stride). Default 0.5.
    pub turn_per_stride: f32,
    /// Probability that the goal is a frame of another scene (distance head only, label
    /// `max_distance`). Default 0.1.
    pub other_scene_goal_prob: f64,
    /// Range `R` of the relative goal pose target ([`relative_goal_pose`]): goal
    /// positions farther than this are shortened to it. Default 5 m (20 strides).
    pub goal_pose_range_m: f32,
    /// Photometric and depth augmentation.
    pub augment: Augmentation,
    /// Not in the paper (off by default): each training frame where the expert turns more
    /// than [`Self::turn_threshold_deg`] within [`TURN_LOOKAHEAD_STRIDES`] strides is drawn
    /// this many extra times per epoch. Hard turns are where the plans go wrong in closed
    /// loop (`docs/results.md`, "shadow runs") and a minority of the frames. Default 0:
    /// every frame once.
    pub turn_repeats: usize,
    /// The turn that makes a frame a turning one for [`Self::turn_repeats`], degrees.
    /// Default 45.
    pub turn_threshold_deg: f32,
    /// Not in the paper (off by default): each frame within [`Self::branch_strides`]
    /// strides of the start of a trajectory that shares its start pose with another
    /// trajectory of the scene (a *branch point*: `collect --nearby-goals-from` plans from
    /// one state to several goals) is drawn this many extra times per epoch. There the same
    /// view asks for different actions by goal, so only the goal image can lower the loss;
    /// elsewhere the view alone mostly says where the demonstration went. Default 0.
    pub branch_repeats: usize,
    /// How many strides from a branch point its frames count for [`Self::branch_repeats`].
    /// Default 2.
    pub branch_strides: usize,
}

/// How far ahead (in waypoint strides) a frame's turn is measured for
/// [`SampleConfig::turn_repeats`]: the horizon's middle waypoint, as the plans' turn
/// table does.
pub const TURN_LOOKAHEAD_STRIDES: usize = 4;

/// The largest [`SampleConfig::turn_repeats`] taken (each repeat is a copy of an index in
/// memory).
pub const MAX_TURN_REPEATS: usize = 100;

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            final_goal_prob: 0.1,
            max_goal_strides: 12,
            distance_label: DistanceLabel::Pose,
            max_distance: 20.0,
            nearby_goal_prob: 0.2,
            nearby_radius_m: 3.0,
            turn_per_stride: 0.5,
            other_scene_goal_prob: 0.1,
            goal_pose_range_m: 5.0,
            augment: Augmentation::default(),
            turn_repeats: 0,
            turn_threshold_deg: 45.0,
            branch_repeats: 0,
            branch_strides: 2,
        }
    }
}

/// The distance label of goals that the demonstration reaches.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DistanceLabel {
    /// The pose distance ([`pose_distance_strides`]), as for nearby views: one scale for
    /// every goal kind. The geodesic is the navmesh's, or the demonstration's own path
    /// length between the two frames where that is shorter or the navmesh has no answer.
    #[default]
    Pose,
    /// Strides elapsed along the demonstration (NoMaD's temporal distance).
    Temporal,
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
    /// The held-out goal protocol of every offline row in `docs/results.md` (final frame
    /// with probability 0.5, subgoals 1–20 strides ahead, today's pose label). Written out
    /// in full, apart from [`Default`], so that a change of the training defaults does not
    /// change the benchmark.
    pub fn offline_benchmark() -> Self {
        Self {
            final_goal_prob: 0.5,
            max_goal_strides: 20,
            distance_label: DistanceLabel::Pose,
            max_distance: 20.0,
            nearby_goal_prob: 0.2,
            nearby_radius_m: 3.0,
            turn_per_stride: 0.5,
            other_scene_goal_prob: 0.1,
            goal_pose_range_m: 5.0,
            augment: Augmentation::default(),
            turn_repeats: 0,
            turn_threshold_deg: 45.0,
            branch_repeats: 0,
            branch_strides: 2,
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=1.0).contains(&self.final_goal_prob) {
            return Err(Error::config(
                "samples.final_goal_prob",
                "must be in [0, 1]",
            ));
        }
        let (near, other) = (self.nearby_goal_prob, self.other_scene_goal_prob);
        if !((0.0..=1.0).contains(&near) && (0.0..=1.0).contains(&other) && near + other < 1.0) {
            return Err(Error::config(
                "samples.nearby_goal_prob / other_scene_goal_prob",
                "must be in [0, 1] and sum to less than 1 (some goals must be imitated)",
            ));
        }
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if !(positive(self.nearby_radius_m)
            && positive(self.turn_per_stride)
            && positive(self.goal_pose_range_m))
        {
            return Err(Error::config(
                "samples.nearby_radius_m / turn_per_stride / goal_pose_range_m",
                "must be positive",
            ));
        }
        for (field, repeats) in [
            ("samples.turn_repeats", self.turn_repeats),
            ("samples.branch_repeats", self.branch_repeats),
        ] {
            if repeats > MAX_TURN_REPEATS {
                return Err(Error::config(
                    field,
                    format!("at most {MAX_TURN_REPEATS}, got {repeats}"),
                ));
            }
        }
        if self.branch_repeats > 0 && self.branch_strides == 0 {
            return Err(Error::config(
                "samples.branch_strides",
                "must be >= 1 where branch_repeats is set",
            ));
        }
        if !(self.turn_threshold_deg.is_finite()
            && (0.0..=180.0).contains(&self.turn_threshold_deg))
        {
            return Err(Error::config(
                "samples.turn_threshold_deg",
                "must be an angle in [0, 180] degrees",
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

/// The training samples of a dataset: every usable frame ([`sample_indices`]), each
/// turning one ([`SampleConfig::turn_repeats`]: the net heading change from the frame to
/// [`TURN_LOOKAHEAD_STRIDES`] strides later, as the plans' turn table measures it) and
/// each one near a branch point ([`SampleConfig::branch_repeats`], [`branch_points`])
/// repeated, the two counts added, in dataset order. `stride` is the control steps between
/// waypoints. A trajectory with fewer poses than frames counts as not turning (the sampler
/// rejects it with an error).
pub fn training_indices(
    dataset: &Dataset,
    samples: &SampleConfig,
    stride: usize,
) -> Vec<SampleIndex> {
    let all = sample_indices(dataset);
    if samples.turn_repeats == 0 && samples.branch_repeats == 0 {
        return all;
    }
    let threshold = samples.turn_threshold_deg.to_radians();
    let ahead = stride * TURN_LOOKAHEAD_STRIDES;
    let mut branching = vec![false; dataset.trajectories.len()];
    if samples.branch_repeats > 0 {
        for i in branch_points(dataset).into_iter().flatten() {
            branching[i] = true;
        }
    }
    let branch_frames = samples.branch_strides.saturating_mul(stride);
    let mut out = Vec::with_capacity(all.len());
    for index in all {
        let poses = &dataset.trajectories[index.trajectory].poses;
        let later = poses.get(index.frame + ahead).or(poses.last());
        let turning = samples.turn_repeats > 0
            && match (poses.get(index.frame), later) {
                (Some(now), Some(later)) => wrap_angle(later.yaw - now.yaw).abs() > threshold,
                _ => false,
            };
        let branch = branching[index.trajectory] && index.frame < branch_frames;
        let copies = 1usize
            .saturating_add(if turning { samples.turn_repeats } else { 0 })
            .saturating_add(if branch { samples.branch_repeats } else { 0 });
        out.extend(std::iter::repeat_n(index, copies));
    }
    out
}

/// The trajectories that start where another of the same scene starts, as groups of
/// trajectory indices (each of two or more, ascending), in the order of their first
/// trajectory: the branch points of [`SampleConfig::branch_repeats`]. `starts[i]` is
/// trajectory `i`'s scene and first pose (`None`: an empty trajectory, never a branch).
/// Starts are the same when they round to the same 1 cm cell and the same 0.01 steps of
/// the heading's unit vector (`collect --nearby-goals-from` starts the demonstrations of
/// one state from one pose, bit for bit; two starts 2 mm apart across a cell edge are not
/// grouped).
pub fn start_groups(starts: &[Option<(usize, Pose2)>]) -> Vec<Vec<usize>> {
    // Headings by their unit vector, so that -π and π are one.
    let key = |(scene, p): (usize, Pose2)| {
        let q = |v: f32, step: f32| (v / step).round() as i64;
        let (x, y) = (q(p.x, 0.01), q(p.y, 0.01));
        (scene, x, y, q(p.yaw.cos(), 0.01), q(p.yaw.sin(), 0.01))
    };
    let mut groups: Vec<Vec<usize>> = Vec::new();
    let mut at = std::collections::HashMap::new();
    for (i, start) in starts.iter().enumerate() {
        let Some(start) = start else { continue };
        let g = *at.entry(key(*start)).or_insert_with(|| {
            groups.push(Vec::new());
            groups.len() - 1
        });
        groups[g].push(i);
    }
    groups.retain(|g| g.len() > 1);
    groups
}

/// The branch points of a dataset ([`start_groups`] of its trajectories' first poses).
pub fn branch_points(dataset: &Dataset) -> Vec<Vec<usize>> {
    let starts: Vec<Option<(usize, Pose2)>> = dataset
        .trajectories
        .iter()
        .map(|t| t.poses.first().map(|&p| (t.scene, p)))
        .collect();
    start_groups(&starts)
}

/// What the goal of a sample is, and so which losses it trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum GoalKind {
    /// The episode's final frame (imitation and distance).
    Final,
    /// A frame 1 to `max_goal_strides` strides ahead (imitation and distance).
    Ahead,
    /// A view near the observation from another traversal or from the past (distance only).
    Nearby,
    /// A frame of another scene (distance only, capped label).
    OtherScene,
}

impl GoalKind {
    /// Whether the expert's waypoints lead to this goal, so the imitation loss applies.
    pub fn imitated(self) -> bool {
        matches!(self, GoalKind::Final | GoalKind::Ahead)
    }
}

/// A drawn sample: indices and labels (the images stay in the dataset).
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// The observation.
    pub index: SampleIndex,
    /// Trajectory of the goal image (the observation's own for imitated goals).
    pub goal_trajectory: usize,
    /// Frame of the goal image in `goal_trajectory`.
    pub goal_frame: usize,
    /// What the goal is.
    pub kind: GoalKind,
    /// The robot's pose at the observation (world frame).
    pub pose: Pose2,
    /// The expert's next waypoints in metres, robot frame.
    pub waypoints: Vec<[f32; 2]>,
    /// The same, as normalized deltas (`T * dims()` values: with headings each delta is
    /// followed by `(cos ψ, sin ψ)` of the heading there).
    pub normalized: Vec<f32>,
    /// Distance label in strides, capped: the pose distance (or, with
    /// [`DistanceLabel::Temporal`], the elapsed strides for imitated goals), the cap for
    /// other scenes.
    pub distance: f32,
    /// For imitated goals, the strides elapsed along the demonstration from the observation
    /// to the goal (uncapped); `None` for the other kinds.
    pub strides_ahead: Option<f32>,
    /// Where the goal view was taken, in the observation's robot frame
    /// ([`relative_goal_pose`]); `None` for goals of other scenes.
    pub goal_pose: Option<[f32; 4]>,
}

/// The relative goal pose target: `[x / R, y / R, cos Δθ, sin Δθ]`, where `(x, y)` is the
/// goal pose's position in the frame of `at` shortened to at most `range_m` = `R` metres
/// (so the first two values lie in the unit disc) and `Δθ` the goal's heading minus
/// the robot's. `range_m` must be positive (as [`SampleConfig::validate`] checks).
pub fn relative_goal_pose(at: Pose2, goal: Pose2, range_m: f32) -> [f32; 4] {
    let local = at.to_local(goal.position());
    let length = local.length();
    let scale = if length > range_m {
        1.0 / length
    } else {
        1.0 / range_m
    };
    let turn = wrap_angle(goal.yaw - at.yaw);
    [local.x * scale, local.y * scale, turn.cos(), turn.sin()]
}

/// Geodesic distance between two points of a dataset scene (for the pose-distance label).
/// `None`: not connected. Implemented for a slice of worlds, one per `Dataset::scenes`
/// entry.
pub trait SceneGeodesic {
    /// Geodesic distance in scene `scene` from `a` to `b`, metres.
    fn geodesic(&self, scene: usize, a: Vec2, b: Vec2) -> Option<f32>;
}

impl SceneGeodesic for [World] {
    fn geodesic(&self, scene: usize, a: Vec2, b: Vec2) -> Option<f32> {
        self.get(scene)?.geodesic_distance(a, b)
    }
}

/// The pose-distance label of a goal seen from `goal` for a robot at `at`, in strides.
pub fn pose_distance_strides(
    geodesic_m: Option<f32>,
    at: Pose2,
    goal: Pose2,
    spacing_m: f32,
    config: &SampleConfig,
) -> f32 {
    match geodesic_m {
        Some(d) if d.is_finite() => {
            let turn = wrap_angle(goal.yaw - at.yaw).abs();
            (d / spacing_m + turn / config.turn_per_stride).min(config.max_distance)
        }
        _ => config.max_distance,
    }
}

/// Length of the polyline through `poses`' positions, metres.
fn path_length(poses: &[Pose2]) -> f32 {
    poses.windows(2).map(|w| w[0].distance(&w[1])).sum()
}

/// Draws the goal of `index` and computes its labels. `geodesic` answers for the scenes
/// of `dataset` (the pose-distance labels ask it: nearby views, and imitated goals under
/// [`DistanceLabel::Pose`]).
pub fn draw_sample(
    dataset: &Dataset,
    actions: &ActionSpace,
    config: &SampleConfig,
    geodesic: &(impl SceneGeodesic + ?Sized),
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
    let (waypoints, normalized) = actions.encode_future(&traj.poses, index.frame)?;
    let pose = traj.poses[index.frame];
    let mut sample = Sample {
        index,
        goal_trajectory: index.trajectory,
        goal_frame: last,
        kind: GoalKind::Final,
        pose,
        waypoints,
        normalized,
        distance: 0.0,
        strides_ahead: None,
        goal_pose: None,
    };
    let range = config.goal_pose_range_m;
    let u: f64 = rng.random();
    if u < config.other_scene_goal_prob {
        let others: Vec<usize> = (0..dataset.trajectories.len())
            .filter(|&t| dataset.trajectories[t].scene != traj.scene)
            .collect();
        if !others.is_empty() {
            let t = others[rng.random_range(0..others.len())];
            sample.goal_trajectory = t;
            sample.goal_frame = rng.random_range(0..dataset.trajectories[t].poses.len());
            sample.kind = GoalKind::OtherScene;
            sample.distance = config.max_distance;
            return Ok(sample);
        }
    } else if u < config.other_scene_goal_prob + config.nearby_goal_prob {
        let radius2 = config.nearby_radius_m * config.nearby_radius_m;
        let near: Vec<(usize, usize)> = dataset
            .trajectories
            .iter()
            .enumerate()
            .filter(|(_, other)| other.scene == traj.scene)
            .flat_map(|(t, other)| {
                // Another traversal anywhere, or this one's past (its future is imitated).
                let end = if t == index.trajectory {
                    index.frame + 1
                } else {
                    other.poses.len()
                };
                other.poses[..end]
                    .iter()
                    .enumerate()
                    .filter(move |(_, p)| {
                        (p.x - pose.x).powi(2) + (p.y - pose.y).powi(2) <= radius2
                    })
                    .map(move |(f, _)| (t, f))
            })
            .collect();
        if !near.is_empty() {
            let (t, f) = near[rng.random_range(0..near.len())];
            let goal = dataset.trajectories[t].poses[f];
            let d = geodesic.geodesic(traj.scene, pose.position(), goal.position());
            sample.goal_trajectory = t;
            sample.goal_frame = f;
            sample.kind = GoalKind::Nearby;
            sample.distance = pose_distance_strides(d, pose, goal, actions.spacing_m, config);
            sample.goal_pose = Some(relative_goal_pose(pose, goal, range));
            return Ok(sample);
        }
    }
    // Imitated goals (also the fallback when no other goal exists).
    if !rng.random_bool(config.final_goal_prob) {
        let k = rng.random_range(1..=config.max_goal_strides);
        sample.goal_frame = (index.frame + k * stride).min(last);
        sample.kind = GoalKind::Ahead;
    }
    let goal = traj.poses[sample.goal_frame];
    let elapsed = ((sample.goal_frame - index.frame) as f32) / stride as f32;
    sample.strides_ahead = Some(elapsed);
    sample.distance = match config.distance_label {
        DistanceLabel::Temporal => elapsed.min(config.max_distance),
        DistanceLabel::Pose => {
            let driven = path_length(&traj.poses[index.frame..=sample.goal_frame]);
            let navmesh = geodesic.geodesic(traj.scene, pose.position(), goal.position());
            let shortest = navmesh.map_or(driven, |d| d.min(driven));
            pose_distance_strides(Some(shortest), pose, goal, actions.spacing_m, config)
        }
    };
    sample.goal_pose = Some(relative_goal_pose(pose, goal, range));
    Ok(sample)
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
    /// The images of the samples in `range` (a shard of the batch).
    pub fn range(&self, range: std::ops::Range<usize>) -> BatchImages {
        BatchImages {
            rgb: self.rgb[range.clone()].to_vec(),
            depth: self.depth[range.clone()].to_vec(),
            goal: self.goal[range].to_vec(),
        }
    }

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
        let goal = &dataset.trajectories[s.goal_trajectory].frames[s.goal_frame];
        let mut rgb = frame.rgb.clone();
        let mut depth = frame.depth_m();
        let mut goal_rgb = goal.rgb.clone();
        if let Some(a) = augment.filter(|a| a.enabled) {
            // One draw for both halves of the 6-channel input: deployment shows the
            // observation and the goal under the same light, and an independent offset is as
            // large as a one-stride change of view.
            let (brightness, contrast) = draw_jitter(a, rng);
            apply_jitter(&mut rgb, brightness, contrast);
            apply_jitter(&mut goal_rgb, brightness, contrast);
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

/// A brightness offset (in 0–255 units) and a contrast factor drawn from `a`'s ranges.
fn draw_jitter(a: &Augmentation, rng: &mut impl Rng) -> (f32, f32) {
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
    (b, c)
}

fn apply_jitter(rgb: &mut [u8], brightness: f32, contrast: f32) {
    for v in rgb.iter_mut() {
        *v = ((*v as f32 - 128.0) * contrast + 128.0 + brightness)
            .round()
            .clamp(0.0, 255.0) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn start_groups_gather_every_trajectory_of_a_branch_point_and_nothing_else() {
        let p = |x: f32, y: f32, yaw: f32| Pose2::new(x, y, yaw);
        let starts = [
            Some((0, p(1.0, 2.0, 0.5))),
            Some((0, p(1.004, 2.0, 0.5))), // the same start within a centimetre
            Some((1, p(1.0, 2.0, 0.5))),   // another scene
            Some((0, p(1.0, 2.0, 1.5))),   // another heading
            None,                          // an empty trajectory
            Some((0, p(3.0, 2.0, std::f32::consts::PI))),
            Some((0, p(3.0, 2.0, -std::f32::consts::PI))), // the same heading, wrapped
        ];
        assert_eq!(start_groups(&starts), vec![vec![0, 1], vec![5, 6]]);
        assert!(start_groups(&[]).is_empty());
        assert!(start_groups(&starts[..1]).is_empty(), "a start of its own");
        let bad = SampleConfig {
            branch_repeats: MAX_TURN_REPEATS + 1,
            ..SampleConfig::default()
        };
        assert!(bad.validate().is_err());
        let none = SampleConfig {
            branch_repeats: 2,
            branch_strides: 0,
            ..SampleConfig::default()
        };
        assert!(none.validate().is_err());
    }
}
