//! `train_rl --dump-rollouts DIR`: each rollout's transitions as the critic saw them, for
//! studying offline what predicts the returns (the critic of sessions 33–34 explained
//! little of them), and [`return_breakdown`], which says how much of the return's variance
//! each reward term makes up (`rollout_stats` prints it). Per iteration `i`:
//!
//! - `iter-NNNNNN.csv`: one row per transition, in rollout order (an episode ends at a row
//!   whose `end` is not `continues`): the decision's control step, how it ends, the scaled
//!   reward and each unscaled reward term, the simulator's state
//!   ([`SimulatorState`]: geodesic distance to the goal, heading error, clearance,
//!   contacts), the critic's value, GAE's return and advantage;
//! - `iter-NNNNNN-context.f32`: the transitions' `C_t`, row-major little-endian `f32`,
//!   `context_width` values a row;
//! - `iter-NNNNNN.json`: the row count, `context_width` and the rollout's family.

use std::path::{Path, PathBuf};

use roamflow_rl::{RewardTerms, Rollout};
use roamflow_world::SceneFamily;
use serde::{Deserialize, Serialize};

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

/// One line of `iter-NNNNNN.csv` (through [`crate::table`]: the header is these names).
#[derive(Debug, Default, Serialize, Deserialize)]
struct CsvRow {
    index: usize,
    step: usize,
    end: String,
    reward: f32,
    success: f32,
    slack: f32,
    progress: f32,
    collision: f32,
    arrival_heading: f32,
    geodesic_m: f32,
    heading_error_rad: f32,
    clearance_m: f32,
    recent_contact_steps: usize,
    contact_steps: usize,
    value: f32,
    #[serde(rename = "return")]
    ret: f32,
    advantage: f32,
}

/// Writes iteration `iteration`'s rollout into `dir`.
pub(super) fn write_rollout(
    dir: &Path,
    iteration: usize,
    family: SceneFamily,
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
    let mut lines = Vec::with_capacity(n);
    let mut contexts = Vec::with_capacity(n * context_width * 4);
    for (i, (t, row)) in rollout.transitions.iter().zip(rows).enumerate() {
        let (terms, state) = (&row.terms, &row.state);
        lines.push(CsvRow {
            index: i,
            step: state.step,
            end: row.end.to_string(),
            reward: t.reward,
            success: terms.success,
            slack: terms.slack,
            progress: terms.progress,
            collision: terms.collision,
            arrival_heading: terms.arrival_heading,
            geodesic_m: state.geodesic_m,
            heading_error_rad: state.heading_error_rad,
            clearance_m: state.clearance_m,
            recent_contact_steps: state.recent_contact_steps,
            contact_steps: state.contact_steps,
            value: t.value,
            ret: rollout.advantages.returns[i],
            advantage: rollout.advantages.advantages[i],
        });
        for v in &t.payload.context {
            contexts.extend_from_slice(&v.to_le_bytes());
        }
    }
    let stem = dir.join(format!("iter-{iteration:06}"));
    crate::table::write_csv(&stem.with_extension("csv"), &lines)?;
    let io = |(path, e): crate::atomic::AtomicWriteError| Error::io(path, e);
    write_atomic(&context_path(&stem.with_extension("csv")), &contexts).map_err(io)?;
    let meta = serde_json::json!({
        "rows": n,
        "context_width": context_width,
        "family": family.name(),
    });
    write_atomic(&stem.with_extension("json"), meta.to_string().as_bytes()).map_err(io)?;
    Ok(())
}

/// One transition of a dumped rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct DumpedTransition {
    /// Whether the episode ends with it (a Stop or the step limit).
    pub ends_episode: bool,
    /// The reward terms, unscaled.
    pub terms: RewardTerms,
    /// The simulator's state at the decision.
    pub state: SimulatorState,
    /// The critic's value (GAE's three are in the scaled reward's units).
    pub value: f32,
    /// GAE's return.
    pub ret: f32,
    /// GAE's advantage.
    pub advantage: f32,
}

/// A dumped rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct DumpedRollout {
    /// Its iteration.
    pub iteration: usize,
    /// Its family.
    pub family: SceneFamily,
    /// Its transitions in order.
    pub transitions: Vec<DumpedTransition>,
}

/// Every rollout `train_rl --dump-rollouts` wrote into `dir`, by iteration.
pub fn read_rollout_dumps(dir: impl AsRef<Path>) -> Result<Vec<DumpedRollout>> {
    let dir = dir.as_ref();
    let mut csvs: Vec<_> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().is_some_and(|x| x == "csv")
                && p.file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with("iter-"))
        })
        .collect();
    csvs.sort();
    if csvs.is_empty() {
        return Err(Error::Input {
            what: "rollout dump",
            reason: format!("no iter-NNNNNN.csv in {}", dir.display()),
        });
    }
    csvs.iter().map(|p| read_one(p)).collect()
}

/// `iter-NNNNNN-context.f32` beside `iter-NNNNNN.csv`.
fn context_path(csv: &Path) -> PathBuf {
    let stem = csv.file_stem().unwrap_or_default().to_string_lossy();
    csv.with_file_name(format!("{stem}-context.f32"))
}

fn read_one(csv: &Path) -> Result<DumpedRollout> {
    let bad = |reason: String| Error::Input {
        what: "rollout dump",
        reason: format!("{}: {reason}", csv.display()),
    };
    let iteration = csv
        .file_stem()
        .and_then(|s| s.to_str())
        .and_then(|s| s.strip_prefix("iter-"))
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| bad("not named iter-NNNNNN.csv".into()))?;
    let meta_path = csv.with_extension("json");
    let meta: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&meta_path).map_err(|e| Error::io(&meta_path, e))?,
    )
    .map_err(|e| bad(format!("its .json: {e}")))?;
    let family: SceneFamily = meta["family"]
        .as_str()
        .ok_or_else(|| bad("its .json names no family".into()))?
        .parse()
        .map_err(|e| bad(format!("{e}")))?;
    let mut transitions = Vec::new();
    for (k, row) in crate::table::read_csv::<CsvRow>(csv)?
        .into_iter()
        .enumerate()
    {
        let line = k + 2;
        let ends_episode = match row.end.as_str() {
            "continues" => false,
            "terminated" | "truncated" => true,
            other => return Err(bad(format!("line {line}: end `{other}`"))),
        };
        let reals = [
            row.reward,
            row.success,
            row.slack,
            row.progress,
            row.collision,
            row.arrival_heading,
            row.geodesic_m,
            row.heading_error_rad,
            row.clearance_m,
            row.value,
            row.ret,
            row.advantage,
        ];
        if let Some(x) = reals.iter().find(|x| !x.is_finite()) {
            return Err(bad(format!("line {line}: `{x}` is not finite")));
        }
        transitions.push(DumpedTransition {
            ends_episode,
            terms: RewardTerms {
                success: row.success,
                slack: row.slack,
                progress: row.progress,
                collision: row.collision,
                arrival_heading: row.arrival_heading,
            },
            state: SimulatorState {
                step: row.step,
                geodesic_m: row.geodesic_m,
                heading_error_rad: row.heading_error_rad,
                clearance_m: row.clearance_m,
                recent_contact_steps: row.recent_contact_steps,
                contact_steps: row.contact_steps,
            },
            value: row.value,
            ret: row.ret,
            advantage: row.advantage,
        });
    }
    if transitions.last().is_some_and(|t| !t.ends_episode) {
        return Err(bad("the last transition does not end its episode".into()));
    }
    // The three files of a rollout are written together; a stopped or copied dump may
    // hold parts of different ones.
    let rows = meta["rows"].as_u64();
    if rows != Some(transitions.len() as u64) {
        return Err(bad(format!(
            "{} transitions, its .json says {rows:?}",
            transitions.len()
        )));
    }
    if let Some(width) = meta["context_width"].as_u64() {
        let context = context_path(csv);
        let bytes = std::fs::metadata(&context)
            .map_err(|e| Error::io(&context, e))?
            .len();
        if bytes != rows.unwrap_or(0) * width * 4 {
            return Err(bad(format!(
                "{} holds {bytes} bytes, not {} rows of {width} f32",
                context.display(),
                transitions.len()
            )));
        }
    }
    Ok(DumpedRollout {
        iteration,
        family,
        transitions,
    })
}

/// One reward term's part of the discounted return from each decision (Monte Carlo within
/// the episode, nothing after its end).
#[derive(Clone, Debug, PartialEq)]
pub struct TermShare {
    /// The term.
    pub term: &'static str,
    /// Mean of its discounted sum from a decision on.
    pub mean: f64,
    /// Its standard deviation.
    pub sd: f64,
    /// `Cov(G_term, G) / Var(G)`: the shares of the terms sum to 1.
    pub share: f64,
}

/// What [`return_breakdown`] finds.
#[derive(Clone, Debug, PartialEq)]
pub struct ReturnBreakdown {
    /// Transitions pooled.
    pub decisions: usize,
    /// Each term's part, in the order success, slack, progress, collision, arrival heading.
    pub terms: Vec<TermShare>,
    /// Share of the decisions whose previous decision had a step in contact.
    pub after_contact: f64,
    /// Mean discounted collision return after such a decision, and after the others
    /// (`None` where there are none).
    pub collision_return_after_contact: (Option<f64>, Option<f64>),
}

/// How much of the discounted return's variance (raw rewards, `gamma` per decision) each
/// term makes up over `rollouts`, and how much the previous decision's contact says of the
/// collisions to come. `Ok(None)` for no transitions or returns that do not vary; an error
/// for `gamma` outside [0, 1].
pub fn return_breakdown(
    rollouts: &[&DumpedRollout],
    gamma: f64,
) -> Result<Option<ReturnBreakdown>> {
    if !(0.0..=1.0).contains(&gamma) {
        return Err(Error::Input {
            what: "discount",
            reason: format!("γ = {gamma}, expected a value in [0, 1]"),
        });
    }
    type Get = fn(&RewardTerms) -> f32;
    let terms: [(&'static str, Get); 5] = [
        ("success", |t| t.success),
        ("slack", |t| t.slack),
        ("progress", |t| t.progress),
        ("collision", |t| t.collision),
        ("arrival_heading", |t| t.arrival_heading),
    ];
    let mut per_term: Vec<Vec<f64>> = vec![Vec::new(); terms.len()];
    let mut after_contact = Vec::new();
    for r in rollouts {
        let n = r.transitions.len();
        for (k, (_, get)) in terms.iter().enumerate() {
            let mut g = vec![0.0; n];
            let mut acc = 0.0;
            for i in (0..n).rev() {
                let t = &r.transitions[i];
                if t.ends_episode {
                    acc = 0.0;
                }
                acc = get(&t.terms) as f64 + gamma * acc;
                g[i] = acc;
            }
            per_term[k].extend(g);
        }
        after_contact.extend(
            r.transitions
                .iter()
                .map(|t| t.state.recent_contact_steps > 0),
        );
    }
    let n = after_contact.len();
    if n == 0 {
        return Ok(None);
    }
    let total: Vec<f64> = (0..n)
        .map(|i| per_term.iter().map(|g| g[i]).sum())
        .collect();
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let cov = |a: &[f64], b: &[f64]| {
        let (ma, mb) = (mean(a), mean(b));
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - ma) * (y - mb))
            .sum::<f64>()
            / a.len() as f64
    };
    let var = cov(&total, &total);
    if !(var.is_finite() && var > 0.0) {
        return Ok(None);
    }
    let collision = &per_term[3];
    let split = |want: bool| {
        let picked: Vec<f64> = (0..n)
            .filter(|&i| after_contact[i] == want)
            .map(|i| collision[i])
            .collect();
        (!picked.is_empty()).then(|| mean(&picked))
    };
    Ok(Some(ReturnBreakdown {
        decisions: n,
        terms: terms
            .iter()
            .zip(&per_term)
            .map(|((term, _), g)| TermShare {
                term,
                mean: mean(g),
                sd: cov(g, g).sqrt(),
                share: cov(g, &total) / var,
            })
            .collect(),
        after_contact: after_contact.iter().filter(|&&c| c).count() as f64 / n as f64,
        collision_return_after_contact: (split(true), split(false)),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn transition(ends: bool, success: f32, collision: f32, recent: usize) -> DumpedTransition {
        DumpedTransition {
            ends_episode: ends,
            terms: RewardTerms {
                success,
                collision,
                ..RewardTerms::default()
            },
            state: SimulatorState {
                geodesic_m: 1.0,
                step: 0,
                heading_error_rad: 0.0,
                clearance_m: 0.5,
                recent_contact_steps: recent,
                contact_steps: 0,
            },
            value: 0.0,
            ret: 0.0,
            advantage: 0.0,
        }
    }

    #[test]
    fn the_breakdown_discounts_within_episodes_and_its_shares_sum_to_one() {
        // Episode 1: a contact, then a success; episode 2: one decision, no reward.
        let rollout = DumpedRollout {
            iteration: 0,
            family: SceneFamily::Apartment,
            transitions: vec![
                transition(false, 0.0, -0.2, 0),
                transition(true, 5.0, 0.0, 2),
                transition(true, 0.0, 0.0, 0),
            ],
        };
        let b = return_breakdown(&[&rollout], 0.5).unwrap().unwrap();
        assert_eq!(b.decisions, 3);
        // Success returns 2.5, 5, 0 (nothing flows across the episode's end); collision
        // -0.2, 0, 0; totals 2.3, 5, 0.
        let success = &b.terms[0];
        assert!((success.mean - 2.5).abs() < 1e-6, "{success:?}");
        let collision = &b.terms[3];
        assert!((collision.mean - (-0.2 / 3.0)).abs() < 1e-6);
        let sum: f64 = b.terms.iter().map(|t| t.share).sum();
        assert!((sum - 1.0).abs() < 1e-6, "{sum}");
        assert_eq!(b.terms[1].share, 0.0);
        assert!((b.after_contact - 1.0 / 3.0).abs() < 1e-6);
        assert_eq!(b.collision_return_after_contact.0, Some(0.0));
        let otherwise = b.collision_return_after_contact.1.unwrap();
        assert!((otherwise - (-0.1)).abs() < 1e-6);
        // Returns that do not vary have no shares.
        let flat = DumpedRollout {
            transitions: vec![transition(true, 0.0, 0.0, 0)],
            ..rollout
        };
        assert!(return_breakdown(&[&flat], 0.5).unwrap().is_none());
        assert!(return_breakdown(&[], 0.5).unwrap().is_none());
        // No decision follows a contact: nothing to average there.
        let calm = DumpedRollout {
            transitions: vec![transition(true, 5.0, 0.0, 0), transition(true, 0.0, 0.0, 0)],
            ..flat.clone()
        };
        let b = return_breakdown(&[&calm], 0.5).unwrap().unwrap();
        assert_eq!(b.collision_return_after_contact, (None, Some(0.0)));
        assert!(return_breakdown(&[&rollout], 1.5).is_err());
        assert!(return_breakdown(&[&rollout], f64::NAN).is_err());
    }
}
