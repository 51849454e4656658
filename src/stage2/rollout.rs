//! Rollouts: the evaluation's closed loop with a stochastic proposer, and the PPO
//! transitions of an episode.
//!
//! The learned agent runs unchanged (graph, localization by the distance head, the 10 Hz
//! tracker, a decision every 5 steps, the Stop rule, the step limit); only where its
//! candidates come from changes: [`StochasticProposer`] samples the stochastic transport
//! (Eqs. 9–11) on `C_t` and records, per decision, what PPO needs later (`C_t`, the chain,
//! its log-probability). [`episode_transitions`] then cuts the episode's path at the
//! decisions: one transition per executed decision, its reward summed over the control
//! steps it covers (the paper's Eq. 12).

use std::cell::RefCell;
use std::rc::Rc;

use burn::tensor::{Device, Tensor, TensorData};
use rand_chacha::ChaCha8Rng;
use roamflow_evaluator::select_best;
use roamflow_meanflow::{ConditionalUnet1D, Exploration, StochasticPolicy};
use roamflow_rl::{Decision, RewardConfig, RewardTerms};
use roamflow_world::{Pose2, World, wrap_angle};

use super::config::Execute;
use crate::error::{Error, Result};
use crate::navigation::{EpisodeTrace, ProposalRequest, Propose};
use crate::policy::{Action, InferencePolicy, to_vec};

/// What a decision left for PPO.
#[derive(Clone, Debug, PartialEq)]
pub struct DecisionRecord {
    /// Control step of the decision.
    pub step: usize,
    /// `C_t`: `d_model` values.
    pub context: Vec<f32>,
    /// The executed chain `x_0 .. x_K`: `(K + 1) T D` values; with
    /// [`Execute::EvaluatorChoiceJoint`], every chain of the tuple, one after another.
    pub states: Vec<f32>,
    /// Its log-probability at sampling time (normalized as the transport says; the mean
    /// over the tuple's chains with [`Execute::EvaluatorChoiceJoint`]).
    pub log_prob: f32,
    /// The image the policy was steered to (the truncation bootstrap encodes the final
    /// frame with it).
    pub goal: Vec<u8>,
}

/// The proposer of Stage II rollouts (see the [module](self) docs).
pub struct StochasticProposer {
    actor: StochasticPolicy<ConditionalUnet1D>,
    execute: Execute,
    /// `None` when evaluating: nothing is kept for PPO.
    records: Option<Rc<RefCell<Vec<DecisionRecord>>>>,
}

impl StochasticProposer {
    /// A proposer sampling `actor` (on a plain device) that appends its decisions to
    /// `records`.
    pub fn new(
        actor: StochasticPolicy<ConditionalUnet1D>,
        execute: Execute,
        records: Rc<RefCell<Vec<DecisionRecord>>>,
    ) -> Self {
        Self {
            actor,
            execute,
            records: Some(records),
        }
    }

    /// A proposer that samples `actor` as the rollouts do but records nothing: for
    /// evaluating the sampled transport on any split (`navigate --sampled`).
    pub fn for_evaluation(actor: StochasticPolicy<ConditionalUnet1D>, execute: Execute) -> Self {
        Self {
            actor,
            execute,
            records: None,
        }
    }
}

impl Propose for StochasticProposer {
    fn propose(
        &mut self,
        policy: &InferencePolicy<'_>,
        request: ProposalRequest<'_>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Action> {
        let p = policy.policy();
        let context = policy.context(&[request.observation], &[request.goal])?;
        let n = if self.execute.evaluator_picks() {
            request.candidates
        } else {
            1
        };
        let [_, d] = context.dims();
        let repeated = context.clone().expand([n, d]);
        let chain = self.actor.sample(repeated, Exploration::Stochastic, rng)?;
        let log_probs = to_vec(
            chain
                .log_prob
                .clone()
                .ok_or_else(|| Error::config("transport", "a stochastic chain has a density"))?,
        )?;
        let [_, k1, t, dim] = chain.states.dims();
        let headings = p.config.actions.headings_of(chain.action())?;
        // Positions only, `[n, T, 2]`, whatever the generator's `dim`.
        let metres = p.config.actions.decode_tensor(chain.action());
        let candidates_flat = to_vec(metres.clone())?;
        let candidates: Vec<Vec<[f32; 2]>> = candidates_flat
            .chunks_exact(t * 2)
            .map(|c| c.chunks_exact(2).map(|w| [w[0], w[1]]).collect())
            .collect();
        let (scores, chosen) = if self.execute.evaluator_picks() {
            let scores = p.score_candidates(
                context.clone(),
                &[request.observation],
                metres.reshape([1, n, t, 2]),
            )?;
            let chosen = select_best(&scores)?.index;
            (scores, chosen)
        } else {
            (vec![0.0; n], 0)
        };
        let joint = self.execute.chains_per_transition(n) > 1;
        let log_prob = if joint {
            log_probs.iter().sum::<f32>() / n as f32
        } else {
            log_probs[chosen]
        };
        if !log_prob.is_finite() {
            return Err(Error::Input {
                what: "rollout log-probability",
                reason: format!("{log_prob} at step {}", request.step),
            });
        }
        let distance = p.context_distances(context.clone())?[0];
        if let Some(records) = &self.records {
            let states = to_vec(chain.states)?;
            let per_chain = k1 * t * dim;
            let kept = if joint {
                states
            } else {
                states[chosen * per_chain..(chosen + 1) * per_chain].to_vec()
            };
            records.borrow_mut().push(DecisionRecord {
                step: request.step,
                context: to_vec(context)?,
                states: kept,
                log_prob,
                goal: request.goal.to_vec(),
            });
        }
        Ok(Action {
            candidates,
            headings,
            scores,
            costs: None,
            chosen,
            distance,
        })
    }
}

/// Where the episode stood at a decision, from the simulator: what the critic reads with
/// [`CriticInputs::Simulator`](super::config::CriticInputs::Simulator) (through
/// [`CriticConfig::features`](super::config::CriticConfig::features)). The policy never
/// sees it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimulatorState {
    /// Geodesic distance from the robot to the goal, metres (off the navmesh: the last
    /// known one).
    pub geodesic_m: f32,
    /// Control steps driven so far.
    pub step: usize,
    /// The robot's heading error to the goal's heading, radians in `[0, π]`.
    pub heading_error_rad: f32,
    /// Signed clearance of the robot's centre from the nearest obstacle, metres.
    pub clearance_m: f32,
    /// Control steps in contact during the previous decision (0 at the first).
    pub recent_contact_steps: usize,
    /// Control steps in contact so far in the episode.
    pub contact_steps: usize,
}

/// How one transition ends.
#[derive(Clone, Debug, PartialEq)]
pub enum TransitionEnd {
    /// The episode goes on after it.
    Continues,
    /// The agent stopped after it (successfully or not).
    Terminated,
    /// The step limit cut the episode: the value of the final state bootstraps it.
    Truncated {
        /// `C_T` of the final frame with the last goal image.
        context: Vec<f32>,
        /// The simulator's state at the end.
        state: SimulatorState,
    },
}

/// One PPO transition before values are known.
#[derive(Clone, Debug, PartialEq)]
pub struct PendingTransition {
    /// `C_t`.
    pub context: Vec<f32>,
    /// The chain.
    pub states: Vec<f32>,
    /// Its log-probability at sampling time.
    pub old_log_prob: f32,
    /// The reward terms (unscaled).
    pub terms: RewardTerms,
    /// How it ends.
    pub end: TransitionEnd,
    /// The simulator's state when the decision was taken.
    pub state: SimulatorState,
}

/// The transitions of one finished episode. `records` are its decisions in order; a
/// decision the agent did not execute (it stopped at that very step) is dropped, and its
/// predecessor ends the episode. `bootstrap` encodes the final frame when the step limit
/// cut the episode. Returns no transition when not one decision was executed.
pub fn episode_transitions(
    records: Vec<DecisionRecord>,
    trace: &EpisodeTrace,
    success: bool,
    world: &World,
    goal: Pose2,
    reward: &RewardConfig,
    bootstrap: impl FnOnce(&DecisionRecord) -> Result<Vec<f32>>,
) -> Result<Vec<PendingTransition>> {
    let steps = trace.contacts.len();
    // A decision at the step the episode ended on was never driven.
    let executed: Vec<DecisionRecord> = records.into_iter().filter(|r| r.step < steps).collect();
    let Some(last) = executed.last() else {
        return Ok(Vec::new());
    };
    let bootstrap_context = if trace.stopped {
        None
    } else {
        Some(bootstrap(last)?)
    };
    // Geodesic distance to the goal at a step; off the navmesh (pressed into an obstacle)
    // the last known one stands in.
    let mut known = world
        .geodesic_distance(trace.poses[0].position(), goal.position())
        .unwrap_or_else(|| trace.poses[0].distance(&goal));
    let mut geodesic_at = |step: usize| -> f32 {
        if let Some(d) = world.geodesic_distance(trace.poses[step].position(), goal.position()) {
            known = d;
        }
        known
    };
    // Each decision covers the steps up to the next one (the last: to the episode's end).
    let bounds: Vec<usize> = executed
        .iter()
        .skip(1)
        .map(|r| r.step)
        .chain(std::iter::once(steps))
        .collect();
    let m = executed.len();
    // The last transition's end is settled after the loop (a truncation needs the final
    // state); `Terminated` marks it meanwhile.
    let mut ends = vec![TransitionEnd::Continues; m - 1];
    ends.push(TransitionEnd::Terminated);
    let mut transitions = Vec::with_capacity(m);
    // The robot's heading error to the goal's heading at a step.
    let heading_error_at = |step: usize| wrap_angle(trace.poses[step].yaw - goal.yaw).abs();
    let contacts_in = |a: usize, b: usize| trace.contacts[a..b].iter().filter(|&&c| c).count();
    let state_at =
        |step: usize, since: usize, geodesic_m: f32, heading_error_rad: f32| SimulatorState {
            geodesic_m,
            step,
            heading_error_rad,
            clearance_m: world.clearance(trace.poses[step].position()),
            recent_contact_steps: contacts_in(since, step),
            contact_steps: contacts_in(0, step),
        };
    let mut before = geodesic_at(executed[0].step);
    let mut heading_before = heading_error_at(executed[0].step);
    // Where the previous decision began (the first has none: its span is empty).
    let mut previous_start = executed[0].step;
    for ((r, end), &until) in executed.into_iter().zip(ends).zip(&bounds) {
        let after = geodesic_at(until);
        let heading_after = heading_error_at(until);
        let contact_steps = contacts_in(r.step, until);
        let last = end != TransitionEnd::Continues;
        let state = state_at(r.step, previous_start, before, heading_before);
        previous_start = r.step;
        let terms = reward.decision(&Decision {
            geodesic_before_m: before,
            geodesic_after_m: after,
            contact_steps,
            stopped_at_goal: last && success && trace.stopped,
            heading_error_before_rad: heading_before,
            heading_error_after_rad: heading_after,
        })?;
        before = after;
        heading_before = heading_after;
        transitions.push(PendingTransition {
            context: r.context,
            states: r.states,
            old_log_prob: r.log_prob,
            terms,
            end,
            state,
        });
    }
    if let (Some(context), Some(last)) = (bootstrap_context, transitions.last_mut()) {
        last.end = TransitionEnd::Truncated {
            context,
            state: state_at(steps, previous_start, before, heading_before),
        };
    }
    Ok(transitions)
}

/// A `[rows, width]` tensor from row-major values on `device`.
pub(crate) fn rows_tensor(
    values: Vec<f32>,
    rows: usize,
    width: usize,
    device: &Device,
) -> Tensor<2> {
    Tensor::from_data(TensorData::new(values, [rows, width]), device)
}

#[cfg(test)]
mod tests {
    use rand::SeedableRng;
    use roamflow_world::{EpisodeConfig, SceneFamily, WorldConfig, generate};

    use super::*;

    fn record(step: usize) -> DecisionRecord {
        DecisionRecord {
            step,
            context: vec![step as f32; 4],
            states: vec![0.5; 8],
            log_prob: -1.25,
            goal: vec![7; 12],
        }
    }

    /// A world, its episode's goal, and 20 steps driven from the episode's start (forward,
    /// then turning), with their contacts.
    fn driven(stopped: bool) -> (World, Pose2, EpisodeTrace) {
        let world = World::new(
            generate(SceneFamily::Apartment, 3).unwrap(),
            WorldConfig::default(),
        )
        .unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let e = world
            .sample_episode(&EpisodeConfig::default(), &mut rng)
            .unwrap();
        let mut poses = vec![e.start];
        let mut contacts = Vec::new();
        for k in 0..20 {
            let out = world
                .step(*poses.last().unwrap(), 0.5, if k < 10 { 0.0 } else { 0.8 })
                .unwrap();
            poses.push(out.pose);
            contacts.push(out.collided);
        }
        let trace = EpisodeTrace {
            poses,
            contacts,
            stopped,
        };
        (world, e.goal, trace)
    }

    #[test]
    fn each_executed_decision_is_one_transition_with_its_steps_rewards() {
        let (world, goal, trace) = driven(true);
        let reward = RewardConfig::default();
        // The decision at step 20 came with the Stop: never driven, so dropped.
        let records = [0, 5, 10, 15, 20].map(record).to_vec();
        let ts = episode_transitions(records, &trace, true, &world, goal, &reward, |_| {
            panic!("a stopped episode needs no bootstrap")
        })
        .unwrap();
        assert_eq!(ts.len(), 4);
        let ends: Vec<_> = ts.iter().map(|t| t.end.clone()).collect();
        assert_eq!(
            ends,
            [
                TransitionEnd::Continues,
                TransitionEnd::Continues,
                TransitionEnd::Continues,
                TransitionEnd::Terminated
            ]
        );
        let success: Vec<f32> = ts.iter().map(|t| t.terms.success).collect();
        assert_eq!(success, [0.0, 0.0, 0.0, 5.0]);
        assert!(ts.iter().all(|t| t.terms.slack == -0.01));
        // Progress telescopes to the decrease of the geodesic distance over the episode.
        let geo = |p: Pose2| {
            world
                .geodesic_distance(p.position(), goal.position())
                .unwrap()
        };
        let progress: f32 = ts.iter().map(|t| t.terms.progress).sum();
        let expected = geo(trace.poses[0]) - geo(trace.poses[20]);
        assert!(
            (progress - expected).abs() < 1e-4,
            "{progress} vs {expected}"
        );
        // Each contact step is charged once, to the decision that covers it.
        let contacts = trace.contacts.iter().filter(|&&c| c).count() as f32;
        let charged: f32 = ts.iter().map(|t| t.terms.collision).sum();
        assert!((charged - (-0.1 * contacts)).abs() < 1e-5);
        for (k, t) in ts.iter().enumerate() {
            let own = trace.contacts[5 * k..5 * (k + 1)]
                .iter()
                .filter(|&&c| c)
                .count();
            assert!((t.terms.collision - (-0.1 * own as f32)).abs() < 1e-6);
            assert_eq!(t.context, vec![(5 * k) as f32; 4]);
            assert_eq!(t.old_log_prob, -1.25);
        }
        // A failed Stop ends the episode without the success reward.
        let failed = episode_transitions(
            [0, 5].map(record).to_vec(),
            &trace,
            false,
            &world,
            goal,
            &reward,
            |_| unreachable!(),
        )
        .unwrap();
        assert_eq!(failed[1].end, TransitionEnd::Terminated);
        assert_eq!(failed[1].terms.success, 0.0);
    }

    #[test]
    fn the_arrival_heading_term_follows_the_driven_headings() {
        let (world, goal, trace) = driven(true);
        let records = || [0, 5, 10, 15].map(record).to_vec();
        let terms = |reward: &RewardConfig| -> Vec<f32> {
            episode_transitions(
                records(),
                &trace,
                false,
                &world,
                goal,
                reward,
                |_| unreachable!(),
            )
            .unwrap()
            .iter()
            .map(|t| t.terms.arrival_heading)
            .collect()
        };
        // Off by default (the paper's reward).
        assert!(terms(&RewardConfig::default()).iter().all(|&t| t == 0.0));
        // With the whole episode inside the radius, each decision earns the decrease of
        // its own heading error, and the episode the decrease from start to end.
        let inside = RewardConfig {
            arrival_heading: 1.5,
            arrival_radius_m: 1e3,
            ..RewardConfig::default()
        };
        let error = |step: usize| wrap_angle(trace.poses[step].yaw - goal.yaw).abs();
        let got = terms(&inside);
        for (k, t) in got.iter().enumerate() {
            let expected = 1.5 * (error(5 * k) - error(5 * (k + 1)));
            assert!(
                (t - expected).abs() < 1e-5,
                "decision {k}: {t} vs {expected}"
            );
        }
        // The robot turns in the second half, so the term is not zero there.
        assert!(got[2..].iter().any(|t| t.abs() > 1e-3), "{got:?}");
        // Beyond the radius everywhere: nothing.
        let outside = RewardConfig {
            arrival_radius_m: 0.0,
            ..inside
        };
        assert!(trace.poses.iter().all(|p| {
            world
                .geodesic_distance(p.position(), goal.position())
                .is_some_and(|d| d > 0.0)
        }));
        assert!(terms(&outside).iter().all(|&t| t == 0.0));
    }

    #[test]
    fn a_truncated_episode_is_bootstrapped_from_its_last_decision_and_goal() {
        let (world, goal, mut trace) = driven(false);
        // Contacts in the second and fourth decisions (the drive itself touches nothing),
        // for the contact counts of the simulator's state.
        for step in [6, 7, 16] {
            trace.contacts[step] = true;
        }
        let mut asked = Vec::new();
        let ts = episode_transitions(
            [0, 5, 10, 15].map(record).to_vec(),
            &trace,
            true, // ignored: only a Stop can succeed
            &world,
            goal,
            &RewardConfig::default(),
            |last| {
                asked.push(last.step);
                Ok(vec![9.0; 4])
            },
        )
        .unwrap();
        assert_eq!(asked, [15]);
        let geo = |p: Pose2| {
            world
                .geodesic_distance(p.position(), goal.position())
                .unwrap()
        };
        let error = |step: usize| wrap_angle(trace.poses[step].yaw - goal.yaw).abs();
        let contacts = |a: usize, b: usize| trace.contacts[a..b].iter().filter(|&&c| c).count();
        assert_eq!(
            ts.last().unwrap().end,
            TransitionEnd::Truncated {
                context: vec![9.0; 4],
                state: SimulatorState {
                    geodesic_m: geo(trace.poses[20]),
                    step: 20,
                    heading_error_rad: error(20),
                    clearance_m: world.clearance(trace.poses[20].position()),
                    recent_contact_steps: contacts(15, 20),
                    contact_steps: contacts(0, 20),
                }
            }
        );
        // Each transition carries the state of its own decision; contacts are those of the
        // decision before it and of the whole episode before it.
        for (k, t) in ts.iter().enumerate() {
            assert_eq!(t.state.step, 5 * k);
            assert_eq!(t.state.geodesic_m, geo(trace.poses[5 * k]));
            assert_eq!(t.state.heading_error_rad, error(5 * k));
            let recent = if k == 0 {
                0
            } else {
                contacts(5 * (k - 1), 5 * k)
            };
            assert_eq!(t.state.recent_contact_steps, recent);
            assert_eq!(t.state.contact_steps, contacts(0, 5 * k));
        }
        assert!(ts.iter().all(|t| t.terms.success == 0.0));
        // An episode that executed no decision has no transition.
        let stopped = EpisodeTrace {
            poses: vec![trace.poses[0]],
            contacts: Vec::new(),
            stopped: true,
        };
        let none = episode_transitions(
            vec![record(0)],
            &stopped,
            true,
            &world,
            goal,
            &RewardConfig::default(),
            |_| unreachable!(),
        )
        .unwrap();
        assert!(none.is_empty());
    }
}
