//! Closed-loop image-goal navigation and its evaluation (the paper's Section IV-A).
//!
//! - [`graph`]: the topological graph of a scene, recorded from coverage traversals, with
//!   per-edge subgoal images;
//! - [`harness`]: prepared episodes shared by every method, the 10 Hz loop (render,
//!   localize, choose the subgoal, `act`, track, step, Stop), the reference rows (expert,
//!   straight-to-subgoal) and the per-episode figures;
//! - [`episode`]: success, SPL, CR and the summary.
//!
//! ```no_run
//! use burn::tensor::Device;
//! use roamflow::navigation::{Benchmark, HarnessConfig, Method, Selection, Summary};
//! use roamflow::RoamFlowPolicy;
//!
//! let policy = RoamFlowPolicy::load("policy.rfp", &Device::flex())?;
//! let config = HarnessConfig { episodes: 10, image_size: policy.config.image_size()[0], ..HarnessConfig::default() };
//! let bench = Benchmark::prepare(config)?;
//! let method = Method::Policy { policy: &policy, candidates: 8, selection: Selection::Evaluator, oracle_localization: false };
//! let results = bench.run(&method, None, |_| {})?;
//! println!("{:?}", Summary::of(&method.name(), &results, bench.config.success.distance_m));
//! # Ok::<(), roamflow::Error>(())
//! ```

pub mod episode;
pub mod graph;
pub mod harness;

pub use episode::{
    EpisodeResult, GoalEstimate, StopReplay, SuccessCriterion, Summary, read_episodes,
    read_visited_starts, replay_stop_rule, spl,
};
pub use graph::{GraphConfig, NavGraph, NodeViews, build_graph};
pub use harness::{
    ALIGN_LOOK_DEG, Benchmark, HarnessConfig, LOOK_AROUND_EVERY_STEPS, Method, Selection, StopRule,
};
