//! Closed-loop image-goal navigation and its evaluation (the paper's Section IV-A).
//!
//! - [`agent`]: what drives the robot. The learned RoamFlow agent sees only what a robot
//!   has (camera frames, odometry, the goal image, the graph's images); the expert and
//!   straight-line references are privileged. The Stop decision is its own
//!   [`StopConfig`]: the paper's rule, by default with a turn in place before Stop (not in
//!   the paper; the one heuristic val showed to help), the other heuristics added since as
//!   options, each marked as not in the paper;
//! - [`benchmark`]: identical episodes for every agent (streamed scene by scene), the 10 Hz
//!   loop and the scoring; two protocols, route graphs (NoMaD's deployment, the default)
//!   and coverage graphs;
//! - [`route`]: the route graph of an episode, recorded by the expert driving it once;
//! - [`graph`]: the robot's graph ([`NavGraph`]: images and edges, no poses), the same with
//!   its recording poses ([`RecordedGraph`]), and coverage graphs;
//! - [`run`]: the `navigate` job (a [`NavigateConfig`] in, results and figures out);
//! - [`episode`]: success, SPL, CR, the summary and its 95% intervals;
//! - [`sensors`]: what an agent receives at each step, and the truth only the privileged
//!   references do.
//!
//! ```no_run
//! use burn::tensor::Device;
//! use roamflow::navigation::{
//!     Benchmark, BenchmarkConfig, LearnedAgent, LearnedConfig, PrivilegedAgent, Summary,
//! };
//! use roamflow::RoamFlowPolicy;
//!
//! let policy = RoamFlowPolicy::load("policy.rfp", &Device::flex())?;
//! let inference = policy.for_inference()?;
//! let config = BenchmarkConfig { episodes: 10, image_size: policy.config.image_size()[0], ..BenchmarkConfig::default() };
//! let bench = Benchmark::new(config)?;
//! let mut agent = LearnedAgent::new(&inference, LearnedConfig::default())?;
//! let results = bench.run(&mut [&mut agent], None, |_, _| {})?;
//! println!("{:?}", Summary::of(&agent.label(), &results[0], bench.config.success.distance_m));
//! # Ok::<(), roamflow::Error>(())
//! ```

pub mod agent;
pub mod benchmark;
pub mod episode;
mod figure;
pub mod graph;
pub mod route;
pub mod run;
pub mod sensors;

pub use agent::{
    Agent, AgentLog, Command, ExpertAgent, GoalPoseTruth, HeadLocalization,
    LOOK_AROUND_EVERY_STEPS, LOOK_DEG, LearnedAgent, LearnedConfig, OracleLocalization,
    PrivilegedAgent, ProposalRequest, Propose, Selection, ShadowAgent, StopConfig, StopRule,
    StraightAgent, Task,
};
pub use benchmark::{
    Benchmark, BenchmarkConfig, EpisodeTrace, GraphKind, PreparedEpisode, PreparedScene,
    SceneStream,
};
pub use episode::{
    DEPARTURE_M, EpisodeResult, EstimateBin, GoalEstimate, LocalizationRecord, LossBreakdown,
    OFFSET_BIN_EDGES_M, OffsetBin, PairedDifference, PlanError, PlanSummary, ROUTE_NODES_AHEAD,
    Relabel, RelabelGoal, RouteDepartures, StopReplay, SuccessCriterion, Summary,
    goal_estimate_bins, left_route, mismatched_episodes, paired_difference, plan_errors, pool_runs,
    pool_stride, read_episodes, read_visited_starts, replay_stop_rule, route_nodes_ahead, spl,
    wilson95,
};
pub use graph::{GraphConfig, NavGraph, NodeViews, RecordedGraph, build_graph};
pub use route::{
    RouteConfig, build_route_graph, goal_replaces, route_graph_frames, route_node_frames,
    route_node_poses,
};
pub use run::{CustomProposer, Method, NavigateConfig, evaluate, evaluate_with};
pub use sensors::{Sensors, Truth};
