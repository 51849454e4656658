//! The training loop: one optimiser step, validation, the resumable checkpoint and the
//! run to the end.

use std::path::Path;
use std::time::Instant;

use std::sync::mpsc::sync_channel;

use burn::module::Module;
use burn::optim::{GradientsAccumulator, GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_encoder::training_ops::{burn_ops_only, with_burn_ops};

use super::curves::write_curves;
use super::data::{STEP_STREAM, VAL_STREAM, stream};
use super::losses::{BatchRef, LossContext};
use super::records::{EpochRecord, RunSummary, StepRecord, TrainingState};
use super::setup::Stage1Trainer;
use super::shards::{
    BatchShare, EncoderTurn, device_seed, initialise_lazy_parameters, settle_running_averages,
};
use crate::checkpoint;
use crate::error::{Error, Result};
use crate::policy::{PolicyHeader, RoamFlowPolicy, to_vec};
use crate::progress::Progress;
use crate::stage1::clip::clip_global_norm;
use crate::stage1::metrics::evaluate;
use crate::stage1::samples::{BatchImages, Sample, SampleIndex, batch_images, draw_sample};

impl<'a> Stage1Trainer<'a> {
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
        let pass = match self.passes(&policy, &samples, &images, &mut rng) {
            Ok(p) if p.values.iter().all(|x| x.is_finite()) => p,
            Ok(p) => {
                self.policy = Some(policy);
                return Err(Error::Input {
                    what: "training loss",
                    reason: format!(
                        "not finite at step {} (total, meanflow, mse, distance, evaluator, \
                         ranking = {:?}); \
                         lower the learning rate",
                        self.step, p.values
                    ),
                });
            }
            Err(e) => {
                self.policy = Some(policy);
                return Err(e);
            }
        };
        let values = pass.values;
        let (mut main_grads, mut evaluator_grads) = (pass.main, pass.evaluator);
        let lr = self.learning_rate();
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
            loss: values[0],
            meanflow_loss: values[1],
            meanflow_mse: values[2],
            distance_loss: values[3],
            evaluator_loss: values[4],
            evaluator_ranking_loss: values[5],
            goal_pose_loss: values[6],
            target_mean: pass.target_mean,
            learning_rate: lr,
            seconds: started.elapsed().as_secs_f64(),
        };
        self.history.steps.push(record.clone());
        self.step += 1;
        Ok(record)
    }

    /// What the losses need from the trainer.
    fn loss_context(&self) -> LossContext<'_> {
        LossContext {
            config: &self.config,
            objective: &self.objective,
        }
    }

    /// The forward and backward passes of one step's batch: on this thread as one shard,
    /// or cut into [`Stage1Config::shards`](crate::stage1::Stage1Config::shards) shards on
    /// a thread each (see [`super::shards`]). `rng` continues the step's stream.
    fn passes(
        &self,
        policy: &RoamFlowPolicy,
        samples: &[Sample],
        images: &BatchImages,
        rng: &mut ChaCha8Rng,
    ) -> Result<Pass> {
        let context = self.loss_context();
        let whole = BatchShare::of(samples);
        let shards = self.config.shards;
        let batch = BatchRef {
            dataset: self.train,
            fields: &self.train_fields,
            worlds: &self.train_worlds,
            samples,
            images,
        };
        self.device
            .seed(device_seed(self.config.seed, self.step, 0));
        if shards == 1 {
            return shard_pass(context, policy, batch, rng, &whole, None);
        }
        initialise_lazy_parameters(policy);
        settle_running_averages(policy);
        let size = samples.len().div_ceil(shards);
        // The reference-ops switch is per thread: the shards' threads take this one's.
        let burn_ops = burn_ops_only();
        let seeds: Vec<u64> = (0..shards).map(|_| rng.random()).collect();
        let drop_path_seeds: Vec<u64> = (0..shards).map(|_| rng.random()).collect();
        // Shard k waits for shard k - 1's Transformer pass and hands over to shard k + 1.
        let (senders, receivers): (Vec<_>, Vec<_>) = (1..shards).map(|_| sync_channel(1)).unzip();
        let waits = std::iter::once(None).chain(receivers.into_iter().map(Some));
        let hand_overs = senders.into_iter().map(Some).chain(std::iter::once(None));
        let results: Vec<Result<Pass>> = std::thread::scope(|scope| {
            let handles: Vec<_> = samples
                .chunks(size)
                .enumerate()
                .zip(waits.zip(hand_overs))
                .map(|((k, chunk), (wait, hand_over))| {
                    // Its own leaves, so that each shard's graph is its own (and its
                    // backward pass does not wait for another's lock).
                    let fork = if self.config.evaluator_only {
                        // Only the evaluator trains. Forked leaves of the frozen parts
                        // would never reach a backward pass, and burn's autodiff keeps
                        // such orphans and sweeps all of them after every backward: the
                        // step grew from 0.2 s to 3 s over 400 steps before this.
                        let mut fork = policy.clone();
                        fork.evaluator = fork.evaluator.fork(&self.device);
                        fork
                    } else {
                        policy.clone().fork(&self.device)
                    };
                    let chunk_images = images.range(k * size..k * size + chunk.len());
                    let seed = seeds[k];
                    let turn = EncoderTurn {
                        seed: device_seed(self.config.seed, self.step, k),
                        drop_path_seed: drop_path_seeds[k],
                        wait,
                        hand_over,
                    };
                    let whole = &whole;
                    let pool = &self.shard_pools[k];
                    scope.spawn(move || {
                        let pass = move || {
                            let mut rng = ChaCha8Rng::seed_from_u64(seed);
                            let shard = BatchRef {
                                samples: chunk,
                                images: &chunk_images,
                                ..batch
                            };
                            shard_pass(context, &fork, shard, &mut rng, whole, Some(&turn))
                        };
                        // Every op of the shard runs on its pool's one thread: no other
                        // shard's work is stolen into it half way.
                        pool.install(move || {
                            if burn_ops {
                                with_burn_ops(pass)
                            } else {
                                pass()
                            }
                        })
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| {
                    h.join().unwrap_or_else(|_| {
                        Err(Error::Input {
                            what: "training step",
                            reason: "a shard's thread panicked".into(),
                        })
                    })
                })
                .collect()
        });
        settle_running_averages(policy);
        let mut main = GradientsAccumulator::new();
        let mut evaluator = GradientsAccumulator::new();
        let mut values = [0.0; 7];
        let mut target_mean = 0.0;
        for result in results {
            let pass = result?;
            for (v, p) in values.iter_mut().zip(pass.values) {
                *v += p;
            }
            target_mean += pass.target_mean;
            main.accumulate(policy, pass.main);
            evaluator.accumulate(&policy.evaluator, pass.evaluator);
        }
        Ok(Pass {
            values,
            target_mean,
            main: main.grads(),
            evaluator: evaluator.grads(),
        })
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
        let (mut dist, mut eval, mut rank, mut n) = (0.0, 0.0, 0.0, 0.0);
        let (mut pose, mut pose_n) = (0.0, 0.0);
        // The MeanFlow error of the imitated rows, split by target kind: the rows with
        // r = t regress onto v, a fixed target; the others onto a target built from the
        // current model's du/dt.
        let (mut fixed, mut fixed_n, mut dependent, mut dependent_n) = (0.0, 0, 0.0, 0);
        for chunk in self.val_set.chunks(self.config.batch_size) {
            let images = batch_images(val, chunk, None, &mut rng);
            let batch = BatchRef {
                dataset: val,
                fields: &self.val_fields,
                worlds: &self.val_worlds,
                samples: chunk,
                images: &images,
            };
            let l = self.loss_context().losses(
                &policy,
                batch,
                &mut rng,
                &BatchShare::of(chunk),
                None,
            )?;
            if let Some(m) = &l.meanflow {
                let ((f, f_n), (d, d_n)) = m.error_by_target_kind()?;
                (fixed, fixed_n, dependent, dependent_n) =
                    (fixed + f, fixed_n + f_n, dependent + d, dependent_n + d_n);
            }
            let v = to_vec(Tensor::cat(
                vec![l.distance, l.evaluator, l.evaluator_ranking, l.goal_pose],
                0,
            ))?;
            let posed = chunk.iter().filter(|s| s.goal_pose.is_some()).count() as f64;
            pose += v[3] as f64 * posed;
            pose_n += posed;
            let w = chunk.len() as f64;
            dist += v[0] as f64 * w;
            eval += v[1] as f64 * w;
            rank += v[2] as f64 * w;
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
            val_meanflow_mse: (fixed + dependent) / (fixed_n + dependent_n).max(1) as f64,
            val_meanflow_mse_fixed_target: fixed / fixed_n.max(1) as f64,
            val_meanflow_mse_model_target: dependent / dependent_n.max(1) as f64,
            val_distance_loss: dist / n,
            val_evaluator_loss: eval / n,
            val_evaluator_ranking_loss: rank / n,
            val_goal_pose_loss: pose / pose_n.max(1.0),
            metrics,
        }))
    }

    /// Writes a resumable checkpoint folder at `path` (weights as a policy file, both
    /// optimizer states, and `state.json` with the configuration, step and history; see
    /// [`checkpoint::write_folder`]).
    pub fn save_checkpoint(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let state = TrainingState {
            step: self.step,
            stage1: self.config.clone(),
            train_samples: self.indices.len(),
            history: self.history.clone(),
        };
        let header = PolicyHeader::training_json(
            crate::policy::CheckpointKind::Stage1,
            1,
            &self.config.policy,
            &state,
            path,
        )?;
        // From the inference view: it carries the BatchNorm running statistics as the
        // training forward passes left them (the autodiff module's record did not).
        let weights = self.policy().clone().valid().weight_bytes()?;
        let record = |o: &ModuleOptimizer| checkpoint::optimizer_bytes(o, path);
        let main = record(&self.optimizer)?;
        let evaluator = record(&self.evaluator_optimizer)?;
        let model_header = PolicyHeader::policy_json(&self.config.policy, 1, path)?;
        checkpoint::write_folder(
            path,
            &header,
            &model_header,
            weights,
            &[
                ("optimizer.bin", &main),
                ("evaluator_optimizer.bin", &evaluator),
            ],
        )
    }

    /// Runs to the end (or to `max_steps`), writing into `out`:
    /// `checkpoint/` (resumable, every `checkpoint_every` steps and at each epoch end),
    /// `train.csv` and `val.csv` (curves), `curves.png` (and `curves.svg`), and at the end `policy.rfp`
    /// (weights only) and `metrics.json` (the last validation), and the weights every
    /// [`snapshot_every`](crate::stage1::Stage1Config::snapshot_every) steps
    /// ([`snapshot_path`]). Each step and each validation is reported to `progress`.
    pub fn run(&mut self, out: impl AsRef<Path>, progress: &dyn Progress) -> Result<RunSummary> {
        let out = out.as_ref();
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let total = self.total_steps();
        let spe = self.steps_per_epoch();
        progress.start(total as u64, self.step as u64);
        let checkpoint_path = out.join("checkpoint");
        while self.step < total {
            let record = self.step()?;
            progress.advance(
                self.step as u64,
                &format!(
                    "{:.2} s/step, epoch {} loss {:.4} mf {:.4} dist {:.2} eval {:.3}",
                    record.seconds,
                    record.epoch,
                    record.loss,
                    record.meanflow_mse,
                    record.distance_loss,
                    record.evaluator_loss
                ),
            );
            let epoch_end = self.step.is_multiple_of(spe) || self.step == total;
            let val_due =
                self.config.val_every > 0 && self.step.is_multiple_of(self.config.val_every);
            if (epoch_end || val_due)
                && let Some(e) = self.validate(record.epoch)?
            {
                progress.note(&format!(
                    "epoch {}: val mf {:.4} (r = t rows {:.4}), ADE chosen {:.3} m / best {:.3} m / first with another goal {:.3} m, spearman {:.3}, close {:.1}%",
                    e.epoch,
                    e.val_meanflow_mse,
                    e.val_meanflow_mse_fixed_target,
                    e.metrics.chosen_ade_m,
                    e.metrics.best_ade_m,
                    e.metrics.shuffled_goal_ade_m,
                    e.metrics.spearman,
                    100.0 * e.metrics.chosen_close_share
                ));
                self.history.epochs.push(e);
            }
            if epoch_end || self.step.is_multiple_of(self.config.checkpoint_every) {
                self.save_checkpoint(&checkpoint_path)?;
                write_curves(&self.history, out)?;
            }
            let every = self.config.snapshot_every;
            if every > 0 && self.step.is_multiple_of(every) {
                let dir = out.join(SNAPSHOTS);
                std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
                self.policy()
                    .clone()
                    .valid()
                    .save(snapshot_path(out, self.step))?;
            }
        }
        progress.finish();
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

/// The folder of a run's snapshots.
const SNAPSHOTS: &str = "snapshots";

/// Where [`Stage1Trainer::run`] keeps the weights after `step` steps when
/// [`snapshot_every`](crate::stage1::Stage1Config::snapshot_every) asks for them:
/// `<out>/snapshots/policy-step-NNNNNN.rfp` (zero-padded, so that the names sort by step).
pub fn snapshot_path(out: impl AsRef<Path>, step: usize) -> std::path::PathBuf {
    out.as_ref()
        .join(SNAPSHOTS)
        .join(format!("policy-step-{step:06}.rfp"))
}

/// One shard's part of a step: its loss values (total, MeanFlow loss, MSE, distance,
/// evaluator, ranking, goal pose; each already scaled by the shard's share of the batch)
/// and its gradients.
struct Pass {
    values: [f64; 7],
    target_mean: f64,
    main: GradientsParams,
    evaluator: GradientsParams,
}

/// The losses of one shard and their gradients.
fn shard_pass(
    context: LossContext<'_>,
    policy: &RoamFlowPolicy,
    batch: BatchRef<'_>,
    rng: &mut ChaCha8Rng,
    whole: &BatchShare,
    turn: Option<&EncoderTurn>,
) -> Result<Pass> {
    let losses = context.losses(policy, batch, rng, whole, turn)?;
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
    ))?;
    let mut out = [0.0; 7];
    for (o, v) in out.iter_mut().zip(&values) {
        *o = *v as f64;
    }
    if !out.iter().all(|v| v.is_finite()) {
        // The step reports it; no backward pass for a step that is not taken.
        return Ok(Pass {
            values: out,
            target_mean: losses.target_mean,
            main: GradientsParams::new(),
            evaluator: GradientsParams::new(),
        });
    }
    // Two updates, as in Algorithm 1: θ (and the encoder, the distance head) by the
    // imitation losses, φ by the regression, each with its own AdamW state and gradient
    // clipping (the evaluator's larger gradients must not shrink the others').
    let mut grads = losses.total.backward();
    let evaluator = GradientsParams::from_module(&mut grads, &policy.evaluator);
    let main = GradientsParams::from_module(&mut grads, policy);
    Ok(Pass {
        values: out,
        target_mean: losses.target_mean,
        main,
        evaluator,
    })
}
