//! [`Stage2Trainer`]: its state, the seeds of its random streams, and starting or resuming
//! a run.

use std::path::Path;

use burn::module::Module;
use burn::optim::{AdamConfig, ModuleOptimizer};
use burn::tensor::Device;
use roamflow_meanflow::{ConditionalUnet1D, StochasticPolicy, VelocityModel};
use roamflow_rl::{RunningRewardScale, ValueConfig, ValueHead};

use super::records::{IterationRecord, Stage2State};
use crate::checkpoint::{self, module_bytes, with_module_bytes};
use crate::error::{Error, Result};
use crate::policy::{RoamFlowPolicy, read_policy_checkpoint};
use crate::stage2::config::Stage2Config;

pub(super) const EPISODE_SALT: u64 = 0x57A6_E2E9;
pub(super) const AGENT_SALT: u64 = 0xA6E7_5A17;
pub(super) const UPDATE_SALT: u64 = 0x0BDA_7E55;
pub(super) const CRITIC_SALT: u64 = 0xC217_1C05;
const INIT_SALT: u64 = 0x1217_5C2A;

/// The Stage II trainer (see the [module](crate::stage2) docs).
pub struct Stage2Trainer {
    pub(super) config: Stage2Config,
    /// The frozen encoder and evaluator (with the generator as it was loaded), on a plain
    /// device.
    pub(super) base: RoamFlowPolicy,
    pub(super) actor: Option<StochasticPolicy<ConditionalUnet1D>>,
    pub(super) value: Option<ValueHead>,
    pub(super) actor_optimizer: ModuleOptimizer,
    pub(super) critic_optimizer: ModuleOptimizer,
    pub(super) reward_scale: RunningRewardScale,
    pub(super) iteration: usize,
    pub(super) history: Vec<IterationRecord>,
    pub(super) device: Device,
    /// Where each rollout is written for offline study ([`Self::dump_rollouts_to`]).
    pub(super) rollout_dump: Option<std::path::PathBuf>,
}

pub(super) fn mix(seed: u64, salt: u64, i: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ salt
            .wrapping_add(i as u64)
            .wrapping_mul(0xBF58_476D_1CE4_E5B9)
}

/// Adam without clipping of its own: the global-norm clip happens before each step.
fn optimizer() -> ModuleOptimizer {
    AdamConfig::new().init()
}

impl Stage2Trainer {
    /// A run starting from `stage1` (any policy checkpoint's weights, on a plain device);
    /// the actor and critic train on `device` (an autodiff device).
    pub fn new(config: Stage2Config, stage1: RoamFlowPolicy, device: &Device) -> Result<Self> {
        config.validate()?;
        if !device.is_autodiff() {
            return Err(Error::config(
                "device",
                "Stage II trains on an autodiff device (Device::flex().autodiff())",
            ));
        }
        let policy_config = stage1.config.clone();
        // Stage II fine-tunes MeanFlow's stochastic transport: a baseline's network is not one.
        policy_config
            .method
            .kind()
            .expect(roamflow_baselines::GeneratorKind::MeanFlow)?;
        let velocity = if config.from_scratch {
            let mut generator = policy_config.generator.clone();
            generator.seed = mix(config.seed, INIT_SALT, 0);
            generator.init(device)?
        } else {
            with_module_bytes(
                policy_config.generator.init(device)?,
                module_bytes(&stage1.generator)?,
                Path::new("<stage I policy>"),
                "generator weights",
            )?
        };
        let noise = config.noise.init(velocity.shape(), device)?;
        let actor = StochasticPolicy::new(velocity, noise, config.transport.clone())?;
        let value = ValueConfig {
            input_dim: config.critic.input_width(policy_config.encoder.d_model),
            hidden: config.value_hidden.clone(),
            seed: mix(config.seed, INIT_SALT, 1),
        }
        .init(device)?;
        Ok(Self {
            reward_scale: RunningRewardScale::new(config.gae.gamma)?,
            actor_optimizer: optimizer(),
            critic_optimizer: optimizer(),
            config,
            base: stage1,
            actor: Some(actor),
            value: Some(value),
            iteration: 0,
            history: Vec::new(),
            device: device.clone(),
            rollout_dump: None,
        })
    }

    /// Continues the run saved in `path` (the `checkpoint/` folder of a Stage II run, or
    /// the `checkpoint.rfp` file runs wrote before session 15).
    /// `expected`, when given, must equal the saved configuration except in `iterations`
    /// and `snapshot_every` (which it replaces: to extend a run, and to keep other
    /// snapshots, neither of which changes the run).
    pub fn resume(
        path: impl AsRef<Path>,
        expected: Option<&Stage2Config>,
        device: &Device,
    ) -> Result<Self> {
        let path = path.as_ref();
        let (header, mut sections) = read_policy_checkpoint(path)?;
        if header.kind != crate::policy::CheckpointKind::Stage2 || sections.len() != 5 {
            return Err(Error::checkpoint(
                path,
                format!(
                    "a `{}` checkpoint with {} sections is not a resumable Stage II run (need \
                     policy, noise head, value head and two optimizer states)",
                    header.kind,
                    sections.len()
                ),
            ));
        }
        let state: Stage2State = serde_json::from_value(header.training.unwrap_or_default())
            .map_err(|e| Error::checkpoint(path, format!("training state: {e}")))?;
        let mut config = state.config.clone();
        if let Some(expected) = expected {
            let same = Stage2Config {
                iterations: config.iterations,
                snapshot_every: config.snapshot_every,
                ..expected.clone()
            } == config;
            if !same {
                return Err(Error::checkpoint(
                    path,
                    format!(
                        "the run was started with another Stage II configuration ({}): resume \
                         it with its own `config.toml`, or start a new run in another folder",
                        stage2_differences(&config, expected).join(", ")
                    ),
                ));
            }
            config.iterations = expected.iterations;
            config.snapshot_every = expected.snapshot_every;
        }
        let record = |bytes: Vec<u8>| checkpoint::optimizer_record(bytes, path);
        let critic_record = record(sections.pop().expect("five sections"))?;
        let actor_record = record(sections.pop().expect("five sections"))?;
        let value_bytes = sections.pop().expect("five sections");
        let noise_bytes = sections.pop().expect("five sections");
        let weights = sections.pop().expect("five sections");
        let plain = device.clone().inner();
        let base = header
            .config
            .init(&plain)?
            .with_weight_bytes(weights, path)?;
        let mut trainer = Self::new(
            Stage2Config {
                from_scratch: false,
                ..config.clone()
            },
            base,
            device,
        )?;
        trainer.config = config;
        let actor = trainer.actor.take().expect("built");
        let noise =
            with_module_bytes(actor.noise.clone(), noise_bytes, path, "noise head weights")?;
        trainer.actor = Some(StochasticPolicy::new(
            actor.velocity,
            noise,
            trainer.config.transport.clone(),
        )?);
        let value = trainer.value.take().expect("built");
        trainer.value = Some(with_module_bytes(
            value,
            value_bytes,
            path,
            "value head weights",
        )?);
        trainer.actor_optimizer = trainer.actor_optimizer.load_record(actor_record);
        trainer.critic_optimizer = trainer.critic_optimizer.load_record(critic_record);
        trainer.reward_scale = state.reward_scale;
        trainer.iteration = state.iteration;
        trainer.history = state.history;
        Ok(trainer)
    }

    /// Also write each rollout's transitions into `dir` (`iter-NNNNNN.csv`, its `C_t` and a
    /// `.json` of the shapes), for studying the critic's targets offline. Does not change
    /// the run.
    pub fn dump_rollouts_to(mut self, dir: impl Into<std::path::PathBuf>) -> Self {
        self.rollout_dump = Some(dir.into());
        self
    }

    /// The settings.
    pub fn config(&self) -> &Stage2Config {
        &self.config
    }

    /// Iterations done.
    pub fn iteration(&self) -> usize {
        self.iteration
    }

    /// Every iteration's record so far.
    pub fn history(&self) -> &[IterationRecord] {
        &self.history
    }

    pub(super) fn actor(&self) -> &StochasticPolicy<ConditionalUnet1D> {
        self.actor
            .as_ref()
            .expect("the actor is back after each update")
    }

    pub(super) fn value(&self) -> &ValueHead {
        self.value
            .as_ref()
            .expect("the critic is back after each update")
    }

    /// The critic as it is now (on the training device).
    pub fn critic(&self) -> &ValueHead {
        self.value()
    }

    /// The stochastic actor as it is now (generator and noise head), on a plain device: what
    /// the rollouts sample.
    pub fn sampling_actor(&self) -> StochasticPolicy<ConditionalUnet1D> {
        self.actor().clone().valid()
    }

    /// The policy as it is now: the frozen encoder and evaluator with the current
    /// generator, on a plain device (what `navigate` runs; deployment is deterministic).
    pub fn policy(&self) -> RoamFlowPolicy {
        RoamFlowPolicy {
            generator: self.actor().velocity.clone().valid(),
            ..self.base.clone()
        }
    }
}

/// The top-level fields in which two Stage II configurations differ.
fn stage2_differences(a: &Stage2Config, b: &Stage2Config) -> Vec<String> {
    let (Ok(serde_json::Value::Object(a)), Ok(serde_json::Value::Object(b))) =
        (serde_json::to_value(a), serde_json::to_value(b))
    else {
        return vec!["(not comparable)".into()];
    };
    a.iter()
        .filter(|(k, v)| {
            !matches!(k.as_str(), "iterations" | "snapshot_every") && b.get(*k) != Some(v)
        })
        .map(|(k, _)| k.clone())
        .collect()
}
