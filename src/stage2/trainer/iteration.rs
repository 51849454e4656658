//! One iteration's rollout: episodes in closed loop on train scenes (scenes in parallel),
//! then values, the reward scale and GAE; and the iteration's record.

use std::cell::RefCell;
use std::rc::Rc;
use std::time::Instant;

use burn::module::Module;
use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;
use roamflow_meanflow::{ConditionalUnet1D, StochasticPolicy, VelocityModel};
use roamflow_rl::{EpisodeEnd, RewardTerms, RolloutBuffer, Transition};

use super::dump::{DumpRow, write_rollout};
use super::records::IterationRecord;
use super::setup::{AGENT_SALT, EPISODE_SALT, Stage2Trainer, mix};
use crate::error::{Error, Result};
use crate::navigation::{Benchmark, BenchmarkConfig, LearnedAgent, LearnedConfig, PreparedScene};
use crate::policy::{InferencePolicy, Observation, to_vec};
use crate::stage2::config::Stage2Config;
use crate::stage2::rollout::{
    DecisionRecord, PendingTransition, StochasticProposer, TransitionEnd, episode_transitions,
    rows_tensor,
};

/// The transition payload: what PPO needs to recompute a chain's log-probability.
#[derive(Clone, Debug)]
pub(super) struct Sample {
    pub(super) context: Vec<f32>,
    pub(super) states: Vec<f32>,
    /// What the critic reads ([`CriticConfig::input`](crate::stage2::CriticConfig::input)).
    pub(super) critic_input: Vec<f32>,
}

impl Stage2Trainer {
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
        let rollout = self.finish_rollout(pending, family)?;
        let explained_variance = rollout.advantages.explained_variance();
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
            arrival_heading_reward: mean(&|e| e.terms.arrival_heading as f64),
            sr: mean(&|e| f64::from(u8::from(e.success))),
            cr: mean(&|e| f64::from(u8::from(e.collided))),
            episode_steps: mean(&|e| e.steps as f64),
            actor_updated: update.actor,
            policy_loss: update.policy_loss,
            value_loss: update.value_loss,
            explained_variance,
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
        family: roamflow_world::SceneFamily,
    ) -> Result<roamflow_rl::Rollout<Sample>> {
        let d = self.base.config.encoder.d_model;
        let critic = &self.config.critic;
        let max_steps = self.config.episodes.max_steps;
        let width = critic.input_width(d);
        let critic_inputs: Vec<Vec<f32>> = pending
            .iter()
            .map(|t| critic.input(&t.context, &t.state, max_steps))
            .collect();
        let mut inputs: Vec<f32> = critic_inputs.concat();
        let bootstraps = !critic.limit_ends_episode;
        for t in &pending {
            if let TransitionEnd::Truncated { context, state } = &t.end
                && bootstraps
            {
                inputs.extend(critic.input(context, state, max_steps));
            }
        }
        let values = self.values(inputs, width)?;
        let mut bootstrap = values[pending.len()..].iter().copied();
        let mut buffer = RolloutBuffer::new();
        let mut dump_rows = Vec::new();
        for ((t, &value), critic_input) in pending.into_iter().zip(&values).zip(critic_inputs) {
            let end = match &t.end {
                TransitionEnd::Continues => EpisodeEnd::Continues,
                TransitionEnd::Terminated => EpisodeEnd::Terminated,
                TransitionEnd::Truncated { .. } if !bootstraps => EpisodeEnd::Terminated,
                TransitionEnd::Truncated { .. } => EpisodeEnd::Truncated {
                    next_value: bootstrap.next().expect("one value per truncation"),
                },
            };
            if self.rollout_dump.is_some() {
                dump_rows.push(DumpRow {
                    terms: t.terms,
                    state: t.state,
                    end: DumpRow::end_name(&t.end),
                });
            }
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
                    critic_input,
                },
                old_log_prob: t.old_log_prob,
                reward,
                value,
                end,
            })?;
        }
        let rollout = buffer.finish(0.0, &self.config.gae)?;
        if let Some(dir) = &self.rollout_dump {
            write_rollout(dir, self.iteration, family, &rollout, &dump_rows, d)?;
        }
        Ok(rollout)
    }

    /// The critic's values of its inputs (`[n, d]` row-major, `d` the critic's input width),
    /// in chunks.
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
                terms += t.terms;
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
