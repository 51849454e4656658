//! The Stage II loop: rollouts in closed loop on train scenes, then a PPO update of the
//! generator θ and the noise head θ' with the encoder and evaluator frozen.

mod curves;
mod dump;
mod iteration;
mod records;
mod run;
mod setup;
mod update;

pub use curves::{comparison_figure, read_curves, write_curves};
pub use dump::{
    DumpedRollout, DumpedTransition, ReturnBreakdown, TermShare, read_rollout_dumps,
    return_breakdown,
};
pub use records::IterationRecord;
pub use run::snapshot_path;
pub use setup::Stage2Trainer;
