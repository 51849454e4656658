//! The settings of a Stage II run.

use roamflow_meanflow::{NoiseHeadConfig, TransportConfig};
use roamflow_rl::{GaeConfig, PpoConfig, RewardConfig, UpdateConfig};
use roamflow_world::{SceneFamily, Split};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::navigation::{BenchmarkConfig, LearnedConfig, Selection};
use crate::stage2::rollout::SimulatorState;

/// What a decision executes during training.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Execute {
    /// One stochastic chain is sampled and its trajectory τ executed: Algorithm 1, and the
    /// PPO ratio is exact.
    #[default]
    Sampled,
    /// `LearnedConfig::candidates` stochastic chains are sampled and the evaluator's choice
    /// is executed, as at deployment. The stored log-probability is the chosen chain's own
    /// density, not the probability of the selection (that has no closed form), so the PPO
    /// ratio is an approximation.
    EvaluatorChoice,
    /// As [`EvaluatorChoice`](Self::EvaluatorChoice), but the PPO action is the whole tuple
    /// of `candidates` chains and the frozen evaluator's choice is part of the
    /// environment: the executed trajectory is a deterministic function of the tuple, so
    /// the tuple's density (the product of its chains') gives an exact ratio. The stored
    /// log-probability is the mean of the chains' normalized ones (ReinFlow's per-dimension
    /// normalization carried over to the tuple's dimensions). Not in the paper; the update
    /// runs the generator on every chain, `candidates` times the work of
    /// [`Sampled`](Self::Sampled).
    EvaluatorChoiceJoint,
}

impl Execute {
    /// The names [`FromStr`](std::str::FromStr) takes.
    pub const NAMES: &'static [&'static str] =
        &["sampled", "evaluator_choice", "evaluator_choice_joint"];

    /// Whether the evaluator picks the executed chain among several.
    pub fn evaluator_picks(self) -> bool {
        !matches!(self, Self::Sampled)
    }

    /// Chains a PPO transition holds when a decision samples `candidates`: the whole tuple
    /// with [`EvaluatorChoiceJoint`](Self::EvaluatorChoiceJoint), the executed one otherwise.
    pub fn chains_per_transition(self, candidates: usize) -> usize {
        match self {
            Self::EvaluatorChoiceJoint => candidates,
            Self::Sampled | Self::EvaluatorChoice => 1,
        }
    }
}

impl std::str::FromStr for Execute {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "sampled" => Ok(Self::Sampled),
            "evaluator_choice" | "evaluator" => Ok(Self::EvaluatorChoice),
            "evaluator_choice_joint" => Ok(Self::EvaluatorChoiceJoint),
            other => Err(Error::config(
                "execute",
                format!(
                    "unknown `{other}`: expected sampled, evaluator_choice or \
                     evaluator_choice_joint"
                ),
            )),
        }
    }
}

/// What the critic reads.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CriticInputs {
    /// `C_t`, the policy's own condition (the paper's critic).
    #[default]
    Context,
    /// Not in the paper: `C_t` and the [`PRIVILEGED_FEATURES`] simulator values of
    /// [`CriticConfig::features`] (an asymmetric actor-critic).
    ContextAndSimulator,
    /// Not in the paper: the simulator values alone. Given both, the critic explains no
    /// more of a new rollout's returns than on `C_t` alone (`docs/results.md`, sessions
    /// 35–36).
    Simulator,
}

impl CriticInputs {
    /// The names [`FromStr`](std::str::FromStr) takes.
    pub const NAMES: &'static [&'static str] = &["context", "context_and_simulator", "simulator"];

    /// Whether `C_t` is among the inputs.
    pub fn reads_context(self) -> bool {
        !matches!(self, Self::Simulator)
    }

    /// Whether the simulator's values are among the inputs.
    pub fn reads_simulator(self) -> bool {
        !matches!(self, Self::Context)
    }
}

impl std::str::FromStr for CriticInputs {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "context" => Ok(Self::Context),
            "context_and_simulator" => Ok(Self::ContextAndSimulator),
            "simulator" => Ok(Self::Simulator),
            other => Err(Error::config(
                "critic.inputs",
                format!("unknown `{other}`: expected context, context_and_simulator or simulator"),
            )),
        }
    }
}

/// How the critic is trained and what it reads, beyond its widths and learning rate.
/// The defaults are the critic the runs up to session 34 trained: `C_t` only, trained in
/// the PPO epochs alone.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CriticConfig {
    /// Critic-only passes over the rollout after the PPO epochs (minibatches of
    /// `update.minibatch_size`). The PPO epochs alone (3 to 10 of 4 minibatches, fewer when
    /// the KL stops them) give the critic a few dozen Adam steps per iteration. Default 0.
    pub extra_epochs: usize,
    /// What it reads. Default [`CriticInputs::Context`] (the paper's). The others are an
    /// asymmetric actor-critic, not in the paper: the critic is used in training only, so
    /// the policy still sees only its image and goal. `C_t` holds the current subgoal
    /// image, not the distance left along the route, the steps left before the limit nor
    /// whether the robot has been pressed against a wall, and in session 35's rollouts the
    /// collision term made up about 70% of the return's variance.
    pub inputs: CriticInputs,
    /// End an episode cut by the step limit with a value of 0 instead of bootstrapping
    /// from the critic's value of its last state. Only for inputs that include the
    /// simulator's values: they hold the steps left, so the limit is part of the state the
    /// critic sees and a state with none left is final, while the bootstrap asks the critic
    /// for a value at 0 steps left, an input no training transition has. Not in the paper
    /// (whose critic cannot see the limit: there the bootstrap is right); not yet measured,
    /// hence off by default.
    pub limit_ends_episode: bool,
}

/// How many simulator values [`CriticConfig::features`] gives.
pub const PRIVILEGED_FEATURES: usize = 6;

impl CriticConfig {
    /// How many values the critic reads for a condition of `context_width`.
    pub fn input_width(&self, context_width: usize) -> usize {
        let context = if self.inputs.reads_context() {
            context_width
        } else {
            0
        };
        let simulator = if self.inputs.reads_simulator() {
            PRIVILEGED_FEATURES
        } else {
            0
        };
        context + simulator
    }

    /// The simulator's values for a decision in `state` of an episode limited to
    /// `max_steps` control steps (none unless the inputs include them), each scaled to
    /// order 1: the geodesic distance to the goal in units of 10 m, the fraction of the
    /// step limit left, the heading error to the goal's heading over π, the clearance in
    /// metres (clamped to `[-1, 2]`), the previous decision's control steps in contact over
    /// 5 (a decision's length at the default `replan_every`; it can exceed 1 after a longer
    /// decision), and the steps in contact so far over the limit.
    pub fn features(&self, state: &SimulatorState, max_steps: usize) -> Vec<f32> {
        if !self.inputs.reads_simulator() {
            return Vec::new();
        }
        let limit = max_steps.max(1) as f32;
        let left = max_steps.saturating_sub(state.step) as f32 / limit;
        vec![
            state.geodesic_m / 10.0,
            left,
            state.heading_error_rad / std::f32::consts::PI,
            state.clearance_m.clamp(-1.0, 2.0),
            state.recent_contact_steps as f32 / 5.0,
            state.contact_steps as f32 / limit,
        ]
    }

    /// The critic's input for a decision: `C_t` and/or the simulator's values.
    pub fn input(&self, context: &[f32], state: &SimulatorState, max_steps: usize) -> Vec<f32> {
        let mut out = if self.inputs.reads_context() {
            context.to_vec()
        } else {
            Vec::new()
        };
        out.extend(self.features(state, max_steps));
        out
    }
}

/// Everything a Stage II run depends on (the paper's Section III-C and Algorithm 1, Stage
/// II). The defaults are the paper's where it gives a value (σ in 0.08–0.14, γ 0.99, λ
/// 0.95, a batch of 1,000 decisions, rewards +5 / −0.01 / −0.1) and ReinFlow's or DPPO's
/// where it does not (`../shared/reference/ppo-for-flow-policies.md`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Stage2Config {
    /// PPO iterations (one rollout and one update each). Default 100.
    pub iterations: usize,
    /// Decisions per rollout: whole episodes are run until the rollout holds at least this
    /// many. Default 1,000 (the paper's batch size).
    pub decisions_per_iteration: usize,
    /// At most this many episodes per rollout. Default 64.
    pub max_episodes_per_iteration: usize,
    /// Scenes rolled out at once (rayon, over the machine's threads). The rollout does not
    /// depend on the thread count: episodes are batched by this number. 1 runs them one
    /// by one, stopping at the first episode that fills the rollout. Default 4.
    pub parallel_envs: usize,
    /// The families trained on, one per iteration in turn. Default apartment and office.
    pub families: Vec<SceneFamily>,
    /// Episodes, graphs and the step limit (the split is always train; the seed is
    /// replaced per iteration; the family by [`families`](Self::families)). Default: the
    /// evaluation's (route graphs, 500 steps), one episode per scene.
    pub episodes: BenchmarkConfig,
    /// The closed loop (the same agent as evaluation). Its selection must be the
    /// evaluator's: what a file's `[agent]` table leaves out comes from
    /// [`LearnedConfig::paper_selection`], not from the navigation default (consensus).
    #[serde(deserialize_with = "paper_agent")]
    pub agent: LearnedConfig,
    /// What a decision executes. Default [`Execute::Sampled`] (Algorithm 1).
    pub execute: Execute,
    /// The chain: K transport steps. Default 1 (one-step, as deployed).
    pub transport: TransportConfig,
    /// The noise head θ'. Default σ in [0.08, 0.14] (the paper's), on `C_t` and the times.
    pub noise: NoiseHeadConfig,
    /// Hidden widths of the value head (on what [`CriticConfig::inputs`] names). Default
    /// `[256, 256]`.
    pub value_hidden: Vec<usize>,
    /// What the critic reads and how long it trains per iteration. Default: `C_t` only,
    /// in the PPO epochs only.
    pub critic: CriticConfig,
    /// The reward (the paper's Eq. 12).
    pub reward: RewardConfig,
    /// GAE. Default γ 0.99, λ 0.95 (the paper's).
    pub gae: GaeConfig,
    /// The clipped objective. Default clip 0.01, log-ratio clamp 1, no entropy bonus
    /// (ReinFlow for visual tasks).
    pub ppo: PpoConfig,
    /// Epochs, minibatches and the KL early stop. Default 10 epochs of minibatches of 250,
    /// stop when an epoch's approximate KL exceeds 0.01 (ReinFlow).
    pub update: UpdateConfig,
    /// Learning rate of θ and θ' (Adam). Default 5e-5 (DPPO's; ReinFlow's is 2e-5).
    pub actor_lr: f64,
    /// Learning rate of the value head (Adam). Default 6.5e-4 (ReinFlow's).
    pub critic_lr: f64,
    /// Iterations that train only the critic before the actor moves. Default 2.
    pub critic_warmup_iterations: usize,
    /// Clip each update's gradients to this global norm. Default 1.
    pub grad_clip_norm: Option<f32>,
    /// Scale rewards by the running deviation of the discounted return. Default true.
    pub reward_scale: bool,
    /// Reinitialise the generator (and start from a fresh noise head) on the Stage I
    /// encoder and evaluator: the paper's "w/o IL Stage" row. Default false.
    pub from_scratch: bool,
    /// Write the resumable checkpoint every this many iterations. Default 1.
    pub checkpoint_every: usize,
    /// Also keep the policy every this many iterations, as weights-only files marked Stage
    /// II under `snapshots/` ([`snapshot_path`](crate::stage2::snapshot_path)), so that an
    /// iteration other than the last can be judged in closed loop afterwards (the training
    /// return of session 33's 300-iteration run rose over its first 100 iterations and fell
    /// after 200). Does not
    /// change the run, and `--resume` may change it. 0 (default): none.
    pub snapshot_every: usize,
    /// Seed of episodes, sampling noise, minibatches and fresh weights.
    pub seed: u64,
}

/// [`Stage2Config::agent`] from a file: the fields its table leaves out are
/// [`LearnedConfig::paper_selection`]'s (the nested tables, the same in both, fill
/// themselves as everywhere else).
fn paper_agent<'de, D: serde::Deserializer<'de>>(
    d: D,
) -> std::result::Result<LearnedConfig, D::Error> {
    use serde::Deserialize;
    use serde::de::Error as _;
    let mut table = serde_json::Map::deserialize(d)?;
    let serde_json::Value::Object(paper) =
        serde_json::to_value(LearnedConfig::paper_selection()).map_err(D::Error::custom)?
    else {
        return Err(D::Error::custom("the agent's settings are a table"));
    };
    for (key, value) in paper {
        table.entry(key).or_insert(value);
    }
    serde_json::from_value(serde_json::Value::Object(table)).map_err(D::Error::custom)
}

impl Default for Stage2Config {
    fn default() -> Self {
        Self {
            iterations: 100,
            decisions_per_iteration: 1000,
            max_episodes_per_iteration: 64,
            parallel_envs: 4,
            families: vec![SceneFamily::Apartment, SceneFamily::Office],
            episodes: BenchmarkConfig {
                split: Split::Train,
                episodes_per_scene: 1,
                figures: 0,
                ..BenchmarkConfig::default()
            },
            agent: LearnedConfig::paper_selection(),
            execute: Execute::Sampled,
            transport: TransportConfig::default(),
            noise: NoiseHeadConfig::default(),
            value_hidden: vec![256, 256],
            critic: CriticConfig::default(),
            reward: RewardConfig::default(),
            gae: GaeConfig::default(),
            ppo: PpoConfig::default(),
            update: UpdateConfig {
                epochs: 10,
                minibatch_size: 250,
                target_kl: Some(0.01),
                normalize_advantages: true,
            },
            actor_lr: 5e-5,
            critic_lr: 6.5e-4,
            critic_warmup_iterations: 2,
            grad_clip_norm: Some(1.0),
            reward_scale: true,
            from_scratch: false,
            checkpoint_every: 1,
            snapshot_every: 0,
            seed: 0,
        }
    }
}

impl Stage2Config {
    /// A configuration small enough for tests: 2 iterations of about 40 decisions on
    /// 60-step episodes.
    pub fn tiny() -> Self {
        Self {
            iterations: 2,
            decisions_per_iteration: 40,
            max_episodes_per_iteration: 8,
            families: vec![SceneFamily::Apartment],
            episodes: BenchmarkConfig {
                max_steps: 60,
                ..Self::default().episodes
            },
            agent: LearnedConfig {
                candidates: 2,
                ..LearnedConfig::paper_selection()
            },
            value_hidden: vec![32],
            update: UpdateConfig {
                epochs: 2,
                minibatch_size: 16,
                ..Self::default().update
            },
            critic_warmup_iterations: 1,
            ..Self::default()
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("iterations", self.iterations),
            ("decisions_per_iteration", self.decisions_per_iteration),
            (
                "max_episodes_per_iteration",
                self.max_episodes_per_iteration,
            ),
            ("checkpoint_every", self.checkpoint_every),
            ("parallel_envs", self.parallel_envs),
        ];
        for (field, v) in positive {
            if v == 0 {
                return Err(Error::config(field, "must be >= 1"));
            }
        }
        if self.families.is_empty() {
            return Err(Error::config("families", "name at least one"));
        }
        if self.episodes.split != Split::Train {
            return Err(Error::config(
                "episodes.split",
                "Stage II rolls out on train scenes only, never val or test",
            ));
        }
        if self.agent.selection != Selection::Evaluator {
            return Err(Error::config(
                "agent.selection",
                "must be `evaluator` (Stage II's default; the navigation default is \
                 `consensus`): the rollout's proposer decides what is executed",
            ));
        }
        for (field, lr) in [("actor_lr", self.actor_lr), ("critic_lr", self.critic_lr)] {
            if !(lr.is_finite() && lr > 0.0) {
                return Err(Error::config(field, format!("must be positive, got {lr}")));
            }
        }
        if let Some(c) = self.grad_clip_norm
            && !(c.is_finite() && c > 0.0)
        {
            return Err(Error::config(
                "grad_clip_norm",
                format!("must be positive, got {c}"),
            ));
        }
        if self.value_hidden.contains(&0) {
            return Err(Error::config("value_hidden", "widths must be >= 1"));
        }
        if self.critic.limit_ends_episode && !self.critic.inputs.reads_simulator() {
            return Err(Error::config(
                "critic.limit_ends_episode",
                "needs critic.inputs that include the simulator's values (the steps left): a \
                 critic on C_t alone cannot see the limit, and its bootstrap is right",
            ));
        }
        self.episodes.validate()?;
        self.agent.validate()?;
        self.transport.validate()?;
        self.noise.validate()?;
        self.reward.validate()?;
        self.gae.validate()?;
        self.ppo.validate()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_critic_reads_the_context_the_simulator_or_both() {
        let state = SimulatorState {
            geodesic_m: 7.5,
            step: 125,
            heading_error_rad: std::f32::consts::FRAC_PI_2,
            clearance_m: 3.0,
            recent_contact_steps: 2,
            contact_steps: 50,
        };
        let context = [0.25f32; 4];
        let paper = CriticConfig::default();
        assert_eq!(paper.input_width(4), 4);
        assert!(paper.features(&state, 500).is_empty());
        assert_eq!(paper.input(&context, &state, 500), context);
        let simulator = [0.75, 0.75, 0.5, 2.0, 0.4, 0.1];
        let both = CriticConfig {
            inputs: CriticInputs::ContextAndSimulator,
            ..CriticConfig::default()
        };
        assert_eq!(both.input_width(4), 4 + PRIVILEGED_FEATURES);
        assert_eq!(both.features(&state, 500), simulator);
        assert_eq!(both.input(&context, &state, 500)[..4], context);
        assert_eq!(both.input(&context, &state, 500)[4..], simulator);
        let alone = CriticConfig {
            inputs: CriticInputs::Simulator,
            ..CriticConfig::default()
        };
        assert_eq!(alone.input_width(4), PRIVILEGED_FEATURES);
        assert_eq!(alone.input(&context, &state, 500), simulator);
        // At or past the limit nothing is left (a truncation's bootstrap state).
        for step in [500, 640] {
            let end = SimulatorState { step, ..state };
            assert_eq!(alone.features(&end, 500)[1], 0.0);
        }
        for name in CriticInputs::NAMES {
            let inputs: CriticInputs = name.parse().unwrap();
            let toml = format!("inputs = \"{name}\"");
            let read: CriticConfig = toml::from_str(&toml).unwrap();
            assert_eq!(read.inputs, inputs);
        }
        assert!("pixels".parse::<CriticInputs>().is_err());
    }
}
