//! [`InferencePolicy`]: a policy with its backbones folded for inference.

use super::*;

/// A [`RoamFlowPolicy`] prepared for inference ([`RoamFlowPolicy::for_inference`]): its
/// `act`, `distances` and the rest give the same results up to float rounding, faster on a
/// CPU.
#[derive(Debug)]
pub struct InferencePolicy<'a> {
    pub(super) policy: &'a RoamFlowPolicy,
    pub(super) encoder: InferenceEncoder<'a>,
}

impl InferencePolicy<'_> {
    /// The policy.
    pub fn policy(&self) -> &RoamFlowPolicy {
        self.policy
    }

    /// Whether the encoder's backbones run folded.
    pub fn is_folded(&self) -> bool {
        self.encoder.is_folded()
    }

    /// [`RoamFlowPolicy::act`].
    pub fn act(
        &self,
        observation: &Observation<'_>,
        goal: &[u8],
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Action> {
        let mut actions = self.act_batch(&[*observation], &[goal], candidates, rng)?;
        Ok(actions.pop().expect("one action per observation"))
    }

    /// [`RoamFlowPolicy::act_batch`].
    pub fn act_batch(
        &self,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
        candidates: usize,
        rng: &mut impl Rng,
    ) -> Result<Vec<Action>> {
        self.policy
            .act_batch_with(&self.encoder, observations, goals, candidates, rng)
    }

    /// [`RoamFlowPolicy::goal_poses`].
    pub fn goal_poses(
        &self,
        observations: &[Observation<'_>],
        goals: &[&[u8]],
    ) -> Result<Vec<[f32; 4]>> {
        self.policy
            .goal_poses_with(&self.encoder, observations, goals)
    }

    /// [`RoamFlowPolicy::distances`].
    pub fn distances(&self, observations: &[Observation<'_>], goals: &[&[u8]]) -> Result<Vec<f32>> {
        self.policy
            .distances_with(&self.encoder, observations, goals)
    }

    /// [`RoamFlowPolicy::distances_to_many`].
    pub fn distances_to_many(
        &self,
        observation: &Observation<'_>,
        goals: &[&[u8]],
    ) -> Result<Vec<f32>> {
        self.policy
            .distances_to_many_with(&self.encoder, observation, goals)
    }

    /// `C_t` of each observation with its goal image: `[B, d_model]`, the condition every
    /// head reads (Stage II caches it per decision, so PPO never runs the backbones).
    pub fn context(&self, observations: &[Observation<'_>], goals: &[&[u8]]) -> Result<Tensor<2>> {
        self.policy.context(&self.encoder, observations, goals)
    }
}
