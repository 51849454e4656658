//! The sampled transport in closed loop on any split: what Stage II's rollouts execute (one
//! stochastic chain per decision, Algorithm 1, or the evaluator's choice of several),
//! measured on `navigate`'s episodes instead of the deterministic deployment
//! (`navigate --sampled RUN|fresh`).
//!
//! A run's training curves come from this execution on train scenes while its val rows come
//! from deployment's; running the same execution on val tells the two gaps apart (train
//! against val scenes, sampled against deterministic).

use std::path::PathBuf;

use burn::tensor::{Tensor, TensorData};
use roamflow_meanflow::{ConditionalUnet1D, StochasticPolicy, VelocityModel};

use super::config::{Execute, Stage2Config};
use super::rollout::StochasticProposer;
use super::trainer::Stage2Trainer;
use crate::error::{Error, Result};
use crate::policy::{RoamFlowPolicy, to_vec};

/// Where the noise head of a sampled evaluation comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum SampledFrom {
    /// A Stage II run folder (`train_rl --out`): its `checkpoint/` holds the noise head, and
    /// its generator must be the evaluated policy's.
    Run(PathBuf),
    /// The noise head a new Stage II run starts with ([`Stage2Config::default`]'s, seeded by
    /// its own `noise.seed`): the Stage I policy's sampled transport as PPO first sees it.
    Fresh,
}

impl SampledFrom {
    /// `fresh` or a run folder.
    pub fn parse(text: &str) -> Self {
        if text == "fresh" {
            Self::Fresh
        } else {
            Self::Run(PathBuf::from(text))
        }
    }
}

impl std::fmt::Display for SampledFrom {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Run(path) => write!(f, "{}", path.display()),
            Self::Fresh => write!(f, "fresh"),
        }
    }
}

/// The stochastic actor to sample: `policy`'s generator with the noise head of `from`, on
/// `policy`'s device.
pub fn sampling_actor(
    from: &SampledFrom,
    policy: &RoamFlowPolicy,
) -> Result<StochasticPolicy<ConditionalUnet1D>> {
    let autodiff = policy.device().autodiff();
    let trainer = match from {
        SampledFrom::Run(run) => {
            let path = run.join("checkpoint");
            if !path.is_dir() {
                return Err(Error::config(
                    "sampled",
                    format!(
                        "{} is not a Stage II run folder (no `checkpoint/` in it)",
                        run.display()
                    ),
                ));
            }
            let trainer = Stage2Trainer::resume(&path, None, &autodiff)?;
            if generator_response(&trainer.policy())? != generator_response(policy)? {
                return Err(Error::config(
                    "sampled",
                    format!(
                        "the generator of {} is not the evaluated checkpoint's: pass that run's \
                         `policy.rfp` as the checkpoint",
                        run.display()
                    ),
                ));
            }
            trainer
        }
        SampledFrom::Fresh => {
            Stage2Trainer::new(Stage2Config::default(), policy.clone(), &autodiff)?
        }
    };
    Ok(trainer.sampling_actor())
}

/// A proposer for `navigate` that samples `from`'s actor and executes as `execute` says.
pub fn sampled_proposer(
    from: &SampledFrom,
    policy: &RoamFlowPolicy,
    execute: Execute,
) -> Result<StochasticProposer> {
    Ok(StochasticProposer::for_evaluation(
        sampling_actor(from, policy)?,
        execute,
    ))
}

/// The generator's output on fixed inputs: its weights compared by value (burnpack bytes
/// also hold parameter ids, which differ between two loads of the same weights).
pub fn generator_response(policy: &RoamFlowPolicy) -> Result<Vec<f32>> {
    let device = policy.device();
    let shape = policy.generator.shape();
    let ramp = |len: usize, scale: f32| -> Vec<f32> {
        (0..len).map(|i| (i as f32 * 0.37).sin() * scale).collect()
    };
    let n = 3;
    let z = Tensor::<3>::from_data(
        TensorData::new(
            ramp(n * shape.horizon * shape.action_dim, 1.0),
            [n, shape.horizon, shape.action_dim],
        ),
        &device,
    );
    let cond = Tensor::<2>::from_data(
        TensorData::new(ramp(n * shape.cond_dim, 0.5), [n, shape.cond_dim]),
        &device,
    );
    let r = Tensor::<1>::from_floats([0.0, 0.2, 0.5], &device);
    let t = Tensor::<1>::from_floats([1.0, 0.7, 0.9], &device);
    to_vec(policy.generator.forward(z, r, t, cond))
}
