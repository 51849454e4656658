//! Several `navigate` runs of one agent (other seeds of the same benchmark) read as one run,
//! and the check that a comparison pairs the same episodes.
//!
//! Pooling renumbers the `k`-th run's episode `i` to `k * stride + i`. Both sides of a
//! comparison must use the same stride and list their runs in the same seed order, so that
//! the pooled indices still pair an episode with itself; [`mismatched_episodes`] says
//! where they do not.

use super::record::EpisodeResult;

/// The renumbering stride for runs whose largest episode index is `max_episode`: the next
/// multiple of 100 above it, so that runs whose indices are all below 100 follow the
/// results' "seed k renumbered +100 k". `None` if that overflows.
pub fn pool_stride(max_episode: usize) -> Option<usize> {
    (max_episode / 100).checked_add(1)?.checked_mul(100)
}

/// The episodes of `runs` as one run, the `k`-th run's episode `i` renumbered
/// `k * stride + i`. `stride` must exceed every episode index (see [`pool_stride`]);
/// `None` when one does not (two runs' episodes would then share an index) or when a new
/// index overflows. Indices stay unique if they were unique within each run.
pub fn pool_runs(runs: Vec<Vec<EpisodeResult>>, stride: usize) -> Option<Vec<EpisodeResult>> {
    let mut pooled = Vec::with_capacity(runs.iter().map(Vec::len).sum());
    for (k, run) in runs.into_iter().enumerate() {
        let offset = k.checked_mul(stride)?;
        for mut r in run {
            if r.episode >= stride {
                return None;
            }
            r.episode = r.episode.checked_add(offset)?;
            pooled.push(r);
        }
    }
    Some(pooled)
}

/// The episode indices both runs hold whose episodes differ: another scene (name or
/// generator seed), start or goal (any coordinate by more than a millimetre, or the yaw by
/// more than a milliradian, unwrapped: the same run writes the same float). A paired
/// comparison is only meaningful where this is empty.
pub fn mismatched_episodes(a: &[EpisodeResult], b: &[EpisodeResult]) -> Vec<usize> {
    let by_episode: std::collections::HashMap<usize, &EpisodeResult> =
        b.iter().map(|r| (r.episode, r)).collect();
    let close = |p: &roamflow_world::Pose2, q: &roamflow_world::Pose2| {
        (p.x - q.x).abs() <= 1e-3 && (p.y - q.y).abs() <= 1e-3 && (p.yaw - q.yaw).abs() <= 1e-3
    };
    let mut mismatched: Vec<usize> = a
        .iter()
        .filter_map(|ra| {
            let rb = by_episode.get(&ra.episode)?;
            let same = ra.scene == rb.scene
                && ra.scene_seed == rb.scene_seed
                && close(&ra.start, &rb.start)
                && close(&ra.goal, &rb.goal);
            (!same).then_some(ra.episode)
        })
        .collect();
    mismatched.sort_unstable();
    mismatched
}
