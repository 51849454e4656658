//! Stage I settings, with the named scales.

use roamflow_evaluator::TargetConfig;
use roamflow_meanflow::MeanFlowConfig;
use serde::{Deserialize, Serialize};

use super::samples::SampleConfig;
use super::trainer::shards::MAX_SHARDS;
use crate::error::{Error, Result};
use crate::policy::{PolicyConfig, named_scale};

/// Everything a Stage I run depends on. The same configuration, data and seed give the
/// same training curve and weights, whether the run is interrupted and resumed or not.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Stage1Config {
    /// The policy being trained.
    pub policy: PolicyConfig,
    /// AdamW learning rate (constant after warm-up, until the decay of
    /// [`Stage1Config::decay_steps`]).
    pub learning_rate: f64,
    /// Linear warm-up steps.
    pub warmup_steps: usize,
    /// Not in the paper (its rate is constant): the last this many steps of the run decay
    /// the learning rate linearly toward zero (a warm-up, stable, decay schedule), the
    /// step at which the run ends being [`Stage1Trainer::total_steps`]. So a run trained at
    /// a constant rate can be resumed with a decay over its last steps, keeping its
    /// optimizer state (`train_il --resume --max-steps N --decay-steps D`). 0 (default):
    /// constant.
    ///
    /// [`Stage1Trainer::total_steps`]: super::Stage1Trainer::total_steps
    pub decay_steps: usize,
    /// AdamW weight decay.
    pub weight_decay: f32,
    /// Gradient-norm clip. By default per parameter tensor (burn's
    /// `GradientClippingConfig::Norm`: each tensor's gradient is scaled to at most this
    /// norm on its own; the doc called it global until 2026-12-16, and every run so far
    /// used it); with [`Stage1Config::grad_clip_global`], by the global norm.
    pub grad_clip_norm: Option<f32>,
    /// Clip by the global norm instead ([`clip`](super::clip)): the imitation update's
    /// gradients (and, separately, the evaluator's) scaled by one factor so that their joint
    /// L2 norm is at most [`Stage1Config::grad_clip_norm`], which keeps the update's
    /// direction. Default false (not yet measured on a run: at the same limit it is much
    /// stricter, a tiny run learns its goal pose head more slowly).
    pub grad_clip_global: bool,
    /// Samples per step.
    pub batch_size: usize,
    /// Passes over the training samples.
    pub epochs: usize,
    /// Stop after this many steps in total (for tests and budgets); `None`: all epochs.
    pub max_steps: Option<usize>,
    /// The MeanFlow objective.
    pub meanflow: MeanFlowConfig,
    /// Weight of the distance head's squared error (NoMaD's `alpha` splits the loss).
    pub distance_weight: f32,
    /// Weight of the evaluator's regression loss.
    pub evaluator_weight: f32,
    /// Weight of the evaluator's ranking term (row-centred squared error, see
    /// `EvaluatorHead::loss_terms`).
    pub evaluator_ranking_weight: f32,
    /// Weight of the relative goal pose head's squared error (an auxiliary target on
    /// `C_t`, see `roamflow_encoder::GoalPoseHead`; the paper has none). Needs
    /// `policy.encoder.goal_pose_head`. Default 0 (off).
    #[serde(default)]
    pub goal_pose_weight: f32,
    /// Proposals per sample from the current generator for the evaluator's regression.
    pub train_candidates: usize,
    /// Constants of the evaluator's target score.
    pub target: TargetConfig,
    /// Weight of a goal-progress term in the evaluator's target, per metre (**not in the
    /// paper**): the decrease of the geodesic distance to the sample's goal position from
    /// the robot to the candidate's last waypoint, added to the paper's `s̃(τ)` (Eqs. 5–7
    /// score clearance and smoothness only; the paper's Fig. 1 says the evaluator selects
    /// "safe, goal-directed behaviors"). Goals of another scene get none. The geodesic
    /// distances are the simulator's (privileged at training time only; the evaluator
    /// sees `C_t`, which holds the goal image). Default 0: the paper's target.
    pub evaluator_progress_weight: f32,
    /// Target scores are clamped below at this value, so that a few absurd early
    /// proposals do not dominate the regression (ranking among trajectories worse than
    /// this does not matter for selection).
    pub target_floor: f32,
    /// Goal sampling and augmentation.
    pub samples: SampleConfig,
    /// Write a resumable checkpoint every this many steps (and at each epoch end).
    pub checkpoint_every: usize,
    /// Also validate every this many steps (0: at epoch ends only).
    pub val_every: usize,
    /// Also keep the weights every this many steps, as policy files like `policy.rfp`
    /// under `snapshots/` ([`snapshot_path`](super::snapshot_path)), so that a run's
    /// checkpoint can be chosen in closed loop afterwards: better offline figures have not
    /// meant a better closed loop (`docs/results.md`, Stage I, session 22). Does not change
    /// the run. 0 (default): none.
    pub snapshot_every: usize,
    /// Held-out samples evaluated at each epoch end (evenly spread over the val set).
    pub val_samples: usize,
    /// Candidates per sample in the offline metrics.
    pub eval_candidates: usize,
    /// Robot radius for the offline close-call share, metres.
    pub robot_radius: f32,
    /// Train the evaluator only, on the frozen encoder and generator (in inference mode):
    /// fits an evaluator of another input on a trained policy. Default false.
    pub evaluator_only: bool,
    /// Seed of every random choice of the run (order, goals, noise, times, augmentation).
    pub seed: u64,
    /// The batch is cut into this many shards, each run forward and backward on its own
    /// thread, their gradients summed before the optimizer step ([`shards`]): 1 or 2.
    /// Default 2 (both cores of a two-core machine; a fixed number, not the machine's, so
    /// that the same seed gives the same run everywhere). Configurations written before the
    /// field existed (2026-12-22) read as 1, the way they ran.
    ///
    /// [`shards`]: super::trainer::shards
    #[serde(default = "one_shard")]
    pub shards: usize,
}

fn one_shard() -> usize {
    1
}

impl Default for Stage1Config {
    fn default() -> Self {
        Self::paper()
    }
}

impl Stage1Config {
    /// The paper's Stage I: AdamW, lr 1e-5, batch 128, 25 epochs.
    pub fn paper() -> Self {
        Self {
            policy: PolicyConfig::paper(),
            learning_rate: 1e-5,
            warmup_steps: 0,
            decay_steps: 0,
            weight_decay: 1e-6,
            grad_clip_norm: Some(1.0),
            grad_clip_global: false,
            batch_size: 128,
            epochs: 25,
            max_steps: None,
            meanflow: MeanFlowConfig::default(),
            distance_weight: 0.01,
            evaluator_weight: 1.0,
            evaluator_ranking_weight: 4.0,
            goal_pose_weight: 0.0,
            train_candidates: 8,
            target: TargetConfig::default(),
            evaluator_progress_weight: 0.0,
            target_floor: -20.0,
            samples: SampleConfig::default(),
            checkpoint_every: 500,
            val_every: 0,
            snapshot_every: 0,
            val_samples: 512,
            eval_candidates: 8,
            robot_radius: 0.18,
            evaluator_only: false,
            seed: 0,
            shards: 2,
        }
    }

    /// For this CPU (about an hour on 2 cores for ~15 k samples): the `small` policy,
    /// a higher learning rate for the short run, batch 32, 4 epochs.
    pub fn small() -> Self {
        Self {
            policy: PolicyConfig::small(),
            learning_rate: 3e-4,
            warmup_steps: 100,
            batch_size: 32,
            epochs: 4,
            checkpoint_every: 100,
            val_every: 500,
            val_samples: 256,
            ..Self::paper()
        }
    }

    /// For tests: the `tiny` policy, batch 8, a fast learning rate.
    pub fn tiny() -> Self {
        Self {
            policy: PolicyConfig::tiny(),
            learning_rate: 2e-3,
            warmup_steps: 0,
            batch_size: 8,
            epochs: 2,
            checkpoint_every: 20,
            val_samples: 32,
            train_candidates: 4,
            eval_candidates: 4,
            ..Self::paper()
        }
    }

    /// `tiny`, `small` or `paper`.
    pub fn named(name: &str) -> Result<Self> {
        named_scale(name, Self::tiny, Self::small, Self::paper)
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        self.policy.validate()?;
        if self.policy.method.is_distilled() {
            return Err(Error::config(
                "policy.method",
                format!(
                    "{} is a distilled student: it is trained from its teacher by \
                     `stage1::distill` (the `distill_il` example), not by Stage I's objective",
                    self.policy.method.method_name()
                ),
            ));
        }
        self.samples.validate()?;
        self.target.validate()?;
        self.meanflow.validate()?;
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(Error::config("learning_rate", "must be positive"));
        }
        if !(1..=MAX_SHARDS).contains(&self.shards) {
            return Err(Error::config(
                "shards",
                format!(
                    "must be 1 to {MAX_SHARDS}, got {} (with more, BatchNorm's running \
                     averages would depend on the order burn sums them in)",
                    self.shards
                ),
            ));
        }
        if self.batch_size < 2 * self.shards {
            return Err(Error::config(
                "batch_size",
                format!(
                    "must be >= 2 per shard, {} for {} shards (BatchNorm needs batch \
                     statistics)",
                    2 * self.shards,
                    self.shards
                ),
            ));
        }
        if self.epochs == 0 || self.train_candidates < 2 || self.eval_candidates == 0 {
            return Err(Error::config(
                "epochs / train_candidates / eval_candidates",
                "need epochs >= 1, train_candidates >= 2, eval_candidates >= 1",
            ));
        }
        if self.checkpoint_every == 0 {
            return Err(Error::config("checkpoint_every", "must be >= 1"));
        }
        if !(self.distance_weight >= 0.0
            && self.evaluator_weight >= 0.0
            && self.evaluator_ranking_weight >= 0.0)
        {
            return Err(Error::config(
                "distance_weight / evaluator_weight / evaluator_ranking_weight",
                "must be >= 0",
            ));
        }
        if !(self.goal_pose_weight.is_finite() && self.goal_pose_weight >= 0.0) {
            return Err(Error::config("goal_pose_weight", "must be >= 0"));
        }
        if self.goal_pose_weight > 0.0 && !self.policy.encoder.goal_pose_head {
            return Err(Error::config(
                "goal_pose_weight",
                "is positive but the policy has no goal pose head \
                 (set policy.encoder.goal_pose_head, or RoamFlowPolicy::with_goal_pose_head)",
            ));
        }
        if !self.target_floor.is_finite() {
            return Err(Error::config("target_floor", "must be finite"));
        }
        if !(self.evaluator_progress_weight.is_finite() && self.evaluator_progress_weight >= 0.0) {
            return Err(Error::config("evaluator_progress_weight", "must be >= 0"));
        }
        Ok(())
    }
}
