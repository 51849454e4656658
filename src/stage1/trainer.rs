//! The Stage I trainer (the paper's Algorithm 1, first loop).
//!
//! Each step, on a batch of demonstration samples (goal kinds in [`super::samples`]):
//! 1. encode observation and goal into `C_t` (gradients reach the encoder);
//! 2. the MeanFlow loss of the expert's normalized trajectory under `C_t` (generator and
//!    encoder), on the samples whose goal the expert's waypoints lead to;
//! 3. the distance head's squared error on every sample's distance label (head and
//!    encoder);
//! 4. proposals from the *current* generator (one MeanFlow step, no gradient), their
//!    target scores from the scene's distance field (Eq. 5), and the evaluator's regression
//!    (Eq. 8's MSE plus a row-centred ranking term) on them given the detached `C_t` and,
//!    if configured, the observation's depth scan (evaluator only: the evaluator learns to
//!    rank, the representation is shaped by imitation);
//! 5. one AdamW step on the weighted sum.
//!
//! With [`Stage1Config::evaluator_only`] only step 4 runs, on the frozen encoder and
//! generator in inference mode.
//!
//! Every random choice is drawn from a ChaCha stream fixed by `(seed, step)` (or
//! `(seed, epoch)` for the sample order), and the resumable checkpoint holds the weights,
//! the optimizer state and the history, so a run resumed from a checkpoint takes exactly
//! the steps the uninterrupted run would have taken.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::record::OptimizerRecord;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Int, Tensor, TensorData};
use indicatif::{ProgressBar, ProgressStyle};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_baselines::{AnyGenerator, Generator};
use roamflow_evaluator::{navdp_labels, rotate_about_start, target_scores};
use roamflow_meanflow::Objective;
use roamflow_world::collision::CollisionWorld;
use roamflow_world::{DistanceField, World, distance_field::DEFAULT_CELL};
use serde::{Deserialize, Serialize};

use super::clip::clip_global_norm;
use super::config::Stage1Config;
use super::metrics::{OfflineMetrics, RobotFrameClearance, evaluate};
use super::samples::{BatchImages, Sample, SampleIndex, batch_images, draw_sample, sample_indices};
use crate::checkpoint;
use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::plot::{Chart, Figure};
use crate::policy::{
    GeneratorMethod, NavDpConfig, PolicyHeader, RoamFlowPolicy, read_policy_checkpoint, to_vec,
};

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
    /// MeanFlow MSE on the held-out samples.
    pub val_meanflow_mse: f64,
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
struct TrainingState {
    step: usize,
    stage1: Stage1Config,
    train_samples: usize,
    history: History,
}

/// What a finished [`Stage1Trainer::run`] reports.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    /// Steps taken in total.
    pub steps: usize,
    /// Final validation metrics (if there is a validation set).
    pub final_metrics: Option<OfflineMetrics>,
    /// The weights-only policy file.
    pub policy_path: PathBuf,
}

const STEP_STREAM: u64 = 1 << 32;
const EPOCH_STREAM: u64 = 2 << 32;
const VAL_STREAM: u64 = 3 << 32;

fn stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

/// Distance fields of every scene of a dataset (for the evaluator's targets).
pub fn distance_fields(dataset: &Dataset) -> Result<Vec<DistanceField>> {
    dataset
        .scenes
        .iter()
        .map(|s| {
            s.scene.validate()?;
            let collision = CollisionWorld::new(s.scene.solids());
            Ok(DistanceField::from_collision(
                &collision,
                s.scene.bounds,
                DEFAULT_CELL,
            )?)
        })
        .collect()
}

fn require_autodiff(device: &Device) -> Result<()> {
    if device.is_autodiff() {
        Ok(())
    } else {
        Err(Error::config(
            "device",
            "training needs an autodiff device (Device::flex().autodiff())",
        ))
    }
}

/// The held-out samples a run with `config` validates on: `config.val_samples` frames
/// evenly spread over `val`, their goals drawn from the run's validation stream (the same
/// samples for every run with the same seed and sampling settings).
pub fn validation_samples(val: &Dataset, config: &Stage1Config) -> Result<Vec<Sample>> {
    let worlds = scene_worlds(val)?;
    let all = sample_indices(val);
    let n = config.val_samples.min(all.len());
    let mut rng = stream(config.seed, VAL_STREAM);
    (0..n)
        .map(|k| {
            let index = all[k * all.len() / n.max(1)];
            draw_sample(
                val,
                &config.policy.actions,
                &config.samples,
                worlds.as_slice(),
                index,
                &mut rng,
            )
        })
        .collect()
}

/// The worlds of every scene of a dataset (for the geodesic labels of nearby views).
pub fn scene_worlds(dataset: &Dataset) -> Result<Vec<World>> {
    (0..dataset.scenes.len())
        .map(|i| Ok(dataset.world(i)?))
        .collect()
}

impl Losses {
    /// The MeanFlow loss and MSE, zeros for a batch without imitated goals.
    fn meanflow_terms(&self) -> (Tensor<1>, Tensor<1>) {
        match &self.meanflow {
            Some(m) => (m.loss.clone(), m.mse.clone()),
            None => {
                let zero = self.distance.zeros_like().detach();
                (zero.clone(), zero)
            }
        }
    }
}

struct Losses {
    total: Tensor<1>,
    /// `None` when no sample of the batch has an imitated goal.
    meanflow: Option<roamflow_meanflow::MeanFlowLoss>,
    distance: Tensor<1>,
    evaluator: Tensor<1>,
    evaluator_ranking: Tensor<1>,
    goal_pose: Tensor<1>,
    target_mean: f64,
}

/// Trains a [`RoamFlowPolicy`] on expert demonstrations (see the [module docs](self)).
pub struct Stage1Trainer<'a> {
    config: Stage1Config,
    train: &'a Dataset,
    val: Option<&'a Dataset>,
    train_fields: Vec<DistanceField>,
    val_fields: Vec<DistanceField>,
    train_worlds: Vec<World>,
    indices: Vec<SampleIndex>,
    val_set: Vec<Sample>,
    policy: Option<RoamFlowPolicy>,
    optimizer: ModuleOptimizer,
    evaluator_optimizer: ModuleOptimizer,
    /// The generator's training objective (MeanFlow's, or a baseline's) and its sampler.
    objective: AnyGenerator,
    device: Device,
    step: usize,
    history: History,
    order: Option<(usize, Vec<usize>)>,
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
        let (header, mut sections) = read_policy_checkpoint(path)?;
        if header.kind != "stage1" || sections.len() != 3 {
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
        let n = sample_indices(train).len();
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
        let indices = sample_indices(train);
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
        let (val_fields, val_set) = match val {
            Some(v) => (distance_fields(v)?, validation_samples(v, &config)?),
            None => (Vec::new(), Vec::new()),
        };
        Ok(Self {
            // MeanFlow's proposals take one step, as they always have (whatever the policy's
            // `sampler_steps`); a baseline's take its own sampler.
            objective: config.policy.method.build(&config.meanflow, 1)?,
            config,
            train,
            val,
            train_fields,
            val_fields,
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

    fn learning_rate(&self) -> f64 {
        let w = self.config.warmup_steps;
        if w == 0 {
            self.config.learning_rate
        } else {
            self.config.learning_rate * ((self.step + 1) as f64 / w as f64).min(1.0)
        }
    }

    fn batch_order(&mut self, epoch: usize) -> &[usize] {
        if self.order.as_ref().is_none_or(|(e, _)| *e != epoch) {
            let mut order: Vec<usize> = (0..self.indices.len()).collect();
            order.shuffle(&mut stream(self.config.seed, EPOCH_STREAM + epoch as u64));
            self.order = Some((epoch, order));
        }
        &self.order.as_ref().expect("just set").1
    }

    fn losses(
        &self,
        policy: &RoamFlowPolicy,
        dataset: &Dataset,
        fields: &[DistanceField],
        samples: &[Sample],
        images: &BatchImages,
        rng: &mut ChaCha8Rng,
    ) -> Result<Losses> {
        let device = policy.device();
        let b = samples.len();
        let t = self.config.policy.actions.horizon;
        let (observations, goals) = images.views();
        let evaluator_only = self.config.evaluator_only;
        let context = if evaluator_only {
            // The frozen encoder in inference mode (BatchNorm running statistics, as at
            // deployment), lifted back to the autodiff device for the evaluator's graph.
            let plain = device.clone().inner();
            let input = policy.encoder_input(&observations, &goals, &plain)?;
            let context = policy.encoder.clone().valid().forward(&input)?.context;
            if device.is_autodiff() {
                context.autodiff()
            } else {
                context
            }
        } else {
            let input = policy.encoder_input(&observations, &goals, &device)?;
            policy.encoder.forward(&input)?.context
        };

        // Imitation only where the expert's waypoints lead to the goal.
        let imitated: Vec<usize> = (0..b).filter(|&k| samples[k].kind.imitated()).collect();
        let meanflow = if imitated.is_empty() || evaluator_only {
            None
        } else {
            let expert: Vec<f32> = imitated
                .iter()
                .flat_map(|&k| samples[k].normalized.iter().copied())
                .collect();
            let m = imitated.len();
            let x = Tensor::<3>::from_data(TensorData::new(expert, [m, t, 2]), &device);
            let rows: Vec<i64> = imitated.iter().map(|&k| k as i64).collect();
            let rows = Tensor::<1, Int>::from_data(TensorData::new(rows, [m]), &device);
            let cond = if m == b {
                context.clone()
            } else {
                context.clone().select(0, rows)
            };
            Some(self.objective.loss(&policy.generator, x, cond, rng)?)
        };

        let distance_target: Vec<f32> = samples.iter().map(|s| s.distance).collect();
        let distance_target =
            Tensor::<1>::from_data(TensorData::new(distance_target, [b]), &device);
        let distance = if evaluator_only {
            Tensor::<1>::zeros([1], &device)
        } else {
            (policy.encoder.distance(context.clone())? - distance_target)
                .powi_scalar(2)
                .mean()
        };

        // The auxiliary relative goal pose, where the goal is in the observation's scene.
        let posed: Vec<usize> = (0..b).filter(|&k| samples[k].goal_pose.is_some()).collect();
        let goal_pose = if evaluator_only || self.config.goal_pose_weight == 0.0 || posed.is_empty()
        {
            Tensor::<1>::zeros([1], &device)
        } else {
            let m = posed.len();
            let target: Vec<f32> = posed
                .iter()
                .flat_map(|&k| samples[k].goal_pose.expect("filtered"))
                .collect();
            let target = Tensor::<2>::from_data(TensorData::new(target, [m, 4]), &device);
            let rows: Vec<i64> = posed.iter().map(|&k| k as i64).collect();
            let rows = Tensor::<1, Int>::from_data(TensorData::new(rows, [m]), &device);
            let predicted = policy.encoder.goal_pose(context.clone().select(0, rows))?;
            (predicted - target).powi_scalar(2).mean()
        };

        let (evaluator, target_mean) = match &self.config.policy.method {
            GeneratorMethod::NavDp(navdp) => {
                let (trajectories, targets, mean) =
                    navdp_critic_targets(navdp, dataset, fields, samples, t, rng)?;
                let trajectories =
                    Tensor::<4>::from_data(TensorData::new(trajectories, [b, 2, t, 2]), &device);
                let targets = Tensor::<2>::from_data(TensorData::new(targets, [b, 2]), &device);
                let condition =
                    policy.evaluator_condition(context.clone().detach(), &observations)?;
                let mut terms = policy
                    .evaluator
                    .loss_terms(condition, trajectories, targets)?;
                // NavDP's critic loss is the MSE alone.
                terms.ranking = terms.ranking.mul_scalar(0.0);
                (terms, mean)
            }
            _ => {
                // Proposals from the current generator, without a graph (MeanFlow: one
                // step; a baseline: its own sampler).
                let n = self.config.train_candidates;
                let plain_context = context.clone().detach().inner();
                let generator = policy.generator.clone().valid();
                let proposals = self.objective.generate(&generator, plain_context, n, rng)?;
                let metres = to_vec(self.config.policy.actions.decode_tensor(proposals))?;
                let mut targets = Vec::with_capacity(b * n);
                for (k, s) in samples.iter().enumerate() {
                    let scene = dataset.trajectories[s.index.trajectory].scene;
                    let clearance = RobotFrameClearance {
                        field: &fields[scene],
                        pose: s.pose,
                    };
                    let chunk = &metres[k * n * t * 2..(k + 1) * n * t * 2];
                    targets.extend(
                        target_scores(chunk, t, &clearance, &self.config.target)?
                            .into_iter()
                            .map(|v| v.max(self.config.target_floor)),
                    );
                }
                let target_mean =
                    targets.iter().map(|&v| v as f64).sum::<f64>() / targets.len() as f64;
                let trajectories =
                    Tensor::<4>::from_data(TensorData::new(metres, [b, n, t, 2]), &device);
                let targets = Tensor::<2>::from_data(TensorData::new(targets, [b, n]), &device);
                let condition =
                    policy.evaluator_condition(context.clone().detach(), &observations)?;
                let terms = policy
                    .evaluator
                    .loss_terms(condition, trajectories, targets)?;
                (terms, target_mean)
            }
        };

        let mut total = distance.clone().mul_scalar(self.config.distance_weight)
            + goal_pose.clone().mul_scalar(self.config.goal_pose_weight)
            + evaluator
                .mse
                .clone()
                .mul_scalar(self.config.evaluator_weight)
            + evaluator
                .ranking
                .clone()
                .mul_scalar(self.config.evaluator_ranking_weight);
        if let Some(m) = &meanflow {
            total = total + m.loss.clone();
        }
        Ok(Losses {
            total,
            meanflow,
            distance,
            evaluator: evaluator.mse,
            evaluator_ranking: evaluator.ranking,
            goal_pose,
            target_mean,
        })
    }

    /// Takes one optimiser step; returns its record (also appended to the history).
    pub fn step(&mut self) -> Result<StepRecord> {
        let started = Instant::now();
        let spe = self.steps_per_epoch();
        let epoch = self.step / spe;
        let position = self.step % spe;
        let batch = self.config.batch_size;
        let order = self.batch_order(epoch)[position * batch..(position + 1) * batch].to_vec();
        let picked: Vec<SampleIndex> = order.iter().map(|&i| self.indices[i]).collect();
        let mut rng = stream(self.config.seed, STEP_STREAM + self.step as u64);
        // Dropout and stochastic depth draw from the device's generator. It is one per
        // process: two trainers stepping concurrently in one process are not reproducible.
        self.device
            .seed(self.config.seed ^ (self.step as u64).wrapping_mul(0x9E37_79B9));
        let samples = picked
            .into_iter()
            .map(|i| {
                draw_sample(
                    self.train,
                    &self.config.policy.actions,
                    &self.config.samples,
                    self.train_worlds.as_slice(),
                    i,
                    &mut rng,
                )
            })
            .collect::<Result<Vec<_>>>()?;
        let images = batch_images(
            self.train,
            &samples,
            Some(&self.config.samples.augment),
            &mut rng,
        );
        let policy = self
            .policy
            .take()
            .expect("the policy is put back after every step");
        let losses = match self.losses(
            &policy,
            self.train,
            &self.train_fields,
            &samples,
            &images,
            &mut rng,
        ) {
            Ok(l) => l,
            Err(e) => {
                self.policy = Some(policy);
                return Err(e);
            }
        };
        let (mf_loss, mf_mse) = losses.meanflow_terms();
        let values = to_vec(Tensor::cat(
            vec![
                losses.total.clone().detach().inner(),
                mf_loss.detach().inner(),
                mf_mse.inner(),
                losses.distance.clone().detach().inner(),
                losses.evaluator.clone().detach().inner(),
                losses.evaluator_ranking.clone().detach().inner(),
                losses.goal_pose.clone().detach().inner(),
            ],
            0,
        ));
        let values = match values {
            Ok(v) if v.iter().all(|x| x.is_finite()) => v,
            Ok(v) => {
                self.policy = Some(policy);
                return Err(Error::Input {
                    what: "training loss",
                    reason: format!(
                        "not finite at step {} (total, meanflow, mse, distance, evaluator, \
                         ranking = {v:?}); \
                         lower the learning rate",
                        self.step
                    ),
                });
            }
            Err(e) => {
                self.policy = Some(policy);
                return Err(e);
            }
        };
        let lr = self.learning_rate();
        // Two updates, as in Algorithm 1: θ (and the encoder, the distance head) by the
        // imitation losses, φ by the regression, each with its own AdamW state and
        // gradient clipping (the evaluator's larger gradients must not shrink the others').
        let mut grads = losses.total.backward();
        let mut evaluator_grads = GradientsParams::from_module(&mut grads, &policy.evaluator);
        let mut main_grads = GradientsParams::from_module(&mut grads, &policy);
        if let Some(max_norm) = self
            .config
            .grad_clip_norm
            .filter(|_| self.config.grad_clip_global)
        {
            clip_global_norm(&policy, &mut main_grads, max_norm);
            clip_global_norm(&policy.evaluator, &mut evaluator_grads, max_norm);
        }
        let policy = if self.config.evaluator_only {
            policy
        } else {
            self.optimizer.step(lr, policy, main_grads)
        };
        let policy = self.evaluator_optimizer.step(lr, policy, evaluator_grads);
        self.policy = Some(policy);
        let record = StepRecord {
            step: self.step,
            epoch,
            loss: values[0] as f64,
            meanflow_loss: values[1] as f64,
            meanflow_mse: values[2] as f64,
            distance_loss: values[3] as f64,
            evaluator_loss: values[4] as f64,
            evaluator_ranking_loss: values[5] as f64,
            goal_pose_loss: values[6] as f64,
            target_mean: losses.target_mean,
            learning_rate: lr,
            seconds: started.elapsed().as_secs_f64(),
        };
        self.history.steps.push(record.clone());
        self.step += 1;
        Ok(record)
    }

    /// Validation losses and offline metrics on the held-out samples (`None` without a
    /// validation set). Deterministic for a given policy and epoch.
    pub fn validate(&self, epoch: usize) -> Result<Option<EpochRecord>> {
        let Some(val) = self.val else {
            return Ok(None);
        };
        if self.val_set.is_empty() {
            return Ok(None);
        }
        let policy = self.policy().clone().valid();
        let mut rng = stream(self.config.seed, VAL_STREAM + 1 + epoch as u64);
        let (mut mf, mut mf_n, mut dist, mut eval, mut rank, mut n) =
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let (mut pose, mut pose_n) = (0.0, 0.0);
        for chunk in self.val_set.chunks(self.config.batch_size) {
            let images = batch_images(val, chunk, None, &mut rng);
            let l = self.losses(&policy, val, &self.val_fields, chunk, &images, &mut rng)?;
            let imitated = chunk.iter().filter(|s| s.kind.imitated()).count() as f64;
            let v = to_vec(Tensor::cat(
                vec![
                    l.meanflow_terms().1,
                    l.distance,
                    l.evaluator,
                    l.evaluator_ranking,
                    l.goal_pose,
                ],
                0,
            ))?;
            let posed = chunk.iter().filter(|s| s.goal_pose.is_some()).count() as f64;
            pose += v[4] as f64 * posed;
            pose_n += posed;
            let w = chunk.len() as f64;
            mf += v[0] as f64 * imitated;
            mf_n += imitated;
            dist += v[1] as f64 * w;
            eval += v[2] as f64 * w;
            rank += v[3] as f64 * w;
            n += w;
        }
        // Trajectory metrics where the expert's waypoints are the answer.
        let imitated: Vec<Sample> = self
            .val_set
            .iter()
            .filter(|s| s.kind.imitated())
            .cloned()
            .collect();
        let metrics = evaluate(
            &policy,
            val,
            &self.val_fields,
            &imitated,
            self.config.eval_candidates,
            &self.config.target,
            self.config.robot_radius,
            self.config.batch_size,
            &mut rng,
        )?;
        Ok(Some(EpochRecord {
            epoch,
            step: self.step,
            val_meanflow_mse: mf / mf_n.max(1.0),
            val_distance_loss: dist / n,
            val_evaluator_loss: eval / n,
            val_evaluator_ranking_loss: rank / n,
            val_goal_pose_loss: pose / pose_n.max(1.0),
            metrics,
        }))
    }

    /// Writes a resumable checkpoint (weights, optimizer state, configuration, history).
    pub fn save_checkpoint(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let state = TrainingState {
            step: self.step,
            stage1: self.config.clone(),
            train_samples: self.indices.len(),
            history: self.history.clone(),
        };
        let header = PolicyHeader::training_json("stage1", 1, &self.config.policy, &state, path)?;
        // From the inference view: it carries the BatchNorm running statistics as the
        // training forward passes left them (the autodiff module's record did not).
        let weights = self.policy().clone().valid().weight_bytes()?;
        let record = |o: &ModuleOptimizer| checkpoint::optimizer_bytes(o, path);
        let main = record(&self.optimizer)?;
        let evaluator = record(&self.evaluator_optimizer)?;
        checkpoint::write(path, &header, &[&weights, &main, &evaluator])
    }

    /// Runs to the end (or to `max_steps`), writing into `out`:
    /// `checkpoint.rfp` (resumable, every `checkpoint_every` steps and at each epoch end),
    /// `train.csv` and `val.csv` (curves), `curves.png` (and `curves.svg`), and at the end `policy.rfp`
    /// (weights only) and `metrics.json` (the last validation).
    pub fn run(&mut self, out: impl AsRef<Path>, progress: bool) -> Result<RunSummary> {
        let out = out.as_ref();
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let total = self.total_steps();
        let spe = self.steps_per_epoch();
        let bar = if progress {
            ProgressBar::new(total as u64)
        } else {
            ProgressBar::hidden()
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} steps ({eta} left) {msg}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_position(self.step as u64);
        // In a log file the bar does not draw: print a line now and then instead.
        let log_lines = progress && !std::io::stderr().is_terminal();
        let checkpoint_path = out.join("checkpoint.rfp");
        while self.step < total {
            let record = self.step()?;
            let message = format!(
                "epoch {} loss {:.4} mf {:.4} dist {:.2} eval {:.3}",
                record.epoch,
                record.loss,
                record.meanflow_mse,
                record.distance_loss,
                record.evaluator_loss
            );
            if log_lines && (self.step.is_multiple_of(50) || self.step == total) {
                tracing::info!(
                    "step {}/{total} ({:.2} s/step): {message}",
                    self.step,
                    record.seconds
                );
            }
            bar.set_message(message);
            bar.inc(1);
            let epoch_end = self.step.is_multiple_of(spe) || self.step == total;
            let val_due =
                self.config.val_every > 0 && self.step.is_multiple_of(self.config.val_every);
            if (epoch_end || val_due)
                && let Some(e) = self.validate(record.epoch)?
            {
                let line = format!(
                    "epoch {}: val mf {:.4}, ADE chosen {:.3} m / best {:.3} m / first with another goal {:.3} m, spearman {:.3}, close {:.1}%",
                    e.epoch,
                    e.val_meanflow_mse,
                    e.metrics.chosen_ade_m,
                    e.metrics.best_ade_m,
                    e.metrics.shuffled_goal_ade_m,
                    e.metrics.spearman,
                    100.0 * e.metrics.chosen_close_share
                );
                if log_lines {
                    tracing::info!("{line}");
                } else if progress {
                    bar.println(line);
                }
                self.history.epochs.push(e);
            }
            if epoch_end || self.step.is_multiple_of(self.config.checkpoint_every) {
                self.save_checkpoint(&checkpoint_path)?;
                write_curves(&self.history, out)?;
            }
        }
        bar.finish_and_clear();
        write_curves(&self.history, out)?;
        let policy_path = out.join("policy.rfp");
        self.policy().clone().valid().save(&policy_path)?;
        let final_metrics = self.history.epochs.last().map(|e| e.metrics.clone());
        let summary = RunSummary {
            steps: self.step,
            final_metrics,
            policy_path,
        };
        let metrics_path = out.join("metrics.json");
        let text = serde_json::to_string_pretty(&summary).expect("serializable");
        crate::atomic::write_atomic(&metrics_path, text.as_bytes())
            .map_err(|(p, e)| Error::io(&p, e))?;
        Ok(summary)
    }
}

/// NavDP's critic data for a batch: per sample the expert's trajectory and its negative
/// (rotated about the start by a yaw within [`NavDpConfig::negative_max_yaw_deg`]), in
/// metres, with NavDP's labels from the scene's distance field; and the mean label.
fn navdp_critic_targets(
    config: &NavDpConfig,
    dataset: &Dataset,
    fields: &[DistanceField],
    samples: &[Sample],
    horizon: usize,
    rng: &mut ChaCha8Rng,
) -> Result<(Vec<f32>, Vec<f32>, f64)> {
    let max_yaw = config.negative_max_yaw_deg.to_radians();
    let mut trajectories = Vec::with_capacity(samples.len() * 2 * horizon * 2);
    let mut labels = Vec::with_capacity(samples.len() * 2);
    for s in samples {
        let yaw = if max_yaw > 0.0 {
            rng.random_range(-max_yaw..=max_yaw)
        } else {
            0.0
        };
        let negative = rotate_about_start(&s.waypoints, yaw);
        let pair: Vec<f32> = s
            .waypoints
            .iter()
            .chain(&negative)
            .flat_map(|p| [p[0], p[1]])
            .collect();
        let scene = dataset.trajectories[s.index.trajectory].scene;
        let clearance = RobotFrameClearance {
            field: &fields[scene],
            pose: s.pose,
        };
        labels.extend(navdp_labels(&pair, horizon, &clearance, &config.labels)?);
        trajectories.extend(pair);
    }
    let mean = labels.iter().map(|&v| v as f64).sum::<f64>() / labels.len().max(1) as f64;
    Ok((trajectories, labels, mean))
}

/// Writes `train.csv` (the columns of [`StepRecord`]), `val.csv` (of [`ValRow`]) and
/// `curves.png` and `curves.svg` for `history` into `out`.
pub fn write_curves(history: &History, out: &Path) -> Result<()> {
    crate::table::write_csv(&out.join("train.csv"), &history.steps)?;
    let val: Vec<ValRow> = history.epochs.iter().map(ValRow::from).collect();
    crate::table::write_csv(&out.join("val.csv"), &val)?;
    curves_figure(history).save_png_and_svg(out.join("curves.png"))?;
    Ok(())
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

/// Moving average over a window, for readable per-step curves.
fn smooth(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let w = window.max(1);
    (0..points.len())
        .map(|i| {
            let lo = i.saturating_sub(w - 1);
            let slice = &points[lo..=i];
            (
                points[i].0,
                slice.iter().map(|p| p.1).sum::<f64>() / slice.len() as f64,
            )
        })
        .collect()
}

fn curves_figure(history: &History) -> Figure {
    let window = (history.steps.len() / 50).max(1);
    let per_step = |f: fn(&StepRecord) -> f64| -> Vec<(f64, f64)> {
        smooth(
            &history
                .steps
                .iter()
                .map(|s| (s.step as f64, f(s)))
                .collect::<Vec<_>>(),
            window,
        )
    };
    let per_epoch = |f: fn(&EpochRecord) -> f64| -> Vec<(f64, f64)> {
        history
            .epochs
            .iter()
            .map(|e| (e.step as f64, f(e)))
            .collect()
    };
    Figure {
        columns: 2,
        charts: vec![
            Chart::new("MeanFlow MSE", "step", "mse")
                .series("train", per_step(|s| s.meanflow_mse))
                .series("val", per_epoch(|e| e.val_meanflow_mse))
                .log_y(true),
            Chart::new("Evaluator MSE and ranking term", "step", "mse")
                .series("train", per_step(|s| s.evaluator_loss))
                .series("val", per_epoch(|e| e.val_evaluator_loss))
                .series("train ranking", per_step(|s| s.evaluator_ranking_loss))
                .series("val ranking", per_epoch(|e| e.val_evaluator_ranking_loss))
                .log_y(true),
            Chart::new("Distance head MSE", "step", "strides^2")
                .series("train", per_step(|s| s.distance_loss))
                .series("val", per_epoch(|e| e.val_distance_loss))
                .log_y(true),
            Chart::new("Val waypoint error (ADE)", "step", "metres")
                .series("chosen", per_epoch(|e| e.metrics.chosen_ade_m))
                .series("best of N", per_epoch(|e| e.metrics.best_ade_m))
                .series(
                    "first (no selection)",
                    per_epoch(|e| e.metrics.random_ade_m),
                ),
            Chart::new("Val evaluator rank correlation", "step", "spearman")
                .series("spearman", per_epoch(|e| e.metrics.spearman)),
            Chart::new("Val close calls (< robot radius)", "step", "share")
                .series("chosen", per_epoch(|e| e.metrics.chosen_close_share))
                .series(
                    "first (no selection)",
                    per_epoch(|e| e.metrics.random_close_share),
                ),
        ],
    }
}
