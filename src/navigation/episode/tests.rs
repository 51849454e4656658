//! Tests of the episode metrics: route nodes ahead, relabelling, SPL, success, Stop
//! replays, summaries, paired differences and Wilson intervals.

use roamflow_world::Pose2;

use super::*;

#[test]
fn route_nodes_ahead_are_the_nearest_segments_end_and_the_next() {
    use roamflow_world::Vec2;
    let route: Vec<Pose2> = (0..4).map(|i| Pose2::new(i as f32, 0.0, 0.0)).collect();
    let ahead = |x: f32, y: f32, n: usize| route_nodes_ahead(&route, Vec2::new(x, y), n);
    assert_eq!(ahead(0.4, 0.3, 2), vec![1, 2]);
    // Off the route to the side of the second segment.
    assert_eq!(ahead(1.5, -0.8, 2), vec![2, 3]);
    // Near the end the last node is the only target, however many are asked for.
    assert_eq!(ahead(2.9, 0.0, 2), vec![3]);
    assert_eq!(ahead(5.0, 1.0, 3), vec![3]);
    assert_eq!(ahead(-1.0, 0.0, 1), vec![1]);
    assert_eq!(
        route_nodes_ahead(&route[..1], Vec2::new(3.0, 0.0), 2),
        vec![0]
    );
    assert!(route_nodes_ahead(&[], Vec2::ZERO, 2).is_empty());
}

#[test]
fn relabelling_toward_the_route_needs_the_route() {
    let route: Vec<Pose2> = (0..3).map(|i| Pose2::new(i as f32, 0.0, 0.0)).collect();
    let mut r = EpisodeResult {
        goal: route[2],
        visited: vec![
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(0.5, 0.6, 1.0),
            // On node 2, facing its way: nothing to demonstrate toward it.
            Pose2::new(2.0, 0.0, 0.0),
        ],
        route: route.clone(),
        ..EpisodeResult::default()
    };
    let goals: Vec<Pose2> = r
        .visited_starts_toward(RelabelGoal::Route)
        .unwrap()
        .iter()
        .map(|s| s.goal)
        .collect();
    assert_eq!(goals, vec![route[1], route[2]]);
    // Node 2 is 1.6 m from the visited state: a 1 m limit leaves node 1 only.
    let near = r
        .visited_starts_toward(Relabel {
            toward: RelabelGoal::Route,
            max_target_m: Some(1.0),
        })
        .unwrap();
    assert_eq!(near.len(), 1);
    assert_eq!(near[0].goal, route[1]);
    assert_eq!(
        r.visited_starts_toward(RelabelGoal::Episode).unwrap(),
        r.visited_starts()
    );
    r.route.clear();
    let err = r.visited_starts_toward(RelabelGoal::Route).unwrap_err();
    assert!(err.to_string().contains("route graphs"), "{err}");
    assert_eq!("route".parse::<RelabelGoal>().unwrap(), RelabelGoal::Route);
    assert!("graph".parse::<RelabelGoal>().is_err());
}

#[test]
fn spl_matches_hand_computation() {
    // Geodesic 4 m, travelled 5 m: 0.8. Shorter than geodesic (cannot happen) caps at 1.
    assert!((spl(true, 4.0, 5.0) - 0.8).abs() < 1e-12);
    assert_eq!(spl(true, 4.0, 3.0), 1.0);
    assert_eq!(spl(false, 4.0, 4.0), 0.0);
}

#[test]
fn success_needs_stop_distance_and_heading() {
    let c = SuccessCriterion::default();
    let goal = Pose2::new(0.0, 0.0, 0.0);
    assert!(c.is_success(true, Pose2::new(0.9, 0.0, 0.4), goal));
    assert!(
        !c.is_success(true, Pose2::new(1.1, 0.0, 0.0), goal),
        "1.1 m away"
    );
    assert!(
        !c.is_success(true, Pose2::new(0.2, 0.0, 40f32.to_radians()), goal),
        "facing 40° away"
    );
    assert!(!c.is_success(true, Pose2::new(0.2, 0.0, -40f32.to_radians()), goal));
    assert!(!c.is_success(false, goal, goal), "no Stop");
    // Heading wraps: 359° is 1° off.
    assert!(c.is_success(true, Pose2::new(0.0, 0.0, 359f32.to_radians()), goal));
}

#[test]
fn stop_rules_replay_at_the_first_decision_they_fire() {
    let at = |strides: f32, distance_m: f32, heading_error_deg: f32| GoalEstimate {
        step: 0,
        strides,
        distance_m,
        heading_error_deg,
    };
    let episode = |estimates: Vec<GoalEstimate>| EpisodeResult {
        goal_estimates: estimates,
        ..EpisodeResult::default()
    };
    let results = [
        // A false dip far out, then the goal, facing it.
        episode(vec![
            at(9.0, 6.0, 0.0),
            at(2.0, 4.0, 10.0),
            at(5.0, 3.0, 0.0),
            at(2.5, 0.5, 5.0),
            at(2.0, 0.4, 5.0),
        ]),
        // The goal's position, facing away.
        episode(vec![at(2.0, 0.3, 90.0)]),
        // Never near.
        episode(vec![at(8.0, 5.0, 0.0)]),
    ];
    let c = SuccessCriterion::default();
    let one = replay_stop_rule(&results, 3.0, 1, &c).unwrap();
    assert_eq!(
        (one.episodes, one.stops, one.stops_beyond, one.successes),
        (3, 2, 1, 0)
    );
    // Two in a row skips the false dip and stops at the goal.
    let two = replay_stop_rule(&results, 3.0, 2, &c).unwrap();
    assert_eq!((two.stops, two.stops_beyond, two.successes), (1, 0, 1));
    assert!((two.sr() - 1.0 / 3.0).abs() < 1e-12);
    // A threshold under every estimate never stops.
    assert_eq!(replay_stop_rule(&results, 1.0, 1, &c).unwrap().stops, 0);
    // A run that stopped cannot be replayed.
    let mut stopped = results.to_vec();
    stopped[2].stopped = true;
    let err = replay_stop_rule(&stopped, 3.0, 1, &c).unwrap_err();
    assert!(err.to_string().contains("Stop disabled"), "{err}");

    // The same estimates by where they were made: two at the goal facing it (2.5 and 2.0
    // strides), one there facing away, one 3 m out, three beyond it.
    let (bins, stoppable) = goal_estimate_bins(&results, &c, 3.0);
    assert_eq!(stoppable, 1, "only the first episode faced the goal there");
    let key = |b: &EstimateBin| (b.distance, b.facing, b.count);
    assert_eq!(
        bins.iter().map(key).collect::<Vec<_>>(),
        [
            ("within", true, 2),
            ("within", false, 1),
            ("to 3 m", true, 1),
            ("beyond 3 m", true, 3),
        ]
    );
    let at_goal = &bins[0];
    assert_eq!(
        (at_goal.p10, at_goal.p90, at_goal.share_below),
        (2.0, 2.5, 1.0)
    );
    let far = &bins[3];
    assert_eq!((far.median, far.share_below), (8.0, 1.0 / 3.0));
}

#[test]
fn summary_counts() {
    let r = |success: bool, collisions: usize, ms: Vec<f64>| EpisodeResult {
        episode: 0,
        scene: "s".into(),
        scene_seed: 0,
        method: "m".into(),
        start: Pose2::default(),
        goal: Pose2::default(),
        end: Pose2::default(),
        stopped: success,
        success,
        spl: if success { 0.5 } else { 0.0 },
        geodesic_m: 1.0,
        path_m: 2.0,
        final_distance_m: 0.0,
        closest_distance_m: if success { 0.5 } else { 1.5 },
        reached_pose: success,
        final_heading_error_deg: 0.0,
        steps: 1,
        collisions,
        inference_ms: ms,
        localizations: 2,
        localizations_correct: 1,
        localization_log: Vec::new(),
        graph_nodes: 3,
        visited: Vec::new(),
        route: Vec::new(),
        goal_estimates: Vec::new(),
        look_arounds: 0,
        heading_turn_steps: 0,
        plan_errors: Vec::new(),
    };
    let s = Summary::of(
        "m",
        &[r(true, 0, vec![1.0, 2.0]), r(false, 3, vec![3.0, 10.0])],
        1.0,
    );
    assert_eq!(s.reached_rate, 0.5);
    assert_eq!(s.reached_pose_rate, 0.5);
    assert_eq!(s.sr, 0.5);
    assert_eq!(s.spl, 0.25);
    assert_eq!(s.cr, 0.5);
    assert_eq!(s.inference_ms_mean, 4.0);
    assert_eq!(s.inference_ms_p95, 10.0);
    assert_eq!(s.localization_accuracy, 0.5);
    // The failure collided and never came near.
    assert_eq!(
        s.losses,
        LossBreakdown {
            failures: 1,
            collision: 1,
            ..LossBreakdown::default()
        }
    );
    // No episode has a localization log: no bins.
    assert!(s.localization_by_offset.is_empty());

    // Two failures that came within the success distance: one stood at the goal pose
    // (a Stop decision lost it), one only passed its position facing away.
    let near = |reached_pose: bool| EpisodeResult {
        closest_distance_m: 0.3,
        reached_pose,
        ..r(false, 0, Vec::new())
    };
    let s = Summary::of("m", &[near(true), near(false)], 1.0);
    assert_eq!((s.reached_rate, s.reached_pose_rate), (1.0, 0.5));
    assert_eq!((s.losses.stop, s.losses.arrival_heading), (2, 1));

    let record = |off_route_m: f32, correct: bool| LocalizationRecord {
        step: 0,
        node: 0,
        correct,
        off_route_m: Some(off_route_m).filter(|d| d.is_finite()),
        heading_off_deg: Some(0.0),
    };
    let mut logged = r(false, 0, Vec::new());
    logged.localization_log = vec![
        record(0.0, true),
        record(0.2, false),
        record(0.25, true),
        record(1.5, true),
        record(7.0, false),
        record(f32::NAN, true),
    ];
    let summary = Summary::of("m", std::slice::from_ref(&logged), 1.0);
    // It leaves at the record 1.5 m out (the fourth); one of the three before was wrong.
    let d = summary.route_departures.expect("a logged episode");
    assert_eq!(
        (d.episodes, d.left, d.localizations_before, d.correct_before),
        (1, 1, 3, 2)
    );
    assert_eq!(d.with_wrong_pick_before, 1);
    assert_eq!(d.median_heading_off_deg, Some(0.0));
    // Per episode: it left; one that stays within 1 m, or logs nothing, did not.
    assert!(left_route(&logged));
    let mut stayed = logged.clone();
    stayed.localization_log.truncate(3);
    assert!(!left_route(&stayed));
    assert!(!left_route(&r(false, 0, Vec::new())));
    assert!(
        Summary::of("m", &[r(true, 0, Vec::new())], 1.0)
            .route_departures
            .is_none()
    );
    let bins = summary.localization_by_offset;
    let counts: Vec<(usize, usize)> = bins.iter().map(|b| (b.localizations, b.correct)).collect();
    assert_eq!(counts, [(2, 1), (1, 1), (0, 0), (1, 1), (1, 0)]);
    assert_eq!(bins[0].to_m, Some(0.25));
    assert_eq!(bins[4].to_m, None);
    assert_eq!(bins[0].accuracy(), 0.5);
    assert!(bins[2].accuracy().is_nan());
}

#[test]
fn paired_differences_are_signed_and_bounded() {
    let run = |outcomes: &[bool]| -> Vec<EpisodeResult> {
        outcomes
            .iter()
            .enumerate()
            .map(|(i, &s)| EpisodeResult {
                episode: i,
                success: s,
                ..EpisodeResult::default()
            })
            .collect()
    };
    let success = |r: &EpisodeResult| r.success;
    // The same outcomes: no difference, an interval around 0.
    let a = run(&[
        true, false, false, true, false, false, false, false, true, false,
    ]);
    let d = paired_difference(&a, &a, success);
    assert_eq!((d.n, d.difference, d.only_a, d.only_b), (10, 0.0, 0, 0));
    assert!(d.ci95[0] < 0.0 && d.ci95[1] > 0.0, "{:?}", d.ci95);
    // 30 of 100 gained, 5 lost: +25 points, an interval above 0 and below 1.
    let before: Vec<bool> = (0..100).map(|i| i < 10).collect();
    let after: Vec<bool> = (0..100)
        .map(|i| (5..10).contains(&i) || (10..40).contains(&i))
        .collect();
    let d = paired_difference(&run(&before), &run(&after), success);
    assert_eq!((d.only_a, d.only_b), (5, 30));
    assert!((d.difference - 0.25).abs() < 1e-12);
    assert!(
        d.ci95[0] > 0.1 && d.ci95[0] < 0.25 && d.ci95[1] > 0.25 && d.ci95[1] < 0.4,
        "{:?}",
        d.ci95
    );
    // Swapping the runs mirrors the interval.
    let r = paired_difference(&run(&after), &run(&before), success);
    assert!((r.ci95[0] + d.ci95[1]).abs() < 1e-12 && (r.ci95[1] + d.ci95[0]).abs() < 1e-12);
    // Only the episodes both ran count.
    let d = paired_difference(&run(&before)[..50], &run(&after), success);
    assert_eq!(d.n, 50);
}

#[test]
fn wilson_intervals_match_known_values() {
    // 8 of 100: 4.1%–15.0% (Wilson); 0 of 30 still allows up to 11.4%.
    let [lo, hi] = wilson95(8, 100);
    assert!(
        (lo - 0.0411).abs() < 5e-4 && (hi - 0.1500).abs() < 5e-4,
        "{lo} {hi}"
    );
    let [lo, hi] = wilson95(0, 30);
    assert!(lo == 0.0 && (hi - 0.1135).abs() < 5e-4, "{hi}");
    assert_eq!(wilson95(0, 0), [0.0, 1.0]);
}

#[test]
fn pooled_runs_pair_each_seeds_episode_with_itself() {
    let run = |scene: &str, n: usize| -> Vec<EpisodeResult> {
        (0..n)
            .map(|i| EpisodeResult {
                episode: i,
                scene: scene.to_string(),
                start: Pose2::new(i as f32, 0.0, 0.0),
                success: i % 2 == 0,
                ..EpisodeResult::default()
            })
            .collect()
    };
    assert_eq!(pool_stride(0), Some(100));
    assert_eq!(pool_stride(99), Some(100));
    assert_eq!(pool_stride(100), Some(200));
    assert_eq!(pool_stride(usize::MAX), None);
    // Two seeds of 100 episodes on each side: 200 pairs, the second seed renumbered +100.
    let a = pool_runs(vec![run("s0", 100), run("s1", 100)], 100).unwrap();
    let b = pool_runs(vec![run("s0", 100), run("s1", 100)], 100).unwrap();
    assert_eq!(a.len(), 200);
    assert_eq!((a[150].episode, a[150].scene.as_str()), (150, "s1"));
    assert_eq!(paired_difference(&a, &b, |r| r.success).n, 200);
    assert!(mismatched_episodes(&a, &b).is_empty());
    // The seeds listed in another order on one side pair other episodes: flagged.
    let swapped = pool_runs(vec![run("s1", 100), run("s0", 100)], 100).unwrap();
    assert_eq!(mismatched_episodes(&a, &swapped).len(), 200);
    // Another start on one episode is flagged, and only that one.
    let mut moved = b.clone();
    moved[7].start.x += 0.5;
    assert_eq!(mismatched_episodes(&a, &moved), vec![7]);
    // A stride no larger than an episode index would merge two episodes: refused.
    assert!(pool_runs(vec![run("s0", 101), run("s1", 1)], 100).is_none());
    // A renumbering that would overflow is refused, not wrapped.
    let stride = usize::MAX / 2 + 1;
    assert!(pool_runs(vec![run("s0", 1), run("s1", 1), run("s2", 1)], stride).is_none());
}
