//! Goal sampling for Stage I: which goals are imitated, and the distance labels of each kind.

mod common;

use common::TempDir;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow::actions::ActionSpace;
use roamflow::dataset::{CollectConfig, Dataset, collect};
use roamflow::progress::Silent;
use roamflow::stage1::{
    GoalKind, SampleConfig, draw_sample, pose_distance_strides, relative_goal_pose, sample_indices,
    scene_worlds,
};
use roamflow_world::{CameraConfig, Pose2, Split};

/// `config`'s collection with 16x16 frames into `tmp`, loaded.
fn collect_16px(tmp: &TempDir, config: CollectConfig) -> Dataset {
    let config = CollectConfig {
        camera: CameraConfig {
            width: 16,
            height: 16,
            ..CameraConfig::default()
        },
        ..config
    };
    collect(&config, tmp.path(), &Silent).unwrap();
    Dataset::load(tmp.path()).unwrap()
}

#[test]
fn pose_distance_label_by_hand() {
    let c = SampleConfig::default();
    let at = Pose2::new(0.0, 0.0, 0.0);
    let goal = Pose2::new(1.0, 0.0, std::f32::consts::FRAC_PI_2);
    // 1 m at 0.25 m per stride, a quarter turn at 0.5 rad per stride.
    let d = pose_distance_strides(Some(1.0), at, goal, 0.25, &c);
    assert!((d - (4.0 + std::f32::consts::PI)).abs() < 1e-5, "{d}");
    // Headings wrap: 350° against 10° is a 20° turn.
    let a = Pose2::new(0.0, 0.0, 350f32.to_radians());
    let b = Pose2::new(0.0, 0.0, 10f32.to_radians());
    let d = pose_distance_strides(Some(0.0), a, b, 0.25, &c);
    assert!((d - 20f32.to_radians() / 0.5).abs() < 1e-4, "{d}");
    // Unreachable and far goals get the cap.
    assert_eq!(
        pose_distance_strides(None, at, goal, 0.25, &c),
        c.max_distance
    );
    assert_eq!(
        pose_distance_strides(Some(50.0), at, goal, 0.25, &c),
        c.max_distance
    );
}

#[test]
fn every_configuration_defaults_to_the_pose_label() {
    use roamflow::stage1::DistanceLabel;
    // A partial table (or one written before the field existed) gets the same label as
    // the defaults: the field never depends on how much of the table is written.
    let partial: SampleConfig = serde_json::from_str(r#"{"final_goal_prob": 0.5}"#).unwrap();
    assert_eq!(partial.distance_label, DistanceLabel::Pose);
    assert_eq!(SampleConfig::default().distance_label, DistanceLabel::Pose);
    let temporal: SampleConfig = serde_json::from_str(r#"{"distance_label": "temporal"}"#).unwrap();
    assert_eq!(temporal.distance_label, DistanceLabel::Temporal);
    let round: SampleConfig =
        serde_json::from_str(&serde_json::to_string(&SampleConfig::default()).unwrap()).unwrap();
    assert_eq!(round, SampleConfig::default());
}

#[test]
fn the_temporal_label_counts_elapsed_strides() {
    use roamflow::stage1::DistanceLabel;
    let tmp = TempDir::new("temporal-label");
    let data = collect_16px(
        &tmp,
        CollectConfig {
            episodes: 1,
            seed: 3,
            ..CollectConfig::default()
        },
    );
    let worlds = scene_worlds(&data).unwrap();
    let actions = ActionSpace::default();
    let c = SampleConfig {
        distance_label: DistanceLabel::Temporal,
        nearby_goal_prob: 0.0,
        other_scene_goal_prob: 0.0,
        ..SampleConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for &i in sample_indices(&data).iter().step_by(7) {
        let s = draw_sample(&data, &actions, &c, worlds.as_slice(), i, &mut rng).unwrap();
        let elapsed = s.strides_ahead.expect("imitated");
        assert_eq!(s.distance, elapsed.min(c.max_distance));
    }
}

#[test]
fn relative_goal_pose_by_hand() {
    let r = 5.0;
    // Robot at (1, 1) facing +y; a goal 2 m ahead facing -x is a quarter turn left.
    let at = Pose2::new(1.0, 1.0, std::f32::consts::FRAC_PI_2);
    let goal = Pose2::new(1.0, 3.0, std::f32::consts::PI);
    let p = relative_goal_pose(at, goal, r);
    let want = [0.4, 0.0, 0.0, 1.0];
    for (got, want) in p.iter().zip(want) {
        assert!((got - want).abs() < 1e-5, "{p:?}");
    }
    // 3 m to the robot's right (world +x), same heading.
    let right = Pose2::new(4.0, 1.0, std::f32::consts::FRAC_PI_2);
    let p = relative_goal_pose(at, right, r);
    assert!((p[0]).abs() < 1e-5 && (p[1] + 0.6).abs() < 1e-5, "{p:?}");
    assert!((p[2] - 1.0).abs() < 1e-5 && p[3].abs() < 1e-5);
    // Beyond the range the position is shortened onto the unit circle, direction kept.
    let far = Pose2::new(1.0 - 30.0, 1.0, std::f32::consts::FRAC_PI_2);
    let p = relative_goal_pose(at, far, r);
    assert!(p[0].abs() < 1e-5 && (p[1] - 1.0).abs() < 1e-5, "{p:?}");
}

#[test]
fn goal_probabilities_are_checked() {
    let bad = SampleConfig {
        nearby_goal_prob: 0.6,
        other_scene_goal_prob: 0.4,
        ..SampleConfig::default()
    };
    assert!(bad.validate().is_err(), "no imitated goals left");
    let bad = SampleConfig {
        nearby_radius_m: 0.0,
        ..SampleConfig::default()
    };
    assert!(bad.validate().is_err());
    let bad = SampleConfig {
        goal_pose_range_m: f32::NAN,
        ..SampleConfig::default()
    };
    assert!(bad.validate().is_err());
    SampleConfig::default().validate().unwrap();
}

#[test]
fn every_goal_kind_has_its_label() {
    let tmp = TempDir::new("samples");
    let data = collect_16px(
        &tmp,
        CollectConfig {
            split: Split::Train,
            episodes: 6,
            episodes_per_scene: 3,
            seed: 5,
            ..CollectConfig::default()
        },
    );
    assert!(data.scenes.len() >= 2, "negatives need a second scene");
    let worlds = scene_worlds(&data).unwrap();
    let actions = ActionSpace::default();
    let c = SampleConfig::default();
    let indices = sample_indices(&data);
    let draw = |seed: u64| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        indices
            .iter()
            .step_by(3)
            .map(|&i| draw_sample(&data, &actions, &c, worlds.as_slice(), i, &mut rng).unwrap())
            .collect::<Vec<_>>()
    };
    let samples = draw(1);
    assert_eq!(samples, draw(1), "the same seed draws the same goals");
    let count = |k: GoalKind| samples.iter().filter(|s| s.kind == k).count();
    let n = samples.len() as f64;
    for (kind, p) in [
        (GoalKind::OtherScene, c.other_scene_goal_prob),
        (GoalKind::Nearby, c.nearby_goal_prob),
    ] {
        let share = count(kind) as f64 / n;
        assert!(
            (share - p).abs() < 0.08,
            "{kind:?}: share {share:.3} of {n} against {p}"
        );
    }
    assert!(count(GoalKind::Final) > 0 && count(GoalKind::Ahead) > 0);
    let stride = actions.waypoint_stride as f32;
    for s in &samples {
        let own = &data.trajectories[s.index.trajectory];
        let goal_traj = &data.trajectories[s.goal_trajectory];
        let goal = goal_traj.poses[s.goal_frame];
        // The goal pose target is where the goal view was taken, unless it is elsewhere.
        match s.kind {
            GoalKind::OtherScene => assert_eq!(s.goal_pose, None),
            _ => assert_eq!(
                s.goal_pose,
                Some(relative_goal_pose(s.pose, goal, c.goal_pose_range_m))
            ),
        }
        match s.kind {
            GoalKind::Final | GoalKind::Ahead => {
                assert!(s.kind.imitated());
                assert_eq!(s.goal_trajectory, s.index.trajectory);
                assert!(s.goal_frame > s.index.frame);
                let temporal = (s.goal_frame - s.index.frame) as f32 / stride;
                assert_eq!(s.strides_ahead, Some(temporal));
                // One label for every kind: the pose distance, over the shorter of the
                // navmesh's geodesic and the demonstration's own path.
                let driven: f32 = own.poses[s.index.frame..=s.goal_frame]
                    .windows(2)
                    .map(|w| w[0].distance(&w[1]))
                    .sum();
                let navmesh =
                    worlds[own.scene].geodesic_distance(s.pose.position(), goal.position());
                let shortest = navmesh.map_or(driven, |d| d.min(driven));
                let label =
                    pose_distance_strides(Some(shortest), s.pose, goal, actions.spacing_m, &c);
                assert_eq!(s.distance, label);
                if s.kind == GoalKind::Final {
                    assert_eq!(s.goal_frame, own.poses.len() - 1);
                }
            }
            GoalKind::Nearby => {
                assert!(!s.kind.imitated());
                assert_eq!(s.strides_ahead, None);
                assert_eq!(goal_traj.scene, own.scene);
                if s.goal_trajectory == s.index.trajectory {
                    assert!(s.goal_frame <= s.index.frame, "never the imitated future");
                }
                let euclid = (goal.x - s.pose.x).hypot(goal.y - s.pose.y);
                assert!(euclid <= c.nearby_radius_m + 1e-4);
                let geodesic =
                    worlds[own.scene].geodesic_distance(s.pose.position(), goal.position());
                let label = pose_distance_strides(geodesic, s.pose, goal, actions.spacing_m, &c);
                assert_eq!(s.distance, label);
                assert!(s.distance >= (euclid / actions.spacing_m).min(c.max_distance) - 1e-3);
            }
            GoalKind::OtherScene => {
                assert!(!s.kind.imitated());
                assert_ne!(goal_traj.scene, own.scene);
                assert_eq!(s.distance, c.max_distance);
            }
        }
    }
}

#[test]
fn the_observation_and_its_goal_share_one_photometric_jitter() {
    use roamflow::stage1::Augmentation;
    use roamflow::stage1::samples::batch_images;
    let tmp = TempDir::new("jitter");
    let data = collect_16px(
        &tmp,
        CollectConfig {
            episodes: 1,
            seed: 2,
            ..CollectConfig::default()
        },
    );
    let worlds = scene_worlds(&data).unwrap();
    let index = sample_indices(&data)[3];
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut sample = draw_sample(
        &data,
        &ActionSpace::default(),
        &SampleConfig::default(),
        worlds.as_slice(),
        index,
        &mut rng,
    )
    .unwrap();
    // The goal is the observation's own frame: with one draw for both halves, the two
    // jittered images stay equal (two independent draws would light them differently).
    sample.goal_trajectory = index.trajectory;
    sample.goal_frame = index.frame;
    let augment = Augmentation {
        depth_noise_m: 0.0,
        ..Augmentation::default()
    };
    let raw = &data.trajectories[index.trajectory].frames[index.frame].rgb;
    for seed in 0..8 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let images = batch_images(&data, &[sample.clone()], Some(&augment), &mut rng);
        assert_eq!(images.rgb[0], images.goal[0], "seed {seed}");
        if seed == 0 {
            assert_ne!(&images.rgb[0], raw, "the jitter did change the light");
        }
    }
}

#[test]
fn route_localization_asks_every_stride_between_nodes() {
    use roamflow::PolicyConfig;
    use roamflow::navigation::route_graph_frames;
    use roamflow::stage1::{LocalizationConfig, route_localization};
    let tmp = TempDir::new("localization");
    let data = collect_16px(
        &tmp,
        CollectConfig {
            episodes: 2,
            seed: 6,
            ..CollectConfig::default()
        },
    );
    let worlds = scene_worlds(&data).unwrap();
    let policy = PolicyConfig::tiny()
        .init(&burn::tensor::Device::flex())
        .unwrap();
    let data = Dataset::load_resized(tmp.path(), policy.config.image_size()).unwrap();
    let c = LocalizationConfig::default();
    let m = route_localization(&policy, &data, worlds.as_slice(), &c).unwrap();
    // Every fifth frame that is not itself a node, on every trajectory with two nodes.
    let expected: usize = data
        .trajectories
        .iter()
        .map(|t| {
            let nodes = route_graph_frames(&t.poses, 1.0, 20f32.to_radians());
            if nodes.len() < 2 {
                return 0;
            }
            (0..t.poses.len())
                .step_by(5)
                .filter(|q| !nodes.contains(q))
                .count()
        })
        .sum();
    assert!(expected > 0);
    assert_eq!(m.queries, expected);
    assert!((0.0..=1.0).contains(&m.accuracy), "{m:?}");
    assert!(m.mean_node_error >= 0.0 && m.mean_node_error <= c.radius as f64);
    let per_family: usize = m.by_family.values().map(|&(_, n)| n).sum();
    assert_eq!(per_family, m.queries);
    // The same policy and data give the same figures.
    assert_eq!(
        m,
        route_localization(&policy, &data, worlds.as_slice(), &c).unwrap()
    );
    let bad = LocalizationConfig {
        query_every: 0,
        ..c
    };
    assert!(route_localization(&policy, &data, worlds.as_slice(), &bad).is_err());
}
