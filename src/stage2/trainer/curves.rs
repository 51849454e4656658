//! The run's curves: `rl.csv`, the `rewards.png` / `rewards.svg` figure, and the paper's
//! Fig. 3 comparing runs.

use std::path::Path;

use super::records::IterationRecord;
use crate::error::Result;
use crate::plot::{Chart, Figure};

/// Writes `rl.csv` (one row per iteration, the columns of [`IterationRecord`]) and
/// `rewards.png` and `rewards.svg` for `history` into `out`.
pub fn write_curves(history: &[IterationRecord], out: &Path) -> Result<()> {
    crate::table::write_csv(&out.join("rl.csv"), history)?;
    curves_figure(history).save_png_and_svg(out.join("rewards.png"))?;
    Ok(())
}

/// Reads the `rl.csv` a run wrote ([`write_curves`]) back into its records.
pub fn read_curves(path: &Path) -> Result<Vec<IterationRecord>> {
    crate::table::read_csv(path)
}

fn curves_figure(history: &[IterationRecord]) -> Figure {
    let at = |f: fn(&IterationRecord) -> f64| -> Vec<(f64, f64)> {
        history
            .iter()
            .map(|r| (r.total_decisions as f64, f(r)))
            .collect()
    };
    Figure {
        columns: 2,
        charts: vec![
            Chart::new("Mean episode return", "decisions", "return")
                .series("return", at(|r| r.mean_return)),
            Chart::new(
                "Success and collision rates",
                "decisions",
                "share of episodes",
            )
            .series("SR", at(|r| r.sr))
            .series("CR", at(|r| r.cr)),
            Chart::new("Reward terms per episode", "decisions", "reward")
                .series("success", at(|r| r.success_reward))
                .series("progress", at(|r| r.progress_reward))
                .series("slack", at(|r| r.slack_reward))
                .series("collision", at(|r| r.collision_reward))
                .series("arrival heading", at(|r| r.arrival_heading_reward)),
            Chart::new("Update", "decisions", "")
                .series("approx KL x100", at(|r| 100.0 * r.approx_kl))
                .series("clip fraction", at(|r| r.clip_fraction))
                .series("sigma x10", at(|r| 10.0 * r.sigma)),
        ],
    }
}

/// The paper's Fig. 3 for several runs side by side: mean episode return, SR and CR per
/// decision collected, one line per run (`(name, records)`), smoothed over `window`
/// iterations.
pub fn comparison_figure(runs: &[(String, Vec<IterationRecord>)], window: usize) -> Figure {
    let line = |records: &[IterationRecord], f: fn(&IterationRecord) -> f64| -> Vec<(f64, f64)> {
        let w = window.max(1);
        (0..records.len())
            .map(|i| {
                let from = (i + 1).saturating_sub(w);
                let slice = &records[from..=i];
                let mean = slice.iter().map(f).sum::<f64>() / slice.len() as f64;
                (records[i].total_decisions as f64, mean)
            })
            .collect()
    };
    let mut charts = vec![
        Chart::new("Mean episode return", "decisions", "return"),
        Chart::new("Success rate (train episodes)", "decisions", "SR"),
        Chart::new("Collision rate (train episodes)", "decisions", "CR"),
    ];
    for (name, records) in runs {
        charts[0] = charts[0]
            .clone()
            .series(name.clone(), line(records, |r| r.mean_return));
        charts[1] = charts[1]
            .clone()
            .series(name.clone(), line(records, |r| r.sr));
        charts[2] = charts[2]
            .clone()
            .series(name.clone(), line(records, |r| r.cr));
    }
    Figure { columns: 3, charts }
}
