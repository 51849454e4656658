//! What a run records: one row of `rl.csv` per iteration, and the state a resumable
//! checkpoint holds besides weights and optimizer state.

use roamflow_rl::RunningRewardScale;
use serde::{Deserialize, Serialize};

use crate::stage2::config::Stage2Config;

/// One iteration's figures (a row of `rl.csv`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// Iteration (from 0).
    pub iteration: usize,
    /// Decisions in total after this iteration.
    pub total_decisions: usize,
    /// Transitions of this rollout.
    pub decisions: usize,
    /// Episodes of this rollout.
    pub episodes: usize,
    /// The family rolled out on.
    pub family: String,
    /// Mean episode return (unscaled rewards).
    pub mean_return: f64,
    /// Mean per episode of each reward term.
    pub success_reward: f64,
    /// Slack term.
    pub slack_reward: f64,
    /// Progress term.
    pub progress_reward: f64,
    /// Collision term.
    pub collision_reward: f64,
    /// Arrival-heading term (not in the paper; 0 unless the reward sets its weight).
    #[serde(default)]
    pub arrival_heading_reward: f64,
    /// Share of episodes that succeeded.
    pub sr: f64,
    /// Share of episodes with at least one collision.
    pub cr: f64,
    /// Mean episode length in control steps.
    pub episode_steps: f64,
    /// Whether the actor moved (false during critic warm-up).
    pub actor_updated: bool,
    /// Mean clipped PPO loss over the actor's minibatches.
    pub policy_loss: f64,
    /// Mean value loss over the update's critic minibatches, those of the critic-only
    /// epochs ([`CriticConfig::extra_epochs`](crate::stage2::CriticConfig::extra_epochs))
    /// included.
    pub value_loss: f64,
    /// How much of the rollout's return variance (GAE's targets) the critic explained
    /// before this update ([`roamflow_rl::Advantages::explained_variance`]): near 0, the
    /// advantages are the returns less a constant. Empty in rows written before
    /// 2026-12-25 and when the returns do not vary.
    #[serde(default)]
    pub explained_variance: Option<f64>,
    /// Mean approximate KL of the last epoch run.
    pub approx_kl: f64,
    /// Mean clip fraction.
    pub clip_fraction: f64,
    /// Epochs run (fewer when the KL stopped the update).
    pub epochs: usize,
    /// Mean σ of the noise head over the rollout's first states.
    pub sigma: f64,
    /// Decisions per second of the rollout (wall clock).
    pub decisions_per_s: f64,
    /// Seconds of the update.
    pub update_s: f64,
}

/// What a resumable checkpoint holds besides weights and optimizer state.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(super) struct Stage2State {
    pub(super) iteration: usize,
    pub(super) config: Stage2Config,
    pub(super) reward_scale: RunningRewardScale,
    pub(super) history: Vec<IterationRecord>,
}
