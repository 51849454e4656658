//! [`collect`]: the worker threads that take scenes in turn, and the index written last.

use std::path::Path;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Instant;

use roamflow_world::HybridAStar;

use super::config::{CollectConfig, config_error};
use super::order::{SceneOrder, Scenes, group_by_scene};
use super::outcome::{CollectSummary, SceneOutcome, assemble, remove_unused};
use super::scene::run_scene;
use crate::dataset::error::DatasetError;
use crate::dataset::format::{
    CREATED_BY, DatasetInfo, FORMAT_VERSION, INDEX_FILE, SCENES_DIR, to_json, write_atomic,
};
use crate::progress::Progress;

pub(super) struct Shared<'a> {
    pub(super) config: &'a CollectConfig,
    pub(super) out: &'a Path,
    pub(super) planner: HybridAStar,
    pub(super) scenes: Scenes,
    max_scenes: usize,
    next: AtomicUsize,
    pub(super) abort: AtomicBool,
    pub(super) written: AtomicUsize,
    outcomes: Mutex<Vec<Option<SceneOutcome>>>,
    pub(super) progress: &'a dyn Progress,
}

impl Shared<'_> {
    fn outcomes(&self) -> std::sync::MutexGuard<'_, Vec<Option<SceneOutcome>>> {
        // A panicking worker cannot leave the list half-updated; keep going.
        self.outcomes.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// How many trajectories scene `k` must still supply, once every scene before it has
    /// finished; `None` while some are running.
    pub(super) fn needed_from(&self, k: usize) -> Option<usize> {
        let outcomes = self.outcomes();
        let mut before = 0;
        for o in &outcomes[..k] {
            before += o.as_ref()?.trajectories.len();
        }
        Some(self.config.target().saturating_sub(before))
    }

    /// Whether the finished prefix of scenes already holds enough trajectories.
    fn prefix_done(&self) -> bool {
        let mut total = 0;
        for o in self.outcomes().iter() {
            let Some(o) = o else { return false };
            total += o.trajectories.len();
            if total >= self.config.target() {
                return true;
            }
        }
        false
    }
}

/// Collects `config.episodes` expert trajectories into `out_dir` (created if missing, and
/// required to be empty) and writes `dataset.json` last.
///
/// Scene `k` is the split index `(a + k b) mod n` (see the format documentation), its
/// episodes come from a generator keyed by `(seed, family, scene seed)`, and the dataset is
/// the first `episodes` trajectories in (scene, episode) order; so a configuration gives
/// byte-identical files for any number of threads. Failed plans and colliding replays are
/// skipped and counted; scenes that fail to build are skipped. The trajectories written
/// so far are reported to `progress` (from the worker threads).
pub fn collect(
    config: &CollectConfig,
    out_dir: impl AsRef<Path>,
    progress: &dyn Progress,
) -> Result<CollectSummary, DatasetError> {
    let started = Instant::now();
    config.validate()?;
    let out = out_dir.as_ref();
    prepare_output(out)?;

    let planner = HybridAStar::new(config.expert.clone()).map_err(config_error)?;
    let seeds = config.split.seeds();
    let n = seeds.end - seeds.start;
    let (scenes, scenes_needed, max_scenes) = if config.starts.is_empty() {
        let needed = config.episodes.div_ceil(config.per_scene());
        // Room for scenes that fail; beyond it the settings are taken to be infeasible.
        let max = (needed.saturating_mul(2).saturating_add(8) as u64).min(n) as usize;
        (Scenes::Drawn(SceneOrder::new(config.seed, n)), needed, max)
    } else {
        let groups = group_by_scene(&config.starts);
        let count = groups.len();
        (Scenes::Given(groups), count, count)
    };
    let threads = match config.threads {
        0 => std::thread::available_parallelism().map_or(1, |t| t.get()),
        t => t,
    }
    .min(scenes_needed)
    .max(1);
    progress.start(config.target() as u64, 0);

    let shared = Shared {
        config,
        out,
        planner,
        scenes,
        max_scenes,
        next: AtomicUsize::new(0),
        abort: AtomicBool::new(false),
        written: AtomicUsize::new(0),
        outcomes: Mutex::new(vec![None; max_scenes]),
        progress,
    };
    let results: Vec<Result<(), DatasetError>> = std::thread::scope(|s| {
        let workers: Vec<_> = (0..threads).map(|_| s.spawn(|| worker(&shared))).collect();
        workers
            .into_iter()
            .map(|w| {
                w.join().unwrap_or_else(|_| {
                    Err(DatasetError::Invalid {
                        path: out.to_path_buf(),
                        reason: "a collection worker panicked".into(),
                    })
                })
            })
            .collect()
    });
    progress.finish();
    for r in results {
        r?;
    }

    let outcomes = shared
        .outcomes
        .into_inner()
        .unwrap_or_else(|e| e.into_inner());
    let assembled = assemble(config, &outcomes);
    remove_unused(out, &outcomes, &assembled)?;
    // Drawn episodes must all be there; given starts may fail one by one (counted as
    // rejected), but not all of them.
    let wanted = if config.starts.is_empty() {
        config.episodes
    } else {
        1
    };
    if assembled.trajectories.len() < wanted {
        return Err(DatasetError::NotEnoughTrajectories {
            wanted,
            got: assembled.trajectories.len(),
            scenes: outcomes.iter().flatten().count(),
        });
    }
    let info = DatasetInfo {
        format_version: FORMAT_VERSION,
        created_by: CREATED_BY.into(),
        config: config.clone(),
        trajectories: assembled.trajectories.clone(),
        scenes: assembled.scenes.clone(),
        frames: assembled.frames,
    };
    let index = out.join(INDEX_FILE);
    let json = to_json(&info).map_err(|source| DatasetError::Json {
        path: index.clone(),
        source,
    })?;
    write_atomic(&index, json.as_bytes())?;
    Ok(CollectSummary {
        trajectories: assembled.trajectories.len(),
        frames: assembled.frames,
        scenes: assembled.scenes.len(),
        rejected_episodes: assembled.rejected,
        seconds: started.elapsed().as_secs_f64(),
    })
}

fn prepare_output(out: &Path) -> Result<(), DatasetError> {
    match std::fs::read_dir(out) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                return Err(DatasetError::OutputNotEmpty {
                    path: out.to_path_buf(),
                });
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(DatasetError::io(out, e)),
    }
    let scenes = out.join(SCENES_DIR);
    std::fs::create_dir_all(&scenes).map_err(|e| DatasetError::io(&scenes, e))
}

fn worker(shared: &Shared<'_>) -> Result<(), DatasetError> {
    loop {
        if shared.abort.load(Ordering::Relaxed) {
            return Ok(());
        }
        let k = shared.next.fetch_add(1, Ordering::Relaxed);
        if k >= shared.max_scenes || shared.prefix_done() {
            return Ok(());
        }
        match run_scene(shared, k) {
            Ok(outcome) => shared.outcomes()[k] = Some(outcome),
            Err(e) => {
                shared.abort.store(true, Ordering::Relaxed);
                return Err(e);
            }
        }
    }
}
