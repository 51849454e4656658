//! Stage II: PPO fine-tuning of the stochastic MeanFlow transport in closed loop (the
//! paper's Section III-C and Algorithm 1, Stage II).
//!
//! Starting from a Stage I policy, the encoder (backbones, Transformer, distance head) and
//! the evaluator stay frozen; the MeanFlow UNet θ and a noise head θ' (σ in the paper's
//! 0.08–0.14) train with the clipped PPO objective, one ratio per whole chain, on rewards
//! from the simulator (Eq. 12: success +5, slack −0.01 per decision, progress in metres of
//! geodesic distance, −0.1 per control step in contact).
//!
//! - [`Stage2Config`]: the run's settings;
//! - [`rollout`]: the evaluation's closed loop ([`crate::navigation`]: graph, localization
//!   by the distance head, tracker, Stop rule, step limit) on train scenes, with a
//!   [`StochasticProposer`] that samples the chain and records `C_t`, the chain and its
//!   log-probability per decision; one decision is one transition, its reward summed over
//!   the control steps it covers;
//! - [`Stage2Trainer`]: rollouts, values, GAE, the update (critic warm-up, KL early stop,
//!   global-norm clip), resumable checkpoints, `rl.csv` and `rewards.png`;
//! - [`CriticConfig`]: what the critic reads, `C_t` (the paper's), the simulator's state at
//!   the decision or both (an asymmetric actor-critic, not in the paper; `docs/results.md`,
//!   sessions 35–36: the state explains about 60% of a new rollout's return variance where
//!   `C_t` explains none), and its own epochs; [`read_rollout_dumps`] and
//!   [`return_breakdown`] study the returns of `train_rl --dump-rollouts`;
//! - [`sampled`]: the rollouts' execution (the sampled transport) on any split, for
//!   `navigate --sampled`.
//!
//! The cached `C_t` is all an update reads: PPO epochs never run the backbones. The policy
//! it writes deploys as Stage I's does (`N` deterministic one-step samples scored by the
//! evaluator); its header says Stage II.
//!
//! ```no_run
//! use burn::tensor::Device;
//! use roamflow::RoamFlowPolicy;
//! use roamflow::progress::Bar;
//! use roamflow::stage2::{Stage2Config, Stage2Trainer};
//!
//! let stage1 = RoamFlowPolicy::load("checkpoints/roamflow-small-il.rfp", &Device::flex())?;
//! let mut trainer = Stage2Trainer::new(Stage2Config::default(), stage1, &Device::flex().autodiff())?;
//! trainer.run("runs/stage2", &Bar::new("iterations"))?;
//! # Ok::<(), roamflow::Error>(())
//! ```

pub mod config;
pub mod rollout;
pub mod sampled;
pub mod trainer;

pub use config::{CriticConfig, CriticInputs, Execute, PRIVILEGED_FEATURES, Stage2Config};
pub use rollout::{DecisionRecord, SimulatorState, StochasticProposer, episode_transitions};
pub use sampled::{SampledFrom, generator_response, sampled_proposer, sampling_actor};
pub use trainer::{
    DumpedRollout, DumpedTransition, IterationRecord, ReturnBreakdown, Stage2Trainer, TermShare,
    comparison_figure, read_curves, read_rollout_dumps, return_breakdown, snapshot_path,
    write_curves,
};
