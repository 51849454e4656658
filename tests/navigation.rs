//! The evaluation harness end to end on a few small episodes: the expert reference reaches
//! its bars, every method runs through the same episodes, and the outputs are sane.

mod common;

use burn::tensor::Device;
use common::TempDir;
use roamflow::navigation::{Benchmark, HarnessConfig, Method, Selection, StopRule, Summary};
use roamflow::{PolicyConfig, RoamFlowPolicy};

fn bench(episodes: usize) -> Benchmark {
    Benchmark::prepare(HarnessConfig {
        episodes,
        image_size: 32,
        seed: 3,
        figures: 1,
        max_steps: 300,
        // An untrained distance head says anything: wait for the goal's node to stop.
        stop_rule: StopRule::GoalNode,
        ..HarnessConfig::default()
    })
    .expect("episodes are drawn")
}

/// The learned agent with 2 candidates, chosen by the evaluator, localized by the truth
/// (an untrained head cannot localize; these tests are about the Stop logic).
fn two_candidates_oracle(policy: &RoamFlowPolicy) -> Method<'_> {
    Method::Policy {
        policy,
        candidates: 2,
        selection: Selection::Evaluator,
        oracle_localization: true,
    }
}

#[test]
fn expert_reference_reaches_its_bars() {
    let bench = bench(6);
    assert_eq!(bench.episodes.len(), 6);
    let results = bench.run(&Method::Expert, None, |_| {}).unwrap();
    let s = Summary::of("expert", &results, bench.config.success.distance_m);
    assert!(s.sr >= 0.95, "expert SR {}", s.sr);
    assert!(s.spl >= 0.9, "expert SPL {}", s.spl);
    assert_eq!(s.cr, 0.0, "the expert's plans are collision-free");
    // SPL is geodesic over travelled: the expert's path is never shorter than the geodesic.
    for r in &results {
        assert!(r.path_m + 1e-3 >= r.geodesic_m, "{r:?}");
        assert!((r.spl - r.geodesic_m as f64 / r.path_m as f64).abs() < 1e-6);
    }
}

#[test]
fn every_method_runs_the_same_episodes() {
    let tmp = TempDir::new("nav");
    let bench = bench(2);
    // The same seed draws the same episodes.
    let again = self::bench(2);
    for (a, b) in bench.episodes.iter().zip(&again.episodes) {
        assert_eq!(
            (a.start, a.goal, &a.goal_rgb),
            (b.start, b.goal, &b.goal_rgb)
        );
    }
    let policy = PolicyConfig::tiny().init(&Device::flex()).unwrap();
    let methods = [
        Method::Policy {
            policy: &policy,
            candidates: 4,
            selection: Selection::Evaluator,
            oracle_localization: false,
        },
        Method::Policy {
            policy: &policy,
            candidates: 4,
            selection: Selection::Random,
            oracle_localization: true,
        },
        Method::Straight,
    ];
    for method in &methods {
        let results = bench.run(method, Some(tmp.path()), |_| {}).unwrap();
        assert_eq!(results.len(), 2);
        for (r, e) in results.iter().zip(&bench.episodes) {
            assert_eq!((r.start, r.goal), (e.start, e.goal));
            assert!(r.steps <= 300 && r.path_m.is_finite());
            assert_eq!(
                r.success,
                r.stopped && r.final_distance_m <= 1.0 && r.final_heading_error_deg <= 30.0
            );
        }
        let s = Summary::of(&method.name(), &results, bench.config.success.distance_m);
        assert!((0.0..=1.0).contains(&s.sr) && (0.0..=1.0).contains(&s.cr));
        if let Method::Policy { .. } = method {
            assert!(s.inference_ms_mean > 0.0, "act was timed");
            assert!(results.iter().all(|r| r.localizations > 0));
        }
    }
    let figure = tmp.path().join("episode_000_roamflow_il.png");
    let img = image::open(&figure).expect("the figure is a PNG");
    assert!(img.width() > 100 && img.height() > 100);
}

#[test]
fn every_decision_stop_rule_tests_the_goal_image_from_the_first_decision() {
    let mut bench = bench(3);
    let policy = PolicyConfig::tiny().init(&Device::flex()).unwrap();
    let method = two_candidates_oracle(&policy);
    // With any estimate accepted, the agent that tests the goal at every decision stops
    // at its first one; the one that waits for the goal's node drives off first (the
    // episodes start more than a node away from their goals).
    bench.config.stop_distance = f32::INFINITY;
    bench.config.stop_rule = StopRule::EveryDecision;
    bench.config.align_before_stop = false; // the Stop itself, without the turn after it
    let every = bench.run(&method, None, |_| {}).unwrap();
    assert!(every.iter().all(|r| r.stopped && r.steps == 0), "{every:?}");
    bench.config.stop_rule = StopRule::GoalNode;
    let goal_node = bench.run(&method, None, |_| {}).unwrap();
    assert!(goal_node.iter().all(|r| r.steps > 0), "{goal_node:?}");
    // An approach distance that accepts any estimate gives the policy the goal image
    // instead of the nodes' from the first decision: other trajectories, no Stop.
    bench.config.stop_distance = 0.0;
    bench.config.stop_rule = StopRule::EveryDecision;
    bench.config.approach_distance = 0.0;
    let nodes = bench.run(&method, None, |_| {}).unwrap();
    bench.config.approach_distance = f32::INFINITY;
    let goal = bench.run(&method, None, |_| {}).unwrap();
    assert!(nodes.iter().chain(&goal).all(|r| !r.stopped));
    let ends =
        |rs: &[roamflow::navigation::EpisodeResult]| rs.iter().map(|r| r.end).collect::<Vec<_>>();
    assert_ne!(ends(&nodes), ends(&goal));
    assert!(StopRule::parse("every-decision").is_ok() && StopRule::parse("always").is_err());
}

#[test]
fn stop_waits_for_confirmations_and_every_estimate_is_recorded_with_its_truth() {
    let mut bench = bench(2);
    let policy = PolicyConfig::tiny().init(&Device::flex()).unwrap();
    let method = two_candidates_oracle(&policy);
    // Any estimate is near enough: with three confirmations the agent stops at its third
    // decision, having driven two decisions' worth of steps.
    bench.config.stop_distance = f32::INFINITY;
    bench.config.stop_rule = StopRule::EveryDecision;
    bench.config.align_before_stop = false;
    bench.config.stop_confirmations = 3;
    let every = bench.config.replan_every;
    let results = bench.run(&method, None, |_| {}).unwrap();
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
    let back: roamflow::navigation::EpisodeResult = serde_json::from_str(&line).unwrap();
    assert_eq!(back.goal_estimates, results[0].goal_estimates);
    // The reference agents make no estimates.
    let straight = bench.run(&Method::Straight, None, |_| {}).unwrap();
    assert!(straight.iter().all(|r| r.goal_estimates.is_empty()));
    // Zero confirmations would never stop and is refused.
    let mut config = bench.config.clone();
    config.stop_confirmations = 0;
    let err = Benchmark::prepare(config).err().expect("refused");
    assert!(err.to_string().contains("stop_confirmations"), "{err}");
}

#[test]
fn a_look_around_turns_in_place_and_stops_only_when_the_best_view_is_near() {
    use roamflow::navigation::LOOK_AROUND_EVERY_STEPS;
    let mut bench = bench(2);
    let policy = PolicyConfig::tiny().init(&Device::flex()).unwrap();
    let method = two_candidates_oracle(&policy);
    bench.config.stop_rule = StopRule::EveryDecision;
    bench.config.align_before_stop = false;
    bench.config.look_around_distance = f32::INFINITY;
    // Nothing is ever near enough to stop: the agent looks around as often as it may,
    // and goes on.
    bench.config.stop_distance = f32::NEG_INFINITY;
    let max_steps = bench.config.max_steps;
    let results = bench.run(&method, None, |_| {}).unwrap();
    for r in &results {
        assert!(!r.stopped, "{r:?}");
        assert!(r.look_arounds >= 2, "{}", r.look_arounds);
        assert!(r.look_arounds <= max_steps / LOOK_AROUND_EVERY_STEPS + 1);
    }
    // Everything is near enough, but the decision itself waits for a second one: the
    // look around at the first decision stops, after a whole turn in place.
    bench.config.stop_distance = f32::INFINITY;
    bench.config.stop_confirmations = 2;
    let results = bench.run(&method, None, |_| {}).unwrap();
    for r in &results {
        assert!(r.stopped && r.look_arounds == 1, "{r:?}");
        assert!(r.steps >= 60, "a whole turn: {} steps", r.steps);
        assert!(r.path_m < 1e-3, "in place: {} m", r.path_m);
        assert_eq!(r.goal_estimates.len(), 1, "one decision");
    }
}

#[test]
fn the_agent_looks_around_once_localized_at_the_goal_node() {
    let mut bench = bench(2);
    let policy = PolicyConfig::tiny().init(&Device::flex()).unwrap();
    let method = two_candidates_oracle(&policy);
    // Start at the goal's position, facing the other way: the navigator is at the goal's
    // node from the first decision. Nothing is near enough to stop.
    for e in &mut bench.episodes {
        e.start = roamflow_world::Pose2::new(e.goal.x, e.goal.y, e.goal.yaw + std::f32::consts::PI);
    }
    bench.config.stop_rule = StopRule::EveryDecision;
    bench.config.stop_distance = f32::NEG_INFINITY;
    bench.config.look_around_distance = 0.0;
    bench.config.max_steps = 120;
    assert!(bench.config.look_around_at_goal_node, "on by default");
    assert_eq!(
        bench.config.look_around_within_hops,
        Some(0),
        "on by default"
    );
    let looking = bench.run(&method, None, |_| {}).unwrap();
    assert!(looking.iter().all(|r| r.look_arounds >= 1), "{looking:?}");
    bench.config.look_around_at_goal_node = false;
    bench.config.look_around_within_hops = None;
    let not = bench.run(&method, None, |_| {}).unwrap();
    assert!(not.iter().all(|r| r.look_arounds == 0), "{not:?}");
    // From the episodes' own starts, several nodes out: a hop limit that any path meets
    // looks around from the first decision, one of none does not.
    let mut far = self::bench(2);
    far.config.stop_distance = f32::NEG_INFINITY;
    far.config.max_steps = 40;
    far.config.look_around_at_goal_node = false;
    far.config.look_around_within_hops = Some(usize::MAX);
    let any = far.run(&method, None, |_| {}).unwrap();
    assert!(any.iter().all(|r| r.look_arounds == 1), "{any:?}");
    far.config.look_around_within_hops = Some(0);
    let none = far.run(&method, None, |_| {}).unwrap();
    assert!(none.iter().all(|r| r.look_arounds == 0), "{none:?}");
}

#[test]
fn graphs_cover_their_scenes_and_are_connected() {
    use rand::SeedableRng;
    use roamflow_world::Vec2;
    let bench = bench(4);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(77);
    for scene in &bench.scenes {
        let map = &scene.graph.map;
        let nodes: Vec<Vec2> = map
            .nodes()
            .iter()
            .map(|n| n.pose.map(|p| Vec2::new(p.x, p.y)).unwrap())
            .collect();
        // Every node reaches every other on the graph.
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
fn visited_states_relabel_into_expert_demonstrations() {
    use roamflow::dataset::{CollectConfig, Dataset, collect};
    use roamflow_world::{CameraConfig, ExpertConfig, expert};

    let bench = Benchmark::prepare(HarnessConfig {
        episodes: 2,
        image_size: 32,
        seed: 3,
        figures: 0,
        max_steps: 120,
        visit_every: 20,
        ..HarnessConfig::default()
    })
    .unwrap();
    // The straight driver wanders and bumps into things: states the expert never visits.
    let results = bench.run(&Method::Straight, None, |_| {}).unwrap();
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
    use roamflow::navigation::read_visited_starts;
    use roamflow_world::SceneFamily;
    let jsonl = TempDir::new("visited");
    std::fs::create_dir_all(jsonl.path()).unwrap();
    let path = jsonl.path().join("episodes.jsonl");
    let lines: Vec<String> = results
        .iter()
        .map(|r| serde_json::to_string(r).unwrap())
        .collect();
    std::fs::write(&path, lines.join("\n") + "\n\n").unwrap();
    assert_eq!(
        read_visited_starts(&path, bench.config.family).unwrap(),
        starts
    );
    let err = read_visited_starts(&path, SceneFamily::Office).unwrap_err();
    assert!(err.to_string().contains("line 1"), "{err}");
    let mut bare = results[0].clone();
    bare.visited.clear();
    std::fs::write(&path, serde_json::to_string(&bare).unwrap()).unwrap();
    assert!(read_visited_starts(&path, bench.config.family).is_err());

    let config = CollectConfig {
        split: bench.config.split,
        camera: CameraConfig {
            width: 32,
            height: 32,
            ..CameraConfig::default()
        },
        starts: starts.clone(),
        threads: 2,
        ..CollectConfig::default()
    };
    let dir = TempDir::new("relabel");
    let summary = collect(&config, dir.path()).unwrap();
    assert_eq!(
        summary.trajectories + summary.rejected_episodes,
        starts.len()
    );
    let dataset = Dataset::load(dir.path()).unwrap();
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
fn align_before_stop_faces_where_the_goal_image_matches_best() {
    use roamflow::Observation;
    use roamflow_world::wrap_angle;

    let config = HarnessConfig {
        episodes: 1,
        image_size: 32,
        seed: 3,
        figures: 0,
        // Any estimate is near enough: Stop at the first decision, then align.
        stop_distance: f32::MAX,
        stop_rule: StopRule::EveryDecision,
        align_before_stop: true,
        ..HarnessConfig::default()
    };
    let bench = Benchmark::prepare(config.clone()).unwrap();
    let policy = PolicyConfig::tiny().init(&Device::flex()).unwrap();
    let method = Method::Policy {
        policy: &policy,
        candidates: 2,
        selection: Selection::Evaluator,
        oracle_localization: false,
    };
    let r = &bench.run(&method, None, |_| {}).unwrap()[0];
    assert!(r.stopped);
    let scene = &bench.scenes[bench.episodes[0].scene];
    let e = &bench.episodes[0];
    // The same turn by hand: a look every 2 steps of 0.1 rad over a full turn.
    let robot = *scene.world.robot();
    let inference = policy.for_inference().unwrap();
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
    let bench = Benchmark::prepare(HarnessConfig {
        align_before_stop: false,
        ..config
    })
    .unwrap();
    let r = &bench.run(&method, None, |_| {}).unwrap()[0];
    assert!(r.stopped);
    assert_eq!((r.steps, r.end), (0, e.start));
}
