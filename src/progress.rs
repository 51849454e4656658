//! The progress bar of every long job: collecting demonstrations, training (Stage I and
//! II, distillation), evaluating, the toys. One look for all of them, made here:
//!
//! ```
//! let bar = roamflow::progress::bar(120, "episodes", true);
//! bar.inc(1);
//! bar.set_message("roamflow_il: 0 successes");
//! bar.finish_and_clear();
//! ```
//!
//! The bar draws on stderr and only on a terminal (indicatif's default), so a job whose
//! output goes to a log file writes no bar into it (the Stage I trainer prints a log line
//! now and then instead; Stage II's `rl.csv` gets a row per iteration).

use indicatif::{ProgressBar, ProgressStyle};

/// A bar of `total` `unit`s (a plural noun: "steps", "episodes"): elapsed time, the bar,
/// the count, the time left and a message; hidden unless `visible`.
pub fn bar(total: u64, unit: &'static str, visible: bool) -> ProgressBar {
    if !visible {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::new(total);
    bar.set_style(style(unit));
    bar
}

fn style(unit: &'static str) -> ProgressStyle {
    let template =
        format!("{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {unit} ({{eta}} left) {{msg}}");
    // A unit with a brace would break the template: fall back to indicatif's plain bar.
    ProgressStyle::with_template(&template)
        .map(|s| s.progress_chars("=> "))
        .unwrap_or_else(|_| ProgressStyle::default_bar())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bars_count_and_hidden_ones_draw_nothing() {
        let b = bar(10, "steps", true);
        b.inc(3);
        assert_eq!((b.position(), b.length()), (3, Some(10)));
        assert!(bar(10, "steps", false).is_hidden());
        // A unit that is not a valid template still gives a bar.
        let odd = bar(2, "{oops", true);
        odd.inc(2);
        assert_eq!(odd.position(), 2);
    }
}
