//! The PPO update: the critic's regression and the actor's clipped objective on
//! minibatches of the rollout, with the global-norm clip before each step.

use burn::optim::GradientsParams;
use burn::tensor::{Tensor, TensorData};
use roamflow_meanflow::VelocityModel;
use roamflow_rl::{MinibatchReport, RlError, clipped_objective, run_update, value_loss};

use super::iteration::Sample;
use super::setup::{CRITIC_SALT, Stage2Trainer, UPDATE_SALT, mix};
use crate::error::{Error, Result};
use crate::policy::to_vec;
use crate::stage1::clip::clip_global_norm;
use crate::stage2::rollout::rows_tensor;

impl Stage2Trainer {
    pub(super) fn update(&mut self, rollout: &roamflow_rl::Rollout<Sample>) -> Result<UpdateStats> {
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
        let critic_width = c.critic.input_width(d);
        let mut step_on = |mb: roamflow_rl::Minibatch<'_>| {
            let mut step = || -> Result<MinibatchReport> {
                let n = mb.indices.len();
                let per_chain = k1 * shape.horizon * shape.action_dim;
                let chains = c.execute.chains_per_transition(c.agent.candidates);
                let mut ctx = Vec::with_capacity(n * d);
                let mut critic_in = Vec::with_capacity(n * critic_width);
                let mut states = Vec::new();
                let mut old = Vec::with_capacity(n);
                for &i in mb.indices {
                    let t = &rollout.transitions[i];
                    if t.payload.states.len() != chains * per_chain {
                        return Err(Error::Input {
                            what: "rollout chain",
                            reason: format!(
                                "{} values, expected {chains} chains of {per_chain}",
                                t.payload.states.len()
                            ),
                        });
                    }
                    critic_in.extend_from_slice(&t.payload.critic_input);
                    if mb.actor {
                        // What the actor's ratio needs (warm-up and critic-only passes skip it).
                        ctx.extend_from_slice(&t.payload.context);
                        states.extend_from_slice(&t.payload.states);
                        old.push(t.old_log_prob);
                    }
                }
                let returns = Tensor::<1>::from_floats(mb.returns.as_slice(), &device);
                // The critic.
                let value = value_slot.as_ref().expect("critic in its slot");
                let critic_in = rows_tensor(critic_in, n, critic_width, &device);
                let loss = value_loss(value.forward(critic_in)?, returns)?;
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
                let ctx = rows_tensor(ctx, n, d, &device);
                let actor = actor_slot.as_ref().expect("actor in its slot");
                let states = Tensor::<4>::from_data(
                    TensorData::new(states, [n * chains, k1, shape.horizon, shape.action_dim]),
                    &device,
                );
                let likelihood = actor.tuple_log_prob(states, ctx, chains)?;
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
        };
        let seed = mix(c.seed, UPDATE_SALT, self.iteration);
        let mut report = run_update(rollout, &c.update, seed, actor_moves, &mut step_on);
        // The critic's own passes: fresh shuffles of the same rollout (their own seed), the
        // actor left alone.
        if report.is_ok() && c.critic.extra_epochs > 0 {
            let critic_only = roamflow_rl::UpdateConfig {
                epochs: c.critic.extra_epochs,
                ..c.update.clone()
            };
            let seed = mix(c.seed, CRITIC_SALT, self.iteration);
            if let Err(e) = run_update(rollout, &critic_only, seed, false, &mut step_on) {
                report = Err(e);
            }
        }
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
}

#[derive(Clone, Copy, Debug, Default)]
pub(super) struct UpdateStats {
    pub(super) actor: bool,
    pub(super) policy_loss: f64,
    pub(super) value_loss: f64,
    pub(super) approx_kl: f64,
    pub(super) clip_fraction: f64,
    pub(super) epochs: usize,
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
