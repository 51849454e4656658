//! A one-call preview of a scene for people: the top-down map with an expert path
//! between a sampled start and goal, and the RGB and depth frames seen from the start.
//! The `render` example of the root package is a thin wrapper around [`render_preview`].

use std::fmt;
use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::camera::{Camera, CameraConfig};
use crate::error::{Result, WorldError};
use crate::expert::{ExpertConfig, HybridAStar};
use crate::navmesh::EpisodeConfig;
use crate::procgen::{SceneFamily, generate};
use crate::raster::TopDown;
use crate::scene::Scene;
use crate::world::{World, WorldConfig};

/// Where the scene of a preview comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum SceneSource {
    /// A procedurally generated scene.
    Generated {
        /// The family.
        family: SceneFamily,
        /// The generator seed.
        seed: u64,
    },
    /// A scene JSON file.
    File(PathBuf),
}

/// What to render and where.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewRequest {
    /// The scene.
    pub source: SceneSource,
    /// Seed of the episode sampler (start and goal).
    pub episode_seed: u64,
    /// Output folder, created if missing.
    pub out: PathBuf,
}

/// What a preview produced.
#[derive(Clone, Debug, PartialEq)]
pub struct PreviewSummary {
    /// Scene name.
    pub scene: String,
    /// Geodesic start-goal distance in metres.
    pub geodesic_distance: f32,
    /// Length of the expert path in metres.
    pub expert_length: f32,
    /// Number of 10 Hz expert steps.
    pub expert_steps: usize,
    /// Files written.
    pub files: Vec<PathBuf>,
}

impl fmt::Display for PreviewSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: episode geodesic {:.2} m, expert path {:.2} m in {} steps; wrote",
            self.scene, self.geodesic_distance, self.expert_length, self.expert_steps
        )?;
        for file in &self.files {
            write!(f, " {}", file.display())?;
        }
        Ok(())
    }
}

/// Loads or generates the scene, samples an episode, plans it with the expert and writes
/// `topdown.png`, `rgb.png` and `depth.png` into the output folder.
pub fn render_preview(request: &PreviewRequest) -> Result<PreviewSummary> {
    let scene = match &request.source {
        SceneSource::Generated { family, seed } => generate(*family, *seed)?,
        SceneSource::File(path) => Scene::load(path)?,
    };
    let world = World::new(scene, WorldConfig::default())?;
    let mut rng = ChaCha8Rng::seed_from_u64(request.episode_seed);
    let episode = world.sample_episode(&EpisodeConfig::default(), &mut rng)?;
    let plan =
        HybridAStar::new(ExpertConfig::default())?.plan(&world, episode.start, episode.goal)?;

    std::fs::create_dir_all(&request.out).map_err(|source| WorldError::Io {
        path: request.out.clone(),
        source,
    })?;
    let out = |name: &str| -> PathBuf { Path::new(&request.out).join(name) };

    let mut map = TopDown::new(world.scene(), 40.0);
    map.draw_navmesh(world.navmesh(), [120, 200, 255]);
    if let Some(path) = world.shortest_path(episode.start.position(), episode.goal.position()) {
        map.draw_path(&path, [150, 150, 150], 1.5);
    }
    map.draw_poses(&plan.poses, [20, 90, 230]);
    map.draw_robot(episode.start, world.robot().radius, [30, 170, 60]);
    map.draw_robot(episode.goal, world.robot().radius, [220, 40, 40]);
    map.save_png(out("topdown.png"))?;

    let camera = Camera::new(world.scene(), CameraConfig::default())?;
    let frame = camera.render(episode.start)?;
    frame.save_rgb_png(out("rgb.png"))?;
    frame.save_depth_png(out("depth.png"))?;

    Ok(PreviewSummary {
        scene: world.scene().name.clone(),
        geodesic_distance: episode.geodesic_distance,
        expert_length: plan.length,
        expert_steps: plan.commands.len(),
        files: vec![out("topdown.png"), out("rgb.png"), out("depth.png")],
    })
}
