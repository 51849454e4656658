//! One decision of the learned agent: the Stop rule, the image to steer to, the candidates
//! and the one to follow, or a look around.

use std::time::Instant;

use roamflow_world::RgbdFrame;

use super::config::Selection;
use super::localize::Localize;
use super::propose::ProposalRequest;
use super::state::{LearnedAgent, Plan, Target};
use crate::error::{Error, Result};
use crate::navigation::agent::stop::{LOOK_AROUND_EVERY_STEPS, StopRule};
use crate::navigation::agent::{Snapshot, Task, Truth};
use crate::policy::Observation;

#[allow(private_bounds)]
impl<'p, L: Localize> LearnedAgent<'p, L> {
    pub(super) fn decide(
        &mut self,
        task: &Task<'_>,
        frame: &RgbdFrame,
        step: usize,
        target: Target,
        truth: Option<&Truth<'_>>,
    ) -> Result<Decision> {
        let c = &self.config;
        let s = &c.stop;
        let policy = self.policy;
        let started = Instant::now();
        let observation = Observation::from(frame);
        // While heading for a node, the every-decision rule first compares the frame with
        // the goal image; a goal recognised near enough becomes the policy's target.
        let goal_estimate = match (target, s.rule) {
            (Target::Node { .. }, StopRule::EveryDecision) => {
                Some(policy.distances(&[observation], &[task.goal_rgb])?[0])
            }
            _ => None,
        };
        let state = self.state.as_mut().expect("begun");
        let near = goal_estimate.is_some_and(|d| d < s.stop_distance);
        if near && state.stop_streak + 1 >= s.confirmations {
            state
                .log
                .inference_ms
                .push(started.elapsed().as_secs_f64() * 1e3);
            if let Some(d) = goal_estimate {
                state.log.goal_estimates.push((step, d));
            }
            return Ok(Decision::Stop);
        }
        let to_goal = matches!(target, Target::Goal)
            || (s.approach_distance > 0.0
                && goal_estimate.is_some_and(|d| d < s.approach_distance));
        let image = match target {
            Target::Node { i, .. } if !to_goal => {
                let subgoal = state.subgoal.as_ref().expect("localized");
                let from_robot = match i {
                    0 => self.localization.way_in_view(
                        policy,
                        task.graph,
                        subgoal.path[0],
                        frame,
                        truth,
                    )?,
                    _ => 0,
                };
                let k = task.graph.subgoal_view(&subgoal.path, i, from_robot)?;
                task.graph.image(subgoal.path[i], k)?
            }
            _ => task.goal_rgb,
        };
        let action = match &mut self.proposer {
            Some(proposer) => proposer.propose(
                policy,
                ProposalRequest {
                    observation,
                    goal: image,
                    candidates: c.candidates,
                    step,
                },
                &mut state.rng,
            )?,
            None => policy.act(&observation, image, c.candidates, &mut state.rng)?,
        };
        let goal_distance = if to_goal {
            action.distance
        } else {
            goal_estimate.unwrap_or(f32::INFINITY)
        };
        state
            .log
            .inference_ms
            .push(started.elapsed().as_secs_f64() * 1e3);
        if goal_distance.is_finite() {
            state.log.goal_estimates.push((step, goal_distance));
        }
        if goal_distance < s.stop_distance {
            state.stop_streak += 1;
            if state.stop_streak >= s.confirmations {
                return Ok(Decision::Stop);
            }
        } else {
            state.stop_streak = 0;
        }
        let rested = state
            .last_look_around
            .is_none_or(|last| step >= last + LOOK_AROUND_EVERY_STEPS);
        let at_goal_node = matches!(target, Target::Goal) && s.look_around_at_goal_node;
        let near_goal_node = matches!(target, Target::Node { hops, .. }
            if s.look_around_within_hops.is_some_and(|n| hops <= n));
        if rested && (goal_distance < s.look_around_distance || at_goal_node || near_goal_node) {
            return Ok(Decision::LookAround);
        }
        let chosen = match c.selection {
            Selection::Evaluator => action.chosen,
            Selection::Random => {
                roamflow_evaluator::select_random(&action.scores, &mut state.rng)
                    .map_err(|e| Error::Input {
                        what: "random selection",
                        reason: e.to_string(),
                    })?
                    .index
            }
        };
        let plan = Plan {
            waypoints: action.candidates[chosen].clone(),
            headings: action.headings.as_ref().map(|h| h[chosen].clone()),
        };
        state.log.plans.push(Snapshot {
            step,
            candidates: action.candidates,
            chosen,
        });
        Ok(Decision::Follow(plan))
    }
}

pub(super) enum Decision {
    Stop,
    /// Turn once in place looking for the goal image; stop facing it if near enough.
    LookAround,
    Follow(Plan),
}
