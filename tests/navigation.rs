//! The benchmark end to end on a few small episodes: the references reach their bars on
//! both protocols, every agent runs the same episodes, streamed or not, the learned agent's
//! Stop options do what they say, and configuration files are strict and round-trip.

mod common;

use std::sync::Arc;

use burn::tensor::Device;
use common::TempDir;
use roamflow::config_file;
use roamflow::navigation::{
    Benchmark, BenchmarkConfig, EpisodeResult, ExpertAgent, GraphKind, LOOK_AROUND_EVERY_STEPS,
    LearnedAgent, LearnedConfig, Method, NavGraph, NavigateConfig, PreparedScene, PrivilegedAgent,
    RecordedGraph, ShadowAgent, StopConfig, StopRule, StraightAgent, Summary, evaluate,
};
use roamflow::policy::InferencePolicy;
use roamflow::{PolicyConfig, RoamFlowPolicy};
use roamflow_topomap::TopoMap;
use roamflow_world::{ExpertConfig, Pose2, wrap_angle};

fn config(episodes: usize, graph: GraphKind) -> BenchmarkConfig {
    BenchmarkConfig {
        episodes,
        image_size: 32,
        seed: 3,
        figures: 1,
        max_steps: 300,
        graph,
        ..BenchmarkConfig::default()
    }
}

fn bench(episodes: usize, graph: GraphKind) -> (Benchmark, Vec<PreparedScene>) {
    let bench = Benchmark::new(config(episodes, graph)).expect("a valid configuration");
    let scenes = bench.prepare_all().expect("episodes are drawn");
    (bench, scenes)
}

fn tiny_policy() -> RoamFlowPolicy {
    PolicyConfig::tiny().init(&Device::flex()).unwrap()
}

/// The learned agent's settings with 2 candidates and this Stop.
/// The paper's Stop rule that never fires, so that an untrained policy decides (and
/// selects) at all.
fn never_stop() -> StopConfig {
    StopConfig {
        stop_distance: -1e9,
        ..StopConfig::paper()
    }
}

/// The paper's agent (the evaluator's selection) with two candidates; the default's
/// consensus selection has tests of its own.
fn two_candidates(stop: StopConfig) -> LearnedConfig {
    LearnedConfig {
        candidates: 2,
        stop,
        ..LearnedConfig::paper_selection()
    }
}

fn run(
    bench: &Benchmark,
    scenes: &[PreparedScene],
    agent: &mut dyn PrivilegedAgent,
) -> Vec<EpisodeResult> {
    bench
        .run_scenes(scenes, &mut [agent], None, |_, _| {})
        .unwrap()
        .remove(0)
}

fn straight() -> StraightAgent {
    let c = LearnedConfig::default();
    StraightAgent::new(c.navigator, c.tracker, c.localize_every).unwrap()
}

fn episodes(
    scenes: &[PreparedScene],
) -> impl Iterator<Item = &roamflow::navigation::PreparedEpisode> {
    scenes.iter().flat_map(|s| &s.episodes)
}

#[test]
fn the_references_reach_their_bars_on_both_protocols() {
    for graph in [GraphKind::Route, GraphKind::Coverage] {
        let (bench, scenes) = bench(6, graph);
        let results = run(
            &bench,
            &scenes,
            &mut ExpertAgent::new(ExpertConfig::default()),
        );
        assert_eq!(results.len(), 6);
        let s = Summary::of("expert", &results, bench.config.success.distance_m);
        assert!(s.sr >= 0.95, "{graph:?}: expert SR {}", s.sr);
        assert!(s.spl >= 0.9, "{graph:?}: expert SPL {}", s.spl);
        assert_eq!(s.cr, 0.0, "the expert's plans are collision-free");
        // SPL is geodesic over travelled: the expert's path is never shorter. A success
        // stood at the goal pose, so it counts as having reached it.
        for r in &results {
            assert!(r.path_m + 1e-3 >= r.geodesic_m, "{r:?}");
            assert!(!r.success || r.reached_pose, "{r:?}");
        }
        assert!(s.reached_pose_rate >= s.sr);
    }
    // On route graphs the straight agent follows the chain the expert recorded.
    let (bench, scenes) = bench(6, GraphKind::Route);
    let results = run(&bench, &scenes, &mut straight());
    let s = Summary::of("straight", &results, bench.config.success.distance_m);
    assert!(
        s.sr >= 0.5,
        "straight SR {} on route graphs: {results:?}",
        s.sr
    );
    assert_eq!(s.localization_accuracy, 1.0, "it localizes by the truth");
}

#[test]
fn route_graphs_are_chains_along_the_route_with_the_goal_view_last() {
    let (bench, scenes) = bench(4, GraphKind::Route);
    for scene in &scenes {
        for e in &scene.episodes {
            let g: &RecordedGraph = &e.graph;
            let n = g.poses.len();
            assert!(n >= 2, "a route of at least two nodes");
            assert_eq!(g.graph.goal_node, Some(n - 1));
            assert_eq!(g.graph.views, 1);
            // A chain: node i joined to i + 1 and nothing else.
            assert_eq!(g.graph.map.edge_count(), n - 1);
            for i in 0..n - 1 {
                assert!(g.graph.map.edge_cost(i, i + 1).is_some(), "edge {i}");
            }
            // The last node is the goal pose, heading included, and its view is the goal image.
            assert_eq!(g.poses[n - 1], e.goal);
            assert_eq!(g.graph.image(n - 1, 0).unwrap(), e.goal_rgb.as_slice());
            // In route order: each node is no farther from the goal along the navmesh than
            // the node two before it (the expert's detours are short), and consecutive nodes
            // are at most the spacing apart.
            let to_goal: Vec<f32> = g
                .poses
                .iter()
                .map(|p| {
                    scene
                        .world
                        .geodesic_distance(p.position(), e.goal.position())
                        .unwrap_or(0.0)
                })
                .collect();
            for i in 2..n {
                assert!(to_goal[i] <= to_goal[i - 2] + 0.3, "{to_goal:?}");
            }
            for w in g.poses.windows(2) {
                assert!(w[0].distance(&w[1]) <= bench.config.route.node_spacing_m + 0.06);
            }
            // The agent starts near the recorded start, not on it.
            let offset = e.start.distance(&g.poses[0]);
            assert!(offset <= bench.config.route.start_offset_m + 1e-4);
            assert!(
                wrap_angle(e.start.yaw - g.poses[0].yaw).abs()
                    <= bench.config.route.start_offset_deg.to_radians() + 1e-4
            );
        }
    }
    assert!(
        episodes(&scenes).any(|e| e.start != e.graph.poses[0]),
        "the start offset moves some starts"
    );
}

#[test]
fn learned_localization_stays_in_its_window() {
    let (bench, scenes) = bench(2, GraphKind::Route);
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    // Never stop (an untrained head may take any view for the goal's).
    let config = two_candidates(StopConfig {
        stop_distance: f32::NEG_INFINITY,
        ..StopConfig::default()
    });
    let radius = config.navigator.radius;
    let mut agent = LearnedAgent::new(&inference, config).unwrap();
    for scene in &scenes {
        for e in &scene.episodes {
            agent_begin_and_run(&bench, scene, e, &mut agent, radius);
        }
    }
}

/// Runs one episode and checks, from the log, that each localization is within `radius`
/// hops (on a chain: node ids) of the one before.
fn agent_begin_and_run(
    bench: &Benchmark,
    scene: &PreparedScene,
    e: &roamflow::navigation::PreparedEpisode,
    agent: &mut LearnedAgent<'_>,
    radius: usize,
) {
    // The benchmark keeps the agent's log in the result only as counts; run the agent
    // through the benchmark with a recording wrapper.
    struct Recording<'a, 'b> {
        inner: &'a mut LearnedAgent<'b>,
        nodes: Vec<usize>,
    }
    impl PrivilegedAgent for Recording<'_, '_> {
        fn label(&self) -> String {
            self.inner.label()
        }
        fn begin_episode(
            &mut self,
            task: &roamflow::navigation::Task<'_>,
            truth: &roamflow::navigation::Truth<'_>,
        ) -> roamflow::Result<()> {
            self.inner.begin_episode(task, truth)
        }
        fn control(
            &mut self,
            task: &roamflow::navigation::Task<'_>,
            sensors: &roamflow::navigation::Sensors<'_>,
            truth: &roamflow::navigation::Truth<'_>,
        ) -> roamflow::Result<roamflow::navigation::Command> {
            self.inner.control(task, sensors, truth)
        }
        fn end_episode(&mut self) -> roamflow::navigation::AgentLog {
            let log = self.inner.end_episode();
            self.nodes = log.localizations.iter().map(|&(_, n)| n).collect();
            log
        }
    }
    let mut recording = Recording {
        inner: agent,
        nodes: Vec::new(),
    };
    let r = bench.run_episode(scene, e, &mut recording, None).unwrap();
    assert!(r.localizations >= 2, "{r:?}");
    assert_eq!(recording.nodes.len(), r.localizations);
    for w in recording.nodes.windows(2) {
        assert!(w[0].abs_diff(w[1]) <= radius, "jumped {} -> {}", w[0], w[1]);
    }
}

#[test]
fn streamed_and_prepared_runs_give_the_same_results() {
    let bench = Benchmark::new(config(3, GraphKind::Route)).unwrap();
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    let mut learned = LearnedAgent::new(&inference, two_candidates(StopConfig::default())).unwrap();
    let mut reference = straight();
    let mut agents: [&mut dyn PrivilegedAgent; 2] = [&mut learned, &mut reference];
    let streamed = bench.run(&mut agents, None, |_, _| {}).unwrap();
    let scenes = bench.prepare_all().unwrap();
    let prepared = bench
        .run_scenes(&scenes, &mut agents, None, |_, _| {})
        .unwrap();
    assert_eq!(streamed.len(), 2);
    for (a, b) in streamed.iter().zip(&prepared) {
        assert_eq!(a.len(), 3);
        let strip = |rs: &[EpisodeResult]| {
            rs.iter()
                .map(|r| EpisodeResult {
                    inference_ms: Vec::new(),
                    ..r.clone()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(strip(a), strip(b), "identical but for the timings");
    }
}

#[test]
fn every_agent_runs_the_same_episodes() {
    let tmp = TempDir::new("nav");
    let (bench, scenes) = bench(2, GraphKind::Coverage);
    // The same seed draws the same episodes.
    let (_, again) = self::bench(2, GraphKind::Coverage);
    for (a, b) in episodes(&scenes).zip(episodes(&again)) {
        assert_eq!(
            (a.start, a.goal, &a.goal_rgb),
            (b.start, b.goal, &b.goal_rgb)
        );
    }
    // The protocols share their episodes (route starts are moved by the offset).
    let (_, route) = self::bench(2, GraphKind::Route);
    for (a, b) in episodes(&scenes).zip(episodes(&route)) {
        assert_eq!(a.goal, b.goal);
        assert!(a.start.distance(&b.start) <= 0.2 + 1e-4);
    }
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    let mut learned = LearnedAgent::new(&inference, two_candidates(StopConfig::default())).unwrap();
    let random = LearnedConfig {
        selection: roamflow::navigation::Selection::Random,
        ..two_candidates(StopConfig::default())
    };
    let mut oracle = LearnedAgent::oracle(&inference, random).unwrap();
    let mut reference = straight();
    let mut agents: [&mut dyn PrivilegedAgent; 3] = [&mut learned, &mut oracle, &mut reference];
    let all = bench
        .run_scenes(&scenes, &mut agents, Some(tmp.path()), |_, _| {})
        .unwrap();
    for (results, agent) in all.iter().zip([
        "roamflow_il",
        "roamflow_il_random_selection_oracle_localization",
        "straight",
    ]) {
        assert_eq!(results.len(), 2);
        for (r, e) in results.iter().zip(episodes(&scenes)) {
            assert_eq!(r.method, agent);
            assert_eq!((r.start, r.goal), (e.start, e.goal));
            assert!(r.steps <= 300 && r.path_m.is_finite());
            assert_eq!(
                r.success,
                r.stopped && r.final_distance_m <= 1.0 && r.final_heading_error_deg <= 30.0
            );
            assert!(r.localizations > 0);
        }
        let s = Summary::of(agent, results, bench.config.success.distance_m);
        assert!((0.0..=1.0).contains(&s.sr) && (0.0..=1.0).contains(&s.cr));
        assert!(s.sr_ci95[0] <= s.sr && s.sr <= s.sr_ci95[1]);
        assert_eq!(
            s.losses.failures,
            results.iter().filter(|r| !r.success).count()
        );
        if agent.starts_with("roamflow") {
            assert!(s.inference_ms_mean > 0.0, "act was timed");
        }
    }
    let figure = tmp.path().join("episode_000_roamflow_il.png");
    let img = image::open(&figure).expect("the figure is a PNG");
    assert!(img.width() > 100 && img.height() > 100);
}

#[test]
fn subgoal_images_face_along_the_path() {
    let (_, scenes) = bench(1, GraphKind::Coverage);
    let g: &RecordedGraph = &scenes[0].episodes[0].graph;
    let nav: &NavGraph = &g.graph;
    let n = g.poses.len();
    let mut checked = 0;
    for (a, b) in [(0, n - 1), (n / 3, 2 * n / 3), (n - 1, n / 2)] {
        let path = nav.map.shortest_path(a, b).unwrap().unwrap().nodes;
        for i in 1..path.len() {
            let k = nav.subgoal_view(&path, i, usize::MAX).unwrap();
            let (p, q) = (g.poses[path[i - 1]].position(), g.poses[path[i]].position());
            if p.distance(q) < 1e-3 {
                continue;
            }
            let way = (q.y - p.y).atan2(q.x - p.x);
            let off = wrap_angle(nav.view_yaw(k) - way).abs();
            // 8 views: the nearest is at most half a view's spacing (22.5°) away.
            assert!(
                off <= 22.6f32.to_radians(),
                "path {path:?} step {i}: {off} rad off"
            );
            checked += 1;
        }
        // The first node's view is the robot's way in, which the caller gives.
        assert_eq!(nav.subgoal_view(&path, 0, 5).unwrap(), 5);
        assert!(
            nav.subgoal_view(&path, 0, nav.views).is_err(),
            "no such view"
        );
        assert!(
            nav.subgoal_view(&path, path.len(), 0).is_err(),
            "past the path"
        );
    }
    assert!(checked > 10);
    // Two nodes without an edge have no subgoal view (it used to be view 0, facing +x).
    let far = (1..n).find(|&b| nav.map.edge_cost(0, b).is_none()).unwrap();
    assert!(nav.subgoal_view(&[0, far], 1, 0).is_err());
    // The way-in view from a point faces from it towards the node.
    let node = g.poses[0].position();
    let k = g.view_facing_from(0, node - roamflow_world::Vec2::new(1.0, 0.0));
    assert_eq!(k, 0, "from the west a node is seen facing east (+x)");
}

#[test]
fn an_empty_or_disconnected_graph_is_an_error_not_a_panic() {
    let (bench, mut scenes) = bench(1, GraphKind::Route);
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    let e = &mut scenes[0].episodes[0];
    let views = e.graph.graph.map.node(0).unwrap().image.clone();
    // No node at all.
    let empty = NavGraph {
        map: TopoMap::new(),
        edge_view: Default::default(),
        views: 1,
        goal_node: None,
    };
    // Two nodes and no edge between them, the goal on the far one.
    let mut apart = TopoMap::new();
    apart.add_node(views.clone(), None);
    let mut other = views;
    other.node = 1;
    apart.add_node(other, None);
    let disconnected = NavGraph {
        map: apart,
        edge_view: Default::default(),
        views: 1,
        goal_node: Some(1),
    };
    // Localized by the truth at the node under the robot, the goal is out of reach.
    let start = e.start;
    let far = Pose2::new(start.x + 10.0, start.y, 0.0);
    for (graph, poses, oracle) in [
        (empty, vec![], false),
        (disconnected, vec![start, far], true),
    ] {
        scenes[0].episodes[0].graph = Arc::new(RecordedGraph::new(graph, poses).unwrap());
        let config = two_candidates(StopConfig::default());
        let err = if oracle {
            let mut learned = LearnedAgent::oracle(&inference, config).unwrap();
            bench.run_scenes(&scenes, &mut [&mut learned], None, |_, _| {})
        } else {
            let mut learned = LearnedAgent::new(&inference, config).unwrap();
            bench.run_scenes(&scenes, &mut [&mut learned], None, |_, _| {})
        }
        .expect_err("an error");
        assert!(err.to_string().contains("topological"), "{err}");
        let err = bench
            .run_scenes(&scenes, &mut [&mut straight()], None, |_, _| {})
            .expect_err("an error");
        let text = err.to_string();
        assert!(
            text.contains("topological") || text.contains("graph"),
            "{text}"
        );
    }
}

#[test]
fn every_decision_stop_rule_tests_the_goal_image_from_the_first_decision() {
    let (bench, scenes) = bench(3, GraphKind::Coverage);
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    let agent = |stop: StopConfig| LearnedAgent::oracle(&inference, two_candidates(stop)).unwrap();
    // With any estimate accepted, the agent that tests the goal at every decision stops
    // at its first one; the one that waits for the goal's node (the paper's) drives off
    // first (the episodes start more than a node away from their goals).
    let every_decision = StopConfig {
        rule: StopRule::EveryDecision,
        stop_distance: f32::INFINITY,
        ..StopConfig::paper()
    };
    let every = run(&bench, &scenes, &mut agent(every_decision.clone()));
    assert!(every.iter().all(|r| r.stopped && r.steps == 0), "{every:?}");
    let goal_node = run(
        &bench,
        &scenes,
        &mut agent(StopConfig {
            stop_distance: f32::INFINITY,
            ..StopConfig::paper()
        }),
    );
    assert!(goal_node.iter().all(|r| r.steps > 0), "{goal_node:?}");
    // An approach distance that accepts any estimate gives the policy the goal image
    // instead of the nodes' from the first decision: other trajectories, no Stop.
    let never = StopConfig {
        stop_distance: 0.0,
        ..every_decision
    };
    let nodes = run(&bench, &scenes, &mut agent(never.clone()));
    let goal = run(
        &bench,
        &scenes,
        &mut agent(StopConfig {
            approach_distance: f32::INFINITY,
            ..never
        }),
    );
    assert!(nodes.iter().chain(&goal).all(|r| !r.stopped));
    let ends = |rs: &[EpisodeResult]| rs.iter().map(|r| r.end).collect::<Vec<_>>();
    assert_ne!(ends(&nodes), ends(&goal));
    assert!("every-decision".parse::<StopRule>().is_ok() && "always".parse::<StopRule>().is_err());
}

#[test]
fn stop_waits_for_confirmations_and_every_estimate_is_recorded_with_its_truth() {
    let (bench, scenes) = bench(2, GraphKind::Coverage);
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    // Any estimate is near enough: with three confirmations the agent stops at its third
    // decision, having driven two decisions' worth of steps.
    let stop = StopConfig {
        rule: StopRule::EveryDecision,
        stop_distance: f32::INFINITY,
        confirmations: 3,
        ..StopConfig::paper()
    };
    let config = two_candidates(stop);
    let every = config.replan_every;
    let results = run(
        &bench,
        &scenes,
        &mut LearnedAgent::oracle(&inference, config.clone()).unwrap(),
    );
    for r in &results {
        assert!(r.stopped && r.steps == 2 * every, "{r:?}");
        let steps: Vec<usize> = r.goal_estimates.iter().map(|g| g.step).collect();
        assert_eq!(steps, vec![0, every, 2 * every]);
        let first = r.goal_estimates[0];
        assert!(first.strides.is_finite());
        assert!((first.distance_m - r.start.distance(&r.goal)).abs() < 1e-5);
        let last = r.goal_estimates[2];
        assert!((last.distance_m - r.final_distance_m).abs() < 1e-5);
        assert!((last.heading_error_deg - r.final_heading_error_deg).abs() < 1e-3);
    }
    // They survive the JSONL line.
    let line = serde_json::to_string(&results[0]).unwrap();
    let back: EpisodeResult = serde_json::from_str(&line).unwrap();
    assert_eq!(back.goal_estimates, results[0].goal_estimates);
    // The reference agents make no estimates.
    let straight = run(&bench, &scenes, &mut straight());
    assert!(straight.iter().all(|r| r.goal_estimates.is_empty()));
    // Zero confirmations would never stop and is refused.
    let mut zero = config;
    zero.stop.confirmations = 0;
    let err = LearnedAgent::new(&inference, zero).err().expect("refused");
    assert!(err.to_string().contains("confirmations"), "{err}");
}

#[test]
fn a_look_around_turns_in_place_and_stops_only_when_the_best_view_is_near() {
    let (bench, scenes) = bench(2, GraphKind::Coverage);
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    let look = StopConfig {
        rule: StopRule::EveryDecision,
        look_around_distance: f32::INFINITY,
        // Nothing is ever near enough to stop: the agent looks around as often as it may,
        // and goes on.
        stop_distance: f32::NEG_INFINITY,
        ..StopConfig::default()
    };
    let max_steps = bench.config.max_steps;
    let results = run(
        &bench,
        &scenes,
        &mut LearnedAgent::oracle(&inference, two_candidates(look.clone())).unwrap(),
    );
    for r in &results {
        assert!(!r.stopped, "{r:?}");
        assert!(r.look_arounds >= 2, "{}", r.look_arounds);
        assert!(r.look_arounds <= max_steps / LOOK_AROUND_EVERY_STEPS + 1);
    }
    // Everything is near enough, but the decision itself waits for a second one: the
    // look around at the first decision stops, after a whole turn in place.
    let near = StopConfig {
        stop_distance: f32::INFINITY,
        confirmations: 2,
        ..look
    };
    let results = run(
        &bench,
        &scenes,
        &mut LearnedAgent::oracle(&inference, two_candidates(near)).unwrap(),
    );
    for r in &results {
        assert!(r.stopped && r.look_arounds == 1, "{r:?}");
        assert!(r.steps >= 60, "a whole turn: {} steps", r.steps);
        assert!(r.path_m < 1e-3, "in place: {} m", r.path_m);
        assert_eq!(r.goal_estimates.len(), 1, "one decision");
    }
}

#[test]
fn the_agent_looks_around_once_localized_at_the_goal_node() {
    let (bench, mut scenes) = bench(2, GraphKind::Coverage);
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    // Start at the goal's position, facing the other way: the navigator is at the goal's
    // node from the first decision. Nothing is near enough to stop.
    for s in &mut scenes {
        for e in &mut s.episodes {
            e.start = Pose2::new(e.goal.x, e.goal.y, e.goal.yaw + std::f32::consts::PI);
        }
    }
    let bench = Benchmark::new(BenchmarkConfig {
        max_steps: 120,
        ..bench.config.clone()
    })
    .unwrap();
    let heuristics = StopConfig {
        stop_distance: f32::NEG_INFINITY,
        ..StopConfig::heuristics()
    };
    assert!(heuristics.look_around_at_goal_node && heuristics.look_around_within_hops == Some(0));
    let looking = run(
        &bench,
        &scenes,
        &mut LearnedAgent::oracle(&inference, two_candidates(heuristics.clone())).unwrap(),
    );
    assert!(looking.iter().all(|r| r.look_arounds >= 1), "{looking:?}");
    let paper = StopConfig {
        stop_distance: f32::NEG_INFINITY,
        ..StopConfig::default()
    };
    let not = run(
        &bench,
        &scenes,
        &mut LearnedAgent::oracle(&inference, two_candidates(paper)).unwrap(),
    );
    assert!(
        not.iter().all(|r| r.look_arounds == 0),
        "the paper's rule never looks: {not:?}"
    );
    // From the episodes' own starts, several nodes out: a hop limit that any path meets
    // looks around from the first decision, one of none does not.
    let (far, far_scenes) = self::bench(2, GraphKind::Coverage);
    let far = Benchmark::new(BenchmarkConfig {
        max_steps: 40,
        ..far.config.clone()
    })
    .unwrap();
    let hops = |n: usize| StopConfig {
        look_around_at_goal_node: false,
        look_around_within_hops: Some(n),
        ..heuristics.clone()
    };
    let any = run(
        &far,
        &far_scenes,
        &mut LearnedAgent::oracle(&inference, two_candidates(hops(usize::MAX))).unwrap(),
    );
    assert!(any.iter().all(|r| r.look_arounds == 1), "{any:?}");
    let none = run(
        &far,
        &far_scenes,
        &mut LearnedAgent::oracle(&inference, two_candidates(hops(0))).unwrap(),
    );
    assert!(none.iter().all(|r| r.look_arounds == 0), "{none:?}");
}

#[test]
fn coverage_graphs_cover_their_scenes_and_are_connected() {
    use rand::SeedableRng;
    use roamflow_world::Vec2;
    let (_, scenes) = bench(4, GraphKind::Coverage);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(77);
    for scene in &scenes {
        let graph: &RecordedGraph = &scene.episodes[0].graph;
        let map = &graph.graph.map;
        // The robot's graph carries no pose; the recording's poses are beside it.
        assert!(map.nodes().iter().all(|n| n.pose.is_none()));
        let nodes: Vec<Vec2> = graph.poses.iter().map(|p| p.position()).collect();
        for b in 1..nodes.len() {
            assert!(
                map.shortest_path(0, b).unwrap().is_some(),
                "{}: node {b} is cut off",
                scene.name
            );
        }
        // Places of the graph's piece drawn independently of the builder: nearly all have
        // a node within 2 m along the navmesh (1.5 m in sight is the builder's aim).
        let navmesh = scene.world.navmesh();
        let piece = navmesh.piece_of(nodes[0]);
        let (mut near, mut total) = (0, 0);
        for _ in 0..200 {
            let Some(p) = navmesh.sample_point(&mut rng) else {
                continue;
            };
            if navmesh.piece_of(p) != piece {
                continue;
            }
            total += 1;
            let best = nodes
                .iter()
                .filter_map(|&q| scene.world.geodesic_distance(p, q))
                .fold(f32::INFINITY, f32::min);
            near += usize::from(best <= 2.0);
        }
        assert!(total > 50);
        let share = near as f64 / total as f64;
        assert!(
            share >= 0.97,
            "{}: {share:.3} of places covered",
            scene.name
        );
    }
}

#[test]
fn configuration_files_are_strict_and_the_written_one_reruns_the_same() {
    use roamflow::config_file::{Format, parse};
    // An unknown field, nested or not, and a wrong type are errors naming the field.
    let err = parse::<NavigateConfig>("[benchmark]\nepisods = 3\n", Format::Toml).unwrap_err();
    assert!(err.to_string().contains("benchmark.episods"), "{err}");
    let err =
        parse::<NavigateConfig>("[agent.stop]\nrule = \"always\"\n", Format::Toml).unwrap_err();
    assert!(err.to_string().contains("agent.stop.rule"), "{err}");
    let err = parse::<NavigateConfig>(r#"{"benchmark": {"episodes": "three"}}"#, Format::Json)
        .unwrap_err();
    assert!(err.to_string().contains("benchmark.episodes"), "{err}");
    let ok: NavigateConfig = parse(
        "methods = [\"expert\", \"straight\"]\n[benchmark]\ngraph = \"coverage\"\n",
        Format::Toml,
    )
    .unwrap();
    assert_eq!(ok.methods, vec![Method::Expert, Method::Straight]);
    assert_eq!(ok.benchmark.graph, GraphKind::Coverage);

    // A run writes its effective configuration; loaded back it is the same and reruns the
    // same episodes to the same results.
    let config = NavigateConfig {
        methods: vec![Method::Expert, Method::Straight],
        benchmark: BenchmarkConfig {
            figures: 0,
            ..config(2, GraphKind::Route)
        },
        ..NavigateConfig::default()
    };
    let first = TempDir::new("navigate-a");
    let summaries = evaluate(&config, first.path(), |_, _| {}).unwrap();
    assert_eq!(summaries.len(), 2);
    let written: NavigateConfig = config_file::load(&first.path().join("config.toml")).unwrap();
    assert_eq!(written, config);
    // ... and the machine it ran on, which `compare` checks.
    assert_eq!(
        roamflow::machine::MachineInfo::read(first.path()).unwrap(),
        Some(roamflow::machine::MachineInfo::current())
    );
    let second = TempDir::new("navigate-b");
    evaluate(&written, second.path(), |_, _| {}).unwrap();
    let read = |dir: &TempDir| std::fs::read_to_string(dir.path().join("episodes.jsonl")).unwrap();
    assert_eq!(read(&first), read(&second));
    assert_eq!(read(&first).lines().count(), 4);
    // The policy's methods need a checkpoint.
    let err = evaluate(
        &NavigateConfig {
            methods: vec![Method::Roamflow],
            ..config
        },
        second.path(),
        |_, _| {},
    )
    .unwrap_err();
    assert!(err.to_string().contains("checkpoint"), "{err}");
}

/// A straight agent's run with visited states every `visit_every` steps, on two episodes.
fn visited_run(
    graph: GraphKind,
    visit_every: usize,
) -> (Benchmark, Vec<roamflow::navigation::EpisodeResult>) {
    let bench = Benchmark::new(BenchmarkConfig {
        figures: 0,
        max_steps: 120,
        visit_every,
        ..config(2, graph)
    })
    .unwrap();
    let scenes = bench.prepare_all().unwrap();
    // The straight agent bumps into things now and then: states the expert never visits.
    let results = run(&bench, &scenes, &mut straight());
    (bench, results)
}

/// The expert's demonstrations from `starts` (32x32 frames) into a new folder `name`;
/// checks that every state gave a demonstration or a rejection.
fn relabel(
    split: roamflow_world::Split,
    starts: &[roamflow::dataset::StartState],
    name: &str,
) -> (TempDir, roamflow::dataset::Dataset) {
    use roamflow::dataset::{CollectConfig, Dataset, collect};
    use roamflow::progress::Silent;
    let config = CollectConfig {
        split,
        camera: roamflow_world::CameraConfig {
            width: 32,
            height: 32,
            ..roamflow_world::CameraConfig::default()
        },
        starts: starts.to_vec(),
        threads: 2,
        ..CollectConfig::default()
    };
    let dir = TempDir::new(name);
    let summary = collect(&config, dir.path(), &Silent).unwrap();
    assert_eq!(
        summary.trajectories + summary.rejected_episodes,
        starts.len()
    );
    assert!(summary.trajectories > 0, "{summary:?}");
    let dataset = Dataset::load(dir.path()).unwrap();
    (dir, dataset)
}

#[test]
fn visited_states_relabel_into_expert_demonstrations() {
    use roamflow::navigation::{RelabelGoal, read_visited_starts};
    use roamflow_world::{SceneFamily, expert};

    let (bench, results) = visited_run(GraphKind::Coverage, 20);
    let mut starts = Vec::new();
    for r in &results {
        assert_eq!(r.visited.len(), r.steps / 20 + 1, "{r:?}");
        assert_eq!(r.visited[0], r.start);
        let visited = r.visited_starts();
        assert_eq!(
            visited.len(),
            r.visited.len() - 1,
            "the episode's start is left out"
        );
        assert!(visited.iter().all(|s| s.goal == r.goal));
        starts.extend(visited);
    }
    assert!(!starts.is_empty());
    // The visited states survive the JSONL round trip that `collect --starts` reads, and
    // the reader refuses another family and a run without visited states.
    let jsonl = TempDir::new("visited");
    std::fs::create_dir_all(jsonl.path()).unwrap();
    let path = jsonl.path().join("episodes.jsonl");
    let lines: Vec<String> = results
        .iter()
        .map(|r| serde_json::to_string(r).unwrap())
        .collect();
    std::fs::write(&path, lines.join("\n") + "\n\n").unwrap();
    assert_eq!(
        read_visited_starts(&path, bench.config.family, RelabelGoal::Episode).unwrap(),
        starts
    );
    let err = read_visited_starts(&path, SceneFamily::Office, RelabelGoal::Episode).unwrap_err();
    assert!(err.to_string().contains("line 1"), "{err}");
    let mut bare = results[0].clone();
    bare.visited.clear();
    std::fs::write(&path, serde_json::to_string(&bare).unwrap()).unwrap();
    assert!(read_visited_starts(&path, bench.config.family, RelabelGoal::Episode).is_err());
    // Coverage graphs write no route: relabelling toward it is refused.
    assert!(results.iter().all(|r| r.route.is_empty()));
    std::fs::write(&path, serde_json::to_string(&results[0]).unwrap()).unwrap();
    let err = read_visited_starts(&path, bench.config.family, RelabelGoal::Route).unwrap_err();
    assert!(err.to_string().contains("route graphs"), "{err}");

    let (_dir, dataset) = relabel(bench.config.split, &starts, "relabel");
    assert_eq!(
        dataset.info.config.starts, starts,
        "the states are recorded"
    );
    let tolerance = ExpertConfig::default().goal_position_tolerance;
    for t in &dataset.trajectories {
        let world = dataset.world(t.scene).unwrap();
        let first = t.poses[0];
        // A demonstration starts at a visited state (moved at most a few cm out of
        // contact, heading kept) and ends at that episode's goal without a collision.
        assert!(
            starts.iter().any(|s| s.goal == t.goal
                && s.start.yaw == first.yaw
                && s.start.distance(&first) <= 0.03),
            "{} starts at no visited state",
            t.name
        );
        let (replayed, collisions) = expert::replay(&world, first, &t.commands).unwrap();
        assert_eq!(collisions, 0, "{}", t.name);
        assert!(replayed.last().unwrap().distance(&t.goal) <= tolerance + 1e-3);
    }
}

#[test]
fn visited_states_relabel_toward_the_route_nodes_ahead() {
    use roamflow::navigation::{ROUTE_NODES_AHEAD, RelabelGoal, route_nodes_ahead};

    let (bench, results) = visited_run(GraphKind::Route, 30);
    let mut starts = Vec::new();
    for r in &results {
        // The route's node poses are written beside the visited states, one per node.
        assert_eq!(r.route.len(), r.graph_nodes, "{r:?}");
        assert_eq!(
            *r.route.last().unwrap(),
            r.goal,
            "the route ends at the goal"
        );
        let toward = r.visited_starts_toward(RelabelGoal::Route).unwrap();
        for s in &toward {
            let node = r.route.iter().position(|p| *p == s.goal).unwrap();
            assert!(
                route_nodes_ahead(&r.route, s.start.position(), ROUTE_NODES_AHEAD).contains(&node),
                "{s:?} aims at node {node}, not a node ahead of it"
            );
        }
        starts.extend(toward);
    }
    assert!(!starts.is_empty());
    starts.truncate(6);
    let (_dir, dataset) = relabel(bench.config.split, &starts, "relabel-route");
    // Each demonstration ends at the route node its state aimed at.
    for t in &dataset.trajectories {
        assert!(starts.iter().any(|s| s.goal == t.goal), "{}", t.name);
    }
}

#[test]
fn align_before_stop_faces_where_the_goal_image_matches_best() {
    use roamflow::Observation;

    let (bench, scenes) = bench(1, GraphKind::Coverage);
    let policy = tiny_policy();
    let inference: InferencePolicy<'_> = policy.for_inference().unwrap();
    // Any estimate is near enough: Stop at the first decision, then align.
    let align = StopConfig {
        rule: StopRule::EveryDecision,
        stop_distance: f32::MAX,
        align_before_stop: true,
        ..StopConfig::default()
    };
    let r = &run(
        &bench,
        &scenes,
        &mut LearnedAgent::new(&inference, two_candidates(align.clone())).unwrap(),
    )[0];
    assert!(r.stopped);
    let scene = &scenes[0];
    let e = &scene.episodes[0];
    // The same turn by hand: a look every 2 steps of 0.1 rad over a full turn.
    let robot = *scene.world.robot();
    let mut pose = e.start;
    let mut best = (f32::INFINITY, pose.yaw);
    let steps = (std::f32::consts::TAU / (robot.omega_max * robot.dt)).ceil() as usize;
    for k in 0..=steps {
        if k % 2 == 0 {
            let frame = scene.camera.render(pose).unwrap();
            let d = inference
                .distances(&[Observation::from(&frame)], &[&e.goal_rgb])
                .unwrap()[0];
            if d < best.0 {
                best = (d, pose.yaw);
            }
        }
        if k < steps {
            pose = scene.world.step(pose, 0.0, robot.omega_max).unwrap().pose;
        }
    }
    assert!(
        r.steps > steps,
        "a full turn and the way back: {} steps",
        r.steps
    );
    assert!(
        r.end.position().distance(e.start.position()) < 1e-4,
        "turned in place"
    );
    assert!(
        wrap_angle(r.end.yaw - best.1).abs() < 2e-3,
        "ends at {} rad, the best look was at {} rad",
        r.end.yaw,
        best.1
    );
    assert_eq!(r.path_m, 0.0, "turning in place adds no path");

    // Without it, the same Stop ends the episode where it started.
    let plain = StopConfig {
        align_before_stop: false,
        ..align
    };
    let r = &run(
        &bench,
        &scenes,
        &mut LearnedAgent::new(&inference, two_candidates(plain)).unwrap(),
    )[0];
    assert!(r.stopped);
    assert_eq!((r.steps, r.end), (0, e.start));
}

#[test]
fn a_baseline_checkpoint_runs_as_its_method_and_as_another_is_an_error_naming_both() {
    let tmp = TempDir::new("navigate-baseline");
    let mut policy_config = PolicyConfig::tiny();
    policy_config.method = "nomad".parse().unwrap();
    let path = tmp.path().join("nomad.rfp");
    policy_config
        .init(&Device::flex())
        .unwrap()
        .save(&path)
        .unwrap();
    let config = NavigateConfig {
        checkpoint: Some(path),
        methods: vec![Method::Nomad],
        benchmark: BenchmarkConfig {
            figures: 0,
            max_steps: 40,
            ..config(1, GraphKind::Route)
        },
        agent: two_candidates(StopConfig::default()),
        ..NavigateConfig::default()
    };
    let summaries = evaluate(&config, &tmp.path().join("run"), |_, _| {}).unwrap();
    // NoMaD picks among its candidates at random, and the results say which method ran.
    assert_eq!(summaries[0].method, "nomad_il_random_selection");
    assert_eq!(summaries[0].episodes, 1);
    let err = evaluate(
        &NavigateConfig {
            methods: vec![Method::Roamflow],
            ..config.clone()
        },
        &tmp.path().join("run2"),
        |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("roamflow") && err.contains("nomad") && err.contains("ddpm"),
        "{err}"
    );
    // NaviDiffusor's network is a DDPM too, but its checkpoint says so: a nomad
    // checkpoint run as navidiffusor is refused, naming both; its own runs.
    let err = evaluate(
        &NavigateConfig {
            methods: vec![Method::Navidiffusor],
            ..config.clone()
        },
        &tmp.path().join("run3"),
        |_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("navidiffusor") && err.contains("nomad"),
        "{err}"
    );
    // Each method's own checkpoint runs as that method, under its own label.
    let run_as = |policy: PolicyConfig, method: Method| {
        let path = tmp.path().join(format!("{}.rfp", method.name()));
        policy.init(&Device::flex()).unwrap().save(&path).unwrap();
        let summaries = evaluate(
            &NavigateConfig {
                checkpoint: Some(path),
                methods: vec![method],
                ..config.clone()
            },
            &tmp.path().join(format!("run-{}", method.name())),
            |_, _| {},
        )
        .unwrap();
        summaries[0].method.clone()
    };
    policy_config.method = "navidiffusor".parse().unwrap();
    assert_eq!(
        run_as(policy_config, Method::Navidiffusor),
        "navidiffusor_il"
    );
    // NavDP: a goal-blind critic on the depth scan chooses among 16 candidates.
    let navdp = PolicyConfig::tiny().with_method("navdp".parse().unwrap());
    assert_eq!(run_as(navdp, Method::Navdp), "navdp_il");
    // NaviBridger: RGB only, one bridged trajectory per decision.
    let navibridger = PolicyConfig::tiny().with_method("navibridger".parse().unwrap());
    assert!(!navibridger.encoder.depth);
    assert_eq!(run_as(navibridger, Method::Navibridger), "navibridger_il");
}

#[test]
fn a_shadowing_agent_drives_as_the_expert_and_scores_the_learners_plans_on_its_path() {
    let (bench, scenes) = bench(2, GraphKind::Route);
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    let config = two_candidates(StopConfig::default());
    let expert = run(
        &bench,
        &scenes,
        &mut ExpertAgent::new(ExpertConfig::default()),
    );
    let learner = LearnedAgent::oracle(&inference, config.clone()).unwrap();
    let mut shadow = ShadowAgent::new(ExpertAgent::new(ExpertConfig::default()), learner);
    let shadowed = run(&bench, &scenes, &mut shadow);
    let driving = run(
        &bench,
        &scenes,
        &mut LearnedAgent::oracle(&inference, config.clone()).unwrap(),
    );
    for ((e, s), d) in expert.iter().zip(&shadowed).zip(&driving) {
        assert_eq!(s.method, "roamflow_il_oracle_localization_shadowing_expert");
        // The expert's drive, to the pose.
        assert_eq!(
            (s.end, s.steps, s.path_m, s.success),
            (e.end, e.steps, e.path_m, e.success)
        );
        assert!(e.plan_errors.is_empty(), "the expert plans no waypoints");
        // The learner's plans, at its schedule, each scored within the expert's path.
        assert!(!s.plan_errors.is_empty() && s.localizations > 0);
        for p in &s.plan_errors {
            assert!(p.step.is_multiple_of(config.replan_every));
            assert!(p.step + 8 * 5 <= s.steps, "{p:?}");
            assert!(p.ade_m.is_finite() && p.best_ade_m <= p.ade_m && p.fde_m.is_finite());
        }
        // A learned agent that drives is scored against its own path.
        assert!(!d.plan_errors.is_empty());
    }
    let summary = Summary::of("shadow", &shadowed, 1.0);
    let plans = summary.plans.expect("plans were scored");
    assert_eq!(
        plans.plans,
        shadowed.iter().map(|r| r.plan_errors.len()).sum::<usize>()
    );
    assert!(plans.best_ade_m_mean <= plans.ade_m_mean);
}

#[test]
fn privileged_selections_run_only_where_the_truth_is_handed_on() {
    use roamflow::navigation::Selection;
    use roamflow::navigation::agent::learned::TruthForSelection;
    let (bench, scenes) = bench(1, GraphKind::Route);
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    let never = never_stop();
    for (selection, label) in [
        (Selection::OracleProgress, "oracle_progress"),
        (Selection::OracleGoalPose, "oracle_goal_pose"),
    ] {
        let config = LearnedConfig {
            selection,
            ..two_candidates(never.clone())
        };
        // The paper's agent alone gets no truth: a clear error, not a panic.
        let mut blind = LearnedAgent::new(&inference, config.clone()).unwrap();
        let err = bench
            .run_scenes(
                &scenes,
                &mut [&mut blind as &mut dyn PrivilegedAgent],
                None,
                |_, _| {},
            )
            .unwrap_err()
            .to_string();
        assert!(err.contains("needs the truth"), "{err}");
        // Handed the truth for the selection, it runs and says so in its label; with oracle
        // localization too, the label says both.
        let mut head = TruthForSelection(LearnedAgent::new(&inference, config.clone()).unwrap());
        let mut oracle = LearnedAgent::oracle(&inference, config).unwrap();
        let all = bench
            .run_scenes(&scenes, &mut [&mut head, &mut oracle], None, |_, _| {})
            .unwrap();
        assert_eq!(all[0][0].method, format!("roamflow_il_{label}_selection"));
        assert_eq!(
            all[1][0].method,
            format!("roamflow_il_{label}_selection_oracle_localization")
        );
        assert!(all.iter().all(|r| r[0].steps > 0 && r[0].localizations > 0));
    }
}

#[test]
fn consensus_selection_needs_no_truth_and_keeping_one_is_the_evaluators_choice() {
    use roamflow::navigation::Selection;
    let (bench, scenes) = bench(1, GraphKind::Route);
    let policy = tiny_policy();
    let inference = policy.for_inference().unwrap();
    let never = never_stop();
    let episode = |config: LearnedConfig| {
        run(
            &bench,
            &scenes,
            &mut LearnedAgent::new(&inference, config).unwrap(),
        )
        .remove(0)
    };
    let consensus = |selection, keep, clearance: Option<f32>| {
        episode(LearnedConfig {
            selection,
            consensus_keep: keep,
            consensus_clearance_m: clearance,
            consensus_memory: 10,
            ..two_candidates(never.clone())
        })
    };
    for clearance in [None, Some(0.25)] {
        let result = consensus(Selection::Consensus, 2, clearance);
        assert_eq!(result.method, "roamflow_il_consensus_selection");
        assert!(result.steps > 0 && result.localizations > 0);
    }
    // The medoid of the single best is the evaluator's pick, and so is the medoid of two
    // (always equally far from each other: the better scored wins): the same episode, step
    // for step.
    let evaluator = consensus(Selection::Evaluator, 1, None);
    for keep in [1, 2] {
        let c = consensus(Selection::Consensus, keep, None);
        assert_eq!(
            (c.end, c.steps, c.path_m),
            (evaluator.end, evaluator.steps, evaluator.path_m)
        );
    }
    // The default agent is this selection with 0.25 m of clearance and 10 decisions of
    // memory: the same episode as those settings spelled out.
    let spelled_out = consensus(Selection::Consensus, 4, Some(0.25));
    let by_default = episode(LearnedConfig {
        candidates: 2,
        stop: never.clone(),
        ..LearnedConfig::default()
    });
    assert_eq!(by_default.method, "roamflow_il_consensus_selection");
    assert_eq!(
        (by_default.end, by_default.steps, by_default.path_m),
        (spelled_out.end, spelled_out.steps, spelled_out.path_m)
    );
}
