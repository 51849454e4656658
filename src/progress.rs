//! How long jobs report their progress: collecting demonstrations, training (Stage I and
//! II), evaluating, distillation and the toys.
//!
//! The library's jobs never draw anything. Collection and the two trainers take a
//! [`Progress`] and tell it how far they have got; evaluation, distillation and the toys
//! call a closure with each episode's or step's typed record instead. Whoever called the
//! job chooses what that looks like. The examples pass a [`Bar`], tests and embedding code pass
//! [`Silent`] or their own implementation (a GUI, a channel, a metrics sink):
//!
//! ```
//! use roamflow::progress::{Bar, Progress};
//!
//! let bar = Bar::new("episodes").log_every(10);
//! bar.start(120, 0);
//! bar.advance(1, "roamflow_il: 0 successes");
//! bar.note("a line kept above the bar");
//! bar.finish();
//! ```
//!
//! A [`Bar`] draws on stderr only when stderr is a terminal. In a log file it writes a
//! `tracing` line every [`Bar::log_every`] units instead (and every note), so a
//! background run's log shows how far it got without a bar's control characters.

use std::io::IsTerminal;
use std::sync::atomic::{AtomicU64, Ordering};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// What a long job tells whoever watches it. Every method has a default that does
/// nothing, so an implementation picks what it needs. `Sync`, because collection reports
/// from several worker threads.
pub trait Progress: Sync {
    /// The job has `total` units, of which `done` are already done (a resumed run).
    fn start(&self, total: u64, done: u64) {
        let _ = (total, done);
    }

    /// `done` units are done now; `message` says how the last one went.
    fn advance(&self, done: u64, message: &str) {
        let _ = (done, message);
    }

    /// A line worth keeping (a validation result), as opposed to the passing message.
    fn note(&self, line: &str) {
        let _ = line;
    }

    /// The job has ended: it reached its end or its step limit (a job that returns an
    /// error does not call it).
    fn finish(&self) {}
}

/// Reports nothing: for tests and for callers that do not watch.
#[derive(Clone, Copy, Debug, Default)]
pub struct Silent;

impl Progress for Silent {}

/// An indicatif bar on a terminal, `tracing` lines in a log file: elapsed time, the bar,
/// the count, the time left and the last message, in one look for every job.
#[derive(Debug)]
pub struct Bar {
    bar: ProgressBar,
    unit: &'static str,
    drawn: bool,
    log_every: u64,
    /// The count, kept here so that reports from several threads only ever raise it.
    done: AtomicU64,
}

impl Bar {
    /// A bar of `unit`s (a plural noun: "steps", "episodes"), drawn on stderr when it is
    /// a terminal; in a log file it writes only the notes until [`Bar::log_every`] asks
    /// for more.
    pub fn new(unit: &'static str) -> Self {
        let drawn = std::io::stderr().is_terminal();
        let target = if drawn {
            ProgressDrawTarget::stderr()
        } else {
            ProgressDrawTarget::hidden()
        };
        let bar = ProgressBar::with_draw_target(None, target);
        bar.set_style(style(unit));
        Self {
            bar,
            unit,
            drawn,
            log_every: 0,
            done: AtomicU64::new(0),
        }
    }

    /// Where the bar is not drawn, write a line every `units` units and at the last one
    /// (0: never).
    pub fn log_every(mut self, units: u64) -> Self {
        self.log_every = units;
        self
    }

    /// The units done so far.
    pub fn position(&self) -> u64 {
        self.done.load(Ordering::Relaxed)
    }

    /// The job's size, once started.
    pub fn length(&self) -> Option<u64> {
        self.bar.length()
    }
}

impl Progress for Bar {
    fn start(&self, total: u64, done: u64) {
        self.done.store(done, Ordering::Relaxed);
        self.bar.set_length(total);
        self.bar.set_position(done);
    }

    fn advance(&self, done: u64, message: &str) {
        // Worker threads may report out of order: the count never goes back, and only
        // the report that raised it past a multiple of `log_every` logs.
        let before = self.done.fetch_max(done, Ordering::Relaxed);
        if done <= before {
            return;
        }
        // Two raisers may set the drawn bar out of order; the next report mends it.
        self.bar.set_position(self.done.load(Ordering::Relaxed));
        if self.drawn {
            self.bar.set_message(message.to_string());
            return;
        }
        let last = self.bar.length() == Some(done);
        // A line each time the count crosses a multiple of `log_every`, so jumps of
        // several units at a time (collection's workers) still log.
        if self.log_every > 0 && (done / self.log_every > before / self.log_every || last) {
            let total = self.bar.length().unwrap_or(done);
            tracing::info!("{} {done}/{total}: {message}", self.unit);
        }
    }

    fn note(&self, line: &str) {
        if self.drawn {
            self.bar.println(line);
        } else {
            tracing::info!("{line}");
        }
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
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
    fn a_bar_counts_from_where_a_resumed_job_starts() {
        let b = Bar::new("steps").log_every(2);
        b.start(10, 3);
        assert_eq!((b.position(), b.length()), (3, Some(10)));
        b.advance(4, "loss 1.0");
        b.advance(9, "loss 0.5");
        assert_eq!(b.position(), 9);
        // A late report from another thread does not move it back.
        b.advance(8, "late");
        assert_eq!(b.position(), 9);
        b.finish();
        // A unit that is not a valid template still gives a bar.
        let odd = Bar::new("{oops");
        odd.start(2, 0);
        odd.advance(2, "");
        assert_eq!(odd.position(), 2);
    }

    #[test]
    fn reports_from_several_threads_end_at_the_highest_count() {
        let b = Bar::new("trajectories").log_every(10);
        b.start(400, 0);
        std::thread::scope(|s| {
            for t in 0..4u64 {
                let b = &b;
                s.spawn(move || {
                    for k in 0..100 {
                        b.advance(4 * k + t + 1, "");
                    }
                });
            }
        });
        assert_eq!(b.position(), 400);
    }
}
