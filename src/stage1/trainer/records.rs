//! What a run records: the per-step and per-epoch numbers, the history, the resumable
//! training state, the run's summary and the rows of `val.csv`.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::stage1::config::Stage1Config;
use crate::stage1::metrics::OfflineMetrics;

/// The numbers of one training step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StepRecord {
    /// Step index (0-based).
    pub step: usize,
    /// Epoch of the step.
    pub epoch: usize,
    /// The optimised sum.
    pub loss: f64,
    /// MeanFlow loss (adaptively weighted).
    pub meanflow_loss: f64,
    /// MeanFlow unweighted mean squared error.
    pub meanflow_mse: f64,
    /// Distance head's mean squared error (strides²).
    pub distance_loss: f64,
    /// Evaluator's mean squared error.
    pub evaluator_loss: f64,
    /// Evaluator's ranking term (row-centred squared error).
    #[serde(default)]
    pub evaluator_ranking_loss: f64,
    /// Relative goal pose head's mean squared error (0 when the target is off: no head,
    /// weight 0 or evaluator-only).
    #[serde(default)]
    pub goal_pose_loss: f64,
    /// Mean target score of the proposals.
    pub target_mean: f64,
    /// Learning rate used.
    pub learning_rate: f64,
    /// Wall time of the step, seconds.
    pub seconds: f64,
}

/// The numbers of one end-of-epoch validation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// Epoch (0-based) just finished.
    pub epoch: usize,
    /// Steps taken so far.
    pub step: usize,
    /// MeanFlow MSE on the held-out samples. Its rows with `r != t` regress onto a target
    /// built from the current model's own du/dt, so two validations of it do not compare
    /// like for like; [`val_meanflow_mse_fixed_target`](Self::val_meanflow_mse_fixed_target)
    /// does.
    pub val_meanflow_mse: f64,
    /// MeanFlow MSE of the held-out rows drawn with `r = t`, whose target (`v = ε − x`)
    /// does not depend on the model: the held-out MeanFlow figure to compare between
    /// validations. 0 in records written before it existed.
    #[serde(default)]
    pub val_meanflow_mse_fixed_target: f64,
    /// MeanFlow MSE of the held-out rows drawn with `r != t` (target from the model's own
    /// du/dt). 0 in records written before it existed.
    #[serde(default)]
    pub val_meanflow_mse_model_target: f64,
    /// Distance MSE on the held-out samples.
    pub val_distance_loss: f64,
    /// Evaluator MSE on proposals for the held-out samples.
    pub val_evaluator_loss: f64,
    /// Evaluator ranking term on the held-out samples.
    #[serde(default)]
    pub val_evaluator_ranking_loss: f64,
    /// Relative goal pose MSE on the held-out samples (0 when the target is off).
    #[serde(default)]
    pub val_goal_pose_loss: f64,
    /// Offline metrics on the held-out samples.
    pub metrics: OfflineMetrics,
}

/// The curves of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct History {
    /// One record per step.
    pub steps: Vec<StepRecord>,
    /// One record per epoch with a validation set.
    pub epochs: Vec<EpochRecord>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub(super) struct TrainingState {
    pub(super) step: usize,
    pub(super) stage1: Stage1Config,
    pub(super) train_samples: usize,
    pub(super) history: History,
}

/// What a finished [`Stage1Trainer::run`](super::Stage1Trainer::run) reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Steps taken in total.
    pub steps: usize,
    /// Final validation metrics (if there is a validation set).
    pub final_metrics: Option<OfflineMetrics>,
    /// The weights-only policy file.
    pub policy_path: PathBuf,
}

/// One line of `val.csv`: an [`EpochRecord`] with its offline metrics inline.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ValRow {
    /// Epoch of the validation.
    pub epoch: usize,
    /// Steps done when it ran.
    pub step: usize,
    /// See [`EpochRecord::val_meanflow_mse`].
    pub val_meanflow_mse: f64,
    /// See [`EpochRecord::val_meanflow_mse_fixed_target`] (0 in tables written before it).
    #[serde(default)]
    pub val_meanflow_mse_fixed_target: f64,
    /// See [`EpochRecord::val_meanflow_mse_model_target`] (0 in tables written before it).
    #[serde(default)]
    pub val_meanflow_mse_model_target: f64,
    /// See [`EpochRecord::val_distance_loss`].
    pub val_distance_loss: f64,
    /// See [`EpochRecord::val_evaluator_loss`].
    pub val_evaluator_loss: f64,
    /// See [`EpochRecord::val_evaluator_ranking_loss`].
    pub val_evaluator_ranking_loss: f64,
    /// See [`EpochRecord::val_goal_pose_loss`].
    pub val_goal_pose_loss: f64,
    /// See [`OfflineMetrics::chosen_ade_m`].
    pub chosen_ade_m: f64,
    /// See [`OfflineMetrics::chosen_fde_m`].
    pub chosen_fde_m: f64,
    /// See [`OfflineMetrics::best_ade_m`].
    pub best_ade_m: f64,
    /// See [`OfflineMetrics::random_ade_m`].
    pub random_ade_m: f64,
    /// See [`OfflineMetrics::spearman`].
    pub spearman: f64,
    /// See [`OfflineMetrics::chosen_close_share`].
    pub chosen_close_share: f64,
    /// See [`OfflineMetrics::random_close_share`].
    pub random_close_share: f64,
    /// See [`OfflineMetrics::distance_mae`].
    pub distance_mae: f64,
    /// See [`OfflineMetrics::distance_mean`].
    pub distance_mean: f64,
    /// See [`OfflineMetrics::shuffled_goal_ade_m`].
    pub shuffled_goal_ade_m: f64,
    /// See [`OfflineMetrics::shuffled_goal_distance_mean`].
    pub shuffled_goal_distance_mean: f64,
    /// See [`OfflineMetrics::near_goal_ade_m`].
    pub near_goal_ade_m: f64,
    /// See [`OfflineMetrics::near_shuffled_goal_ade_m`].
    pub near_shuffled_goal_ade_m: f64,
}

impl From<&EpochRecord> for ValRow {
    fn from(e: &EpochRecord) -> Self {
        let m = &e.metrics;
        Self {
            epoch: e.epoch,
            step: e.step,
            val_meanflow_mse: e.val_meanflow_mse,
            val_meanflow_mse_fixed_target: e.val_meanflow_mse_fixed_target,
            val_meanflow_mse_model_target: e.val_meanflow_mse_model_target,
            val_distance_loss: e.val_distance_loss,
            val_evaluator_loss: e.val_evaluator_loss,
            val_evaluator_ranking_loss: e.val_evaluator_ranking_loss,
            val_goal_pose_loss: e.val_goal_pose_loss,
            chosen_ade_m: m.chosen_ade_m,
            chosen_fde_m: m.chosen_fde_m,
            best_ade_m: m.best_ade_m,
            random_ade_m: m.random_ade_m,
            spearman: m.spearman,
            chosen_close_share: m.chosen_close_share,
            random_close_share: m.random_close_share,
            distance_mae: m.distance_mae,
            distance_mean: m.distance_mean,
            shuffled_goal_ade_m: m.shuffled_goal_ade_m,
            shuffled_goal_distance_mean: m.shuffled_goal_distance_mean,
            near_goal_ade_m: m.near_goal_ade_m,
            near_shuffled_goal_ade_m: m.near_shuffled_goal_ade_m,
        }
    }
}
