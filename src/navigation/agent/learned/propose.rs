//! Where a decision's candidate trajectories come from ([`Propose`]), and what it asks
//! for ([`ProposalRequest`]).

use rand_chacha::ChaCha8Rng;

use crate::error::Result;
use crate::policy::{Action, InferencePolicy, Observation};

/// What a decision asks its [`Propose`]r for.
#[derive(Clone, Copy, Debug)]
pub struct ProposalRequest<'a> {
    /// The current frame.
    pub observation: Observation<'a>,
    /// The image the policy is steered to (the subgoal node's, or the goal itself).
    pub goal: &'a [u8],
    /// Candidates wanted ([`LearnedConfig::candidates`](super::LearnedConfig::candidates)).
    pub candidates: usize,
    /// The control step of the decision.
    pub step: usize,
}

/// Where a decision's candidate trajectories come from. Without one the agent calls the
/// policy's `act` (the paper's deployment: `N` deterministic one-step samples scored by
/// the evaluator); Stage II's rollouts sample the stochastic transport instead and record
/// what PPO needs ([`crate::stage2`]). The agent follows [`Action::chosen`] (unless its
/// selection is [`Selection::Random`](super::Selection::Random)) and reads
/// [`Action::distance`] for its Stop rule.
pub trait Propose {
    /// The candidates for one decision; `rng` is the agent's per-episode stream.
    fn propose(
        &mut self,
        policy: &InferencePolicy<'_>,
        request: ProposalRequest<'_>,
        rng: &mut ChaCha8Rng,
    ) -> Result<Action>;
}
