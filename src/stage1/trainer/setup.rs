//! [`Stage1Trainer`]: its state, the ways to start a run (fresh, from a policy, resumed
//! from a checkpoint) and its accessors.

use std::path::Path;

use burn::module::Module;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::record::OptimizerRecord;
use burn::optim::{AdamWConfig, ModuleOptimizer};
use burn::tensor::Device;
use rand::seq::SliceRandom;
use roamflow_baselines::AnyGenerator;
use roamflow_world::{DistanceField, World};

use super::data::{
    EPOCH_STREAM, distance_fields, require_autodiff, scene_worlds, stream, validation_samples_in,
};
use super::records::{History, TrainingState};
use crate::checkpoint;
use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::policy::{RoamFlowPolicy, read_policy_checkpoint};
use crate::stage1::config::Stage1Config;
use crate::stage1::samples::{Sample, SampleIndex, training_indices};

/// Trains a [`RoamFlowPolicy`] on expert demonstrations (see the [module docs](super)).
pub struct Stage1Trainer<'a> {
    pub(super) config: Stage1Config,
    pub(super) train: &'a Dataset,
    pub(super) val: Option<&'a Dataset>,
    pub(super) train_fields: Vec<DistanceField>,
    pub(super) val_fields: Vec<DistanceField>,
    pub(super) val_worlds: Vec<World>,
    pub(super) train_worlds: Vec<World>,
    pub(super) indices: Vec<SampleIndex>,
    pub(super) val_set: Vec<Sample>,
    pub(super) policy: Option<RoamFlowPolicy>,
    pub(super) optimizer: ModuleOptimizer,
    pub(super) evaluator_optimizer: ModuleOptimizer,
    /// The generator's training objective (MeanFlow's, or a baseline's) and its sampler.
    pub(super) objective: AnyGenerator,
    pub(super) device: Device,
    pub(super) step: usize,
    pub(super) history: History,
    pub(super) order: Option<(usize, Vec<usize>)>,
    /// One single-thread rayon pool per shard (none for one shard), kept for the run.
    pub(super) shard_pools: Vec<rayon::ThreadPool>,
}

impl<'a> Stage1Trainer<'a> {
    /// A fresh run: the policy is initialised from `config.policy` on `device` (an
    /// autodiff device, for example `Device::flex().autodiff()`).
    pub fn new(
        config: Stage1Config,
        train: &'a Dataset,
        val: Option<&'a Dataset>,
        device: &Device,
    ) -> Result<Self> {
        config.validate()?;
        require_autodiff(device)?;
        let policy = config.policy.init(device)?;
        Self::build(
            config,
            train,
            val,
            device,
            policy,
            None,
            0,
            History::default(),
        )
    }

    /// A fresh run that starts from `policy`'s weights (moved to `device`, an autodiff
    /// device) instead of an initialisation; `config.policy` must be `policy.config`. With
    /// [`Stage1Config::evaluator_only`] this fits an evaluator on a trained policy.
    pub fn from_policy(
        config: Stage1Config,
        policy: RoamFlowPolicy,
        train: &'a Dataset,
        val: Option<&'a Dataset>,
        device: &Device,
    ) -> Result<Self> {
        config.validate()?;
        require_autodiff(device)?;
        if policy.config != config.policy {
            return Err(Error::config(
                "policy",
                format!(
                    "the starting policy differs from the configuration in: {}",
                    crate::policy::config_differences(&policy.config, &config.policy).join(", ")
                ),
            ));
        }
        // Through the bytes, as a resume does: parameters made on the autodiff device.
        let policy = config
            .policy
            .init(device)?
            .with_weight_bytes(policy.weight_bytes()?, Path::new("<starting policy>"))?;
        Self::build(
            config,
            train,
            val,
            device,
            policy,
            None,
            0,
            History::default(),
        )
    }

    /// The configuration a resumable checkpoint continues with: its policy's image size is
    /// the size to load the datasets at for [`resume`](Self::resume).
    pub fn resumable_config(path: impl AsRef<Path>) -> Result<Stage1Config> {
        Ok(read_resumable(path.as_ref())?.0.stage1)
    }

    /// Continues the run saved in the resumable checkpoint `path` (written by
    /// [`save_checkpoint`](Self::save_checkpoint) or [`run`](Self::run)); `train` must be
    /// the dataset it was trained on.
    pub fn resume(
        path: impl AsRef<Path>,
        train: &'a Dataset,
        val: Option<&'a Dataset>,
        device: &Device,
    ) -> Result<Self> {
        let path = path.as_ref();
        let (state, mut sections) = read_resumable(path)?;
        let n = training_indices(
            train,
            &state.stage1.samples,
            state.stage1.policy.actions.waypoint_stride,
        )
        .len();
        if n != state.train_samples {
            return Err(Error::checkpoint(
                path,
                format!(
                    "it was trained on {} samples, the dataset given has {n}: resume with the same dataset",
                    state.train_samples
                ),
            ));
        }
        let record = |bytes: Vec<u8>| checkpoint::optimizer_record(bytes, path);
        let evaluator_record = record(sections.pop().expect("three sections"))?;
        let main_record = record(sections.pop().expect("three sections"))?;
        let weights = sections.pop().expect("three sections");
        let policy = state
            .stage1
            .policy
            .init(device)?
            .with_weight_bytes(weights, path)?;
        Self::build(
            state.stage1,
            train,
            val,
            device,
            policy,
            Some((main_record, evaluator_record)),
            state.step,
            state.history,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn build(
        config: Stage1Config,
        train: &'a Dataset,
        val: Option<&'a Dataset>,
        device: &Device,
        policy: RoamFlowPolicy,
        optimizer_records: Option<(OptimizerRecord, OptimizerRecord)>,
        step: usize,
        history: History,
    ) -> Result<Self> {
        let [h, w] = config.policy.image_size();
        for (name, d) in std::iter::once(("training", train)).chain(val.map(|v| ("validation", v)))
        {
            if d.image_size() != [h, w] {
                return Err(Error::config(
                    "policy.encoder.image_size",
                    format!(
                        "is {h}x{w} but the {name} dataset {} has {:?} frames: load it with \
                         Dataset::load_resized",
                        d.root.display(),
                        d.image_size()
                    ),
                ));
            }
        }
        let indices = training_indices(
            train,
            &config.samples,
            config.policy.actions.waypoint_stride,
        );
        if indices.len() < config.batch_size {
            return Err(Error::config(
                "batch_size",
                format!(
                    "{} is more than the {} training samples",
                    config.batch_size,
                    indices.len()
                ),
            ));
        }
        // Per-tensor clipping is the optimizer's; the global one happens before each step.
        let mut adamw = AdamWConfig::new().with_weight_decay(config.weight_decay);
        if let Some(c) = config.grad_clip_norm.filter(|_| !config.grad_clip_global) {
            adamw = adamw.with_grad_clipping(Some(GradientClippingConfig::Norm(c)));
        }
        let mut optimizer = adamw.clone().init();
        let mut evaluator_optimizer = adamw.init();
        if let Some((main, evaluator)) = optimizer_records {
            optimizer = optimizer.load_record(main);
            evaluator_optimizer = evaluator_optimizer.load_record(evaluator);
        }
        let train_fields = distance_fields(train)?;
        let train_worlds = scene_worlds(train)?;
        let (val_fields, val_worlds, val_set) = match val {
            Some(v) => {
                let worlds = scene_worlds(v)?;
                let samples = validation_samples_in(v, &worlds, &config)?;
                (distance_fields(v)?, worlds, samples)
            }
            None => (Vec::new(), Vec::new(), Vec::new()),
        };
        let shard_pools = if config.shards > 1 {
            super::shards::shard_pools(config.shards)?
        } else {
            Vec::new()
        };
        Ok(Self {
            shard_pools,
            // MeanFlow's proposals take one step, as they always have (whatever the policy's
            // `sampler_steps`); a baseline's take its own sampler.
            objective: config.policy.method.build(&config.meanflow, 1)?,
            config,
            train,
            val,
            train_fields,
            val_fields,
            val_worlds,
            train_worlds,
            indices,
            val_set,
            policy: Some(policy),
            optimizer,
            evaluator_optimizer,
            device: device.clone(),
            step,
            history,
            order: None,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &Stage1Config {
        &self.config
    }

    /// Steps taken so far.
    pub fn steps_done(&self) -> usize {
        self.step
    }

    /// Steps per epoch (the last partial batch of an epoch is dropped).
    pub fn steps_per_epoch(&self) -> usize {
        self.indices.len() / self.config.batch_size
    }

    /// Steps the run takes in total.
    pub fn total_steps(&self) -> usize {
        let all = self.steps_per_epoch() * self.config.epochs;
        self.config.max_steps.map_or(all, |m| m.min(all))
    }

    /// Changes where the run stops (a resumed run may go further or stop earlier than
    /// the original budget; the steps themselves are unchanged).
    pub fn set_max_steps(&mut self, max_steps: Option<usize>) {
        self.config.max_steps = max_steps;
    }

    /// Changes how often the weights are kept as snapshots (0: never); the steps
    /// themselves are unchanged, so a resumed run may ask for them.
    pub fn set_snapshot_every(&mut self, every: usize) {
        self.config.snapshot_every = every;
    }

    /// Changes the number of epochs (to extend a finished run from its checkpoint; the
    /// sample order of each epoch depends only on the seed and the epoch).
    pub fn set_epochs(&mut self, epochs: usize) -> Result<()> {
        if epochs == 0 {
            return Err(Error::config("epochs", "must be >= 1"));
        }
        self.config.epochs = epochs;
        Ok(())
    }

    /// The curves so far.
    pub fn history(&self) -> &History {
        &self.history
    }

    /// The policy being trained (on the autodiff device).
    pub fn policy(&self) -> &RoamFlowPolicy {
        self.policy
            .as_ref()
            .expect("the policy is put back after every step")
    }

    /// The trained policy, moved to the plain device for inference.
    pub fn into_policy(mut self) -> RoamFlowPolicy {
        self.policy
            .take()
            .expect("the policy is put back after every step")
            .valid()
    }

    /// Changes the decay at the end of the run ([`Stage1Config::decay_steps`]; 0:
    /// constant), to resume a run trained at a constant rate with a decay over its last
    /// steps. The steps before the decay are unchanged.
    pub fn set_decay_steps(&mut self, steps: usize) {
        self.config.decay_steps = steps;
    }

    /// The learning rate of the next step: linear warm-up, constant, then the linear
    /// decay of [`Stage1Config::decay_steps`] over the last steps of the run.
    pub fn learning_rate(&self) -> f64 {
        let base = self.config.learning_rate;
        let w = self.config.warmup_steps;
        let warm = if w == 0 {
            1.0
        } else {
            ((self.step + 1) as f64 / w as f64).min(1.0)
        };
        let d = self.config.decay_steps;
        let left = self.total_steps().saturating_sub(self.step);
        let decay = if d > 0 && left <= d {
            // The last step runs at base / d, not at zero: no step is wasted.
            left as f64 / d as f64
        } else {
            1.0
        };
        base * warm * decay
    }

    pub(super) fn batch_order(&mut self, epoch: usize) -> &[usize] {
        if self.order.as_ref().is_none_or(|(e, _)| *e != epoch) {
            let mut order: Vec<usize> = (0..self.indices.len()).collect();
            order.shuffle(&mut stream(self.config.seed, EPOCH_STREAM + epoch as u64));
            self.order = Some((epoch, order));
        }
        &self.order.as_ref().expect("just set").1
    }
}

/// A Stage I training checkpoint's state and its sections (weights and the two optimizers').
fn read_resumable(path: &Path) -> Result<(TrainingState, Vec<Vec<u8>>)> {
    let (header, sections) = read_policy_checkpoint(path)?;
    if header.kind != crate::policy::CheckpointKind::Stage1 || sections.len() != 3 {
        return Err(Error::checkpoint(
            path,
            format!(
                "a `{}` checkpoint with {} sections is not resumable (need a Stage I \
                     training checkpoint: weights and optimizer state)",
                header.kind,
                sections.len()
            ),
        ));
    }
    let state: TrainingState = serde_json::from_value(header.training.unwrap_or_default())
        .map_err(|e| Error::checkpoint(path, format!("training state: {e}")))?;
    if state.stage1.policy != header.config {
        return Err(Error::checkpoint(
            path,
            "training state and policy configuration disagree",
        ));
    }
    Ok((state, sections))
}
