//! The benchmark's settings ([`BenchmarkConfig`]) and its two protocols ([`GraphKind`]).

use roamflow_world::{EpisodeConfig, SceneFamily, Split};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::navigation::episode::SuccessCriterion;
use crate::navigation::graph::GraphConfig;
use crate::navigation::route::RouteConfig;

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
    /// Record the robot's pose every this many steps in
    /// [`EpisodeResult::visited`](crate::navigation::EpisodeResult::visited) (0: none, the
    /// default). The states a policy visits, for the expert to relabel (`collect --starts`;
    /// DAgger-style, not in the paper). On route graphs the route's node poses go beside
    /// them ([`EpisodeResult::route`](crate::navigation::EpisodeResult::route)).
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
