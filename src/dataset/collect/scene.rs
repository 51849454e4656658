//! One scene's part of a collection: its demonstrations rendered and written, trajectory
//! by trajectory.

use std::sync::atomic::Ordering;

use roamflow_world::{Camera, RgbdFrame, World, generate};

use super::demos::{Demo, demonstrate, demonstrate_from};
use super::order::{Scenes, scene_rng};
use super::outcome::{SceneOutcome, TrajRecord};
use super::workers::Shared;
use crate::dataset::error::DatasetError;
use crate::dataset::format::{
    DEPTH_DIR, FORMAT_VERSION, META_FILE, RGB_DIR, TrajectoryMeta, encode_depth, encode_rgb,
    frame_file, scene_name, scene_path, to_json, trajectory_name, write_atomic,
};

pub(super) fn run_scene(shared: &Shared<'_>, k: usize) -> Result<SceneOutcome, DatasetError> {
    let config = shared.config;
    let world_error = |context: String| move |source| DatasetError::World { context, source };
    let (scene_seed, given) = match &shared.scenes {
        Scenes::Drawn(order) => (
            config
                .split
                .seed(order.index(k))
                .map_err(world_error(format!("scene {k}")))?,
            None,
        ),
        Scenes::Given(groups) => (groups[k].0, Some(groups[k].1.as_slice())),
    };
    let name = scene_name(config.family, scene_seed);
    let mut outcome = SceneOutcome {
        name: name.clone(),
        trajectories: Vec::new(),
        rejected: 0,
    };
    // A scene the generator or the world rejects is skipped, not fatal.
    let Ok(scene) = generate(config.family, scene_seed) else {
        return Ok(outcome);
    };
    let scene_json = scene.to_json();
    let Ok(world) = World::new(scene, config.world) else {
        return Ok(outcome);
    };
    let camera = Camera::new(world.scene(), config.camera)
        .map_err(world_error(format!("camera for scene {name}")))?;
    let mut rng = scene_rng(config.seed, config.family, scene_seed);
    let mut given = given.map(|starts| starts.iter());
    let target = config.per_scene();
    let mut draws = 0;
    while !shared.abort.load(Ordering::Relaxed) {
        let demo = match &mut given {
            // Every given state once.
            Some(starts) => match starts.next() {
                Some(start) => demonstrate_from(&world, &shared.planner, start),
                None => break,
            },
            // Drawn episodes until the scene's share is written or its draws run out.
            None => {
                if outcome.trajectories.len() >= target
                    || draws >= target * config.attempts_per_episode
                    || shared
                        .needed_from(k)
                        .is_some_and(|needed| outcome.trajectories.len() >= needed)
                {
                    break;
                }
                draws += 1;
                demonstrate(&world, &shared.planner, config, &mut rng)
            }
        };
        match demo {
            Some(demo) => record(
                shared,
                &mut outcome,
                &scene_json,
                scene_seed,
                &camera,
                &demo,
            )?,
            None => outcome.rejected += 1,
        }
    }
    Ok(outcome)
}

/// Writes `demo` as the scene's next trajectory (and the scene file with its first).
fn record(
    shared: &Shared<'_>,
    outcome: &mut SceneOutcome,
    scene_json: &str,
    scene_seed: u64,
    camera: &Camera,
    demo: &Demo,
) -> Result<(), DatasetError> {
    if outcome.trajectories.is_empty() {
        write_atomic(
            &scene_path(shared.out, &outcome.name),
            scene_json.as_bytes(),
        )?;
    }
    let traj = trajectory_name(&outcome.name, outcome.trajectories.len());
    let frames = write_trajectory(shared, &traj, &outcome.name, scene_seed, camera, demo)?;
    outcome.trajectories.push(TrajRecord {
        name: traj,
        frames,
        rejected_before: outcome.rejected,
    });
    let written = shared.written.fetch_add(1, Ordering::Relaxed) + 1;
    shared.progress.advance(
        written.min(shared.config.target()) as u64,
        &format!("last from {}", outcome.name),
    );
    Ok(())
}

/// Renders and writes one trajectory folder; `meta.json` goes last. Returns the frames.
fn write_trajectory(
    shared: &Shared<'_>,
    traj: &str,
    scene: &str,
    scene_seed: u64,
    camera: &Camera,
    demo: &Demo,
) -> Result<usize, DatasetError> {
    let config = shared.config;
    let dir = shared.out.join(traj);
    for sub in [RGB_DIR, DEPTH_DIR] {
        let path = dir.join(sub);
        std::fs::create_dir_all(&path).map_err(|e| DatasetError::io(&path, e))?;
    }
    let (w, h) = (config.camera.width, config.camera.height);
    let mut frame = RgbdFrame::new(w, h, config.camera.max_depth);
    for (k, &pose) in demo.poses.iter().enumerate() {
        camera
            .render_into(pose, &mut frame)
            .map_err(|source| DatasetError::World {
                context: format!("rendering frame {k} of {traj}"),
                source,
            })?;
        let rgb_path = dir.join(RGB_DIR).join(frame_file(k));
        let bytes = encode_rgb(&rgb_path, frame.rgb(), w, h)?;
        std::fs::write(&rgb_path, bytes).map_err(|e| DatasetError::io(&rgb_path, e))?;
        let depth_path = dir.join(DEPTH_DIR).join(frame_file(k));
        let bytes = encode_depth(&depth_path, frame.depth(), w, h)?;
        std::fs::write(&depth_path, bytes).map_err(|e| DatasetError::io(&depth_path, e))?;
    }
    let dt = config.world.robot.dt;
    let dt64 = decimal_f64(dt);
    let meta = TrajectoryMeta {
        format_version: FORMAT_VERSION,
        scene: scene.into(),
        family: config.family,
        scene_seed,
        camera: config.camera,
        dt,
        start: demo.episode.start,
        goal: demo.episode.goal,
        geodesic_distance: demo.episode.geodesic_distance,
        length: demo.plan.length,
        poses: demo.poses.iter().map(|p| [p.x, p.y, p.yaw]).collect(),
        // Rounded to nanoseconds so that 3 * 0.1 is written as 0.3.
        timestamps: (0..demo.poses.len())
            .map(|k| (k as f64 * dt64 * 1e9).round() / 1e9)
            .collect(),
        commands: demo.plan.commands.iter().map(|&(v, w)| [v, w]).collect(),
        frames: demo.poses.len(),
    };
    let path = dir.join(META_FILE);
    let json = to_json(&meta).map_err(|source| DatasetError::Json {
        path: path.clone(),
        source,
    })?;
    write_atomic(&path, json.as_bytes())?;
    Ok(demo.poses.len())
}

/// The f32 control period as the decimal f64 it was written as (0.1, not 0.100000001).
fn decimal_f64(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(x as f64)
}
