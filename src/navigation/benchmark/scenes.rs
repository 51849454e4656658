//! The benchmark's scenes and episodes, drawn from its seed and built as the run reaches
//! them: the scene, its camera, the episodes' goal images and graphs, and the offset
//! starts of route graphs.

use std::sync::Arc;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_world::{Camera, CameraConfig, Pose2, Vec2, World, WorldConfig, generate, wrap_angle};

use super::config::{BenchmarkConfig, GraphKind};
use super::runner::Benchmark;
use crate::error::{Error, Result};
use crate::navigation::graph::{RecordedGraph, build_graph};
use crate::navigation::route::{RouteConfig, build_route_graph};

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
}
