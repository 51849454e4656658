//! What the scenes produced, and the dataset assembled from them: the first trajectories
//! in (scene, episode) order, whatever the number of threads.

use std::collections::HashSet;
use std::path::Path;

use super::config::CollectConfig;
use crate::dataset::error::DatasetError;
use crate::dataset::format::scene_path;

/// What a collection produced.
#[derive(Clone, Debug, PartialEq)]
pub struct CollectSummary {
    /// Trajectories written (always the configured `episodes`).
    pub trajectories: usize,
    /// Frames written over all trajectories.
    pub frames: usize,
    /// Scenes that contributed at least one trajectory.
    pub scenes: usize,
    /// Episode draws rejected (sampling or planning failed, or the replay collided)
    /// among the scenes and draws that produced the dataset.
    pub rejected_episodes: usize,
    /// Wall-clock seconds.
    pub seconds: f64,
}

impl std::fmt::Display for CollectSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} trajectories, {} frames from {} scenes ({} episodes rejected) in {:.1} s \
             ({:.0} frames/s)",
            self.trajectories,
            self.frames,
            self.scenes,
            self.rejected_episodes,
            self.seconds,
            self.frames as f64 / self.seconds.max(1e-9)
        )
    }
}

/// One written trajectory.
#[derive(Clone, Debug)]
pub(super) struct TrajRecord {
    pub(super) name: String,
    pub(super) frames: usize,
    /// Rejected draws in this scene before this trajectory.
    pub(super) rejected_before: usize,
}

/// What one scene produced. Deterministic given the configuration and `k`, except that
/// it may stop early once the trajectories before it are known to suffice.
#[derive(Clone, Debug)]
pub(super) struct SceneOutcome {
    pub(super) name: String,
    pub(super) trajectories: Vec<TrajRecord>,
    pub(super) rejected: usize,
}

/// The dataset: the first `episodes` trajectories in (scene, episode) order.
pub(super) struct Assembled {
    pub(super) trajectories: Vec<String>,
    pub(super) scenes: Vec<String>,
    pub(super) frames: usize,
    pub(super) rejected: usize,
}

pub(super) fn assemble(config: &CollectConfig, outcomes: &[Option<SceneOutcome>]) -> Assembled {
    let mut a = Assembled {
        trajectories: Vec::new(),
        scenes: Vec::new(),
        frames: 0,
        rejected: 0,
    };
    let mut remaining = config.target();
    for outcome in outcomes {
        let Some(o) = outcome else { break };
        if remaining == 0 {
            break;
        }
        let take = o.trajectories.len().min(remaining);
        // The last scene may have stopped early; count only what led to its kept
        // trajectories so that the number does not depend on timing.
        a.rejected += if take == remaining && take > 0 {
            o.trajectories[take - 1].rejected_before
        } else {
            o.rejected
        };
        remaining -= take;
        if take > 0 {
            a.scenes.push(o.name.clone());
        }
        for t in &o.trajectories[..take] {
            a.trajectories.push(t.name.clone());
            a.frames += t.frames;
        }
    }
    a
}

/// Deletes trajectory folders and scene files written beyond the dataset.
pub(super) fn remove_unused(
    out: &Path,
    outcomes: &[Option<SceneOutcome>],
    kept: &Assembled,
) -> Result<(), DatasetError> {
    let trajectories: HashSet<&str> = kept.trajectories.iter().map(String::as_str).collect();
    let scenes: HashSet<&str> = kept.scenes.iter().map(String::as_str).collect();
    for o in outcomes.iter().flatten() {
        for t in &o.trajectories {
            if !trajectories.contains(t.name.as_str()) {
                let dir = out.join(&t.name);
                std::fs::remove_dir_all(&dir).map_err(|e| DatasetError::io(&dir, e))?;
            }
        }
        if !o.trajectories.is_empty() && !scenes.contains(o.name.as_str()) {
            let path = scene_path(out, &o.name);
            std::fs::remove_file(&path).map_err(|e| DatasetError::io(&path, e))?;
        }
    }
    Ok(())
}
