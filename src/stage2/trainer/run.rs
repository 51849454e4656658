//! The resumable checkpoint and the run to the last iteration.

use std::path::Path;

use burn::module::Module;
use burn::optim::ModuleOptimizer;

use super::curves::write_curves;
use super::records::Stage2State;
use super::setup::Stage2Trainer;
use crate::checkpoint::{self, module_bytes};
use crate::error::{Error, Result};
use crate::policy::PolicyHeader;
use crate::progress::Progress;

impl Stage2Trainer {
    /// Writes the resumable checkpoint folder at `path`: weights (the policy with its
    /// current generator, as a policy file marked Stage II), noise head, value head, both
    /// optimizer states, and `state.json` with the run's state
    /// ([`checkpoint::write_folder`]).
    pub fn save_checkpoint(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let state = Stage2State {
            iteration: self.iteration,
            config: self.config.clone(),
            reward_scale: self.reward_scale.clone(),
            history: self.history.clone(),
        };
        let header = PolicyHeader::training_json(
            crate::policy::CheckpointKind::Stage2,
            2,
            &self.base.config,
            &state,
            path,
        )?;
        let record = |o: &ModuleOptimizer| checkpoint::optimizer_bytes(o, path);
        let weights = self.policy().weight_bytes()?;
        let noise = module_bytes(&self.actor().noise.clone().valid())?;
        let value = module_bytes(&self.value().clone().valid())?;
        let model_header = PolicyHeader::policy_json(&self.base.config, 2, path)?;
        checkpoint::write_folder(
            path,
            &header,
            &model_header,
            weights,
            &[
                ("noise_head.bpk", &noise),
                ("value_head.bpk", &value),
                ("actor_optimizer.bin", &record(&self.actor_optimizer)?),
                ("critic_optimizer.bin", &record(&self.critic_optimizer)?),
            ],
        )
    }

    /// Runs to `config.iterations`, writing into `out`: `checkpoint/` (resumable, every
    /// `checkpoint_every` iterations and at the end), `policy.rfp` (weights only, marked
    /// Stage II, with it), `rl.csv` and `rewards.png` (and `.svg`), and every
    /// `snapshot_every` iterations a [`snapshot_path`] file. Each iteration is reported to
    /// `progress`.
    pub fn run(&mut self, out: impl AsRef<Path>, progress: &dyn Progress) -> Result<()> {
        let out = out.as_ref();
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let total = self.config.iterations;
        progress.start(total as u64, self.iteration as u64);
        while self.iteration < total {
            let r = self.run_iteration()?;
            progress.advance(
                self.iteration as u64,
                &format!(
                    "return {:.2} SR {:.0}% CR {:.0}% kl {:.4} {:.0} dec/s",
                    r.mean_return,
                    100.0 * r.sr,
                    100.0 * r.cr,
                    r.approx_kl,
                    r.decisions_per_s
                ),
            );
            if self.iteration.is_multiple_of(self.config.checkpoint_every)
                || self.iteration == total
            {
                self.save_checkpoint(out.join("checkpoint"))?;
                self.policy().save_stage(out.join("policy.rfp"), 2)?;
                write_curves(&self.history, out)?;
            }
            let every = self.config.snapshot_every;
            if every > 0 && self.iteration.is_multiple_of(every) {
                let path = snapshot_path(out, self.iteration);
                let dir = path.parent().expect("a snapshot lies in a folder");
                std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
                self.policy().save_stage(&path, 2)?;
            }
        }
        progress.finish();
        Ok(())
    }
}

/// Where [`Stage2Trainer::run`] keeps the policy after `iteration` iterations when
/// [`snapshot_every`](crate::stage2::Stage2Config::snapshot_every) asks for it:
/// `<out>/snapshots/policy-iter-NNNNNN.rfp` (weights only, marked Stage II; zero-padded,
/// so that the names sort by iteration). `navigate --checkpoint` reads it.
pub fn snapshot_path(out: impl AsRef<Path>, iteration: usize) -> std::path::PathBuf {
    out.as_ref()
        .join("snapshots")
        .join(format!("policy-iter-{iteration:06}.rfp"))
}
