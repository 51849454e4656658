//! End-to-end tests of `roamflow::dataset`: collect small datasets, load them back,
//! check them against the simulator, and break files on purpose.

mod common;

use common::TempDir;
use roamflow::dataset::{
    CollectConfig, Dataset, DatasetError, FORMAT_VERSION, collect, frame_file,
};
use roamflow::progress::Silent;
use roamflow_world::{Camera, CameraConfig, ExpertConfig, expert};

fn small_config(threads: usize) -> CollectConfig {
    CollectConfig {
        episodes: 3,
        episodes_per_scene: 2,
        seed: 3,
        camera: CameraConfig {
            width: 32,
            height: 32,
            ..CameraConfig::default()
        },
        threads,
        ..CollectConfig::default()
    }
}

fn collect_small(tag: &str, threads: usize) -> TempDir {
    let dir = TempDir::new(tag);
    let summary =
        collect(&small_config(threads), dir.path(), &Silent).expect("collection succeeds");
    assert_eq!(summary.trajectories, 3);
    assert!(summary.frames >= 3 * 2, "{summary:?}");
    assert!((1..=3).contains(&summary.scenes), "{summary:?}");
    dir
}

#[test]
fn collected_trajectories_match_the_simulator() {
    let dir = collect_small("sim", 2);
    let dataset = Dataset::load(dir.path()).expect("loads");
    assert_eq!(dataset.trajectories.len(), 3);
    assert_eq!(dataset.image_size(), [32, 32]);
    assert_eq!(dataset.frames(), dataset.info.frames);
    let tolerance = ExpertConfig::default().goal_position_tolerance;

    for t in &dataset.trajectories {
        let world = dataset.world(t.scene).expect("the scene rebuilds");
        // The recorded poses are exactly what the commands drive the robot through.
        let (replayed, collisions) = expert::replay(&world, t.poses[0], &t.commands).unwrap();
        assert_eq!(collisions, 0, "{}", t.name);
        assert_eq!(replayed, t.poses, "{}", t.name);
        assert_eq!(t.frames.len(), t.poses.len(), "{}", t.name);
        assert_eq!(t.timestamps.len(), t.poses.len());
        for (k, &ts) in t.timestamps.iter().enumerate() {
            assert!((ts - k as f64 * 0.1).abs() < 1e-9, "timestamp {k}: {ts}");
        }
        let end = *t.poses.last().unwrap();
        assert!(
            end.distance(&t.goal) <= tolerance + 1e-3,
            "{}: {end:?}",
            t.name
        );

        // Frames equal a fresh render: colour exactly, depth within the 1 mm quantum.
        let camera = Camera::new(world.scene(), t.camera).unwrap();
        for k in [0, t.poses.len() / 2, t.poses.len() - 1] {
            let fresh = camera.render(t.poses[k]).unwrap();
            assert_eq!(t.frames[k].rgb, fresh.rgb(), "{} frame {k}", t.name);
            for (a, b) in t.frames[k].depth_m().iter().zip(fresh.depth()) {
                assert!(
                    (a - b).abs() <= 0.0005 + 1e-6,
                    "{} frame {k}: {a} vs {b}",
                    t.name
                );
            }
        }
        // The goal image is the view from the final pose.
        let goal = t.goal_frame().unwrap();
        assert_eq!(goal, t.frames.last().unwrap());
        assert_eq!(goal.rgb, camera.render(end).unwrap().rgb());
    }
}

#[test]
fn output_is_identical_for_any_thread_count() {
    let one = collect_small("t1", 1);
    let two = collect_small("t2", 2);
    let read = |dir: &TempDir, file: &str| std::fs::read(dir.path().join(file)).unwrap();
    assert_eq!(read(&one, "dataset.json"), read(&two, "dataset.json"));
    let dataset = Dataset::load(one.path()).unwrap();
    let last = &dataset.trajectories[2].name;
    for file in [
        format!("{last}/meta.json"),
        format!("{last}/rgb/{}", frame_file(5)),
        format!("{last}/depth/{}", frame_file(5)),
    ] {
        assert_eq!(read(&one, &file), read(&two, &file), "{file}");
    }
    // No stray folders: the root holds the index, the scenes and the listed trajectories.
    for dir in [&one, &two] {
        let entries = std::fs::read_dir(dir.path()).unwrap().count();
        assert_eq!(entries, 2 + dataset.trajectories.len());
        let scenes = std::fs::read_dir(dir.path().join("scenes"))
            .unwrap()
            .count();
        assert_eq!(scenes, dataset.scenes.len());
    }
}

#[test]
fn resized_loading_averages_blocks() {
    let dir = collect_small("resize", 0);
    let full = Dataset::load(dir.path()).unwrap();
    let small = Dataset::load_resized(dir.path(), [16, 16]).unwrap();
    assert_eq!(small.image_size(), [16, 16]);
    let (a, b) = (
        &full.trajectories[0].frames[0],
        &small.trajectories[0].frames[0],
    );
    assert_eq!(b.rgb.len(), 16 * 16 * 3);
    assert_eq!(b.depth_mm.len(), 16 * 16);
    // Output pixel (0, 0) is the mean of input pixels (0..2, 0..2), back in whole millimetres.
    let (ad, bd) = (a.depth_m(), b.depth_m());
    let mean_depth = (ad[0] + ad[1] + ad[32] + ad[33]) / 4.0;
    assert!((bd[0] - mean_depth).abs() <= 0.0005 + 1e-6);
    let mean_red = (a.rgb[0] as f32 + a.rgb[3] as f32 + a.rgb[96] as f32 + a.rgb[99] as f32) / 4.0;
    assert_eq!(b.rgb[0], mean_red.round() as u8);
    // Upsampling goes through bilinear interpolation and keeps values in range.
    let mut big = full.clone();
    big.resize([40, 48]).unwrap();
    assert_eq!(big.image_size(), [40, 48]);
    let f = &big.trajectories[0].frames[0];
    assert_eq!(f.depth_mm.len(), 40 * 48);
    let max = a.depth_mm.iter().copied().max().unwrap();
    assert!(f.depth_mm.iter().all(|&d| d <= max));
    assert!(Dataset::load_resized(dir.path(), [0, 16]).is_err());
}

#[test]
fn broken_files_are_errors_naming_them() {
    let dir = collect_small("broken", 0);
    let dataset = Dataset::load(dir.path()).unwrap();
    let name = dataset.trajectories[1].name.clone();
    let traj = dir.path().join(&name);

    // A truncated PNG.
    let png = traj.join("rgb").join(frame_file(3));
    let bytes = std::fs::read(&png).unwrap();
    std::fs::write(&png, &bytes[..bytes.len() / 2]).unwrap();
    let err = Dataset::load(dir.path()).unwrap_err();
    assert!(matches!(err, DatasetError::PngDecode { .. }), "{err}");
    assert!(
        err.to_string().contains(&png.display().to_string()),
        "{err}"
    );
    std::fs::write(&png, &bytes).unwrap();

    // A frame missing on disk.
    let depth = traj.join("depth").join(frame_file(0));
    let depth_bytes = std::fs::read(&depth).unwrap();
    std::fs::remove_file(&depth).unwrap();
    let err = Dataset::load(dir.path()).unwrap_err();
    assert!(matches!(err, DatasetError::FrameCount { .. }), "{err}");
    assert!(err.to_string().contains(&name), "{err}");
    std::fs::write(&depth, &depth_bytes).unwrap();

    // Another format version in meta.json.
    let meta = traj.join("meta.json");
    let text = std::fs::read_to_string(&meta).unwrap();
    let old = format!("\"format_version\": {FORMAT_VERSION}");
    assert!(text.contains(&old));
    std::fs::write(&meta, text.replacen(&old, "\"format_version\": 7", 1)).unwrap();
    let err = Dataset::load(dir.path()).unwrap_err().to_string();
    assert!(err.contains(&meta.display().to_string()), "{err}");
    assert!(err.contains("format version 7"), "{err}");
    assert!(err.contains("version 1"), "{err}");

    // An unknown scene.
    let scene = format!(
        "\"scene\": \"{}\"",
        dataset.scenes[dataset.trajectories[1].scene].name
    );
    std::fs::write(
        &meta,
        text.replacen(&scene, "\"scene\": \"nowhere_000001\"", 1),
    )
    .unwrap();
    let err = Dataset::load(dir.path()).unwrap_err();
    assert!(matches!(err, DatasetError::UnknownScene { .. }), "{err}");
    assert!(err.to_string().contains("nowhere_000001"), "{err}");

    // Invalid JSON.
    std::fs::write(&meta, &text[..text.len() / 2]).unwrap();
    let err = Dataset::load(dir.path()).unwrap_err();
    assert!(matches!(err, DatasetError::Json { .. }), "{err}");
    assert!(
        err.to_string().contains(&meta.display().to_string()),
        "{err}"
    );
    std::fs::write(&meta, &text).unwrap();
    Dataset::load(dir.path()).expect("the repaired dataset loads again");

    // No dataset.json: an interrupted collection.
    let index = dir.path().join("dataset.json");
    std::fs::remove_file(&index).unwrap();
    let err = Dataset::load(dir.path()).unwrap_err();
    assert!(matches!(err, DatasetError::NotADataset { .. }), "{err}");
    let err = err.to_string();
    assert!(
        err.contains(&index.display().to_string()) && err.contains("interrupted"),
        "{err}"
    );

    // Collecting into a folder that holds files is refused.
    let err = collect(&small_config(1), dir.path(), &Silent).unwrap_err();
    assert!(matches!(err, DatasetError::OutputNotEmpty { .. }), "{err}");
}

#[test]
fn failed_plans_are_skipped_and_infeasible_settings_fail() {
    // A tiny search budget makes the expert fail on longer episodes.
    let mut config = small_config(2);
    config.expert.max_expansions = 50;
    config.expert.fallback_max_expansions = 10;
    config.episodes_per_scene = 1;
    config.attempts_per_episode = 20;
    let dir = TempDir::new("rejects");
    let summary = collect(&config, dir.path(), &Silent).expect("collection succeeds");
    assert_eq!(summary.trajectories, 3);
    assert!(summary.rejected_episodes > 0, "{summary:?}");
    let dataset = Dataset::load(dir.path()).unwrap();
    assert_eq!(dataset.info.config.expert.max_expansions, 50);
    // The same rejections, counted the same way, with one thread.
    config.threads = 1;
    let again = TempDir::new("rejects1");
    let summary1 = collect(&config, again.path(), &Silent).unwrap();
    assert_eq!(summary1.rejected_episodes, summary.rejected_episodes);
    assert_eq!(
        std::fs::read(dir.path().join("dataset.json")).unwrap(),
        std::fs::read(again.path().join("dataset.json")).unwrap()
    );

    // Episodes longer than any scene: nothing to collect, and no dataset.json.
    let mut config = small_config(2);
    config.episode.min_geodesic = 500.0;
    config.episode.max_geodesic = 600.0;
    config.episode.max_attempts = 20;
    let dir = TempDir::new("infeasible");
    let err = collect(&config, dir.path(), &Silent).unwrap_err();
    assert!(
        matches!(
            err,
            DatasetError::NotEnoughTrajectories {
                got: 0,
                wanted: 3,
                ..
            }
        ),
        "{err}"
    );
    assert!(!dir.path().join("dataset.json").exists());
}

#[test]
fn recovery_starts_begin_next_to_a_wall_facing_it() {
    let mut config = small_config(2);
    config.recovery_starts = 1.0;
    let dir = TempDir::new("recovery");
    collect(&config, dir.path(), &Silent).expect("collection succeeds");
    let dataset = Dataset::load(dir.path()).unwrap();
    assert_eq!(dataset.info.config.recovery_starts, 1.0);
    let tolerance = ExpertConfig::default().goal_position_tolerance;
    for t in &dataset.trajectories {
        let world = dataset.world(t.scene).unwrap();
        let start = t.poses[0];
        let gap = world.clearance(start.position()) - world.robot().radius;
        assert!(
            (0.004..=0.26).contains(&gap),
            "{}: {gap} m from the wall",
            t.name
        );
        // Facing the wall: within 75° (and some slack for the gradient's change along the
        // move) of the direction to the nearest obstacle.
        let toward = -world
            .distance_field()
            .gradient(start.position())
            .normalize();
        let cos = start.heading().dot(toward);
        assert!(
            cos >= 75f32.to_radians().cos() - 0.15,
            "{}: cos {cos}",
            t.name
        );
        // The recorded start-goal distance is the moved start's.
        let geodesic = world
            .geodesic_distance(start.position(), t.goal.position())
            .unwrap();
        assert!((geodesic - t.geodesic_distance).abs() < 1e-4, "{}", t.name);
        // Still a demonstration that reaches the goal without touching anything.
        let (replayed, collisions) = expert::replay(&world, start, &t.commands).unwrap();
        assert_eq!(collisions, 0, "{}", t.name);
        assert!(replayed.last().unwrap().distance(&t.goal) <= tolerance + 1e-3);
    }
    // Out of range: a configuration error naming the field.
    config.recovery_starts = 1.5;
    let err = collect(&config, TempDir::new("recovery-bad").path(), &Silent).unwrap_err();
    assert!(
        matches!(&err, DatasetError::Config { field, .. } if field == "recovery_starts"),
        "{err}"
    );
}

#[test]
fn datasets_append_with_their_scenes() {
    let a_dir = collect_small("append-a", 0);
    let b_dir = TempDir::new("append-b");
    let mut config = small_config(0);
    config.seed = 4;
    collect(&config, b_dir.path(), &Silent).unwrap();
    let mut a = Dataset::load(a_dir.path()).unwrap();
    let b = Dataset::load(b_dir.path()).unwrap();
    let (na, frames) = (a.trajectories.len(), a.frames() + b.frames());
    a.append(b.clone()).unwrap();
    assert_eq!(a.trajectories.len(), na + b.trajectories.len());
    assert_eq!(a.frames(), frames);
    assert_eq!(a.info.frames, frames);
    assert_eq!(a.info.trajectories.len(), a.trajectories.len());
    assert_eq!(a.info.scenes.len(), a.scenes.len());
    // Every appended trajectory still points at its own scene.
    for (t, original) in a.trajectories[na..].iter().zip(&b.trajectories) {
        assert_eq!(
            a.scene_of(t).unwrap().name,
            b.scene_of(original).unwrap().name
        );
        assert_eq!(t.poses, original.poses);
    }
    // Other world settings or another frame size: refused, and nothing is added.
    let mut other_world = b.clone();
    other_world.info.config.world.robot.radius += 0.05;
    assert!(a.append(other_world).is_err());
    let mut smaller = b;
    smaller.resize([16, 16]).unwrap();
    assert!(a.append(smaller).is_err());
    assert_eq!(a.trajectories.len(), na + 3);
}

#[test]
fn given_starts_are_moved_out_of_contact_and_bad_ones_are_counted_or_refused() {
    use rand::SeedableRng;
    use roamflow::dataset::{StartState, unstuck};
    use roamflow_world::{Pose2, Split, World, WorldConfig, generate};

    let scene_seed = Split::Train.seed(5).unwrap();
    let world = World::new(
        generate(roamflow_world::SceneFamily::Apartment, scene_seed).unwrap(),
        WorldConfig::default(),
    )
    .unwrap();
    let episode = world
        .sample_episode(
            &Default::default(),
            &mut rand_chacha::ChaCha8Rng::seed_from_u64(1),
        )
        .unwrap();
    // The start pushed against the nearest wall, as a pinned robot would be.
    let radius = world.robot().radius;
    let p = episode.start.position();
    let away = world.distance_field().gradient(p).normalize();
    let touching = p - away * (world.clearance(p) - radius);
    let pinned = Pose2::new(touching.x, touching.y, episode.start.yaw);
    assert!(world.clearance(touching) - radius < 0.005);
    let moved = unstuck(&world, pinned).expect("room to move out");
    let gap = world.clearance(moved.position()) - radius;
    assert!((0.01..=0.03).contains(&gap), "{gap} m out of contact");
    assert_eq!(moved.yaw, pinned.yaw, "the heading is kept");
    assert_eq!(
        unstuck(&world, episode.start),
        Some(episode.start),
        "free poses stay"
    );

    let state = |start| StartState {
        scene_seed,
        start,
        goal: episode.goal,
    };
    let far_outside = Pose2::new(-50.0, -50.0, 0.0);
    let mut config = small_config(1);
    config.starts = vec![state(episode.start), state(pinned), state(far_outside)];
    let dir = TempDir::new("starts");
    let summary = collect(&config, dir.path(), &Silent).unwrap();
    assert_eq!((summary.trajectories, summary.rejected_episodes), (2, 1));
    let dataset = Dataset::load(dir.path()).unwrap();
    assert_eq!(dataset.trajectories[0].poses[0], episode.start);
    assert_eq!(dataset.trajectories[1].poses[0], moved);
    assert!(dataset.trajectories.iter().all(|t| t.goal == episode.goal));

    // Every state failing is an error, and so is a scene outside the split.
    config.starts = vec![state(far_outside)];
    let err = collect(&config, TempDir::new("starts-none").path(), &Silent).unwrap_err();
    assert!(
        matches!(err, DatasetError::NotEnoughTrajectories { got: 0, .. }),
        "{err}"
    );
    config.starts = vec![StartState {
        scene_seed: Split::Test.seed(0).unwrap(),
        ..state(episode.start)
    }];
    let err = collect(&config, TempDir::new("starts-split").path(), &Silent).unwrap_err();
    assert!(
        matches!(&err, DatasetError::Config { field, .. } if field == "starts"),
        "{err}"
    );
    config.starts = vec![state(Pose2::new(f32::NAN, 0.0, 0.0))];
    let err = collect(&config, TempDir::new("starts-nan").path(), &Silent).unwrap_err();
    assert!(
        matches!(&err, DatasetError::Config { field, .. } if field == "starts"),
        "{err}"
    );
}

#[test]
fn nearby_goals_give_one_state_several_demonstrations() {
    use roamflow::dataset::{NearbyGoalConfig, nearby_goal_starts};
    use roamflow_world::wrap_angle;

    let source = collect_small("nearby-source", 2);
    let dataset = Dataset::load(source.path()).unwrap();
    let config = NearbyGoalConfig {
        frame_every: 30,
        goals_per_state: 3,
        ..NearbyGoalConfig::default()
    };
    let starts = nearby_goal_starts(&dataset, &config).unwrap();
    assert_eq!(
        starts,
        nearby_goal_starts(&dataset, &config).unwrap(),
        "seeded"
    );
    let other = NearbyGoalConfig {
        seed: 1,
        ..config.clone()
    };
    assert_ne!(starts, nearby_goal_starts(&dataset, &other).unwrap());
    let states: usize = dataset
        .trajectories
        .iter()
        .map(|t| t.poses.len().div_ceil(config.frame_every))
        .sum();
    assert!(
        starts.len() >= 2 * states,
        "{} goals for {states} states",
        starts.len()
    );
    for s in &starts {
        let d = s.start.distance(&s.goal);
        assert!(
            (config.min_strides * config.stride_m - 1e-4
                ..=config.max_strides * config.stride_m + 1e-4)
                .contains(&d),
            "{d} m"
        );
        let way = (s.goal.y - s.start.y).atan2(s.goal.x - s.start.x);
        assert!(
            wrap_angle(s.goal.yaw - way).abs() <= config.heading_spread_deg.to_radians() + 1e-4
        );
        // Every state is a recorded pose.
        assert!(
            dataset
                .trajectories
                .iter()
                .any(|t| t.poses.contains(&s.start))
        );
    }
    // The expert demonstrates them: the same first view, several futures.
    let out = TempDir::new("nearby-demos");
    let collect_config = CollectConfig {
        starts: starts.clone(),
        ..small_config(2)
    };
    let summary = collect(&collect_config, out.path(), &Silent).unwrap();
    assert!(summary.trajectories * 10 >= starts.len() * 9, "{summary:?}");
    let demos = Dataset::load(out.path()).unwrap();
    let first = &demos.trajectories[0];
    let siblings: Vec<_> = demos
        .trajectories
        .iter()
        .filter(|t| t.poses[0] == first.poses[0])
        .collect();
    assert!(siblings.len() >= 2, "one state, several goals");
    assert!(
        siblings
            .iter()
            .all(|t| t.frames[0].rgb == first.frames[0].rgb)
    );
    assert!(
        siblings
            .iter()
            .any(|t| t.goal != first.goal && t.poses[5] != first.poses[5])
    );
    // Bad settings are refused.
    let zero = NearbyGoalConfig {
        goals_per_state: 0,
        ..config
    };
    assert!(nearby_goal_starts(&dataset, &zero).is_err());
}

#[test]
fn arrival_goals_lie_close_and_face_any_way() {
    // `collect --nearby-goals-from ... --nearby-min-strides 0.5 --nearby-max-strides 4
    // --nearby-heading-spread-deg 180`: goals at the robot's feet with an episode goal's
    // uniform heading, so that the expert demonstrates the final turn onto the goal pose.
    use roamflow::dataset::{NearbyGoalConfig, nearby_goal_starts};
    use roamflow_world::wrap_angle;

    let source = collect_small("arrival-source", 2);
    let dataset = Dataset::load(source.path()).unwrap();
    let config = NearbyGoalConfig {
        frame_every: 10,
        goals_per_state: 3,
        min_strides: 0.5,
        max_strides: 4.0,
        heading_spread_deg: 180.0,
        ..NearbyGoalConfig::default()
    };
    let starts = nearby_goal_starts(&dataset, &config).unwrap();
    assert!(starts.len() >= 20, "{} goals", starts.len());
    let mut turned_away = 0;
    for s in &starts {
        let d = s.start.distance(&s.goal);
        let (near, far) = (
            config.min_strides * config.stride_m,
            config.max_strides * config.stride_m,
        );
        assert!((near - 1e-4..=far + 1e-4).contains(&d), "{d} m");
        let way = (s.goal.y - s.start.y).atan2(s.goal.x - s.start.x);
        if wrap_angle(s.goal.yaw - way).abs() > std::f32::consts::FRAC_PI_2 {
            turned_away += 1;
        }
    }
    // Uniform headings face away from the way there about half the time; the default
    // spread (30°) never does.
    assert!(
        turned_away * 5 >= starts.len(),
        "{turned_away} of {} goals face away",
        starts.len()
    );
}
