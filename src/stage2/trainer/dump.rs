//! `train_rl --dump-rollouts DIR`: each rollout's transitions as the critic saw them, for
//! studying offline what predicts the returns (the critic of sessions 33–34 explained
//! little of them). Per iteration `i`:
//!
//! - `iter-NNNNNN.csv`: one row per transition, in rollout order (an episode ends at a row
//!   whose `end` is not `continues`): the decision's control step, how it ends, the scaled
//!   reward and each unscaled reward term, the simulator's state (geodesic distance to the
//!   goal, heading error), the critic's value, GAE's return and advantage;
//! - `iter-NNNNNN-context.f32`: the transitions' `C_t`, row-major little-endian `f32`,
//!   `context_width` values a row (written in `iter-NNNNNN.json` with the row count).

use std::fmt::Write as _;
use std::path::Path;

use roamflow_rl::{RewardTerms, Rollout};

use super::iteration::Sample;
use crate::atomic::write_atomic;
use crate::error::{Error, Result};
use crate::stage2::rollout::{SimulatorState, TransitionEnd};

/// What the dump keeps of a transition beside the rollout's own record.
pub(super) struct DumpRow {
    pub(super) terms: RewardTerms,
    pub(super) state: SimulatorState,
    pub(super) end: &'static str,
}

impl DumpRow {
    pub(super) fn end_name(end: &TransitionEnd) -> &'static str {
        match end {
            TransitionEnd::Continues => "continues",
            TransitionEnd::Terminated => "terminated",
            TransitionEnd::Truncated { .. } => "truncated",
        }
    }
}

/// Writes iteration `iteration`'s rollout into `dir`.
pub(super) fn write_rollout(
    dir: &Path,
    iteration: usize,
    rollout: &Rollout<Sample>,
    rows: &[DumpRow],
    context_width: usize,
) -> Result<()> {
    let n = rollout.transitions.len();
    if rows.len() != n {
        return Err(Error::Input {
            what: "rollout dump",
            reason: format!("{} rows for {n} transitions", rows.len()),
        });
    }
    let mut csv = String::from(
        "index,step,end,reward,success,slack,progress,collision,geodesic_m,\
         heading_error_rad,value,return,advantage\n",
    );
    let mut contexts = Vec::with_capacity(n * context_width * 4);
    for (i, (t, row)) in rollout.transitions.iter().zip(rows).enumerate() {
        let _ = writeln!(
            csv,
            "{i},{},{},{},{},{},{},{},{},{},{},{},{}",
            row.state.step,
            row.end,
            t.reward,
            row.terms.success,
            row.terms.slack,
            row.terms.progress,
            row.terms.collision,
            row.state.geodesic_m,
            row.state.heading_error_rad,
            t.value,
            rollout.advantages.returns[i],
            rollout.advantages.advantages[i],
        );
        for v in &t.payload.context {
            contexts.extend_from_slice(&v.to_le_bytes());
        }
    }
    let stem = dir.join(format!("iter-{iteration:06}"));
    let io = |(path, e): crate::atomic::AtomicWriteError| Error::io(path, e);
    write_atomic(&stem.with_extension("csv"), csv.as_bytes()).map_err(io)?;
    let path = dir.join(format!("iter-{iteration:06}-context.f32"));
    write_atomic(&path, &contexts).map_err(io)?;
    let meta = serde_json::json!({ "rows": n, "context_width": context_width });
    write_atomic(&stem.with_extension("json"), meta.to_string().as_bytes()).map_err(io)?;
    Ok(())
}
