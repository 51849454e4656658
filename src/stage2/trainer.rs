//! The Stage II loop: rollouts in closed loop on train scenes, then a PPO update of the
//! generator θ and the noise head θ' with the encoder and evaluator frozen.

use std::cell::RefCell;
use std::path::Path;
use std::rc::Rc;
use std::time::Instant;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use roamflow_meanflow::{ConditionalUnet1D, StochasticPolicy, VelocityModel};
use roamflow_rl::{
    EpisodeEnd, MinibatchReport, RewardTerms, RlError, RolloutBuffer, RunningRewardScale,
    Transition, ValueConfig, ValueHead, clipped_objective, run_update, value_loss,
};
use serde::{Deserialize, Serialize};

use super::config::Stage2Config;
use super::rollout::{
    DecisionRecord, PendingTransition, StochasticProposer, TransitionEnd, episode_transitions,
    rows_tensor,
};
use crate::checkpoint::{self, module_bytes, with_module_bytes};
use crate::error::{Error, Result};
use crate::navigation::{Benchmark, BenchmarkConfig, LearnedAgent, LearnedConfig, PreparedScene};
use crate::plot::{Chart, Figure};
use crate::policy::{
    InferencePolicy, Observation, PolicyHeader, RoamFlowPolicy, read_policy_checkpoint, to_vec,
};
use crate::stage1::clip::clip_global_norm;

const EPISODE_SALT: u64 = 0x57A6_E2E9;
const AGENT_SALT: u64 = 0xA6E7_5A17;
const UPDATE_SALT: u64 = 0x0BDA_7E55;
const INIT_SALT: u64 = 0x1217_5C2A;

/// One iteration's figures (a row of `rl.csv`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// Iteration (from 0).
    pub iteration: usize,
    /// Decisions in total after this iteration.
    pub total_decisions: usize,
    /// Transitions of this rollout.
    pub decisions: usize,
    /// Episodes of this rollout.
    pub episodes: usize,
    /// The family rolled out on.
    pub family: String,
    /// Mean episode return (unscaled rewards).
    pub mean_return: f64,
    /// Mean per episode of each reward term.
    pub success_reward: f64,
    /// Slack term.
    pub slack_reward: f64,
    /// Progress term.
    pub progress_reward: f64,
    /// Collision term.
    pub collision_reward: f64,
    /// Share of episodes that succeeded.
    pub sr: f64,
    /// Share of episodes with at least one collision.
    pub cr: f64,
    /// Mean episode length in control steps.
    pub episode_steps: f64,
    /// Whether the actor moved (false during critic warm-up).
    pub actor_updated: bool,
    /// Mean clipped PPO loss over the actor's minibatches.
    pub policy_loss: f64,
    /// Mean value loss.
    pub value_loss: f64,
    /// Mean approximate KL of the last epoch run.
    pub approx_kl: f64,
    /// Mean clip fraction.
    pub clip_fraction: f64,
    /// Epochs run (fewer when the KL stopped the update).
    pub epochs: usize,
    /// Mean σ of the noise head over the rollout's first states.
    pub sigma: f64,
    /// Decisions per second of the rollout (wall clock).
    pub decisions_per_s: f64,
    /// Seconds of the update.
    pub update_s: f64,
}

/// What a resumable checkpoint holds besides weights and optimizer state.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Stage2State {
    iteration: usize,
    config: Stage2Config,
    reward_scale: RunningRewardScale,
    history: Vec<IterationRecord>,
}

/// The transition payload: what PPO needs to recompute a chain's log-probability.
#[derive(Clone, Debug)]
struct Sample {
    context: Vec<f32>,
    states: Vec<f32>,
}

/// The Stage II trainer (see the [module](super) docs).
pub struct Stage2Trainer {
    config: Stage2Config,
    /// The frozen encoder and evaluator (with the generator as it was loaded), on a plain
    /// device.
    base: RoamFlowPolicy,
    actor: Option<StochasticPolicy<ConditionalUnet1D>>,
    value: Option<ValueHead>,
    actor_optimizer: ModuleOptimizer,
    critic_optimizer: ModuleOptimizer,
    reward_scale: RunningRewardScale,
    iteration: usize,
    history: Vec<IterationRecord>,
    device: Device,
}

fn mix(seed: u64, salt: u64, i: usize) -> u64 {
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
            input_dim: policy_config.encoder.d_model,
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
        })
    }

    /// Continues the run saved in `path` (a `checkpoint.rfp` of a Stage II run).
    /// `expected`, when given, must equal the saved configuration except in `iterations`
    /// (which it replaces, to extend a run).
    pub fn resume(
        path: impl AsRef<Path>,
        expected: Option<&Stage2Config>,
        device: &Device,
    ) -> Result<Self> {
        let path = path.as_ref();
        let (header, mut sections) = read_policy_checkpoint(path)?;
        if header.kind != "stage2" || sections.len() != 5 {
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

    fn actor(&self) -> &StochasticPolicy<ConditionalUnet1D> {
        self.actor
            .as_ref()
            .expect("the actor is back after each update")
    }

    fn value(&self) -> &ValueHead {
        self.value
            .as_ref()
            .expect("the critic is back after each update")
    }

    /// The policy as it is now: the frozen encoder and evaluator with the current
    /// generator, on a plain device (what `navigate` runs; deployment is deterministic).
    pub fn policy(&self) -> RoamFlowPolicy {
        RoamFlowPolicy {
            generator: self.actor().velocity.clone().valid(),
            ..self.base.clone()
        }
    }

    /// One rollout and one update; returns the iteration's record.
    pub fn run_iteration(&mut self) -> Result<IterationRecord> {
        let c = self.config.clone();
        let i = self.iteration;
        let family = c.families[i % c.families.len()];
        let bench = Benchmark::new(BenchmarkConfig {
            family,
            seed: mix(c.seed, EPISODE_SALT, i),
            episodes: c.max_episodes_per_iteration,
            image_size: self.base.config.image_size()[0],
            figures: 0,
            ..c.episodes.clone()
        })?;
        let started = Instant::now();
        let policy = self.policy();
        let inference = policy.for_inference()?;
        let actor = self.actor().clone().valid();
        let agent = LearnedConfig {
            seed: mix(c.seed, AGENT_SALT, i),
            ..c.agent.clone()
        };
        let rollout = SceneRollout {
            bench: &bench,
            inference: &inference,
            actor: &actor,
            agent: &agent,
            config: &c,
        };
        let mut pending: Vec<PendingTransition> = Vec::new();
        let mut episodes: Vec<EpisodeOutcome> = Vec::new();
        let mut scenes = bench.scenes();
        // Scenes in batches of `parallel_envs`, each batch's episodes at once; every
        // episode's noise is keyed by its index and the batches by the setting, not by the
        // threads, so the rollout is the same on any number of threads.
        while pending.len() < c.decisions_per_iteration {
            let batch = scenes
                .by_ref()
                .take(c.parallel_envs)
                .collect::<Result<Vec<PreparedScene>>>()?;
            if batch.is_empty() {
                break;
            }
            let results: Vec<Result<Vec<EpisodeRollout>>> =
                batch.par_iter().map(|scene| rollout.scene(scene)).collect();
            for episode in results
                .into_iter()
                .collect::<Result<Vec<_>>>()?
                .into_iter()
                .flatten()
            {
                episodes.push(episode.outcome);
                pending.extend(episode.transitions);
            }
        }
        if pending.is_empty() {
            return Err(Error::Input {
                what: "rollout",
                reason: format!(
                    "{} episodes of iteration {i} executed no decision",
                    episodes.len()
                ),
            });
        }
        let rollout_s = started.elapsed().as_secs_f64();
        let rollout = self.finish_rollout(pending)?;
        let update_started = Instant::now();
        let update = self.update(&rollout)?;
        let n = episodes.len() as f64;
        let mean = |f: &dyn Fn(&EpisodeOutcome) -> f64| episodes.iter().map(f).sum::<f64>() / n;
        let decisions = rollout.transitions.len();
        let record = IterationRecord {
            iteration: i,
            total_decisions: self.history.last().map_or(0, |r| r.total_decisions) + decisions,
            decisions,
            episodes: episodes.len(),
            family: family.name().to_string(),
            mean_return: mean(&|e| e.terms.total() as f64),
            success_reward: mean(&|e| e.terms.success as f64),
            slack_reward: mean(&|e| e.terms.slack as f64),
            progress_reward: mean(&|e| e.terms.progress as f64),
            collision_reward: mean(&|e| e.terms.collision as f64),
            sr: mean(&|e| f64::from(u8::from(e.success))),
            cr: mean(&|e| f64::from(u8::from(e.collided))),
            episode_steps: mean(&|e| e.steps as f64),
            actor_updated: update.actor,
            policy_loss: update.policy_loss,
            value_loss: update.value_loss,
            approx_kl: update.approx_kl,
            clip_fraction: update.clip_fraction,
            epochs: update.epochs,
            sigma: self.mean_sigma(&rollout)?,
            decisions_per_s: decisions as f64 / rollout_s.max(1e-9),
            update_s: update_started.elapsed().as_secs_f64(),
        };
        self.iteration += 1;
        self.history.push(record.clone());
        Ok(record)
    }

    /// Values for every transition (and the bootstrap states), the reward scale, GAE.
    fn finish_rollout(
        &mut self,
        pending: Vec<PendingTransition>,
    ) -> Result<roamflow_rl::Rollout<Sample>> {
        let d = self.base.config.encoder.d_model;
        let mut contexts: Vec<f32> = Vec::with_capacity(pending.len() * d);
        for t in &pending {
            contexts.extend_from_slice(&t.context);
        }
        for t in &pending {
            if let TransitionEnd::Truncated(next) = &t.end {
                contexts.extend_from_slice(next);
            }
        }
        let values = self.values(contexts, d)?;
        let mut bootstrap = values[pending.len()..].iter().copied();
        let mut buffer = RolloutBuffer::new();
        for (t, &value) in pending.into_iter().zip(&values) {
            let end = match t.end {
                TransitionEnd::Continues => EpisodeEnd::Continues,
                TransitionEnd::Terminated => EpisodeEnd::Terminated,
                TransitionEnd::Truncated(_) => EpisodeEnd::Truncated {
                    next_value: bootstrap.next().expect("one value per truncation"),
                },
            };
            let raw = t.terms.total();
            let reward = if self.config.reward_scale {
                self.reward_scale.scale(raw, end)?
            } else {
                raw
            };
            buffer.push(Transition {
                payload: Sample {
                    context: t.context,
                    states: t.states,
                },
                old_log_prob: t.old_log_prob,
                reward,
                value,
                end,
            })?;
        }
        Ok(buffer.finish(0.0, &self.config.gae)?)
    }

    /// The critic's values of `contexts` (`[n, d]` row-major), in chunks.
    fn values(&self, contexts: Vec<f32>, d: usize) -> Result<Vec<f32>> {
        let critic = self.value().clone().valid();
        let device = self.base.device();
        let mut out = Vec::with_capacity(contexts.len() / d);
        for chunk in contexts.chunks(1024 * d) {
            let rows = chunk.len() / d;
            out.extend(to_vec(critic.forward(rows_tensor(
                chunk.to_vec(),
                rows,
                d,
                &device,
            ))?)?);
        }
        Ok(out)
    }

    fn mean_sigma(&self, rollout: &roamflow_rl::Rollout<Sample>) -> Result<f64> {
        let actor = self.actor().clone().valid();
        let shape = actor.velocity.shape();
        let d = shape.cond_dim;
        let per_state = shape.horizon * shape.action_dim;
        let n = rollout.transitions.len().min(256);
        let mut ctx = Vec::with_capacity(n * d);
        let mut x0 = Vec::with_capacity(n * per_state);
        for t in &rollout.transitions[..n] {
            ctx.extend_from_slice(&t.payload.context);
            x0.extend_from_slice(&t.payload.states[..per_state]);
        }
        let device = self.base.device();
        let x0 = Tensor::<3>::from_data(
            TensorData::new(x0, [n, shape.horizon, shape.action_dim]),
            &device,
        );
        let grid = actor.time_grid();
        let log_sigma =
            actor
                .noise
                .log_sigma(x0, rows_tensor(ctx, n, d, &device), grid[0], grid[1]);
        let values = to_vec(log_sigma.exp())?;
        Ok(values.iter().map(|&v| v as f64).sum::<f64>() / values.len().max(1) as f64)
    }

    fn update(&mut self, rollout: &roamflow_rl::Rollout<Sample>) -> Result<UpdateStats> {
        let c = self.config.clone();
        let actor_moves = self.iteration >= c.critic_warmup_iterations;
        let shape = self.actor().velocity.shape();
        let (d, k1) = (shape.cond_dim, c.transport.steps + 1);
        let device = self.device.clone();
        let mut actor_slot = self.actor.take();
        let mut value_slot = self.value.take();
        let mut stats = UpdateStats {
            actor: actor_moves,
            ..UpdateStats::default()
        };
        let (mut actor_batches, mut value_batches) = (0usize, 0usize);
        let mut failure: Option<Error> = None;
        let actor_optimizer = &mut self.actor_optimizer;
        let critic_optimizer = &mut self.critic_optimizer;
        let report = run_update(
            rollout,
            &c.update,
            mix(c.seed, UPDATE_SALT, self.iteration),
            actor_moves,
            |mb| {
                let mut step = || -> Result<MinibatchReport> {
                    let n = mb.indices.len();
                    let mut ctx = Vec::with_capacity(n * d);
                    let mut states = Vec::new();
                    let mut old = Vec::with_capacity(n);
                    for &i in mb.indices {
                        let t = &rollout.transitions[i];
                        ctx.extend_from_slice(&t.payload.context);
                        states.extend_from_slice(&t.payload.states);
                        old.push(t.old_log_prob);
                    }
                    let ctx = rows_tensor(ctx, n, d, &device);
                    let returns = Tensor::<1>::from_floats(mb.returns.as_slice(), &device);
                    // The critic.
                    let value = value_slot.as_ref().expect("critic in its slot");
                    let loss = value_loss(value.forward(ctx.clone())?, returns)?;
                    let v = scalar(&loss)?;
                    if !v.is_finite() {
                        return Err(diverged("value loss", v));
                    }
                    let mut grads = GradientsParams::from_grads(loss.backward(), value);
                    if let Some(max) = c.grad_clip_norm {
                        clip_global_norm(value, &mut grads, max);
                    }
                    let value = value_slot.take().expect("critic in its slot");
                    value_slot = Some(critic_optimizer.step(c.critic_lr, value, grads));
                    stats.value_loss += v as f64;
                    value_batches += 1;
                    if !mb.actor {
                        return Ok(MinibatchReport::default());
                    }
                    // The actor: the chains' log-probabilities under the current θ, θ'.
                    let actor = actor_slot.as_ref().expect("actor in its slot");
                    let states = Tensor::<4>::from_data(
                        TensorData::new(states, [n, k1, shape.horizon, shape.action_dim]),
                        &device,
                    );
                    let likelihood = actor.log_prob(states, ctx)?;
                    let entropy = (c.ppo.entropy_coef > 0.0).then_some(likelihood.entropy);
                    let out = clipped_objective(
                        likelihood.log_prob,
                        Tensor::<1>::from_floats(old.as_slice(), &device),
                        Tensor::<1>::from_floats(mb.advantages.as_slice(), &device),
                        entropy,
                        &c.ppo,
                    )?;
                    let l = scalar(&out.loss)?;
                    if !l.is_finite() {
                        return Err(diverged("policy loss", l));
                    }
                    let mut grads = GradientsParams::from_grads(out.loss.backward(), actor);
                    if let Some(max) = c.grad_clip_norm {
                        clip_global_norm(actor, &mut grads, max);
                    }
                    let actor = actor_slot.take().expect("actor in its slot");
                    actor_slot = Some(actor_optimizer.step(c.actor_lr, actor, grads));
                    stats.policy_loss += l as f64;
                    stats.clip_fraction += out.clip_fraction as f64;
                    actor_batches += 1;
                    Ok(MinibatchReport {
                        approx_kl: out.approx_kl,
                    })
                };
                step().map_err(|e| {
                    let reason = e.to_string();
                    failure = Some(e);
                    RlError::InvalidConfig {
                        field: "update",
                        reason,
                    }
                })
            },
        );
        self.actor = actor_slot;
        self.value = value_slot;
        if let Some(e) = failure {
            return Err(e);
        }
        let report = report?;
        if self.actor.is_none() || self.value.is_none() {
            return Err(Error::config(
                "update",
                "a module was lost in a failed step",
            ));
        }
        stats.value_loss /= value_batches.max(1) as f64;
        stats.policy_loss /= actor_batches.max(1) as f64;
        stats.clip_fraction /= actor_batches.max(1) as f64;
        stats.approx_kl = report.epoch_kl.last().copied().unwrap_or(0.0) as f64;
        stats.epochs = report.epochs;
        Ok(stats)
    }

    /// Writes the resumable checkpoint: weights (the policy with its current generator),
    /// noise head, value head, both optimizer states, and the run's state.
    pub fn save_checkpoint(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let state = Stage2State {
            iteration: self.iteration,
            config: self.config.clone(),
            reward_scale: self.reward_scale.clone(),
            history: self.history.clone(),
        };
        let header = PolicyHeader::training_json("stage2", 2, &self.base.config, &state, path)?;
        let record = |o: &ModuleOptimizer| checkpoint::optimizer_bytes(o, path);
        let weights = self.policy().weight_bytes()?;
        let noise = module_bytes(&self.actor().noise.clone().valid())?;
        let value = module_bytes(&self.value().clone().valid())?;
        checkpoint::write(
            path,
            &header,
            &[
                &weights,
                &noise,
                &value,
                &record(&self.actor_optimizer)?,
                &record(&self.critic_optimizer)?,
            ],
        )
    }

    /// Runs to `config.iterations`, writing into `out`: `checkpoint.rfp` (resumable, every
    /// `checkpoint_every` iterations and at the end), `policy.rfp` (weights only, marked
    /// Stage II, with it), `rl.csv` and `rewards.png` (and `.svg`). `progress` shows a bar.
    pub fn run(&mut self, out: impl AsRef<Path>, progress: bool) -> Result<()> {
        let out = out.as_ref();
        std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
        let total = self.config.iterations;
        let bar = if progress {
            ProgressBar::new(total as u64)
        } else {
            ProgressBar::hidden()
        };
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{bar:30}] {pos}/{len} iterations ({eta} left) {msg}",
            )
            .expect("valid template")
            .progress_chars("=> "),
        );
        bar.set_position(self.iteration as u64);
        while self.iteration < total {
            let r = self.run_iteration()?;
            bar.set_message(format!(
                "return {:.2} SR {:.0}% CR {:.0}% kl {:.4} {:.0} dec/s",
                r.mean_return,
                100.0 * r.sr,
                100.0 * r.cr,
                r.approx_kl,
                r.decisions_per_s
            ));
            bar.inc(1);
            if self.iteration.is_multiple_of(self.config.checkpoint_every)
                || self.iteration == total
            {
                self.save_checkpoint(out.join("checkpoint.rfp"))?;
                self.policy().save_stage(out.join("policy.rfp"), 2)?;
                write_curves(&self.history, out)?;
            }
        }
        bar.finish();
        Ok(())
    }
}

/// Everything an episode of a rollout reads, shared by the threads.
struct SceneRollout<'a> {
    bench: &'a Benchmark,
    inference: &'a InferencePolicy<'a>,
    actor: &'a StochasticPolicy<ConditionalUnet1D>,
    agent: &'a LearnedConfig,
    config: &'a Stage2Config,
}

/// One episode's transitions and score.
struct EpisodeRollout {
    outcome: EpisodeOutcome,
    transitions: Vec<PendingTransition>,
}

impl SceneRollout<'_> {
    /// Runs the scene's episodes with an agent of its own.
    fn scene(&self, scene: &PreparedScene) -> Result<Vec<EpisodeRollout>> {
        let records: Rc<RefCell<Vec<DecisionRecord>>> = Rc::default();
        let proposer =
            StochasticProposer::new(self.actor.clone(), self.config.execute, Rc::clone(&records));
        let mut agent = LearnedAgent::new(self.inference, self.agent.clone())?
            .with_proposer(Box::new(proposer));
        let mut out = Vec::with_capacity(scene.episodes.len());
        for e in &scene.episodes {
            let (result, trace) = self.bench.run_episode_traced(scene, e, &mut agent, None)?;
            let decided = std::mem::take(&mut *records.borrow_mut());
            let transitions = episode_transitions(
                decided,
                &trace,
                result.success,
                &scene.world,
                e.goal,
                &self.config.reward,
                |last| {
                    let pose = *trace.poses.last().expect("at least the start");
                    let frame = scene.camera.render(pose)?;
                    to_vec(
                        self.inference
                            .context(&[Observation::from(&frame)], &[&last.goal])?,
                    )
                },
            )?;
            let mut terms = RewardTerms::default();
            for t in &transitions {
                terms.success += t.terms.success;
                terms.slack += t.terms.slack;
                terms.progress += t.terms.progress;
                terms.collision += t.terms.collision;
            }
            out.push(EpisodeRollout {
                outcome: EpisodeOutcome {
                    terms,
                    success: result.success,
                    collided: result.collisions > 0,
                    steps: result.steps,
                },
                transitions,
            });
        }
        Ok(out)
    }
}

/// What one rollout episode scored.
struct EpisodeOutcome {
    terms: RewardTerms,
    success: bool,
    collided: bool,
    steps: usize,
}

#[derive(Clone, Copy, Debug, Default)]
struct UpdateStats {
    actor: bool,
    policy_loss: f64,
    value_loss: f64,
    approx_kl: f64,
    clip_fraction: f64,
    epochs: usize,
}

fn scalar(t: &Tensor<1>) -> Result<f32> {
    Ok(to_vec(t.clone())?.first().copied().unwrap_or(f32::NAN))
}

fn diverged(what: &'static str, value: f32) -> Error {
    Error::Input {
        what,
        reason: format!(
            "{value}: the update diverged; the last checkpoint is intact (lower the learning \
             rates)"
        ),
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
        .filter(|(k, v)| k.as_str() != "iterations" && b.get(*k) != Some(v))
        .map(|(k, _)| k.clone())
        .collect()
}

/// Writes `rl.csv` (one row per iteration, the columns of [`IterationRecord`]) and
/// `rewards.png` and `rewards.svg` for `history` into `out`.
pub fn write_curves(history: &[IterationRecord], out: &Path) -> Result<()> {
    crate::table::write_csv(&out.join("rl.csv"), history)?;
    curves_figure(history).save_png_and_svg(out.join("rewards.png"))?;
    Ok(())
}

/// Reads the `rl.csv` a run wrote ([`write_curves`]) back into its records.
pub fn read_curves(path: &Path) -> Result<Vec<IterationRecord>> {
    crate::table::read_csv(path)
}

fn curves_figure(history: &[IterationRecord]) -> Figure {
    let at = |f: fn(&IterationRecord) -> f64| -> Vec<(f64, f64)> {
        history
            .iter()
            .map(|r| (r.total_decisions as f64, f(r)))
            .collect()
    };
    Figure {
        columns: 2,
        charts: vec![
            Chart::new("Mean episode return", "decisions", "return")
                .series("return", at(|r| r.mean_return)),
            Chart::new(
                "Success and collision rates",
                "decisions",
                "share of episodes",
            )
            .series("SR", at(|r| r.sr))
            .series("CR", at(|r| r.cr)),
            Chart::new("Reward terms per episode", "decisions", "reward")
                .series("success", at(|r| r.success_reward))
                .series("progress", at(|r| r.progress_reward))
                .series("slack", at(|r| r.slack_reward))
                .series("collision", at(|r| r.collision_reward)),
            Chart::new("Update", "decisions", "")
                .series("approx KL x100", at(|r| 100.0 * r.approx_kl))
                .series("clip fraction", at(|r| r.clip_fraction))
                .series("sigma x10", at(|r| 10.0 * r.sigma)),
        ],
    }
}

/// The paper's Fig. 3 for several runs side by side: mean episode return, SR and CR per
/// decision collected, one line per run (`(name, records)`), smoothed over `window`
/// iterations.
pub fn comparison_figure(runs: &[(String, Vec<IterationRecord>)], window: usize) -> Figure {
    let line = |records: &[IterationRecord], f: fn(&IterationRecord) -> f64| -> Vec<(f64, f64)> {
        let w = window.max(1);
        (0..records.len())
            .map(|i| {
                let from = (i + 1).saturating_sub(w);
                let slice = &records[from..=i];
                let mean = slice.iter().map(f).sum::<f64>() / slice.len() as f64;
                (records[i].total_decisions as f64, mean)
            })
            .collect()
    };
    let mut charts = vec![
        Chart::new("Mean episode return", "decisions", "return"),
        Chart::new("Success rate (train episodes)", "decisions", "SR"),
        Chart::new("Collision rate (train episodes)", "decisions", "CR"),
    ];
    for (name, records) in runs {
        charts[0] = charts[0]
            .clone()
            .series(name.clone(), line(records, |r| r.mean_return));
        charts[1] = charts[1]
            .clone()
            .series(name.clone(), line(records, |r| r.sr));
        charts[2] = charts[2]
            .clone()
            .series(name.clone(), line(records, |r| r.cr));
    }
    Figure { columns: 3, charts }
}
