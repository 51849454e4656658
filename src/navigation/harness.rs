//! The closed-loop evaluation harness.
//!
//! [`Benchmark::prepare`] draws the episodes of a family's split (scenes, start and goal
//! poses, goal images and topological graphs) from a seed, so every method sees exactly
//! the same ones; [`Benchmark::run`] drives one [`Method`] through them at 10 Hz and
//! returns one [`EpisodeResult`] each.
//!
//! The learned agent never sees a ground-truth pose: it localizes the goal image on the
//! graph, localizes itself among the nodes near its last estimate with the policy's
//! temporal-distance head, takes the next node's image as the subgoal (the goal image
//! itself once the goal node is reached or, by default, once the distance head puts the
//! goal within [`HarnessConfig::approach_distance`]), calls `act`, tracks the chosen
//! trajectory with the proportional controller, and issues Stop when the distance head
//! puts the goal within [`HarnessConfig::stop_distance`] strides (tested at every decision
//! by default, see [`StopRule`]), after a turn in place to the heading where the goal
//! image matches best ([`HarnessConfig::align_before_stop`]). Once the goal's node is
//! reached, or while localized at it, it also looks around in place and stops facing the
//! goal if the best view is near enough ([`HarnessConfig::look_around_at_goal_node`],
//! [`HarnessConfig::look_around_within_hops`]): the robot often reaches the
//! goal's position facing elsewhere, where the goal image does not match. Every decision's
//! estimate is recorded with the truth beside it ([`EpisodeResult::goal_estimates`]), so
//! [`replay_stop_rule`](super::replay_stop_rule) can measure other Stop thresholds on a run
//! without Stop. Two reference rows go through the same loop and scoring: the Hybrid A*
//! expert replaying its plan, and a privileged agent that localizes by position and drives
//! straight at the subgoal node.

use std::path::Path;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_topomap::{BoxError, DistanceModel, Navigator, NavigatorConfig, TopoMap};
use roamflow_world::raster::TopDown;
use roamflow_world::tracker::{TrackerConfig, WaypointTracker};
use roamflow_world::{
    Camera, CameraConfig, EpisodeConfig, ExpertConfig, HybridAStar, Pose2, RgbdFrame, SceneFamily,
    Split, Vec2, World, WorldConfig, generate, wrap_angle,
};
use serde::{Deserialize, Serialize};

use super::episode::{EpisodeResult, GoalEstimate, SuccessCriterion, spl};
use super::graph::{GraphConfig, NavGraph, NodeViews, build_graph};
use crate::actions::{to_robot_frame, to_world_frame};
use crate::error::{Error, Result};
use crate::policy::{InferencePolicy, Observation, RoamFlowPolicy};

/// How candidates are chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The evaluator's best (the paper's method).
    Evaluator,
    /// A uniformly random candidate (the paper's ablation).
    Random,
}

impl Selection {
    /// Parses `evaluator` or `random`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "evaluator" => Ok(Self::Evaluator),
            "random" => Ok(Self::Random),
            other => Err(Error::config(
                "selection",
                format!("unknown selection `{other}`: expected evaluator or random"),
            )),
        }
    }
}

/// When the learned agent tests whether to issue Stop.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopRule {
    /// Only once the navigator has reached the goal's node and the policy is given the
    /// goal image itself: stop when the distance head puts it within
    /// [`HarnessConfig::stop_distance`].
    GoalNode,
    /// At every decision: while the subgoal is a graph node, the distance head also
    /// compares the frame with the goal image (one more encoder pass, counted in the
    /// decision's time), so a wrong goal localization or a graph gap does not rule out
    /// stopping where the goal is in view.
    #[default]
    EveryDecision,
}

impl StopRule {
    /// Parses `goal-node` or `every-decision`.
    pub fn parse(s: &str) -> Result<Self> {
        match s {
            "goal-node" => Ok(Self::GoalNode),
            "every-decision" => Ok(Self::EveryDecision),
            other => Err(Error::config(
                "stop rule",
                format!("unknown stop rule `{other}`: expected goal-node or every-decision"),
            )),
        }
    }
}

/// An agent the harness can drive.
pub enum Method<'a> {
    /// The learned policy.
    Policy {
        /// The policy, on a plain device.
        policy: &'a RoamFlowPolicy,
        /// Candidates per decision.
        candidates: usize,
        /// How one is chosen.
        selection: Selection,
        /// Localize by the true position instead of the distance head (a diagnostic row:
        /// separates localization errors from control errors).
        oracle_localization: bool,
    },
    /// The Hybrid A* expert replaying its plan (privileged reference).
    Expert,
    /// Localizes by true position and drives straight at the subgoal node (privileged
    /// reference).
    Straight,
}

impl Method<'_> {
    /// The name used in the results.
    pub fn name(&self) -> String {
        match self {
            Method::Policy {
                selection,
                oracle_localization,
                ..
            } => {
                let base = match selection {
                    Selection::Evaluator => "roamflow_il",
                    Selection::Random => "roamflow_il_random_selection",
                };
                if *oracle_localization {
                    format!("{base}_oracle_localization")
                } else {
                    base.into()
                }
            }
            Method::Expert => "expert".into(),
            Method::Straight => "straight".into(),
        }
    }
}

/// Settings of an evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HarnessConfig {
    /// Scene family.
    pub family: SceneFamily,
    /// Seed split.
    pub split: Split,
    /// Episodes in total.
    pub episodes: usize,
    /// Episodes per scene.
    pub episodes_per_scene: usize,
    /// Seed of scenes, episodes, graphs and the agents' noise.
    pub seed: u64,
    /// Camera image size (the policy's).
    pub image_size: usize,
    /// Step limit per episode (10 Hz). Default 500 (50 s; the expert needs at most about
    /// 250 for the 10 m episodes).
    pub max_steps: usize,
    /// Decide (localize and act) every this many steps. Default 5 (2 Hz, one waypoint).
    pub replan_every: usize,
    /// Localize on the graph every this many steps (a multiple of `replan_every`).
    /// Default 10 (1 Hz).
    pub localize_every: usize,
    /// Which waypoint of the chosen trajectory the controller tracks. Default 1.
    pub track_index: usize,
    /// Stop when the distance head puts the goal image within this many strides.
    /// Default 3 (chosen on the val split: at 2 the shipped policy never stopped).
    pub stop_distance: f32,
    /// Stop only once this many decisions in a row put the goal image within
    /// [`HarnessConfig::stop_distance`] (1: at the first). Default 1.
    pub stop_confirmations: usize,
    /// When the learned agent tests for Stop. Default [`StopRule::EveryDecision`] (chosen
    /// on the val split, see `docs/results.md`).
    pub stop_rule: StopRule,
    /// With [`StopRule::EveryDecision`]: when the distance head puts the goal image within
    /// this many strides, the policy is given the goal image instead of the next node's
    /// (the final approach starts where the goal is recognised, not only at the goal's
    /// node; 0: only at the goal's node). Default 5.
    pub approach_distance: f32,
    /// Before issuing Stop, the learned agent turns once in place, compares a view every
    /// [`ALIGN_LOOK_DEG`] with the goal image, and turns back to the heading the distance
    /// head likes best (the goal's heading counts for success, and the head's labels include
    /// the heading difference). Costs 64–77 steps (6–8 s) per Stop. Default true (chosen on
    /// 100 train-split episodes; on the test split it was no better, see
    /// `docs/results.md`).
    pub align_before_stop: bool,
    /// When a decision that does not stop puts the goal image within this many strides,
    /// the learned agent turns once in place, comparing a view every [`ALIGN_LOOK_DEG`]
    /// with the goal image, and stops facing the best view if that one is within
    /// [`HarnessConfig::stop_distance`] (a look around needs no further confirmation);
    /// otherwise it goes on from the best heading. At most once every
    /// [`LOOK_AROUND_EVERY_STEPS`]. The distance labels include the heading difference, so
    /// a robot that passes the goal facing elsewhere sees it as far; a look around finds
    /// it. 0 (the default): never.
    pub look_around_distance: f32,
    /// Also look around (as for [`HarnessConfig::look_around_distance`]) once the navigator
    /// has reached the goal's node (the goal node is the subgoal and the distance head puts
    /// it within the navigator's close threshold; from then on the policy heads for the goal
    /// image itself): there the robot is often at the goal's position facing elsewhere.
    /// Default true (chosen on 30 val and 30 train-split episodes, see `docs/results.md`).
    pub look_around_at_goal_node: bool,
    /// Also look around while the graph path from the node the robot is localized at to the
    /// goal's node has at most this many hops (`None`: never). Default `Some(0)`: while
    /// localized at the goal's node (chosen on 30 val and 30 train-split episodes together
    /// with [`HarnessConfig::look_around_at_goal_node`], see `docs/results.md`; 2 hops
    /// fires too often).
    pub look_around_within_hops: Option<usize>,
    /// Episode sampler.
    pub episode: EpisodeConfig,
    /// Graph recording.
    pub graph: GraphConfig,
    /// Localization and subgoal rule.
    pub navigator: NavigatorConfig,
    /// The success test.
    pub success: SuccessCriterion,
    /// Waypoint controller.
    pub tracker: TrackerConfig,
    /// Top-down figures for the first this many episodes.
    pub figures: usize,
    /// Run the policy's backbones folded ([`RoamFlowPolicy::for_inference`]; on plain
    /// Flex). Default true; false runs burn's ops (for timing comparisons).
    pub folded_backbones: bool,
    /// Record the robot's pose every this many steps in [`EpisodeResult::visited`] (0:
    /// none, the default). The states a policy visits, for the expert to relabel
    /// (`collect --starts`; DAgger-style, not in the paper).
    pub visit_every: usize,
}

impl Default for HarnessConfig {
    fn default() -> Self {
        Self {
            family: SceneFamily::Apartment,
            split: Split::Test,
            episodes: 100,
            episodes_per_scene: 2,
            seed: 0,
            image_size: 64,
            max_steps: 500,
            replan_every: 5,
            localize_every: 10,
            track_index: 1,
            stop_distance: 3.0,
            stop_confirmations: 1,
            stop_rule: StopRule::EveryDecision,
            approach_distance: 5.0,
            align_before_stop: true,
            look_around_distance: 0.0,
            look_around_at_goal_node: true,
            look_around_within_hops: Some(0),
            episode: EpisodeConfig::default(),
            graph: GraphConfig::default(),
            // NoMaD's window is 4 nodes; ours are denser (a node at every path vertex).
            navigator: NavigatorConfig {
                radius: 3,
                ..NavigatorConfig::default()
            },
            success: SuccessCriterion::default(),
            tracker: TrackerConfig::default(),
            figures: 6,
            folded_backbones: true,
            visit_every: 0,
        }
    }
}

/// One prepared episode.
pub struct PreparedEpisode {
    /// Index in the benchmark.
    pub index: usize,
    /// Index into [`Benchmark::scenes`].
    pub scene: usize,
    /// Start pose.
    pub start: Pose2,
    /// Goal pose.
    pub goal: Pose2,
    /// Geodesic start–goal distance.
    pub geodesic_m: f32,
    /// The goal image (RGB at the goal pose).
    pub goal_rgb: Vec<u8>,
}

/// A scene of the benchmark with what the agents use there.
pub struct PreparedScene {
    /// Scene name.
    pub name: String,
    /// Generator seed of the scene (`roamflow_world::generate(family, seed)`).
    pub seed: u64,
    /// The simulator.
    pub world: World,
    /// The camera at the policy's image size.
    pub camera: Camera,
    /// The topological graph.
    pub graph: NavGraph,
}

/// The episodes every method runs.
pub struct Benchmark {
    /// Settings.
    pub config: HarnessConfig,
    /// The scenes.
    pub scenes: Vec<PreparedScene>,
    /// The episodes.
    pub episodes: Vec<PreparedEpisode>,
}

const EPISODE_SALT: u64 = 0x5EED_E915_0DE5;

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl Benchmark {
    /// Draws scenes, episodes, goal images and graphs (deterministic in the seed).
    pub fn prepare(config: HarnessConfig) -> Result<Self> {
        if config.episodes == 0
            || config.episodes_per_scene == 0
            || config.replan_every == 0
            || config.localize_every == 0
            || config.stop_confirmations == 0
        {
            return Err(Error::config(
                "harness",
                "episodes, episodes_per_scene, replan_every, localize_every and \
                 stop_confirmations must be >= 1",
            ));
        }
        let camera_config = CameraConfig {
            width: config.image_size,
            height: config.image_size,
            ..CameraConfig::default()
        };
        let mut scenes = Vec::new();
        let mut episodes = Vec::new();
        let mut k = 0u64;
        while episodes.len() < config.episodes {
            if k > 4 * config.episodes as u64 + 16 {
                return Err(Error::config(
                    "harness",
                    format!("only {} episodes could be drawn", episodes.len()),
                ));
            }
            let seed = config
                .split
                .seed((config.seed.wrapping_mul(7919) + k) % 1000)?;
            k += 1;
            let Ok(scene) = generate(config.family, seed) else {
                continue;
            };
            let name = scene.name.clone();
            let Ok(world) = World::new(scene, WorldConfig::default()) else {
                continue;
            };
            let camera = Camera::new(world.scene(), camera_config)?;
            // Separate streams: the episodes do not change with the graph's settings.
            let graph = build_graph(
                &world,
                &camera,
                &config.graph,
                &mut stream(config.seed, seed),
            )?;
            let mut rng = stream(config.seed ^ EPISODE_SALT, seed);
            let scene_index = scenes.len();
            let mut added = 0;
            let mut attempts = 0;
            while added < config.episodes_per_scene
                && episodes.len() < config.episodes
                && attempts < 20
            {
                attempts += 1;
                let Ok(e) = world.sample_episode(&config.episode, &mut rng) else {
                    continue;
                };
                // The graph was recorded on one connected piece: keep episodes on it.
                let piece = world.navmesh().piece_of(graph_anchor(&graph));
                if world.navmesh().piece_of(e.start.position()) != piece
                    || world.navmesh().piece_of(e.goal.position()) != piece
                {
                    continue;
                }
                episodes.push(PreparedEpisode {
                    index: episodes.len(),
                    scene: scene_index,
                    start: e.start,
                    goal: e.goal,
                    geodesic_m: e.geodesic_distance,
                    goal_rgb: camera.render(e.goal)?.rgb().to_vec(),
                });
                added += 1;
            }
            scenes.push(PreparedScene {
                name,
                seed,
                world,
                camera,
                graph,
            });
        }
        Ok(Self {
            config,
            scenes,
            episodes,
        })
    }

    /// Runs `method` on every episode; `figures` (if given) receives top-down pictures of
    /// the first [`HarnessConfig::figures`] episodes. `progress` is called after each.
    pub fn run(
        &self,
        method: &Method<'_>,
        figures: Option<&Path>,
        mut progress: impl FnMut(&EpisodeResult),
    ) -> Result<Vec<EpisodeResult>> {
        // The policy prepared for inference once for the whole run (folding reads every
        // weight).
        let prepared = match method {
            Method::Policy { policy, .. } if self.config.folded_backbones => {
                Some(policy.for_inference()?)
            }
            Method::Policy { policy, .. } => Some(policy.unfolded()),
            _ => None,
        };
        let mut out = Vec::with_capacity(self.episodes.len());
        for e in &self.episodes {
            let draw = figures.filter(|_| e.index < self.config.figures);
            let r = self.run_episode(method, prepared.as_ref(), e, draw)?;
            progress(&r);
            out.push(r);
        }
        Ok(out)
    }

    fn run_episode(
        &self,
        method: &Method<'_>,
        prepared: Option<&InferencePolicy<'_>>,
        e: &PreparedEpisode,
        figures: Option<&Path>,
    ) -> Result<EpisodeResult> {
        let scene = &self.scenes[e.scene];
        let mut trace = Trace::new(e.start);
        match method {
            Method::Expert => self.run_expert(scene, e, &mut trace)?,
            Method::Straight => self.run_graph_agent(scene, e, &mut trace, &mut StraightDriver)?,
            Method::Policy {
                candidates,
                selection,
                oracle_localization,
                ..
            } => {
                let policy = prepared.ok_or_else(|| {
                    Error::config("method", "the policy was not prepared for the run")
                })?;
                let mut driver = PolicyDriver {
                    policy,
                    candidates: *candidates,
                    selection: *selection,
                    oracle: *oracle_localization,
                    rng: stream(self.config.seed ^ 0x5eed, e.index as u64),
                    stop_streak: 0,
                    last_look_around: None,
                };
                self.run_graph_agent(scene, e, &mut trace, &mut driver)?
            }
        }
        let end = trace.pose;
        let success = self.config.success.is_success(trace.stopped, end, e.goal);
        let result = EpisodeResult {
            episode: e.index,
            scene: scene.name.clone(),
            scene_seed: scene.seed,
            method: method.name(),
            start: e.start,
            goal: e.goal,
            end,
            stopped: trace.stopped,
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
            inference_ms: trace.inference_ms.clone(),
            localizations: trace.localizations,
            localizations_correct: trace.localizations_correct,
            visited: match self.config.visit_every {
                0 => Vec::new(),
                n => trace.poses.iter().step_by(n).copied().collect(),
            },
            look_arounds: trace.look_arounds,
            goal_estimates: trace
                .goal_estimates
                .iter()
                .map(|&(step, strides)| {
                    let pose = trace.poses[step];
                    GoalEstimate {
                        step,
                        strides,
                        distance_m: pose.distance(&e.goal),
                        heading_error_deg: wrap_angle(pose.yaw - e.goal.yaw).abs().to_degrees(),
                    }
                })
                .collect(),
        };
        if let Some(dir) = figures {
            std::fs::create_dir_all(dir).map_err(|err| Error::io(dir, err))?;
            let path = dir.join(format!("episode_{:03}_{}.png", e.index, result.method));
            draw_episode(scene, e, &trace, &path)?;
        }
        Ok(result)
    }

    fn run_expert(
        &self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        trace: &mut Trace,
    ) -> Result<()> {
        let planner = HybridAStar::new(ExpertConfig::default())?;
        let Ok(plan) = planner.plan(&scene.world, e.start, e.goal) else {
            return Ok(()); // no plan: the expert does not stop, the episode fails
        };
        for &(v, omega) in plan.commands.iter().take(self.config.max_steps) {
            trace.step(&scene.world, v, omega)?;
        }
        trace.stopped = trace.steps == plan.commands.len();
        Ok(())
    }

    fn run_graph_agent(
        &self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        trace: &mut Trace,
        driver: &mut dyn Driver,
    ) -> Result<()> {
        let c = &self.config;
        let graph = &scene.graph;
        let tracker = WaypointTracker::new(c.tracker)?;
        let robot = *scene.world.robot();
        let mut navigator = Navigator::new(c.navigator).map_err(topo)?;
        let goal_node = driver.localize_goal(&navigator, scene, e)?;
        let mut frame = scene.camera.render(trace.pose)?;
        let mut subgoal = driver.start(&mut navigator, scene, &frame, trace.pose, goal_node)?;
        let mut approaching = false;
        let mut plan: Option<(Pose2, Vec<[f32; 2]>)> = None;
        // After a look around, decide again at once instead of standing until the next
        // decision step.
        let mut decide_now = false;
        while trace.steps < c.max_steps {
            if decide_now || trace.steps.is_multiple_of(c.replan_every) {
                decide_now = false;
                frame = scene.camera.render(trace.pose)?;
                let localize = trace.steps.is_multiple_of(c.localize_every.max(1));
                if trace.steps > 0 && localize {
                    subgoal = driver.update(&mut navigator, scene, &frame, trace.pose)?;
                }
                if localize {
                    trace.localizations += 1;
                }
                let truth = graph.nearest_node(&scene.world, trace.pose.position());
                let chosen = graph.map.node(subgoal.current).and_then(|n| n.pose);
                let close =
                    chosen.is_some_and(|p| (p.x - trace.pose.x).hypot(p.y - trace.pose.y) <= 1.0);
                if localize && (truth == Some(subgoal.current) || close) {
                    trace.localizations_correct += 1;
                }
                approaching |= subgoal.reached_goal;
                let target = if approaching {
                    Target::Goal
                } else {
                    Target::Node(
                        subgoal.current,
                        subgoal.node,
                        subgoal.path.len().saturating_sub(1),
                    )
                };
                match driver.decide(scene, e, trace, &frame, target, c)? {
                    Decision::Stop => {
                        if c.align_before_stop {
                            driver.align(scene, e, trace, c)?;
                        }
                        trace.stopped = true;
                        return Ok(());
                    }
                    Decision::LookAround => {
                        trace.look_arounds += 1;
                        let best = driver.align(scene, e, trace, c)?;
                        if best.is_some_and(|d| d < c.stop_distance) {
                            trace.stopped = true;
                            return Ok(());
                        }
                        plan = None;
                        decide_now = true;
                        continue;
                    }
                    Decision::Follow(waypoints) => plan = Some((trace.pose, waypoints)),
                    Decision::Command(v, omega) => {
                        plan = None;
                        trace.step(&scene.world, v, omega)?;
                        continue;
                    }
                }
            }
            let (v, omega) = match &plan {
                Some((origin, waypoints)) => {
                    let w = waypoints[c.track_index.min(waypoints.len() - 1)];
                    let target = to_world_frame(*origin, w);
                    let local = to_robot_frame(trace.pose, Pose2::new(target[0], target[1], 0.0));
                    tracker.command(Vec2::new(local[0], local[1]), &robot)?
                }
                None => (0.0, 0.0),
            };
            trace.step(&scene.world, v, omega)?;
        }
        Ok(())
    }
}

fn graph_anchor(graph: &NavGraph) -> Vec2 {
    graph
        .map
        .nodes()
        .first()
        .and_then(|n| n.pose)
        .map_or(Vec2::ZERO, |p| Vec2::new(p.x, p.y))
}

fn topo(e: roamflow_topomap::TopoMapError) -> Error {
    Error::Input {
        what: "topological navigation",
        reason: e.to_string(),
    }
}

/// What the agent heads for.
#[derive(Clone, Copy, Debug)]
enum Target {
    /// The node `to`, coming from `from`, with the hops left from `from` to the goal's node.
    Node(usize, usize, usize),
    /// The goal image itself.
    Goal,
}

enum Decision {
    Stop,
    /// Turn once in place looking for the goal image ([`HarnessConfig::look_around_distance`]);
    /// stop facing it if it is near enough, go on otherwise.
    LookAround,
    Follow(Vec<[f32; 2]>),
    Command(f32, f32),
}

/// A decision as the figure shows it: where the robot was, its candidates (robot frame)
/// and the index of the chosen one.
type Snapshot = (Pose2, Vec<Vec<[f32; 2]>>, usize);

/// The state of a running episode, and what the figure shows.
struct Trace {
    pose: Pose2,
    poses: Vec<Pose2>,
    steps: usize,
    collisions: usize,
    path_m: f32,
    stopped: bool,
    inference_ms: Vec<f64>,
    localizations: usize,
    localizations_correct: usize,
    /// The distance head's estimate to the goal image at each decision that made one
    /// (step, strides).
    goal_estimates: Vec<(usize, f32)>,
    /// Turns in place looking for the goal ([`Decision::LookAround`]).
    look_arounds: usize,
    /// Candidates and the chosen one at some decisions, for the figure.
    snapshots: Vec<Snapshot>,
}

impl Trace {
    fn new(start: Pose2) -> Self {
        Self {
            pose: start,
            poses: vec![start],
            steps: 0,
            collisions: 0,
            path_m: 0.0,
            stopped: false,
            inference_ms: Vec::new(),
            localizations: 0,
            localizations_correct: 0,
            goal_estimates: Vec::new(),
            look_arounds: 0,
            snapshots: Vec::new(),
        }
    }

    fn step(&mut self, world: &World, v: f32, omega: f32) -> Result<()> {
        let out = world.step(self.pose, v, omega)?;
        self.path_m += self.pose.position().distance(out.pose.position());
        self.collisions += usize::from(out.collided);
        self.pose = out.pose;
        self.poses.push(out.pose);
        self.steps += 1;
        Ok(())
    }
}

/// The parts of a graph-following agent.
trait Driver {
    fn localize_goal(
        &mut self,
        nav: &Navigator,
        scene: &PreparedScene,
        e: &PreparedEpisode,
    ) -> Result<usize>;
    fn start(
        &mut self,
        nav: &mut Navigator,
        scene: &PreparedScene,
        frame: &RgbdFrame,
        pose: Pose2,
        goal_node: usize,
    ) -> Result<roamflow_topomap::Subgoal>;
    fn update(
        &mut self,
        nav: &mut Navigator,
        scene: &PreparedScene,
        frame: &RgbdFrame,
        pose: Pose2,
    ) -> Result<roamflow_topomap::Subgoal>;
    fn decide(
        &mut self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        trace: &mut Trace,
        frame: &RgbdFrame,
        target: Target,
        config: &HarnessConfig,
    ) -> Result<Decision>;
    /// Called before Stop when [`HarnessConfig::align_before_stop`] is set, and for a
    /// [`Decision::LookAround`]: a chance to turn in place. Returns the best estimate of the
    /// distance to the goal image seen on the way, if any. Does nothing by default.
    fn align(
        &mut self,
        _scene: &PreparedScene,
        _e: &PreparedEpisode,
        _trace: &mut Trace,
        _config: &HarnessConfig,
    ) -> Result<Option<f32>> {
        Ok(None)
    }
}

/// How often [`HarnessConfig::align_before_stop`] compares a view with the goal image
/// while turning (degrees of heading).
pub const ALIGN_LOOK_DEG: f32 = 11.5;

/// Fewest steps between two looks around ([`HarnessConfig::look_around_distance`]): 5 s,
/// so that the robot has moved on before it looks again.
pub const LOOK_AROUND_EVERY_STEPS: usize = 50;

/// The policy's distance head as the graph's distance model: a node's distance is the
/// smallest over its localization views.
struct HeadDistance<'a> {
    policy: &'a InferencePolicy<'a>,
}

/// What a distance is measured from: the current frame, or (for goal localization) the
/// node's own view against the goal image.
enum Query<'a> {
    Frame(&'a RgbdFrame),
    GoalImage(&'a [u8]),
}

impl DistanceModel<NodeViews, Query<'_>> for HeadDistance<'_> {
    fn distances(
        &mut self,
        query: &Query<'_>,
        images: &[&NodeViews],
    ) -> std::result::Result<Vec<f32>, BoxError> {
        let mut owners = Vec::new();
        let mut observations = Vec::new();
        let mut goals: Vec<&[u8]> = Vec::new();
        for (i, node) in images.iter().enumerate() {
            for &k in &node.localization_views {
                owners.push(i);
                match query {
                    Query::Frame(f) => {
                        observations.push(Observation::from(*f));
                        goals.push(&node.views[k]);
                    }
                    Query::GoalImage(g) => {
                        observations.push(Observation {
                            rgb: &node.views[k],
                            depth: &node.depths[k],
                        });
                        goals.push(g);
                    }
                }
            }
        }
        let mut best = vec![f32::INFINITY; images.len()];
        for (chunk_o, (chunk_g, chunk_i)) in observations
            .chunks(64)
            .zip(goals.chunks(64).zip(owners.chunks(64)))
        {
            let d = match query {
                Query::Frame(f) => self
                    .policy
                    .distances_to_many(&Observation::from(*f), chunk_g)?,
                Query::GoalImage(_) => self.policy.distances(chunk_o, chunk_g)?,
            };
            for (&i, v) in chunk_i.iter().zip(d) {
                best[i] = best[i].min(v);
            }
        }
        Ok(best)
    }
}

struct PolicyDriver<'a> {
    policy: &'a InferencePolicy<'a>,
    candidates: usize,
    selection: Selection,
    oracle: bool,
    rng: ChaCha8Rng,
    /// Decisions in a row so far that put the goal within the stop distance.
    stop_streak: usize,
    /// Step of the last look around.
    last_look_around: Option<usize>,
}

impl Driver for PolicyDriver<'_> {
    fn localize_goal(
        &mut self,
        nav: &Navigator,
        scene: &PreparedScene,
        e: &PreparedEpisode,
    ) -> Result<usize> {
        if self.oracle {
            return StraightDriver.localize_goal(nav, scene, e);
        }
        let mut model = HeadDistance {
            policy: self.policy,
        };
        Ok(nav
            .localize_goal(&scene.graph.map, &mut model, &Query::GoalImage(&e.goal_rgb))
            .map_err(topo)?
            .node)
    }

    fn start(
        &mut self,
        nav: &mut Navigator,
        scene: &PreparedScene,
        frame: &RgbdFrame,
        pose: Pose2,
        goal_node: usize,
    ) -> Result<roamflow_topomap::Subgoal> {
        if self.oracle {
            return StraightDriver.start(nav, scene, frame, pose, goal_node);
        }
        let mut model = HeadDistance {
            policy: self.policy,
        };
        nav.start(
            &scene.graph.map,
            &mut model,
            &Query::Frame(frame),
            goal_node,
        )
        .map_err(topo)
    }

    fn update(
        &mut self,
        nav: &mut Navigator,
        scene: &PreparedScene,
        frame: &RgbdFrame,
        pose: Pose2,
    ) -> Result<roamflow_topomap::Subgoal> {
        if self.oracle {
            return StraightDriver.update(nav, scene, frame, pose);
        }
        let mut model = HeadDistance {
            policy: self.policy,
        };
        nav.update(&scene.graph.map, &mut model, &Query::Frame(frame))
            .map_err(topo)
    }

    fn decide(
        &mut self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        trace: &mut Trace,
        frame: &RgbdFrame,
        target: Target,
        config: &HarnessConfig,
    ) -> Result<Decision> {
        let started = Instant::now();
        let observation = Observation::from(frame);
        // While heading for a node, the every-decision rule first compares the frame with
        // the goal image; a goal recognised near enough becomes the policy's target.
        let goal_estimate = match (target, config.stop_rule) {
            (Target::Node(..), StopRule::EveryDecision) => {
                Some(self.policy.distances(&[observation], &[&e.goal_rgb])?[0])
            }
            _ => None,
        };
        let near = goal_estimate.is_some_and(|d| d < config.stop_distance);
        if near && self.stop_streak + 1 >= config.stop_confirmations {
            // Stopping: no trajectory is needed.
            trace
                .inference_ms
                .push(started.elapsed().as_secs_f64() * 1e3);
            if let Some(d) = goal_estimate {
                trace.goal_estimates.push((trace.steps, d));
            }
            return Ok(Decision::Stop);
        }
        let to_goal = matches!(target, Target::Goal)
            || (config.approach_distance > 0.0
                && goal_estimate.is_some_and(|d| d < config.approach_distance));
        let image = match target {
            Target::Node(from, to, _) if !to_goal => scene
                .graph
                .subgoal_image(from, to)
                .ok_or_else(|| Error::config("graph", format!("no node {to}")))?,
            _ => e.goal_rgb.as_slice(),
        };
        let action = self
            .policy
            .act(&observation, image, self.candidates, &mut self.rng)?;
        let goal_distance = if to_goal {
            action.distance
        } else {
            goal_estimate.unwrap_or(f32::INFINITY)
        };
        trace
            .inference_ms
            .push(started.elapsed().as_secs_f64() * 1e3);
        if goal_distance.is_finite() {
            trace.goal_estimates.push((trace.steps, goal_distance));
        }
        if goal_distance < config.stop_distance {
            self.stop_streak += 1;
            if self.stop_streak >= config.stop_confirmations {
                return Ok(Decision::Stop);
            }
        } else {
            self.stop_streak = 0;
        }
        let rested = self
            .last_look_around
            .is_none_or(|s| trace.steps >= s + LOOK_AROUND_EVERY_STEPS);
        let at_goal_node = matches!(target, Target::Goal) && config.look_around_at_goal_node;
        let near_goal_node = matches!(target, Target::Node(_, _, hops)
            if config.look_around_within_hops.is_some_and(|n| hops <= n));
        if rested && (goal_distance < config.look_around_distance || at_goal_node || near_goal_node)
        {
            self.last_look_around = Some(trace.steps);
            self.stop_streak = 0;
            return Ok(Decision::LookAround);
        }
        let chosen = match self.selection {
            Selection::Evaluator => action.chosen,
            Selection::Random => self.rng.random_range(0..action.candidates.len()),
        };
        if trace.snapshots.len() < 64 && (trace.steps / config.replan_every).is_multiple_of(8) {
            trace
                .snapshots
                .push((trace.pose, action.candidates.clone(), chosen));
        }
        Ok(Decision::Follow(action.candidates[chosen].clone()))
    }

    fn align(
        &mut self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        trace: &mut Trace,
        config: &HarnessConfig,
    ) -> Result<Option<f32>> {
        let robot = *scene.world.robot();
        let turn = robot.omega_max * robot.dt;
        // A robot that cannot turn (or a NaN rate) stops as it is.
        if turn.is_nan() || turn <= 0.0 {
            return Ok(None);
        }
        let look_every = ((ALIGN_LOOK_DEG.to_radians() / turn).round() as usize).max(1);
        let steps = (std::f32::consts::TAU / turn).ceil() as usize;
        let mut best = (f32::INFINITY, trace.pose.yaw);
        for k in 0..=steps {
            if k.is_multiple_of(look_every) {
                let frame = scene.camera.render(trace.pose)?;
                let d = self
                    .policy
                    .distances(&[Observation::from(&frame)], &[&e.goal_rgb])?[0];
                if d < best.0 {
                    best = (d, trace.pose.yaw);
                }
            }
            if k == steps || trace.steps >= config.max_steps {
                break;
            }
            trace.step(&scene.world, 0.0, robot.omega_max)?;
        }
        // Back to the best heading the shorter way (at most half a turn).
        for _ in 0..=steps / 2 + 1 {
            let error = wrap_angle(best.1 - trace.pose.yaw);
            if error.abs() < 1e-3 || trace.steps >= config.max_steps {
                break;
            }
            let omega = (error / robot.dt).clamp(-robot.omega_max, robot.omega_max);
            trace.step(&scene.world, 0.0, omega)?;
        }
        Ok(best.0.is_finite().then_some(best.0))
    }
}

/// Privileged reference: localizes by true position (distance in strides of 0.25 m) and
/// steers straight at the subgoal node; at the goal it turns to the goal heading and stops.
struct StraightDriver;

const STRIDE_M: f32 = 0.25;

impl StraightDriver {
    #[allow(clippy::type_complexity)]
    fn distances<'m>(
        map: &'m TopoMap<NodeViews>,
        world: &'m World,
    ) -> impl FnMut(&Pose2, &[&NodeViews]) -> std::result::Result<Vec<f32>, BoxError> + 'm {
        move |q: &Pose2, images: &[&NodeViews]| {
            // Node payloads carry no pose: find each node's pose by identity in the map.
            Ok(images
                .iter()
                .map(|img| {
                    map.nodes()
                        .iter()
                        .find(|n| std::ptr::eq(&n.image, *img))
                        .and_then(|n| n.pose)
                        .and_then(|np| world.geodesic_distance(q.position(), Vec2::new(np.x, np.y)))
                        .map_or(f32::INFINITY, |d| d / STRIDE_M)
                })
                .collect())
        }
    }
}

impl Driver for StraightDriver {
    fn localize_goal(
        &mut self,
        _nav: &Navigator,
        scene: &PreparedScene,
        e: &PreparedEpisode,
    ) -> Result<usize> {
        scene
            .graph
            .nearest_node(&scene.world, e.goal.position())
            .ok_or_else(|| Error::config("graph", "no node is reachable from the goal"))
    }

    fn start(
        &mut self,
        nav: &mut Navigator,
        scene: &PreparedScene,
        _frame: &RgbdFrame,
        pose: Pose2,
        goal_node: usize,
    ) -> Result<roamflow_topomap::Subgoal> {
        let mut model = Self::distances(&scene.graph.map, &scene.world);
        nav.start(&scene.graph.map, &mut model, &pose, goal_node)
            .map_err(topo)
    }

    fn update(
        &mut self,
        nav: &mut Navigator,
        scene: &PreparedScene,
        _frame: &RgbdFrame,
        pose: Pose2,
    ) -> Result<roamflow_topomap::Subgoal> {
        let mut model = Self::distances(&scene.graph.map, &scene.world);
        nav.update(&scene.graph.map, &mut model, &pose)
            .map_err(topo)
    }

    fn decide(
        &mut self,
        scene: &PreparedScene,
        e: &PreparedEpisode,
        trace: &mut Trace,
        _frame: &RgbdFrame,
        target: Target,
        _config: &HarnessConfig,
    ) -> Result<Decision> {
        let goal_point = match target {
            Target::Goal => e.goal.position(),
            Target::Node(_, to, _) => scene
                .graph
                .map
                .node(to)
                .and_then(|n| n.pose)
                .map(|p| Vec2::new(p.x, p.y))
                .ok_or_else(|| Error::config("graph", format!("node {to} has no pose")))?,
        };
        let local = to_robot_frame(trace.pose, Pose2::new(goal_point.x, goal_point.y, 0.0));
        if matches!(target, Target::Goal) && trace.pose.distance(&e.goal) < 0.3 {
            let error = wrap_angle(e.goal.yaw - trace.pose.yaw);
            if error.abs() < 10f32.to_radians() {
                return Ok(Decision::Stop);
            }
            let robot = scene.world.robot();
            return Ok(Decision::Command(
                0.0,
                (error / robot.dt).clamp(-robot.omega_max, robot.omega_max),
            ));
        }
        // Straight at the point: one waypoint repeated.
        Ok(Decision::Follow(vec![local; 2]))
    }
}

const GREY: [u8; 3] = [150, 150, 150];
const BLUE: [u8; 3] = [0, 114, 178];
const ORANGE: [u8; 3] = [230, 159, 0];
const GREEN: [u8; 3] = [0, 158, 115];
const RED: [u8; 3] = [213, 94, 0];

/// The paper's Fig. 4 style: candidates in grey and the chosen one in orange at some
/// decisions, the executed path in blue, graph nodes as small dots, start green, goal red.
fn draw_episode(
    scene: &PreparedScene,
    e: &PreparedEpisode,
    trace: &Trace,
    path: &Path,
) -> Result<()> {
    let mut top = TopDown::new(scene.world.scene(), 40.0);
    top.draw_navmesh(scene.world.navmesh(), [225, 238, 225]);
    for edge in scene.graph.map.edges() {
        let (a, b) = (scene.graph.map.node(edge.a), scene.graph.map.node(edge.b));
        if let (Some(pa), Some(pb)) = (a.and_then(|n| n.pose), b.and_then(|n| n.pose)) {
            top.draw_path(
                &[Vec2::new(pa.x, pa.y), Vec2::new(pb.x, pb.y)],
                [200, 200, 230],
                1.0,
            );
        }
    }
    for (pose, candidates, chosen) in &trace.snapshots {
        for (i, c) in candidates.iter().enumerate() {
            if i != *chosen {
                let w: Vec<Vec2> = c.iter().map(|p| Vec2::new(p[0], p[1])).collect();
                top.draw_trajectory(*pose, &w, GREY);
            }
        }
        let w: Vec<Vec2> = candidates[*chosen]
            .iter()
            .map(|p| Vec2::new(p[0], p[1]))
            .collect();
        top.draw_trajectory(*pose, &w, ORANGE);
    }
    let executed: Vec<Vec2> = trace.poses.iter().map(|p| p.position()).collect();
    top.draw_path(&executed, BLUE, 2.5);
    top.draw_marker(e.start.position(), GREEN);
    top.draw_marker(e.goal.position(), RED);
    top.draw_robot(trace.pose, scene.world.robot().radius, BLUE);
    top.save_png(path)?;
    Ok(())
}
