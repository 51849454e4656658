//! Loading a dataset into memory, with every check that makes a broken file an error.

use std::collections::{HashMap, HashSet};
use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use roamflow_world::{CameraConfig, Pose2, World, scene::Scene};

use super::error::DatasetError;
use super::format::{
    DEPTH_DIR, DatasetInfo, INDEX_FILE, META_FILE, RGB_DIR, TrajectoryMeta, decode_depth,
    decode_rgb, depth_to_mm, frame_file, mm_to_depth, read_versioned, scene_path,
};
use super::resize::{check_size, resize_frame};

/// One RGB-D frame.
///
/// Depth stays in the dataset's own encoding, whole millimetres in a `u16`: half the memory
/// of metres in `f32` (a loaded 96x96 training set of 300,000 frames takes 14 GB instead of
/// 20), and [`Frame::depth_m`] gives back exactly the metres a decoder to `f32` would.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Colour, `height x width x 3` (HWC), row-major, row 0 at the top.
    pub rgb: Vec<u8>,
    /// Depth in millimetres, `height x width`, row-major; 0 where nothing was seen.
    pub depth_mm: Vec<u16>,
}

impl Frame {
    /// A frame from colour and depth in metres (rounded to the millimetre, as stored).
    pub fn from_metres(rgb: Vec<u8>, depth: &[f32]) -> Frame {
        Frame {
            rgb,
            depth_mm: depth.iter().map(|&d| depth_to_mm(d)).collect(),
        }
    }

    /// Depth in metres, `height x width`, row-major; 0 where nothing was seen.
    pub fn depth_m(&self) -> Vec<f32> {
        self.depth_mm.iter().map(|&mm| mm_to_depth(mm)).collect()
    }
}

/// A scene of the dataset.
#[derive(Clone, Debug)]
pub struct SceneRecord {
    /// Its name, e.g. `apartment_000123`.
    pub name: String,
    /// The scene, enough to rebuild the [`World`] and its distance field.
    pub scene: Scene,
}

/// One expert demonstration: `poses[k]` is where `frames[k]` was seen, at
/// `timestamps[k]`, and `commands[k]` drives `poses[k]` to `poses[k + 1]`.
#[derive(Clone, Debug)]
pub struct Trajectory {
    /// Folder name, e.g. `apartment_000123_01`.
    pub name: String,
    /// Index into [`Dataset::scenes`].
    pub scene: usize,
    /// Robot pose of every frame.
    pub poses: Vec<Pose2>,
    /// Seconds of every frame (`k * dt`).
    pub timestamps: Vec<f64>,
    /// `(v, ω)` in m/s and rad/s; one fewer than poses.
    pub commands: Vec<(f32, f32)>,
    /// One frame per pose; the last is the goal image.
    pub frames: Vec<Frame>,
    /// The camera; after resizing, `width` and `height` are the new size (the field of
    /// view is kept).
    pub camera: CameraConfig,
    /// Control period in seconds.
    pub dt: f32,
    /// The episode's goal pose (the final pose is within the expert's tolerance of it).
    pub goal: Pose2,
    /// Shortest-path start-goal distance in metres.
    pub geodesic_distance: f32,
    /// Metres the expert travels.
    pub length: f32,
}

impl Trajectory {
    /// The goal image: the last frame (`None` only for an empty trajectory).
    pub fn goal_frame(&self) -> Option<&Frame> {
        self.frames.last()
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// `[height, width]` of the frames.
    pub fn image_size(&self) -> [usize; 2] {
        [self.camera.height, self.camera.width]
    }
}

/// A dataset in memory.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The folder it was loaded from.
    pub root: PathBuf,
    /// `dataset.json`.
    pub info: DatasetInfo,
    /// The scenes, in `dataset.json` order.
    pub scenes: Vec<SceneRecord>,
    /// The trajectories, in `dataset.json` order.
    pub trajectories: Vec<Trajectory>,
}

impl Dataset {
    /// Reads a dataset with all its frames.
    ///
    /// Every file is checked: a missing `dataset.json` (an interrupted collection), another
    /// format version, JSON that does not parse, a PNG that does not decode or has the
    /// wrong size or pixel format, frame counts that differ from the poses, an unknown
    /// scene or a non-finite number are errors that name the file.
    pub fn load(root: impl AsRef<Path>) -> Result<Dataset, DatasetError> {
        load(root.as_ref(), None)
    }

    /// [`Dataset::load`], with every frame resampled to `size = [height, width]` while
    /// decoding (see [`resize_frame`]).
    pub fn load_resized(root: impl AsRef<Path>, size: [usize; 2]) -> Result<Dataset, DatasetError> {
        check_size(size)?;
        load(root.as_ref(), Some(size))
    }

    /// Resamples every frame to `size = [height, width]` in place.
    pub fn resize(&mut self, size: [usize; 2]) -> Result<(), DatasetError> {
        check_size(size)?;
        for t in &mut self.trajectories {
            resize_trajectory(t, size)?;
        }
        Ok(())
    }

    /// Adds `other`'s scenes and trajectories after this dataset's (to train on several
    /// collections at once), and their names and frames to [`Dataset::info`] (whose
    /// `config` stays this dataset's). Both must have the same frame size and world
    /// settings (the robot and the distance field, which [`Dataset::world`] rebuilds from
    /// this dataset's settings).
    pub fn append(&mut self, other: Dataset) -> Result<(), DatasetError> {
        let mismatch = |reason: String| DatasetError::Invalid {
            path: other.root.clone(),
            reason,
        };
        if other.image_size() != self.image_size() {
            return Err(mismatch(format!(
                "its frames are {:?}, the others {:?}",
                other.image_size(),
                self.image_size()
            )));
        }
        if other.info.config.world != self.info.config.world {
            return Err(mismatch(format!(
                "its world settings differ from those of {}",
                self.root.display()
            )));
        }
        let offset = self.scenes.len();
        self.info.trajectories.extend(other.info.trajectories);
        self.info.scenes.extend(other.info.scenes);
        self.info.frames += other.info.frames;
        self.scenes.extend(other.scenes);
        self.trajectories
            .extend(other.trajectories.into_iter().map(|mut t| {
                t.scene += offset;
                t
            }));
        Ok(())
    }

    /// Total number of frames.
    pub fn frames(&self) -> usize {
        self.trajectories.iter().map(Trajectory::len).sum()
    }

    /// `[height, width]` of the frames (the same for every trajectory).
    pub fn image_size(&self) -> [usize; 2] {
        self.trajectories.first().map_or(
            [
                self.info.config.camera.height,
                self.info.config.camera.width,
            ],
            Trajectory::image_size,
        )
    }

    /// The scene of a trajectory.
    pub fn scene_of(&self, trajectory: &Trajectory) -> Option<&SceneRecord> {
        self.scenes.get(trajectory.scene)
    }

    /// Rebuilds the [`World`] of scene `index` with the collection's world settings (for
    /// the distance field, collision checks or geodesics).
    pub fn world(&self, index: usize) -> Result<World, DatasetError> {
        let record = self.scenes.get(index).ok_or_else(|| DatasetError::Config {
            field: "scene index".into(),
            reason: format!("{index} is past the {} scenes", self.scenes.len()),
        })?;
        World::new(record.scene.clone(), self.info.config.world).map_err(|source| {
            DatasetError::Scene {
                path: scene_path(&self.root, &record.name),
                source,
            }
        })
    }
}

fn resize_trajectory(t: &mut Trajectory, size: [usize; 2]) -> Result<(), DatasetError> {
    let from = t.image_size();
    for f in &mut t.frames {
        *f = resize_frame(f, from, size)?;
    }
    t.camera.height = size[0];
    t.camera.width = size[1];
    Ok(())
}

/// A name that is one plain path component, so a crafted index cannot point elsewhere.
fn check_name(index: &Path, what: &str, name: &str) -> Result<(), DatasetError> {
    let mut components = Path::new(name).components();
    match (components.next(), components.next()) {
        (Some(Component::Normal(_)), None) => Ok(()),
        _ => Err(DatasetError::Invalid {
            path: index.to_path_buf(),
            reason: format!("{what} name `{name}` is not a plain folder name"),
        }),
    }
}

fn load(root: &Path, size: Option<[usize; 2]>) -> Result<Dataset, DatasetError> {
    let index = root.join(INDEX_FILE);
    match std::fs::metadata(&index) {
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(DatasetError::NotADataset { path: index });
        }
        Err(e) => return Err(DatasetError::io(&index, e)),
    }
    let info: DatasetInfo = read_versioned(&index)?;
    for (what, names) in [("scene", &info.scenes), ("trajectory", &info.trajectories)] {
        let mut seen = HashSet::new();
        for name in names {
            check_name(&index, what, name)?;
            if !seen.insert(name) {
                return Err(DatasetError::Invalid {
                    path: index.clone(),
                    reason: format!("{what} `{name}` is listed twice"),
                });
            }
        }
    }

    let mut scenes = Vec::with_capacity(info.scenes.len());
    for name in &info.scenes {
        let path = scene_path(root, name);
        let scene = Scene::load(&path).map_err(|source| DatasetError::Scene { path, source })?;
        scenes.push(SceneRecord {
            name: name.clone(),
            scene,
        });
    }
    let scene_index: HashMap<&str, usize> = info
        .scenes
        .iter()
        .enumerate()
        .map(|(i, n)| (n.as_str(), i))
        .collect();

    let trajectories = load_parallel(root, &info, &scene_index, size)?;
    let frames: usize = trajectories.iter().map(Trajectory::len).sum();
    if frames != info.frames {
        return Err(DatasetError::Invalid {
            path: index,
            reason: format!(
                "lists {} frames in total but the trajectories hold {frames}",
                info.frames
            ),
        });
    }
    Ok(Dataset {
        root: root.to_path_buf(),
        info,
        scenes,
        trajectories,
    })
}

/// Decodes trajectories on all cores; the error of the first failing trajectory (in
/// index order among those tried) is returned.
fn load_parallel(
    root: &Path,
    info: &DatasetInfo,
    scenes: &HashMap<&str, usize>,
    size: Option<[usize; 2]>,
) -> Result<Vec<Trajectory>, DatasetError> {
    let n = info.trajectories.len();
    let threads = std::thread::available_parallelism()
        .map_or(1, |t| t.get())
        .min(n)
        .max(1);
    let next = AtomicUsize::new(0);
    let failed = AtomicBool::new(false);
    let work = || {
        let mut done = Vec::new();
        while !failed.load(Ordering::Relaxed) {
            let i = next.fetch_add(1, Ordering::Relaxed);
            let Some(name) = info.trajectories.get(i) else {
                break;
            };
            let result = load_trajectory(root, name, info, scenes, size);
            failed.fetch_or(result.is_err(), Ordering::Relaxed);
            done.push((i, result));
        }
        done
    };
    let mut results: Vec<(usize, Result<Trajectory, DatasetError>)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads).map(|_| s.spawn(work)).collect();
        handles
            .into_iter()
            .flat_map(|h| {
                h.join().unwrap_or_else(|_| {
                    vec![(
                        0,
                        Err(DatasetError::Invalid {
                            path: root.to_path_buf(),
                            reason: "a loading thread panicked".into(),
                        }),
                    )]
                })
            })
            .collect()
    });
    results.sort_by_key(|(i, _)| *i);
    results.into_iter().map(|(_, r)| r).collect()
}

fn load_trajectory(
    root: &Path,
    name: &str,
    info: &DatasetInfo,
    scenes: &HashMap<&str, usize>,
    size: Option<[usize; 2]>,
) -> Result<Trajectory, DatasetError> {
    let dir = root.join(name);
    let meta_path = dir.join(META_FILE);
    let meta: TrajectoryMeta = read_versioned(&meta_path)?;
    let invalid = |reason: String| DatasetError::Invalid {
        path: meta_path.clone(),
        reason,
    };
    let scene = *scenes
        .get(meta.scene.as_str())
        .ok_or_else(|| DatasetError::UnknownScene {
            path: meta_path.clone(),
            scene: meta.scene.clone(),
        })?;
    let n = meta.poses.len();
    if n == 0 {
        return Err(invalid("has no poses".into()));
    }
    if meta.frames != n || meta.timestamps.len() != n || meta.commands.len() + 1 != n {
        return Err(invalid(format!(
            "{n} poses need {n} frames, {n} timestamps and {} commands; found {}, {} and {}",
            n - 1,
            meta.frames,
            meta.timestamps.len(),
            meta.commands.len()
        )));
    }
    let non_finite = |what, index| DatasetError::NonFinite {
        path: meta_path.clone(),
        what,
        index,
    };
    if let Some(i) = meta
        .poses
        .iter()
        .position(|p| !p.iter().all(|v| v.is_finite()))
    {
        return Err(non_finite("pose", i));
    }
    if let Some(i) = meta.timestamps.iter().position(|t| !t.is_finite()) {
        return Err(non_finite("timestamp", i));
    }
    if let Some(i) = meta
        .commands
        .iter()
        .position(|c| !c.iter().all(|v| v.is_finite()))
    {
        return Err(non_finite("command", i));
    }
    for (what, pose) in [("start", meta.start), ("goal", meta.goal)] {
        if !pose.is_finite() {
            return Err(invalid(format!("non-finite {what} pose {pose:?}")));
        }
    }
    meta.camera
        .validate()
        .map_err(|e| invalid(format!("camera: {e}")))?;
    let (w, h) = (meta.camera.width, meta.camera.height);
    let expected = &info.config.camera;
    if (w, h) != (expected.width, expected.height) {
        return Err(invalid(format!(
            "camera is {w}x{h} but dataset.json says {}x{}",
            expected.width, expected.height
        )));
    }

    for sub in [RGB_DIR, DEPTH_DIR] {
        let path = dir.join(sub);
        let found = count_png(&path)?;
        if found != n {
            return Err(DatasetError::FrameCount {
                path,
                expected: n,
                found,
            });
        }
    }
    let mut frames = Vec::with_capacity(n);
    for k in 0..n {
        let file = frame_file(k);
        let rgb = decode_rgb(&dir.join(RGB_DIR).join(&file), w, h)?;
        let depth_mm = decode_depth(&dir.join(DEPTH_DIR).join(&file), w, h)?;
        let frame = Frame { rgb, depth_mm };
        frames.push(match size {
            Some(size) => resize_frame(&frame, [h, w], size)?,
            None => frame,
        });
    }
    let mut camera = meta.camera;
    if let Some([th, tw]) = size {
        camera.height = th;
        camera.width = tw;
    }
    Ok(Trajectory {
        name: name.to_string(),
        scene,
        poses: meta
            .poses
            .iter()
            .map(|&[x, y, yaw]| Pose2::new(x, y, yaw))
            .collect(),
        timestamps: meta.timestamps,
        commands: meta.commands.iter().map(|&[v, w]| (v, w)).collect(),
        frames,
        camera,
        dt: meta.dt,
        goal: meta.goal,
        geodesic_distance: meta.geodesic_distance,
        length: meta.length,
    })
}

fn count_png(dir: &Path) -> Result<usize, DatasetError> {
    let entries = std::fs::read_dir(dir).map_err(|e| DatasetError::io(dir, e))?;
    let mut count = 0;
    for entry in entries {
        let entry = entry.map_err(|e| DatasetError::io(dir, e))?;
        count += usize::from(entry.path().extension().is_some_and(|e| e == "png"));
    }
    Ok(count)
}
