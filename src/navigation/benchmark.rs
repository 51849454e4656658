//! The closed-loop benchmark: identical episodes for every agent, run at 10 Hz and
//! scored from the outside.
//!
//! [`Benchmark`] draws the episodes of a family's split from a seed (scenes, start and
//! goal poses, goal images and graphs), so every agent sees exactly the same ones, and
//! runs [`PrivilegedAgent`]s through them (every [`Agent`](super::Agent) is one). Two
//! protocols ([`GraphKind`]):
//!
//! - **route** (the default; NoMaD's deployment): each episode's graph is the chain of
//!   frames the expert recorded driving its route once ([`super::route`]); the goal image is
//!   that drive's terminal frame and the agent starts near (not exactly at) the recorded
//!   start ([`RouteConfig::start_offset_m`]);
//! - **coverage** (the harder exploration setting): one graph per scene, recorded by tours
//!   of the whole scene ([`super::graph::build_graph`]), and goal images at random headings.
//!
//! Scenes are prepared as the run reaches them and dropped after their last episode
//! ([`Benchmark::run`]), so memory does not grow with the episode count; every agent runs
//! a scene's episodes before the next scene is built. [`Benchmark::prepare_all`] and
//! [`Benchmark::run_scenes`] do the same on scenes prepared up front (tests change them).

use std::path::Path;
use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_world::{
    Camera, CameraConfig, EpisodeConfig, Pose2, SceneFamily, Split, Vec2, World, WorldConfig,
    generate, wrap_angle,
};
use serde::{Deserialize, Serialize};

use super::agent::{AgentLog, Command, PrivilegedAgent, Task};
use super::episode::{EpisodeResult, GoalEstimate, LocalizationRecord, SuccessCriterion, spl};
use super::figure::draw_episode;
use super::graph::{GraphConfig, RecordedGraph, build_graph};
use super::route::{RouteConfig, build_route_graph};
use super::sensors::{Sensors, Truth};
use crate::error::{Error, Result};

/// Which topological graph the agents get.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GraphKind {
    /// A chain recorded by the expert along the episode's own route (NoMaD's protocol).
    #[default]
    Route,
    /// One graph of the whole scene from coverage tours (the exploration setting).
    Coverage,
}

impl GraphKind {
    /// The names [`FromStr`](std::str::FromStr) takes.
    pub const NAMES: &'static [&'static str] = &["route", "coverage"];

    /// The name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Route => "route",
            Self::Coverage => "coverage",
        }
    }
}

impl std::str::FromStr for GraphKind {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "route" => Ok(Self::Route),
            "coverage" => Ok(Self::Coverage),
            other => Err(Error::config(
                "graph",
                format!("unknown graph `{other}`: expected route or coverage"),
            )),
        }
    }
}

/// Settings of the benchmark: which episodes, on which graphs, scored how.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BenchmarkConfig {
    /// Scene family.
    pub family: SceneFamily,
    /// Seed split.
    pub split: Split,
    /// Episodes in total.
    pub episodes: usize,
    /// Episodes per scene.
    pub episodes_per_scene: usize,
    /// Seed of scenes, episodes, graphs and start offsets.
    pub seed: u64,
    /// Camera image size (the policy's).
    pub image_size: usize,
    /// Step limit per episode (10 Hz). Default 500 (50 s; the expert needs at most about
    /// 250 for the 10 m episodes).
    pub max_steps: usize,
    /// The protocol. Default [`GraphKind::Route`].
    pub graph: GraphKind,
    /// Route graphs and the start offset.
    pub route: RouteConfig,
    /// Coverage graphs.
    pub coverage: GraphConfig,
    /// Episode sampler.
    pub episode: EpisodeConfig,
    /// The success test.
    pub success: SuccessCriterion,
    /// Top-down figures for the first this many episodes.
    pub figures: usize,
    /// Record the robot's pose every this many steps in [`EpisodeResult::visited`] (0:
    /// none, the default). The states a policy visits, for the expert to relabel
    /// (`collect --starts`; DAgger-style, not in the paper). On route graphs the route's
    /// node poses go beside them ([`EpisodeResult::route`]).
    pub visit_every: usize,
}

impl Default for BenchmarkConfig {
    fn default() -> Self {
        Self {
            family: SceneFamily::Apartment,
            split: Split::Test,
            episodes: 100,
            episodes_per_scene: 2,
            seed: 0,
            image_size: 64,
            max_steps: 500,
            graph: GraphKind::Route,
            route: RouteConfig::default(),
            coverage: GraphConfig::default(),
            episode: EpisodeConfig::default(),
            success: SuccessCriterion::default(),
            figures: 6,
            visit_every: 0,
        }
    }
}

impl BenchmarkConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.episodes == 0 || self.episodes_per_scene == 0 || self.image_size == 0 {
            return Err(Error::config(
                "benchmark",
                "episodes, episodes_per_scene and image_size must be >= 1",
            ));
        }
        self.route.validate()?;
        self.coverage.validate()
    }
}

/// One prepared episode.
pub struct PreparedEpisode {
    /// Index in the benchmark.
    pub index: usize,
    /// Where the agent starts (on route graphs: the recorded start moved by the offset).
    pub start: Pose2,
    /// Goal pose.
    pub goal: Pose2,
    /// Geodesic start–goal distance.
    pub geodesic_m: f32,
    /// The goal image (RGB at the goal pose; on route graphs the recording's last frame).
    pub goal_rgb: Vec<u8>,
    /// The graph the agent gets, with its recording poses (shared by a scene's episodes
    /// on coverage graphs).
    pub graph: Arc<RecordedGraph>,
}

/// A scene of the benchmark with its episodes.
pub struct PreparedScene {
    /// Scene name.
    pub name: String,
    /// Generator seed of the scene (`roamflow_world::generate(family, seed)`).
    pub seed: u64,
    /// The simulator.
    pub world: World,
    /// The camera at the policy's image size.
    pub camera: Camera,
    /// The scene's episodes, in order.
    pub episodes: Vec<PreparedEpisode>,
    /// Episodes drawn here but left out because the expert could not record their route.
    pub skipped: usize,
}

/// The benchmark: a configuration and the episodes it defines (see the [module](self)
/// docs).
pub struct Benchmark {
    /// Settings.
    pub config: BenchmarkConfig,
}

const EPISODE_SALT: u64 = 0x5EED_E915_0DE5;
const START_SALT: u64 = 0x57A2_70FF_5E75;

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// The scenes of a benchmark in order, each built when asked for.
pub struct SceneStream<'b> {
    config: &'b BenchmarkConfig,
    camera: CameraConfig,
    k: u64,
    drawn: usize,
    scenes_passed_over: usize,
}

impl SceneStream<'_> {
    /// Scenes passed over so far because their coverage graph could not be recorded.
    pub fn scenes_passed_over(&self) -> usize {
        self.scenes_passed_over
    }
}

impl Iterator for SceneStream<'_> {
    type Item = Result<PreparedScene>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_scene().transpose()
    }
}

impl SceneStream<'_> {
    fn next_scene(&mut self) -> Result<Option<PreparedScene>> {
        let config = self.config;
        while self.drawn < config.episodes {
            if self.k > 4 * config.episodes as u64 + 16 {
                return Err(Error::config(
                    "benchmark",
                    format!("only {} episodes could be drawn", self.drawn),
                ));
            }
            let seed = config
                .split
                .seed((config.seed.wrapping_mul(7919) + self.k) % 1000)?;
            self.k += 1;
            let Ok(scene) = generate(config.family, seed) else {
                continue;
            };
            let name = scene.name.clone();
            let Ok(world) = World::new(scene, WorldConfig::default()) else {
                continue;
            };
            let camera = Camera::new(world.scene(), self.camera)?;
            // A scene whose coverage graph cannot be recorded (no tour found a route) is
            // passed over like one that does not generate: the settings were checked up
            // front, so this is the scene's doing.
            let coverage = match config.graph {
                GraphKind::Coverage => {
                    let Ok(graph) = build_graph(
                        &world,
                        &camera,
                        &config.coverage,
                        &mut stream(config.seed, seed),
                    ) else {
                        self.scenes_passed_over += 1;
                        continue;
                    };
                    Some(Arc::new(graph))
                }
                GraphKind::Route => None,
            };
            let prepared = self.prepare_scene(name, seed, world, camera, coverage)?;
            if prepared.episodes.is_empty() && prepared.skipped == 0 {
                continue;
            }
            return Ok(Some(prepared));
        }
        Ok(None)
    }

    fn prepare_scene(
        &mut self,
        name: String,
        seed: u64,
        world: World,
        camera: Camera,
        coverage: Option<Arc<RecordedGraph>>,
    ) -> Result<PreparedScene> {
        let config = self.config;
        // Episodes stay on the navmesh piece the coverage graph is recorded on (its first
        // draw from the graph's stream), on both protocols, so that they share episodes.
        let navmesh = world.navmesh();
        let piece = navmesh
            .sample_point(&mut stream(config.seed, seed))
            .and_then(|p| navmesh.piece_of(p));
        let mut rng = stream(config.seed ^ EPISODE_SALT, seed);
        let mut episodes = Vec::new();
        let mut skipped = 0;
        let mut attempts = 0;
        while episodes.len() + skipped < config.episodes_per_scene
            && self.drawn < config.episodes
            && attempts < 20
        {
            attempts += 1;
            let Ok(e) = world.sample_episode(&config.episode, &mut rng) else {
                continue;
            };
            if navmesh.piece_of(e.start.position()) != piece
                || navmesh.piece_of(e.goal.position()) != piece
            {
                continue;
            }
            let index = self.drawn;
            self.drawn += 1;
            let goal_rgb = camera.render(e.goal)?.rgb().to_vec();
            let (start, graph) = match &coverage {
                Some(graph) => (e.start, Arc::clone(graph)),
                None => {
                    let Ok(graph) =
                        build_route_graph(&world, &camera, e.start, e.goal, &config.route)
                    else {
                        skipped += 1;
                        continue;
                    };
                    let start = offset_start(
                        &world,
                        e.start,
                        &config.route,
                        &mut stream(config.seed ^ START_SALT, index as u64),
                    );
                    (start, Arc::new(graph))
                }
            };
            let geodesic_m = if start == e.start {
                e.geodesic_distance
            } else {
                world
                    .geodesic_distance(start.position(), e.goal.position())
                    .unwrap_or(e.geodesic_distance)
            };
            episodes.push(PreparedEpisode {
                index,
                start,
                goal: e.goal,
                geodesic_m,
                goal_rgb,
                graph,
            });
        }
        Ok(PreparedScene {
            name,
            seed,
            world,
            camera,
            episodes,
            skipped,
        })
    }
}

/// `start` moved by up to the route's offset in position and heading, to a place where the
/// robot fits (2 cm of clearance to spare) and on the same navmesh piece; `start` itself
/// if 50 draws find none.
fn offset_start(world: &World, start: Pose2, route: &RouteConfig, rng: &mut impl Rng) -> Pose2 {
    if route.start_offset_m == 0.0 && route.start_offset_deg == 0.0 {
        return start;
    }
    let navmesh = world.navmesh();
    let piece = navmesh.piece_of(start.position());
    let radius = world.robot().radius;
    for _ in 0..50 {
        let r = route.start_offset_m * rng.random::<f32>().sqrt();
        let a = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let dyaw = route.start_offset_deg.to_radians() * rng.random_range(-1.0f32..=1.0);
        let p = start.position() + Vec2::new(a.cos(), a.sin()) * r;
        if world.clearance(p) >= radius + 0.02 && navmesh.piece_of(p) == piece {
            return Pose2::new(p.x, p.y, wrap_angle(start.yaw + dyaw));
        }
    }
    start
}

impl Benchmark {
    /// A benchmark of these settings (checked).
    pub fn new(config: BenchmarkConfig) -> Result<Self> {
        config.validate()?;
        Ok(Self { config })
    }

    /// The scenes in order, each built when the iterator reaches it.
    pub fn scenes(&self) -> SceneStream<'_> {
        SceneStream {
            config: &self.config,
            camera: CameraConfig {
                width: self.config.image_size,
                height: self.config.image_size,
                ..CameraConfig::default()
            },
            k: 0,
            drawn: 0,
            scenes_passed_over: 0,
        }
    }

    /// Every scene, prepared up front (memory grows with the episode count: for tests and
    /// small runs).
    pub fn prepare_all(&self) -> Result<Vec<PreparedScene>> {
        self.scenes().collect()
    }

    /// Runs every agent on every episode, streaming the scenes: each scene is built, all
    /// agents run its episodes, and it is dropped. Returns one list of results per agent,
    /// in episode order; `progress` is called after each episode with the agent's index.
    /// `figures` (if given) receives top-down pictures of the first
    /// [`BenchmarkConfig::figures`] episodes.
    pub fn run(
        &self,
        agents: &mut [&mut dyn PrivilegedAgent],
        figures: Option<&Path>,
        mut progress: impl FnMut(usize, &EpisodeResult),
    ) -> Result<Vec<Vec<EpisodeResult>>> {
        let mut out: Vec<Vec<EpisodeResult>> = agents.iter().map(|_| Vec::new()).collect();
        for scene in self.scenes() {
            let scene = scene?;
            self.run_scene(&scene, agents, figures, &mut progress, &mut out)?;
        }
        Ok(out)
    }

    /// [`Benchmark::run`] on scenes prepared up front.
    pub fn run_scenes(
        &self,
        scenes: &[PreparedScene],
        agents: &mut [&mut dyn PrivilegedAgent],
        figures: Option<&Path>,
        mut progress: impl FnMut(usize, &EpisodeResult),
    ) -> Result<Vec<Vec<EpisodeResult>>> {
        let mut out: Vec<Vec<EpisodeResult>> = agents.iter().map(|_| Vec::new()).collect();
        for scene in scenes {
            self.run_scene(scene, agents, figures, &mut progress, &mut out)?;
        }
        Ok(out)
    }

    fn run_scene(
        &self,
        scene: &PreparedScene,
        agents: &mut [&mut dyn PrivilegedAgent],
        figures: Option<&Path>,
        progress: &mut impl FnMut(usize, &EpisodeResult),
        out: &mut [Vec<EpisodeResult>],
    ) -> Result<()> {
        for (a, agent) in agents.iter_mut().enumerate() {
            for e in &scene.episodes {
                let draw = figures.filter(|_| e.index < self.config.figures);
                let r = self.run_episode(scene, e, &mut **agent, draw)?;
                progress(a, &r);
                out[a].push(r);
            }
        }
        Ok(())
    }

    /// Runs one agent on one episode and scores it.
    pub fn run_episode(
        &self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        agent: &mut dyn PrivilegedAgent,
        figures: Option<&Path>,
    ) -> Result<EpisodeResult> {
        Ok(self.run_episode_traced(scene, e, agent, figures)?.0)
    }

    /// [`run_episode`](Self::run_episode), also returning the path step by step (what
    /// Stage II computes its rewards from).
    pub fn run_episode_traced(
        &self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        agent: &mut dyn PrivilegedAgent,
        figures: Option<&Path>,
    ) -> Result<(EpisodeResult, EpisodeTrace)> {
        let c = &self.config;
        let world = &scene.world;
        let task = Task {
            goal_rgb: &e.goal_rgb,
            graph: &e.graph.graph,
            robot: *world.robot(),
            episode: e.index,
        };
        let truth = |pose: Pose2| Truth {
            world,
            graph: &e.graph,
            start: e.start,
            goal: e.goal,
            pose,
        };
        let mut trace = Trace::new(e.start);
        agent.begin_episode(&task, &truth(e.start))?;
        let mut stopped = false;
        while trace.steps < c.max_steps {
            let sensors = Sensors::new(&scene.camera, trace.pose, e.start, trace.steps);
            match agent.control(&task, &sensors, &truth(trace.pose))? {
                Command::Stop => {
                    stopped = true;
                    break;
                }
                Command::Drive { v, omega } => trace.step(world, v, omega)?,
            }
        }
        let log = agent.end_episode();
        let result = self.score(scene, e, &agent.label(), &trace, stopped, &log);
        if let Some(dir) = figures {
            std::fs::create_dir_all(dir).map_err(|err| Error::io(dir, err))?;
            let path = dir.join(format!("episode_{:03}_{}.png", e.index, result.method));
            draw_episode(scene, e, &trace.poses, &log, &path)?;
        }
        let trace = EpisodeTrace {
            poses: trace.poses,
            contacts: trace.contacts,
            stopped,
        };
        Ok((result, trace))
    }

    fn score(
        &self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        method: &str,
        trace: &Trace,
        stopped: bool,
        log: &AgentLog,
    ) -> EpisodeResult {
        let end = trace.pose;
        let success = self.config.success.is_success(stopped, end, e.goal);
        let graph = &e.graph;
        // A localization is right when it picked the node nearest the true position (along
        // the navmesh) or a node within 1 m of the robot.
        let localization_log: Vec<LocalizationRecord> = log
            .localizations
            .iter()
            .map(|&(step, node)| {
                let pose = trace.poses[step.min(trace.poses.len() - 1)];
                let correct = graph.nearest_node(&scene.world, pose.position()) == Some(node)
                    || graph
                        .poses
                        .get(node)
                        .is_some_and(|p| p.distance(&pose) <= 1.0);
                LocalizationRecord {
                    step,
                    node,
                    correct,
                    off_route_m: Some(graph.distance_to_edges(pose.position()))
                        .filter(|d| d.is_finite()),
                    heading_off_deg: Some(graph.heading_off_deg(pose)).filter(|d| d.is_finite()),
                }
            })
            .collect();
        let localizations_correct = localization_log.iter().filter(|r| r.correct).count();
        EpisodeResult {
            episode: e.index,
            scene: scene.name.clone(),
            scene_seed: scene.seed,
            method: method.to_string(),
            start: e.start,
            goal: e.goal,
            end,
            stopped,
            success,
            spl: spl(success, e.geodesic_m, trace.path_m),
            geodesic_m: e.geodesic_m,
            path_m: trace.path_m,
            final_distance_m: end.distance(&e.goal),
            closest_distance_m: trace
                .poses
                .iter()
                .map(|p| p.distance(&e.goal))
                .fold(end.distance(&e.goal), f32::min),
            final_heading_error_deg: wrap_angle(end.yaw - e.goal.yaw).abs().to_degrees(),
            steps: trace.steps,
            collisions: trace.collisions,
            inference_ms: log.inference_ms.clone(),
            localizations: log.localizations.len(),
            localizations_correct,
            localization_log,
            graph_nodes: graph.poses.len(),
            visited: match self.config.visit_every {
                0 => Vec::new(),
                n => trace.poses.iter().step_by(n).copied().collect(),
            },
            route: match (self.config.visit_every, self.config.graph) {
                (1.., GraphKind::Route) => graph.poses.clone(),
                _ => Vec::new(),
            },
            look_arounds: log.look_arounds,
            goal_estimates: log
                .goal_estimates
                .iter()
                .map(|&(step, strides)| {
                    let pose = trace.poses[step.min(trace.poses.len() - 1)];
                    GoalEstimate {
                        step,
                        strides,
                        distance_m: pose.distance(&e.goal),
                        heading_error_deg: wrap_angle(pose.yaw - e.goal.yaw).abs().to_degrees(),
                    }
                })
                .collect(),
        }
    }
}

/// An episode's path, control step by control step.
#[derive(Clone, Debug, PartialEq)]
pub struct EpisodeTrace {
    /// The pose before each step and after the last: `steps + 1` poses.
    pub poses: Vec<Pose2>,
    /// Whether the robot was in contact during each step: `steps` flags.
    pub contacts: Vec<bool>,
    /// Whether the episode ended by the agent's Stop (otherwise by the step limit).
    pub stopped: bool,
}

/// The robot's path through an episode.
struct Trace {
    pose: Pose2,
    poses: Vec<Pose2>,
    contacts: Vec<bool>,
    steps: usize,
    collisions: usize,
    path_m: f32,
}

impl Trace {
    fn new(start: Pose2) -> Self {
        Self {
            pose: start,
            poses: vec![start],
            contacts: Vec::new(),
            steps: 0,
            collisions: 0,
            path_m: 0.0,
        }
    }

    fn step(&mut self, world: &World, v: f32, omega: f32) -> Result<()> {
        let out = world.step(self.pose, v, omega)?;
        self.path_m += self.pose.position().distance(out.pose.position());
        self.collisions += usize::from(out.collided);
        self.contacts.push(out.collided);
        self.pose = out.pose;
        self.poses.push(out.pose);
        self.steps += 1;
        Ok(())
    }
}
