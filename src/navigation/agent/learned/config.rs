//! The learned agent's settings ([`LearnedConfig`]) and how it picks a candidate
//! ([`Selection`]).

use roamflow_topomap::NavigatorConfig;
use roamflow_world::tracker::TrackerConfig;
use serde::{Deserialize, Serialize};

use super::distance::topo;
use crate::error::{Error, Result};
use crate::navigation::agent::stop::StopConfig;

/// How a candidate is chosen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Selection {
    /// The policy's own choice ([`Action::chosen`](crate::policy::Action::chosen)): the
    /// evaluator's best (the paper's method), or for NaviDiffusor the candidate of lowest
    /// guidance cost.
    #[default]
    Evaluator,
    /// A uniformly random candidate (the paper's ablation).
    Random,
    /// Privileged, a diagnostic (not in the paper): the candidate that ends nearest the
    /// goal by geodesic distance among those whose path keeps the robot's radius clear of
    /// obstacles, by the simulator's distance field and the true pose. What selection
    /// could give if the evaluator knew the way to the goal; needs the truth
    /// (`roamflow`, which then localizes by its head as ever, `roamflow-oracle` or
    /// `roamflow-shadow`).
    OracleProgress,
    /// Not in the paper: the evaluator's score minus
    /// [`LearnedConfig::goal_pose_miss_weight`] times how far the candidate passes from where
    /// the policy's own heads put the target image (the goal pose head's bearing, the
    /// distance head's strides times the waypoint spacing). Needs a policy with the goal
    /// pose head (`train_il --goal-pose-weight`); one more encoder pass per decision.
    GoalPose,
    /// Privileged, a diagnostic (not in the paper): [`Selection::GoalPose`] with the true
    /// position of the image steered to (the subgoal node's recording position, or the
    /// goal's) in place of the heads' estimate: what that rule could give with perfect
    /// heads. Needs the truth, as [`Selection::OracleProgress`] does.
    OracleGoalPose,
    /// Not in the paper: the medoid of the [`LearnedConfig::consensus_keep`] best-scored
    /// candidates, the one whose polyline is nearest on average to all the others
    /// ([`roamflow_evaluator::select_consensus`]): the generator's densest mode, with the
    /// evaluator's worst left out. The learned agent's default ([`LearnedConfig::default`],
    /// with its clearance filter and memory) since session 28; this enum's own default stays
    /// the paper's [`Selection::Evaluator`].
    Consensus,
}

impl Selection {
    /// Every selection, in the order of [`Selection::NAMES`].
    pub const ALL: [Selection; 6] = [
        Self::Evaluator,
        Self::Random,
        Self::OracleProgress,
        Self::GoalPose,
        Self::OracleGoalPose,
        Self::Consensus,
    ];

    /// The names [`FromStr`](std::str::FromStr) takes.
    pub const NAMES: &'static [&'static str] = &[
        "evaluator",
        "random",
        "oracle-progress",
        "goal-pose",
        "oracle-goal-pose",
        "consensus",
    ];

    /// The name [`FromStr`](std::str::FromStr) takes for it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Evaluator => "evaluator",
            Self::Random => "random",
            Self::OracleProgress => "oracle-progress",
            Self::GoalPose => "goal-pose",
            Self::OracleGoalPose => "oracle-goal-pose",
            Self::Consensus => "consensus",
        }
    }
}

impl std::str::FromStr for Selection {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        Self::ALL
            .into_iter()
            .find(|selection| selection.name() == s)
            .ok_or_else(|| {
                Error::config(
                    "selection",
                    format!(
                        "unknown selection `{s}`: expected one of {}",
                        Self::NAMES.join(", ")
                    ),
                )
            })
    }
}

/// With [`Selection::OracleGoalPose`] (a diagnostic): which part of the target's position
/// is the truth, the rest being the heads' estimate as [`Selection::GoalPose`] has it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GoalPoseTruth {
    /// The true position: bearing and range.
    #[default]
    Position,
    /// The true bearing, the distance head's range.
    Bearing,
    /// The true range, the goal pose head's bearing.
    Range,
}

impl GoalPoseTruth {
    /// The names [`FromStr`](std::str::FromStr) takes.
    pub const NAMES: &'static [&'static str] = &["position", "bearing", "range"];
}

impl std::str::FromStr for GoalPoseTruth {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "position" => Ok(Self::Position),
            "bearing" => Ok(Self::Bearing),
            "range" => Ok(Self::Range),
            other => Err(Error::config(
                "oracle_goal_pose_truth",
                format!("unknown `{other}`: expected position, bearing or range"),
            )),
        }
    }
}

/// The most earlier decisions [`LearnedConfig::consensus_memory`] may keep (10 minutes at
/// 2 Hz: odometry drift makes older points meaningless on a real robot).
pub const MAX_CONSENSUS_MEMORY: usize = 1200;

/// Settings of the learned agent.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct LearnedConfig {
    /// Candidate trajectories per decision. Default 8.
    pub candidates: usize,
    /// How one is chosen. Default [`Selection::Consensus`] with its depth-frame clearance
    /// and memory (not in the paper; it passed its val rule in session 27, see
    /// `docs/results.md`); [`LearnedConfig::paper_selection`] is the paper's evaluator.
    pub selection: Selection,
    /// Decide every this many control steps. Default 5 (2 Hz, one waypoint stride).
    pub replan_every: usize,
    /// Localize every this many control steps (a multiple of `replan_every`). Default 10
    /// (1 Hz).
    pub localize_every: usize,
    /// Which waypoint of the chosen trajectory the controller tracks. Default 1.
    pub track_index: usize,
    /// For a policy that predicts headings (not in the paper; NoMaD's controller has the
    /// rule for 4-D waypoints at an exact zero): a plan whose tracked waypoint lies closer than
    /// this (metres) to where the plan was made is an in-place turn, and the robot turns
    /// toward the waypoint's heading. Default 0.1 m, a fifth of what the robot drives at
    /// full speed in the 1 s to the default tracked waypoint.
    pub turn_radius_m: f32,
    /// Localization window and close threshold. Default NoMaD's (radius 4 nodes, close
    /// threshold 3 strides).
    pub navigator: NavigatorConfig,
    /// The waypoint controller.
    pub tracker: TrackerConfig,
    /// When to Stop (the paper's rule with a turn before Stop by default;
    /// [`StopConfig::paper`] is the paper's alone).
    pub stop: StopConfig,
    /// With [`Selection::GoalPose`] (and [`Selection::OracleGoalPose`]): score points per metre by which a candidate passes
    /// from the estimated target. Default 2: half a metre costs as much as a quarter of one
    /// waypoint touching an obstacle in the evaluator's target.
    pub goal_pose_miss_weight: f32,
    /// With [`Selection::OracleGoalPose`]: what of the target's position is the truth.
    /// Default all of it.
    pub oracle_goal_pose_truth: GoalPoseTruth,
    /// With [`Selection::Consensus`]: how many of the best-scored candidates the medoid
    /// is taken among (all of them count as the others it must agree with). Default 4, the
    /// better half of 8.
    pub consensus_keep: usize,
    /// With [`Selection::Consensus`] (not in the paper): only the candidates whose
    /// polyline keeps this many metres from every obstacle point of the current depth
    /// frame (or, where the robot is nearer already, comes no nearer) can be chosen;
    /// where none does, all can. `None`: no such filter. Default 0.25 m (half a robot
    /// diameter; 0.35 m did no better on val).
    #[serde(with = "clearance_serde")]
    pub consensus_clearance_m: Option<f32>,
    /// With [`LearnedConfig::consensus_clearance_m`]: the obstacle points of this many
    /// earlier decisions' depth frames count too, carried into the robot's frame now by
    /// odometry (a short memory of what has left the camera's view). Default 10 (5 s at
    /// the default 2 Hz decisions).
    pub consensus_memory: usize,
    /// Seed of the sampling noise (with the episode index).
    pub seed: u64,
}

/// [`LearnedConfig::consensus_clearance_m`] in files: metres, or `"off"` for `None`
/// (TOML has no null, and a left-out key takes the default, 0.25 m); JSON's `null` of files
/// written before session 28 reads as `None` too.
mod clearance_serde {
    use serde::{Deserialize, Deserializer, Serializer};

    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Repr {
        Metres(f32),
        Word(String),
    }

    pub fn serialize<S: Serializer>(value: &Option<f32>, s: S) -> Result<S::Ok, S::Error> {
        match value {
            Some(m) => s.serialize_f32(*m),
            None => s.serialize_str("off"),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<f32>, D::Error> {
        match Option::<Repr>::deserialize(d)? {
            Some(Repr::Metres(m)) => Ok(Some(m)),
            Some(Repr::Word(w)) if w == "off" => Ok(None),
            Some(Repr::Word(w)) => Err(serde::de::Error::custom(format!(
                "consensus_clearance_m: expected metres or \"off\", got \"{w}\""
            ))),
            None => Ok(None),
        }
    }
}

impl Default for LearnedConfig {
    fn default() -> Self {
        Self {
            candidates: 8,
            selection: Selection::Consensus,
            replan_every: 5,
            localize_every: 10,
            track_index: 1,
            turn_radius_m: 0.1,
            navigator: NavigatorConfig::default(),
            tracker: TrackerConfig::default(),
            stop: StopConfig::default(),
            goal_pose_miss_weight: 2.0,
            oracle_goal_pose_truth: GoalPoseTruth::Position,
            consensus_keep: 4,
            consensus_clearance_m: Some(0.25),
            consensus_memory: 10,
            seed: 0,
        }
    }
}

impl LearnedConfig {
    /// The default settings with the paper's selection: the evaluator's best-scored
    /// candidate, no consensus, no clearance filter, no memory (what Stage II's rollouts
    /// execute, and the rows before session 28).
    pub fn paper_selection() -> Self {
        Self {
            selection: Selection::Evaluator,
            consensus_clearance_m: None,
            consensus_memory: 0,
            ..Self::default()
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.candidates == 0
            || self.replan_every == 0
            || self.localize_every == 0
            || self.consensus_keep == 0
        {
            return Err(Error::config(
                "agent",
                "candidates, replan_every, localize_every and consensus_keep must be >= 1",
            ));
        }
        if !(self.turn_radius_m.is_finite() && self.turn_radius_m >= 0.0) {
            return Err(Error::config(
                "agent.turn_radius_m",
                format!("must be non-negative, got {}", self.turn_radius_m),
            ));
        }
        if !(self.goal_pose_miss_weight.is_finite() && self.goal_pose_miss_weight >= 0.0) {
            return Err(Error::config(
                "agent.goal_pose_miss_weight",
                format!("must be non-negative, got {}", self.goal_pose_miss_weight),
            ));
        }
        if self.consensus_memory > MAX_CONSENSUS_MEMORY {
            return Err(Error::config(
                "agent.consensus_memory",
                format!(
                    "at most {MAX_CONSENSUS_MEMORY} decisions, got {}",
                    self.consensus_memory
                ),
            ));
        }
        if let Some(m) = self.consensus_clearance_m
            && !(m.is_finite() && m >= 0.0)
        {
            return Err(Error::config(
                "agent.consensus_clearance_m",
                format!("must be non-negative, got {m}"),
            ));
        }
        self.navigator.validate().map_err(topo)?;
        self.tracker.validate()?;
        self.stop.validate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_is_consensus_and_every_clearance_survives_a_config_file() {
        let default = LearnedConfig::default();
        assert_eq!(default.selection, Selection::Consensus);
        assert_eq!(
            (default.consensus_clearance_m, default.consensus_memory),
            (Some(0.25), 10)
        );
        let paper = LearnedConfig::paper_selection();
        assert_eq!(paper.selection, Selection::Evaluator);
        assert_eq!(
            (paper.consensus_clearance_m, paper.consensus_memory),
            (None, 0)
        );
        assert_eq!(paper.stop, default.stop, "only the selection differs");
        for config in [default, paper] {
            let text = toml::to_string(&config).unwrap();
            let back: LearnedConfig = toml::from_str(&text).unwrap();
            assert_eq!(back, config, "{text}");
            let json = serde_json::to_string(&config).unwrap();
            assert_eq!(
                serde_json::from_str::<LearnedConfig>(&json).unwrap(),
                config
            );
        }
        // JSON written before session 28 said `null`; a word other than `off` is an error.
        let old: LearnedConfig =
            serde_json::from_str(r#"{"selection": "consensus", "consensus_clearance_m": null}"#)
                .unwrap();
        assert_eq!(old.consensus_clearance_m, None);
        let err = toml::from_str::<LearnedConfig>("consensus_clearance_m = \"none\"")
            .unwrap_err()
            .to_string();
        assert!(err.contains("off"), "{err}");
    }

    #[test]
    fn selection_names_parse_back_and_unknown_ones_are_refused() {
        let names: Vec<&str> = Selection::ALL.iter().map(|s| s.name()).collect();
        assert_eq!(names, Selection::NAMES);
        for &name in Selection::NAMES {
            let parsed: Selection = name.parse().unwrap();
            assert_eq!(parsed.name(), name);
        }
        for &name in GoalPoseTruth::NAMES {
            assert!(name.parse::<GoalPoseTruth>().is_ok());
        }
        assert!("heading".parse::<GoalPoseTruth>().is_err());
        let err = "best".parse::<Selection>().unwrap_err().to_string();
        assert!(err.contains("consensus"), "{err}");
        let bad = LearnedConfig {
            consensus_keep: 0,
            ..LearnedConfig::default()
        };
        assert!(bad.validate().is_err());
        let bad = LearnedConfig {
            consensus_memory: usize::MAX,
            ..LearnedConfig::default()
        };
        assert!(bad.validate().is_err());
        let bad = LearnedConfig {
            consensus_clearance_m: Some(f32::NAN),
            ..LearnedConfig::default()
        };
        assert!(bad.validate().is_err());
    }
}
