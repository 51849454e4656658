//! The Stage I trainer (the paper's Algorithm 1, first loop).
//!
//! Each step, on a batch of demonstration samples (goal kinds in [`super::samples`]):
//! 1. encode observation and goal into `C_t` (gradients reach the encoder);
//! 2. the MeanFlow loss of the expert's normalized trajectory under `C_t` (generator and
//!    encoder), on the samples whose goal the expert's waypoints lead to;
//! 3. the distance head's squared error on every sample's distance label (head and
//!    encoder);
//! 4. proposals from the *current* generator (one MeanFlow step, no gradient), their
//!    target scores from the scene's distance field (Eq. 5), and the evaluator's regression
//!    (Eq. 8's MSE plus a row-centred ranking term) on them given the detached `C_t` and,
//!    if configured, the observation's depth scan (evaluator only: the evaluator learns to
//!    rank, the representation is shaped by imitation);
//! 5. one AdamW step on the weighted sum.
//!
//! Steps 1–4 and the backward pass run on [`Stage1Config::shards`](super::Stage1Config::shards)
//! threads, each on its part of the batch with its own autodiff graph; the gradients are
//! summed before the optimizer step (see [`shards`]).
//!
//! With [`Stage1Config::evaluator_only`](super::Stage1Config::evaluator_only) only step 4
//! runs, on the frozen encoder and generator in inference mode.
//!
//! Every random choice is drawn from a ChaCha stream fixed by `(seed, step)` (or
//! `(seed, epoch)` for the sample order), and the resumable checkpoint holds the weights,
//! the optimizer state and the history, so a run resumed from a checkpoint takes exactly
//! the steps the uninterrupted run would have taken.

mod curves;
mod data;
mod losses;
mod records;
mod setup;
pub mod shards;
mod step;

pub use curves::write_curves;
pub use data::{distance_fields, scene_worlds, validation_samples};
pub use records::{EpochRecord, History, RunSummary, StepRecord, ValRow};
pub use setup::Stage1Trainer;
pub use step::snapshot_path;
