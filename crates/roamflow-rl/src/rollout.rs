//! The rollout buffer: one transition per decision, with whatever the policy needs to
//! recompute its log-probability later (for RoamFlow, the cached condition `C_t` and the
//! sampled chain), and the running reward scale that PPO fine-tunes of flow policies use.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use crate::advantage::{Advantages, EpisodeEnd, GaeConfig, gae};
use crate::error::{Result, RlError, check_finite};

/// One decision of a rollout.
#[derive(Clone, Debug, PartialEq)]
pub struct Transition<T> {
    /// What the policy needs to evaluate this action again (cached condition, chain states).
    pub payload: T,
    /// The action's (normalized) log-probability under the policy that sampled it.
    pub old_log_prob: f32,
    /// The reward (already scaled, if a [`RunningRewardScale`] is in use).
    pub reward: f32,
    /// The critic's value of the state the decision was taken in.
    pub value: f32,
    /// How the decision leaves its episode.
    pub end: EpisodeEnd,
}

/// Transitions in time order, several episodes back to back.
#[derive(Clone, Debug, Default)]
pub struct RolloutBuffer<T> {
    transitions: Vec<Transition<T>>,
}

/// A finished rollout: the transitions with their advantages and returns.
#[derive(Clone, Debug)]
pub struct Rollout<T> {
    /// The transitions, in the order they were pushed.
    pub transitions: Vec<Transition<T>>,
    /// GAE's advantages and the critic's targets, one per transition.
    pub advantages: Advantages,
}

impl<T> RolloutBuffer<T> {
    /// An empty buffer.
    pub fn new() -> Self {
        Self {
            transitions: Vec::new(),
        }
    }

    /// Adds one decision; a NaN or infinite number is an error and adds nothing.
    pub fn push(&mut self, t: Transition<T>) -> Result<()> {
        let bootstrap = match t.end {
            EpisodeEnd::Truncated { next_value } => next_value,
            _ => 0.0,
        };
        check_finite(
            "transition",
            &[t.old_log_prob, t.reward, t.value, bootstrap],
        )?;
        self.transitions.push(t);
        Ok(())
    }

    /// Decisions held.
    pub fn len(&self) -> usize {
        self.transitions.len()
    }

    /// Whether the buffer is empty.
    pub fn is_empty(&self) -> bool {
        self.transitions.is_empty()
    }

    /// Ends the rollout: GAE over every transition, bootstrapping the last one from
    /// `last_value` when its episode goes on.
    pub fn finish(self, last_value: f32, config: &GaeConfig) -> Result<Rollout<T>> {
        let rewards: Vec<f32> = self.transitions.iter().map(|t| t.reward).collect();
        let values: Vec<f32> = self.transitions.iter().map(|t| t.value).collect();
        let ends: Vec<EpisodeEnd> = self.transitions.iter().map(|t| t.end).collect();
        let advantages = gae(&rewards, &values, &ends, last_value, config)?;
        Ok(Rollout {
            transitions: self.transitions,
            advantages,
        })
    }
}

impl<T> Rollout<T> {
    /// The indices `0..len` shuffled by `seed` and cut into minibatches of `size` (the last
    /// one may be shorter): the same seed gives the same minibatches.
    pub fn minibatches(&self, size: usize, seed: u64) -> Result<Vec<Vec<usize>>> {
        if size == 0 {
            return Err(RlError::InvalidConfig {
                field: "minibatch size",
                reason: "must be positive".into(),
            });
        }
        let mut order: Vec<usize> = (0..self.transitions.len()).collect();
        order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
        Ok(order.chunks(size).map(<[usize]>::to_vec).collect())
    }
}

/// Running scale for rewards: divides each reward by the running standard deviation of the
/// discounted return (`R ← γ R + r`, reset at each episode's end), as DPPO's and ReinFlow's
/// `reward_scale_running` do. Rewards keep their sign and their relative sizes; the critic
/// sees targets of about unit scale whatever the reward's units. It serializes, so that a
/// resumed run scales as the interrupted one would have.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunningRewardScale {
    gamma: f32,
    running_return: f64,
    count: f64,
    mean: f64,
    m2: f64,
}

impl RunningRewardScale {
    /// A scale with discount `gamma` (in (0, 1]) and no history.
    pub fn new(gamma: f32) -> Result<Self> {
        if !(gamma > 0.0 && gamma <= 1.0) {
            return Err(RlError::InvalidConfig {
                field: "reward scale gamma",
                reason: format!("must be in (0, 1], got {gamma}"),
            });
        }
        Ok(Self {
            gamma,
            running_return: 0.0,
            count: 0.0,
            mean: 0.0,
            m2: 0.0,
        })
    }

    /// The standard deviation of the discounted returns seen so far (1 before two of them).
    pub fn std(&self) -> f32 {
        if self.count < 2.0 {
            return 1.0;
        }
        ((self.m2 / self.count).sqrt() as f32).max(1e-8)
    }

    /// Takes one reward into the statistics and returns it scaled; `end` says whether its
    /// episode ends here (the running return restarts).
    pub fn scale(&mut self, reward: f32, end: EpisodeEnd) -> Result<f32> {
        check_finite("reward", &[reward])?;
        self.running_return = self.gamma as f64 * self.running_return + reward as f64;
        // Welford's update of the returns' mean and variance.
        self.count += 1.0;
        let delta = self.running_return - self.mean;
        self.mean += delta / self.count;
        self.m2 += delta * (self.running_return - self.mean);
        let scaled = reward / self.std();
        if end != EpisodeEnd::Continues {
            self.running_return = 0.0;
        }
        Ok(scaled)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn transition(reward: f32, value: f32, end: EpisodeEnd) -> Transition<usize> {
        Transition {
            payload: 0,
            old_log_prob: -1.0,
            reward,
            value,
            end,
        }
    }

    #[test]
    fn finishing_runs_gae_over_the_transitions() {
        let ends = [
            EpisodeEnd::Continues,
            EpisodeEnd::Truncated { next_value: 4.0 },
            EpisodeEnd::Terminated,
        ];
        let (rewards, values) = ([1.0, 2.0, 3.0], [0.5, 1.0, 1.5]);
        let mut buffer = RolloutBuffer::new();
        for i in 0..3 {
            buffer
                .push(transition(rewards[i], values[i], ends[i]))
                .unwrap();
        }
        assert_eq!(buffer.len(), 3);
        let config = GaeConfig::default();
        let rollout = buffer.finish(7.0, &config).unwrap();
        let want = gae(&rewards, &values, &ends, 7.0, &config).unwrap();
        assert_eq!(rollout.advantages, want);
    }

    #[test]
    fn bad_transitions_are_refused() {
        let mut buffer = RolloutBuffer::new();
        assert!(
            buffer
                .push(transition(f32::NAN, 0.0, EpisodeEnd::Continues))
                .is_err()
        );
        assert!(
            buffer
                .push(transition(
                    0.0,
                    0.0,
                    EpisodeEnd::Truncated {
                        next_value: f32::INFINITY
                    }
                ))
                .is_err()
        );
        assert!(buffer.is_empty());
    }

    #[test]
    fn minibatches_partition_the_rollout_and_follow_the_seed() {
        let mut buffer = RolloutBuffer::new();
        for i in 0..10 {
            buffer
                .push(transition(i as f32, 0.0, EpisodeEnd::Continues))
                .unwrap();
        }
        let rollout = buffer.finish(0.0, &GaeConfig::default()).unwrap();
        let a = rollout.minibatches(4, 3).unwrap();
        assert_eq!(a.iter().map(Vec::len).collect::<Vec<_>>(), [4, 4, 2]);
        let mut all: Vec<usize> = a.iter().flatten().copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..10).collect::<Vec<_>>());
        assert_eq!(a, rollout.minibatches(4, 3).unwrap());
        assert_ne!(a, rollout.minibatches(4, 4).unwrap());
        assert!(rollout.minibatches(0, 3).is_err());
    }

    #[test]
    fn the_running_scale_brings_returns_to_unit_scale_and_restarts_per_episode() {
        // Episodes of 10 rewards of 100: the discounted returns' spread is in the hundreds.
        let mut scale = RunningRewardScale::new(0.9).unwrap();
        assert_eq!(scale.std(), 1.0);
        let mut last = 0.0;
        for _episode in 0..50 {
            for step in 0..10 {
                let end = if step == 9 {
                    EpisodeEnd::Terminated
                } else {
                    EpisodeEnd::Continues
                };
                last = scale.scale(100.0, end).unwrap();
            }
        }
        // Returns run 100, 190, ..., 651 in every episode: their deviation is about 175.
        assert!(
            scale.std() > 150.0 && scale.std() < 200.0,
            "{}",
            scale.std()
        );
        assert!(last > 0.4 && last < 0.7, "{last}");
        assert!(scale.scale(f32::NAN, EpisodeEnd::Continues).is_err());
        assert!(RunningRewardScale::new(0.0).is_err());
    }
}
