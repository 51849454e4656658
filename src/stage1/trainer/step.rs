//! The training loop: one optimiser step, validation, the resumable checkpoint and the
//! run to the end.

use std::io::IsTerminal;
use std::path::Path;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{GradientsParams, ModuleOptimizer};
use burn::tensor::Tensor;

use super::curves::write_curves;
use super::data::{STEP_STREAM, VAL_STREAM, stream};
use super::records::{EpochRecord, RunSummary, StepRecord, TrainingState};
use super::setup::Stage1Trainer;
use crate::checkpoint;
use crate::error::{Error, Result};
use crate::policy::{PolicyHeader, to_vec};
use crate::stage1::clip::clip_global_norm;
use crate::stage1::metrics::evaluate;
use crate::stage1::samples::{Sample, SampleIndex, batch_images, draw_sample};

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
    /// (weights only) and `metrics.json` (the last validation).
    pub fn run(&mut self, out: impl AsRef<Path>, progress: bool) -> Result<RunSummary> {
        let out = out.as_ref();
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let total = self.total_steps();
        let spe = self.steps_per_epoch();
        let bar = crate::progress::bar(total as u64, "steps", progress);
        bar.set_position(self.step as u64);
        // In a log file the bar does not draw: print a line now and then instead.
        let log_lines = progress && !std::io::stderr().is_terminal();
        let checkpoint_path = out.join("checkpoint");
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
