//! The closed-loop benchmark: identical episodes for every agent, run at 10 Hz and
//! scored from the outside.
//!
//! [`Benchmark`] draws the episodes of a family's split from a seed (scenes, start and
//! goal poses, goal images and graphs), so every agent sees exactly the same ones, and
//! runs [`PrivilegedAgent`](super::PrivilegedAgent)s through them (every
//! [`Agent`](super::Agent) is one). Two protocols ([`GraphKind`]):
//!
//! - **route** (the default; NoMaD's deployment): each episode's graph is the chain of
//!   frames the expert recorded driving its route once ([`super::route`]); the goal image is
//!   that drive's terminal frame and the agent starts near (not exactly at) the recorded
//!   start ([`RouteConfig::start_offset_m`](super::RouteConfig::start_offset_m));
//! - **coverage** (the harder exploration setting): one graph per scene, recorded by tours
//!   of the whole scene ([`super::graph::build_graph`]), and goal images at random headings.
//!
//! Scenes are prepared as the run reaches them and dropped after their last episode
//! ([`Benchmark::run`]), so memory does not grow with the episode count; every agent runs
//! a scene's episodes before the next scene is built. [`Benchmark::prepare_all`] and
//! [`Benchmark::run_scenes`] do the same on scenes prepared up front (tests change them).

mod config;
mod runner;
mod scenes;
mod score;

pub use config::{BenchmarkConfig, GraphKind};
pub use runner::{Benchmark, EpisodeTrace};
pub use scenes::{PreparedEpisode, PreparedScene, SceneStream};
