//! Collecting expert demonstrations: scenes, episodes, Hybrid A* plans, rendered frames.

use std::collections::HashSet;
use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_world::{
    Camera, CameraConfig, Episode, EpisodeConfig, ExpertConfig, ExpertPlan, HybridAStar, Pose2,
    RgbdFrame, SceneFamily, Split, World, WorldConfig, WorldError, expert, generate,
};
use serde::{Deserialize, Serialize};

use super::error::DatasetError;
use super::format::{
    CREATED_BY, DEPTH_DIR, DatasetInfo, FORMAT_VERSION, INDEX_FILE, META_FILE, RGB_DIR, SCENES_DIR,
    TrajectoryMeta, encode_depth, encode_rgb, frame_file, scene_name, scene_path, to_json,
    trajectory_name, write_atomic,
};

/// What to collect. Serialized into `dataset.json` (without `threads` and `progress`).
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
    /// toward it (see [`recovery_start`]), so that the demonstrations show how to get away
    /// from a wall, a state the expert's own paths never visit. In `[0, 1]`. Default 0 (not
    /// in the paper).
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
    /// Show an indicatif progress bar on stderr. Default `false`.
    #[serde(skip)]
    pub progress: bool,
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
            progress: false,
        }
    }
}

fn config_error(source: WorldError) -> DatasetError {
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
    fn per_scene(&self) -> usize {
        self.episodes_per_scene.min(self.episodes)
    }

    /// Trajectories the collection writes at most.
    fn target(&self) -> usize {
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
    /// obstacle, see [`unstuck`]).
    pub start: Pose2,
    /// Where it ends.
    pub goal: Pose2,
}

/// Where the scenes and their episodes come from.
enum Scenes {
    /// Scene `k` is the split index `order.index(k)`; episodes are drawn.
    Drawn(SceneOrder),
    /// Scene `k` is the `k`-th group's seed, with that group's start states.
    Given(Vec<(u64, Vec<StartState>)>),
}

/// The given starts grouped by scene, scenes in order of first appearance.
fn group_by_scene(starts: &[StartState]) -> Vec<(u64, Vec<StartState>)> {
    let mut groups: Vec<(u64, Vec<StartState>)> = Vec::new();
    for s in starts {
        match groups.iter_mut().find(|(seed, _)| *seed == s.scene_seed) {
            Some((_, list)) => list.push(*s),
            None => groups.push((s.scene_seed, vec![*s])),
        }
    }
    groups
}

/// What a collection produced.
#[derive(Clone, Debug, PartialEq)]
pub struct CollectSummary {
    /// Trajectories written (always the configured `episodes`).
    pub trajectories: usize,
    /// Frames written over all trajectories.
    pub frames: usize,
    /// Scenes that contributed at least one trajectory.
    pub scenes: usize,
    /// Episode draws rejected (sampling or planning failed, or the replay collided)
    /// among the scenes and draws that produced the dataset.
    pub rejected_episodes: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
}

impl std::fmt::Display for CollectSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} trajectories, {} frames from {} scenes ({} episodes rejected) in {:.1} s \
             ({:.0} frames/s)",
            self.trajectories,
            self.frames,
            self.scenes,
            self.rejected_episodes,
            self.seconds,
            self.frames as f64 / self.seconds.max(1e-9)
        )
    }
}

/// The split index of the `k`-th scene: `(offset + k * stride) mod n`, with `offset` and
/// `stride` drawn from the collection seed and `stride` coprime with `n`, so the first
/// `n` scenes are all different and a seed always gives the same sequence.
#[derive(Clone, Copy, Debug)]
struct SceneOrder {
    n: u64,
    offset: u64,
    stride: u64,
}

impl SceneOrder {
    fn new(seed: u64, n: u64) -> Self {
        let offset = splitmix64(seed) % n;
        let mut stride = (splitmix64(seed ^ 0x5851_F42D_4C95_7F2D) % n).max(1);
        while gcd(stride, n) != 1 {
            stride = stride % (n - 1).max(1) + 1;
        }
        Self { n, offset, stride }
    }

    fn index(&self, k: usize) -> u64 {
        ((self.offset as u128 + k as u128 * self.stride as u128) % self.n as u128) as u64
    }
}

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn gcd(mut a: u64, mut b: u64) -> u64 {
    while b != 0 {
        (a, b) = (b, a % b);
    }
    a
}

/// The episode generator of one scene: ChaCha8 keyed by collection seed, family and scene
/// seed, so a scene's episodes do not depend on which other scenes were drawn.
fn scene_rng(seed: u64, family: SceneFamily, scene_seed: u64) -> ChaCha8Rng {
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    key[8..16].copy_from_slice(&scene_seed.to_le_bytes());
    let tag = family.name().as_bytes();
    let len = tag.len().min(8);
    key[16..16 + len].copy_from_slice(&tag[..len]);
    key[24..].copy_from_slice(b"episodes");
    ChaCha8Rng::from_seed(key)
}

/// The f32 control period as the decimal f64 it was written as (0.1, not 0.100000001).
fn decimal_f64(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(x as f64)
}

/// One written trajectory.
#[derive(Clone, Debug)]
struct TrajRecord {
    name: String,
    frames: usize,
    /// Rejected draws in this scene before this trajectory.
    rejected_before: usize,
}

/// What one scene produced. Deterministic given the configuration and `k`, except that
/// it may stop early once the trajectories before it are known to suffice.
#[derive(Clone, Debug)]
struct SceneOutcome {
    name: String,
    trajectories: Vec<TrajRecord>,
    rejected: usize,
}

struct Shared<'a> {
    config: &'a CollectConfig,
    out: &'a Path,
    planner: HybridAStar,
    scenes: Scenes,
    max_scenes: usize,
    next: AtomicUsize,
    abort: AtomicBool,
    written: AtomicUsize,
    outcomes: Mutex<Vec<Option<SceneOutcome>>>,
    bar: ProgressBar,
}

impl Shared<'_> {
    fn outcomes(&self) -> std::sync::MutexGuard<'_, Vec<Option<SceneOutcome>>> {
        // A panicking worker cannot leave the list half-updated; keep going.
        self.outcomes.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// How many trajectories scene `k` must still supply, once every scene before it has
    /// finished; `None` while some are running.
    fn needed_from(&self, k: usize) -> Option<usize> {
        let outcomes = self.outcomes();
        let mut before = 0;
        for o in &outcomes[..k] {
            before += o.as_ref()?.trajectories.len();
        }
        Some(self.config.target().saturating_sub(before))
    }

    /// Whether the finished prefix of scenes already holds enough trajectories.
    fn prefix_done(&self) -> bool {
        let mut total = 0;
        for o in self.outcomes().iter() {
            let Some(o) = o else { return false };
            total += o.trajectories.len();
            if total >= self.config.target() {
                return true;
            }
        }
        false
    }
}

/// Collects `config.episodes` expert trajectories into `out_dir` (created if missing, and
/// required to be empty) and writes `dataset.json` last.
///
/// Scene `k` is the split index `(a + k b) mod n` (see the format documentation), its
/// episodes come from a generator keyed by `(seed, family, scene seed)`, and the dataset is
/// the first `episodes` trajectories in (scene, episode) order; so a configuration gives
/// byte-identical files for any number of threads. Failed plans and colliding replays are
/// skipped and counted; scenes that fail to build are skipped.
pub fn collect(
    config: &CollectConfig,
    out_dir: impl AsRef<Path>,
) -> Result<CollectSummary, DatasetError> {
    let started = Instant::now();
    config.validate()?;
    let out = out_dir.as_ref();
    prepare_output(out)?;

    let planner = HybridAStar::new(config.expert.clone()).map_err(config_error)?;
    let seeds = config.split.seeds();
    let n = seeds.end - seeds.start;
    let (scenes, scenes_needed, max_scenes) = if config.starts.is_empty() {
        let needed = config.episodes.div_ceil(config.per_scene());
        // Room for scenes that fail; beyond it the settings are taken to be infeasible.
        let max = (needed.saturating_mul(2).saturating_add(8) as u64).min(n) as usize;
        (Scenes::Drawn(SceneOrder::new(config.seed, n)), needed, max)
    } else {
        let groups = group_by_scene(&config.starts);
        let count = groups.len();
        (Scenes::Given(groups), count, count)
    };
    let threads = match config.threads {
        0 => std::thread::available_parallelism().map_or(1, |t| t.get()),
        t => t,
    }
    .min(scenes_needed)
    .max(1);
    let bar = if config.progress {
        let bar = ProgressBar::new(config.target() as u64);
        if let Ok(style) = ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {pos}/{len} trajectories, eta {eta}",
        ) {
            bar.set_style(style.progress_chars("=> "));
        }
        bar
    } else {
        ProgressBar::hidden()
    };

    let shared = Shared {
        config,
        out,
        planner,
        scenes,
        max_scenes,
        next: AtomicUsize::new(0),
        abort: AtomicBool::new(false),
        written: AtomicUsize::new(0),
        outcomes: Mutex::new(vec![None; max_scenes]),
        bar,
    };
    let results: Vec<Result<(), DatasetError>> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads).map(|_| s.spawn(|| worker(&shared))).collect();
        workers
            .into_iter()
            .map(|w| {
                w.join().unwrap_or_else(|_| {
                    Err(DatasetError::Invalid {
                        path: out.to_path_buf(),
                        reason: "a collection worker panicked".into(),
                    })
                })
            })
            .collect()
    });
    shared.bar.finish_and_clear();
    for r in results {
        r?;
    }

    let outcomes = shared
        .outcomes
        .into_inner()
        .unwrap_or_else(|e| e.into_inner());
    let assembled = assemble(config, &outcomes);
    remove_unused(out, &outcomes, &assembled)?;
    // Drawn episodes must all be there; given starts may fail one by one (counted as
    // rejected), but not all of them.
    let wanted = if config.starts.is_empty() {
        config.episodes
    } else {
        1
    };
    if assembled.trajectories.len() < wanted {
        return Err(DatasetError::NotEnoughTrajectories {
            wanted,
            got: assembled.trajectories.len(),
            scenes: outcomes.iter().flatten().count(),
        });
    }
    let info = DatasetInfo {
        format_version: FORMAT_VERSION,
        created_by: CREATED_BY.into(),
        config: config.clone(),
        trajectories: assembled.trajectories.clone(),
        scenes: assembled.scenes.clone(),
        frames: assembled.frames,
    };
    let index = out.join(INDEX_FILE);
    let json = to_json(&info).map_err(|source| DatasetError::Json {
        path: index.clone(),
        source,
    })?;
    write_atomic(&index, json.as_bytes())?;
    Ok(CollectSummary {
        trajectories: assembled.trajectories.len(),
        frames: assembled.frames,
        scenes: assembled.scenes.len(),
        rejected_episodes: assembled.rejected,
        seconds: started.elapsed().as_secs_f64(),
    })
}

fn prepare_output(out: &Path) -> Result<(), DatasetError> {
    match std::fs::read_dir(out) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                return Err(DatasetError::OutputNotEmpty {
                    path: out.to_path_buf(),
                });
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(DatasetError::io(out, e)),
    }
    let scenes = out.join(SCENES_DIR);
    std::fs::create_dir_all(&scenes).map_err(|e| DatasetError::io(&scenes, e))
}

fn worker(shared: &Shared<'_>) -> Result<(), DatasetError> {
    loop {
        if shared.abort.load(Ordering::Relaxed) {
            return Ok(());
        }
        let k = shared.next.fetch_add(1, Ordering::Relaxed);
        if k >= shared.max_scenes || shared.prefix_done() {
            return Ok(());
        }
        match run_scene(shared, k) {
            Ok(outcome) => shared.outcomes()[k] = Some(outcome),
            Err(e) => {
                shared.abort.store(true, Ordering::Relaxed);
                return Err(e);
            }
        }
    }
}

/// A demonstration that planned and replayed without collision.
struct Demo {
    episode: Episode,
    plan: ExpertPlan,
    poses: Vec<Pose2>,
}

/// One episode draw; `None` when sampling or planning failed or the replay collided.
fn demonstrate(
    world: &World,
    planner: &HybridAStar,
    config: &CollectConfig,
    rng: &mut ChaCha8Rng,
) -> Option<Demo> {
    let mut episode = world.sample_episode(&config.episode, rng).ok()?;
    // Only draw when asked, so that the default keeps the datasets it always gave. A start
    // that cannot be moved (no room, or cut off from the goal) stays where it was.
    if config.recovery_starts > 0.0 && rng.random::<f32>() < config.recovery_starts {
        let goal = episode.goal.position();
        if let Some(start) = recovery_start(world, episode.start, rng)
            && let Some(geodesic) = world.geodesic_distance(start.position(), goal)
        {
            episode.start = start;
            episode.geodesic_distance = geodesic;
            episode.euclidean_distance = start.position().distance(goal);
        }
    }
    plan_and_replay(world, planner, episode)
}

/// The expert's plan for `episode` and its replay; `None` when planning fails or the
/// replay collides.
fn plan_and_replay(world: &World, planner: &HybridAStar, episode: Episode) -> Option<Demo> {
    let plan = planner.plan(world, episode.start, episode.goal).ok()?;
    let (poses, collisions) = expert::replay(world, episode.start, &plan.commands).ok()?;
    (collisions == 0 && poses.iter().all(Pose2::is_finite)).then_some(Demo {
        episode,
        plan,
        poses,
    })
}

/// Closest clearance beyond the robot's radius of a recovery start, and the farthest (m).
const RECOVERY_GAP: std::ops::Range<f32> = 0.01..0.25;

/// Largest angle between a recovery start's heading and the direction of the nearest
/// obstacle (radians, 75°).
const RECOVERY_HEADING: f32 = 1.309;

/// `start` moved along the distance field's gradient to `radius + gap` from the nearest
/// obstacle (`gap` uniform in 1–25 cm) and turned to face that obstacle, within 75°;
/// `None` when the moved pose does not fit.
pub fn recovery_start(world: &World, start: Pose2, rng: &mut impl Rng) -> Option<Pose2> {
    let radius = world.robot().radius;
    let p = start.position();
    let away = world.distance_field().gradient(p).try_normalize()?;
    let gap = rng.random_range(RECOVERY_GAP);
    let moved = p - away * (world.clearance(p) - radius - gap).max(0.0);
    let toward = (-away).to_angle();
    let yaw = toward + rng.random_range(-RECOVERY_HEADING..=RECOVERY_HEADING);
    let pose = Pose2::new(moved.x, moved.y, roamflow_world::wrap_angle(yaw));
    (pose.is_finite() && world.clearance(moved) >= radius + RECOVERY_GAP.start / 2.0)
        .then_some(pose)
}

fn run_scene(shared: &Shared<'_>, k: usize) -> Result<SceneOutcome, DatasetError> {
    let config = shared.config;
    let world_error = |context: String| move |source| DatasetError::World { context, source };
    let (scene_seed, given) = match &shared.scenes {
        Scenes::Drawn(order) => (
            config
                .split
                .seed(order.index(k))
                .map_err(world_error(format!("scene {k}")))?,
            None,
        ),
        Scenes::Given(groups) => (groups[k].0, Some(groups[k].1.as_slice())),
    };
    let name = scene_name(config.family, scene_seed);
    let mut outcome = SceneOutcome {
        name: name.clone(),
        trajectories: Vec::new(),
        rejected: 0,
    };
    // A scene the generator or the world rejects is skipped, not fatal.
    let Ok(scene) = generate(config.family, scene_seed) else {
        return Ok(outcome);
    };
    let scene_json = scene.to_json();
    let Ok(world) = World::new(scene, config.world) else {
        return Ok(outcome);
    };
    let camera = Camera::new(world.scene(), config.camera)
        .map_err(world_error(format!("camera for scene {name}")))?;
    let mut rng = scene_rng(config.seed, config.family, scene_seed);
    let mut given = given.map(|starts| starts.iter());
    let target = config.per_scene();
    let mut draws = 0;
    while !shared.abort.load(Ordering::Relaxed) {
        let demo = match &mut given {
            // Every given state once.
            Some(starts) => match starts.next() {
                Some(start) => demonstrate_from(&world, &shared.planner, start),
                None => break,
            },
            // Drawn episodes until the scene's share is written or its draws run out.
            None => {
                if outcome.trajectories.len() >= target
                    || draws >= target * config.attempts_per_episode
                    || shared
                        .needed_from(k)
                        .is_some_and(|needed| outcome.trajectories.len() >= needed)
                {
                    break;
                }
                draws += 1;
                demonstrate(&world, &shared.planner, config, &mut rng)
            }
        };
        match demo {
            Some(demo) => record(
                shared,
                &mut outcome,
                &scene_json,
                scene_seed,
                &camera,
                &demo,
            )?,
            None => outcome.rejected += 1,
        }
    }
    Ok(outcome)
}

/// Writes `demo` as the scene's next trajectory (and the scene file with its first).
fn record(
    shared: &Shared<'_>,
    outcome: &mut SceneOutcome,
    scene_json: &str,
    scene_seed: u64,
    camera: &Camera,
    demo: &Demo,
) -> Result<(), DatasetError> {
    if outcome.trajectories.is_empty() {
        write_atomic(
            &scene_path(shared.out, &outcome.name),
            scene_json.as_bytes(),
        )?;
    }
    let traj = trajectory_name(&outcome.name, outcome.trajectories.len());
    let frames = write_trajectory(shared, &traj, &outcome.name, scene_seed, camera, demo)?;
    outcome.trajectories.push(TrajRecord {
        name: traj,
        frames,
        rejected_before: outcome.rejected,
    });
    let written = shared.written.fetch_add(1, Ordering::Relaxed) + 1;
    shared
        .bar
        .set_position(written.min(shared.config.target()) as u64);
    Ok(())
}

/// The expert's demonstration from a given state; `None` when it cannot plan or its
/// replay collides.
fn demonstrate_from(world: &World, planner: &HybridAStar, state: &StartState) -> Option<Demo> {
    let start = unstuck(world, state.start)?;
    let goal = state.goal;
    let geodesic = world.geodesic_distance(start.position(), goal.position())?;
    let episode = Episode {
        start,
        goal,
        geodesic_distance: geodesic,
        euclidean_distance: start.position().distance(goal.position()),
    };
    plan_and_replay(world, planner, episode)
}

/// `pose`, moved straight away from the nearest obstacle to 2 cm beyond the robot's
/// radius when it is nearer (a robot pinned against a wall touches it, and the
/// planner does not start in contact); the heading is kept. `None` when it does not fit.
pub fn unstuck(world: &World, pose: Pose2) -> Option<Pose2> {
    let radius = world.robot().radius;
    let p = pose.position();
    let clearance = world.clearance(p);
    if clearance >= radius + UNSTUCK_GAP {
        return Some(pose);
    }
    let away = world.distance_field().gradient(p).try_normalize()?;
    let moved = p + away * (radius + UNSTUCK_GAP - clearance);
    (world.clearance(moved) >= radius + UNSTUCK_GAP / 2.0)
        .then(|| Pose2::new(moved.x, moved.y, pose.yaw))
}

/// How far beyond the robot's radius [`unstuck`] moves a pose (m).
const UNSTUCK_GAP: f32 = 0.02;

/// Renders and writes one trajectory folder; `meta.json` goes last. Returns the frames.
fn write_trajectory(
    shared: &Shared<'_>,
    traj: &str,
    scene: &str,
    scene_seed: u64,
    camera: &Camera,
    demo: &Demo,
) -> Result<usize, DatasetError> {
    let config = shared.config;
    let dir = shared.out.join(traj);
    for sub in [RGB_DIR, DEPTH_DIR] {
        let path = dir.join(sub);
        std::fs::create_dir_all(&path).map_err(|e| DatasetError::io(&path, e))?;
    }
    let (w, h) = (config.camera.width, config.camera.height);
    let mut frame = RgbdFrame::new(w, h, config.camera.max_depth);
    for (k, &pose) in demo.poses.iter().enumerate() {
        camera
            .render_into(pose, &mut frame)
            .map_err(|source| DatasetError::World {
                context: format!("rendering frame {k} of {traj}"),
                source,
            })?;
        let rgb_path = dir.join(RGB_DIR).join(frame_file(k));
        let bytes = encode_rgb(&rgb_path, frame.rgb(), w, h)?;
        std::fs::write(&rgb_path, bytes).map_err(|e| DatasetError::io(&rgb_path, e))?;
        let depth_path = dir.join(DEPTH_DIR).join(frame_file(k));
        let bytes = encode_depth(&depth_path, frame.depth(), w, h)?;
        std::fs::write(&depth_path, bytes).map_err(|e| DatasetError::io(&depth_path, e))?;
    }
    let dt = config.world.robot.dt;
    let dt64 = decimal_f64(dt);
    let meta = TrajectoryMeta {
        format_version: FORMAT_VERSION,
        scene: scene.into(),
        family: config.family,
        scene_seed,
        camera: config.camera,
        dt,
        start: demo.episode.start,
        goal: demo.episode.goal,
        geodesic_distance: demo.episode.geodesic_distance,
        length: demo.plan.length,
        poses: demo.poses.iter().map(|p| [p.x, p.y, p.yaw]).collect(),
        // Rounded to nanoseconds so that 3 * 0.1 is written as 0.3.
        timestamps: (0..demo.poses.len())
            .map(|k| (k as f64 * dt64 * 1e9).round() / 1e9)
            .collect(),
        commands: demo.plan.commands.iter().map(|&(v, w)| [v, w]).collect(),
        frames: demo.poses.len(),
    };
    let path = dir.join(META_FILE);
    let json = to_json(&meta).map_err(|source| DatasetError::Json {
        path: path.clone(),
        source,
    })?;
    write_atomic(&path, json.as_bytes())?;
    Ok(demo.poses.len())
}

/// The dataset: the first `episodes` trajectories in (scene, episode) order.
struct Assembled {
    trajectories: Vec<String>,
    scenes: Vec<String>,
    frames: usize,
    rejected: usize,
}

fn assemble(config: &CollectConfig, outcomes: &[Option<SceneOutcome>]) -> Assembled {
    let mut a = Assembled {
        trajectories: Vec::new(),
        scenes: Vec::new(),
        frames: 0,
        rejected: 0,
    };
    let mut remaining = config.target();
    for outcome in outcomes {
        let Some(o) = outcome else { break };
        if remaining == 0 {
            break;
        }
        let take = o.trajectories.len().min(remaining);
        // The last scene may have stopped early; count only what led to its kept
        // trajectories so that the number does not depend on timing.
        a.rejected += if take == remaining && take > 0 {
            o.trajectories[take - 1].rejected_before
        } else {
            o.rejected
        };
        remaining -= take;
        if take > 0 {
            a.scenes.push(o.name.clone());
        }
        for t in &o.trajectories[..take] {
            a.trajectories.push(t.name.clone());
            a.frames += t.frames;
        }
    }
    a
}

/// Deletes trajectory folders and scene files written beyond the dataset.
fn remove_unused(
    out: &Path,
    outcomes: &[Option<SceneOutcome>],
    kept: &Assembled,
) -> Result<(), DatasetError> {
    let trajectories: HashSet<&str> = kept.trajectories.iter().map(String::as_str).collect();
    let scenes: HashSet<&str> = kept.scenes.iter().map(String::as_str).collect();
    for o in outcomes.iter().flatten() {
        for t in &o.trajectories {
            if !trajectories.contains(t.name.as_str()) {
                let dir = out.join(&t.name);
                std::fs::remove_dir_all(&dir).map_err(|e| DatasetError::io(&dir, e))?;
            }
        }
        if !o.trajectories.is_empty() && !scenes.contains(o.name.as_str()) {
            let path = scene_path(out, &o.name);
            std::fs::remove_file(&path).map_err(|e| DatasetError::io(&path, e))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_order_visits_distinct_indices() {
        for (seed, n) in [(0, 1000), (7, 1000), (3, 1_000_000), (11, 1)] {
            let order = SceneOrder::new(seed, n);
            let count = (n as usize).min(1000);
            let seen: HashSet<u64> = (0..count).map(|k| order.index(k)).collect();
            assert_eq!(seen.len(), count, "seed {seed}, n {n}");
            assert!(seen.iter().all(|&i| i < n));
        }
        // Different seeds give different sequences.
        let a = SceneOrder::new(1, 1000);
        let b = SceneOrder::new(2, 1000);
        assert_ne!(
            (0..5).map(|k| a.index(k)).collect::<Vec<_>>(),
            (0..5).map(|k| b.index(k)).collect::<Vec<_>>()
        );
    }

    #[test]
    fn assemble_takes_a_prefix_and_counts_rejections_deterministically() {
        let t = |name: &str, rejected_before| TrajRecord {
            name: name.into(),
            frames: 10,
            rejected_before,
        };
        let config = CollectConfig {
            episodes: 3,
            ..CollectConfig::default()
        };
        let outcomes = vec![
            Some(SceneOutcome {
                name: "a".into(),
                trajectories: vec![t("a0", 1), t("a1", 2)],
                rejected: 2,
            }),
            Some(SceneOutcome {
                name: "b".into(),
                trajectories: vec![],
                rejected: 10,
            }),
            Some(SceneOutcome {
                name: "c".into(),
                trajectories: vec![t("c0", 0), t("c1", 4)],
                rejected: 4,
            }),
            None,
        ];
        let a = assemble(&config, &outcomes);
        assert_eq!(a.trajectories, ["a0", "a1", "c0"]);
        assert_eq!(a.scenes, ["a", "c"]);
        assert_eq!(a.frames, 30);
        assert_eq!(a.rejected, 2 + 10);
    }

    #[test]
    fn validate_rejects_zero_counts_and_too_many_episodes() {
        assert!(CollectConfig::default().validate().is_ok());
        let zero = CollectConfig {
            episodes_per_scene: 0,
            ..CollectConfig::default()
        };
        assert!(
            zero.validate()
                .unwrap_err()
                .to_string()
                .contains("episodes_per_scene")
        );
        let many = CollectConfig {
            split: Split::Val,
            episodes: 5000,
            ..CollectConfig::default()
        };
        assert!(
            many.validate()
                .unwrap_err()
                .to_string()
                .contains("1000 scenes")
        );
    }
}
