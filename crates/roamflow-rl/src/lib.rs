//! # roamflow-rl
//!
//! Reinforcement-learning pieces for RoamFlow's Stage II (the paper's Section III-C), with
//! no dependency on the other RoamFlow crates, so that any policy whose action is a sampled
//! chain can use them:
//!
//! - [`RewardConfig`] and [`RewardTerms`]: the paper's Eq. 12, a success reward on a
//!   successful Stop, a slack penalty per decision, the decrease of the geodesic distance
//!   to the goal as progress, and a penalty per control step in contact, each term kept
//!   apart so that curves can show it.
//! - [`gae`]: generalized advantage estimation over a rollout of several episodes, with
//!   truncated episodes (the step limit) bootstrapped from the value of their last state
//!   and terminated ones not; [`Advantages::explained_variance`] says how much of the
//!   returns' variance the critic explains.
//!
//! - [`clipped_objective`]: the clipped PPO loss with one ratio per whole sampled chain,
//!   its log-probability normalized per dimension and step and the log-ratio clamped
//!   (ReinFlow), with the clip fraction and an approximate KL for early stopping.
//!
//! - [`RolloutBuffer`]: one [`Transition`] per decision with the policy's own payload (for
//!   RoamFlow, the cached `C_t` and the sampled chain), finished with GAE into a
//!   [`Rollout`] with seeded minibatches; [`RunningRewardScale`] scales rewards by the
//!   running deviation of the discounted return.
//!
//! - [`ValueHead`] ([`ValueConfig`]): the critic, a seeded MLP on the frozen condition,
//!   trained with [`value_loss`] and an optimizer of its own.
//!
//! - [`run_update`] ([`UpdateConfig`]): the epochs of one update, seeded minibatches,
//!   advantages normalized over the rollout, early stopping on the approximate KL and
//!   critic-only warm-up iterations; the policy's work is a closure.
//!
//! `tests/bandit.rs` runs them as a PPO loop on a one-dimensional Gaussian bandit, which
//! it solves (the return goes from -4.2 to -0.25, the optimum). The root package's `stage2`
//! module runs them in closed loop on the navigation simulator.
//!
//! ## Quick start
//!
//! ```
//! use roamflow_rl::{Decision, EpisodeEnd, GaeConfig, RewardConfig, gae};
//!
//! let reward = RewardConfig::default(); // the paper's: +5, -0.01, progress, -0.1
//! let terms = reward.decision(&Decision {
//!     geodesic_before_m: 3.0,
//!     geodesic_after_m: 2.6,
//!     contact_steps: 1,
//!     stopped_at_goal: false,
//!     heading_error_before_rad: 0.3,
//!     heading_error_after_rad: 0.2,
//! })?;
//! assert!((terms.total() - (0.4 - 0.01 - 0.1)).abs() < 1e-6);
//!
//! // Two decisions of one episode that ends at the goal.
//! let rewards = [terms.total(), 5.0];
//! let values = [1.0, 2.0];
//! let ends = [EpisodeEnd::Continues, EpisodeEnd::Terminated];
//! let out = gae(&rewards, &values, &ends, 0.0, &GaeConfig::default())?;
//! assert_eq!(out.advantages.len(), 2);
//! # Ok::<(), roamflow_rl::RlError>(())
//! ```

pub mod advantage;
pub mod error;
pub mod ppo;
pub mod reward;
pub mod rollout;
pub mod update;
pub mod value;

pub use advantage::{Advantages, EpisodeEnd, GaeConfig, gae};
pub use error::{Result, RlError};
pub use ppo::{PpoConfig, PpoLoss, clipped_objective, normalize_advantages, normalized_log_prob};
pub use reward::{Decision, RewardConfig, RewardTerms};
pub use rollout::{Rollout, RolloutBuffer, RunningRewardScale, Transition};
pub use update::{Minibatch, MinibatchReport, UpdateConfig, UpdateReport, run_update};
pub use value::{ValueConfig, ValueHead, value_loss};
