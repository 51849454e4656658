//! The run's curves: `train.csv`, `val.csv` and the `curves.png` / `curves.svg` figure.

use std::path::Path;

use super::records::{EpochRecord, History, StepRecord, ValRow};
use crate::error::Result;
use crate::plot::{Chart, Figure};

/// Writes `train.csv` (the columns of [`StepRecord`]), `val.csv` (of [`ValRow`]) and
/// `curves.png` and `curves.svg` for `history` into `out`.
pub fn write_curves(history: &History, out: &Path) -> Result<()> {
    crate::table::write_csv(&out.join("train.csv"), &history.steps)?;
    let val: Vec<ValRow> = history.epochs.iter().map(ValRow::from).collect();
    crate::table::write_csv(&out.join("val.csv"), &val)?;
    curves_figure(history).save_png_and_svg(out.join("curves.png"))?;
    Ok(())
}

/// Moving average over a window, for readable per-step curves.
fn smooth(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let w = window.max(1);
    (0..points.len())
        .map(|i| {
            let lo = i.saturating_sub(w - 1);
            let slice = &points[lo..=i];
            (
                points[i].0,
                slice.iter().map(|p| p.1).sum::<f64>() / slice.len() as f64,
            )
        })
        .collect()
}

fn curves_figure(history: &History) -> Figure {
    let window = (history.steps.len() / 50).max(1);
    let per_step = |f: fn(&StepRecord) -> f64| -> Vec<(f64, f64)> {
        smooth(
            &history
                .steps
                .iter()
                .map(|s| (s.step as f64, f(s)))
                .collect::<Vec<_>>(),
            window,
        )
    };
    let per_epoch = |f: fn(&EpochRecord) -> f64| -> Vec<(f64, f64)> {
        history
            .epochs
            .iter()
            .map(|e| (e.step as f64, f(e)))
            .collect()
    };
    Figure {
        columns: 2,
        charts: vec![
            Chart::new("MeanFlow MSE", "step", "mse")
                .series("train", per_step(|s| s.meanflow_mse))
                .series("val", per_epoch(|e| e.val_meanflow_mse))
                .series(
                    "val, r = t rows (fixed target)",
                    per_epoch(|e| e.val_meanflow_mse_fixed_target),
                )
                .log_y(true),
            Chart::new("Evaluator MSE and ranking term", "step", "mse")
                .series("train", per_step(|s| s.evaluator_loss))
                .series("val", per_epoch(|e| e.val_evaluator_loss))
                .series("train ranking", per_step(|s| s.evaluator_ranking_loss))
                .series("val ranking", per_epoch(|e| e.val_evaluator_ranking_loss))
                .log_y(true),
            Chart::new("Distance head MSE", "step", "strides^2")
                .series("train", per_step(|s| s.distance_loss))
                .series("val", per_epoch(|e| e.val_distance_loss))
                .log_y(true),
            Chart::new("Val waypoint error (ADE)", "step", "metres")
                .series("chosen", per_epoch(|e| e.metrics.chosen_ade_m))
                .series("best of N", per_epoch(|e| e.metrics.best_ade_m))
                .series(
                    "first (no selection)",
                    per_epoch(|e| e.metrics.random_ade_m),
                ),
            Chart::new("Val evaluator rank correlation", "step", "spearman")
                .series("spearman", per_epoch(|e| e.metrics.spearman)),
            Chart::new("Val close calls (< robot radius)", "step", "share")
                .series("chosen", per_epoch(|e| e.metrics.chosen_close_share))
                .series(
                    "first (no selection)",
                    per_epoch(|e| e.metrics.random_close_share),
                ),
        ],
    }
}
