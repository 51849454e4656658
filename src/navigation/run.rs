//! The `navigate` job as a library call: one configuration (a file, with flags on top),
//! a benchmark, the methods, and the output folder.
//!
//! [`evaluate`] writes into its folder the effective configuration (`config.toml`, which
//! [`crate::config_file::load`] reads back to the same run), the machine it ran on
//! (`machine.json`, [`crate::machine`]), one `episodes.jsonl` line per
//! episode as it finishes, `summary.json` and the top-down figures.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::agent::learned::TruthForSelection;
use super::agent::{
    ExpertAgent, LearnedAgent, LearnedConfig, PrivilegedAgent, Propose, Selection, ShadowAgent,
    StraightAgent,
};
use super::benchmark::{Benchmark, BenchmarkConfig};
use super::episode::Summary;
use crate::device::DeviceSpec;
use crate::error::{Error, Result};
use crate::policy::{RoamFlowPolicy, policy_stage};

/// Candidates NavDP samples per decision (its `sample_num`).
pub const NAVDP_CANDIDATES: usize = 16;

/// Trajectories NaviBridger samples per decision: one, executed as it is (the paper's
/// Table I gives it no selection).
pub const NAVIBRIDGER_CANDIDATES: usize = 1;

/// An agent `navigate` can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The learned RoamFlow agent (the paper's).
    Roamflow,
    /// The same with localization by the true position (privileged diagnostic).
    RoamflowOracle,
    /// The expert drives while the learned agent with oracle localization only proposes;
    /// its plans are scored against the expert's path (privileged diagnostic, not in the
    /// paper: [`ShadowAgent`]).
    RoamflowShadow,
    /// The Hybrid A* expert (privileged reference).
    Expert,
    /// Localizes by position, drives straight at the subgoal node (privileged reference).
    Straight,
    /// The learned agent with NoMaD's generator (a DDPM checkpoint), choosing among its
    /// candidates at random as NoMaD does.
    Nomad,
    /// The learned agent with FlowNav's generator (a flow-matching checkpoint), choosing at
    /// random as FlowNav does.
    Flownav,
    /// NoMaD's generator after progressive distillation, choosing at random.
    NomadDistilled,
    /// FlowNav's generator after one-step distillation, choosing at random.
    FlownavDistilled,
    /// NaviDiffusor: NoMaD's generator steered by an obstacle cost from the current depth
    /// image, choosing the candidate of lowest cost (a NaviDiffusor checkpoint).
    Navidiffusor,
    /// NavDP: NoMaD's generator, 16 candidates scored by NavDP's goal-blind critic, the
    /// best one chosen (a NavDP checkpoint).
    Navdp,
    /// NaviBridger: a diffusion bridge from a straight line ahead, one trajectory per
    /// decision, executed as it is (a NaviBridger checkpoint).
    Navibridger,
}

impl Method {
    /// The names [`FromStr`](std::str::FromStr) takes (`policy` is also taken, for
    /// `roamflow`).
    pub const NAMES: &'static [&'static str] = &[
        "roamflow",
        "roamflow-oracle",
        "roamflow-shadow",
        "expert",
        "straight",
        "nomad",
        "flownav",
        "nomad-distilled",
        "flownav-distilled",
        "navidiffusor",
        "navdp",
        "navibridger",
        "policy",
    ];

    /// The name on the command line and in config files.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Roamflow => "roamflow",
            Self::RoamflowOracle => "roamflow-oracle",
            Self::RoamflowShadow => "roamflow-shadow",
            Self::Expert => "expert",
            Self::Straight => "straight",
            Self::Nomad => "nomad",
            Self::Flownav => "flownav",
            Self::NomadDistilled => "nomad-distilled",
            Self::FlownavDistilled => "flownav-distilled",
            Self::Navidiffusor => "navidiffusor",
            Self::Navdp => "navdp",
            Self::Navibridger => "navibridger",
        }
    }

    /// Whether it runs the policy.
    pub fn needs_policy(&self) -> bool {
        self.policy_method().is_some()
    }

    /// The method the policy checkpoint must hold (its
    /// [`GeneratorMethod::method_name`](crate::policy::GeneratorMethod::method_name);
    /// `None` for the privileged references, which run no policy).
    pub fn policy_method(&self) -> Option<&'static str> {
        match self {
            Self::Roamflow | Self::RoamflowOracle | Self::RoamflowShadow => Some("roamflow"),
            Self::Expert | Self::Straight => None,
            other => Some(other.name()),
        }
    }
}

impl std::str::FromStr for Method {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "roamflow" | "policy" => Ok(Self::Roamflow),
            "roamflow-oracle" => Ok(Self::RoamflowOracle),
            "roamflow-shadow" => Ok(Self::RoamflowShadow),
            "expert" => Ok(Self::Expert),
            "straight" => Ok(Self::Straight),
            "nomad" => Ok(Self::Nomad),
            "flownav" => Ok(Self::Flownav),
            "nomad-distilled" => Ok(Self::NomadDistilled),
            "flownav-distilled" => Ok(Self::FlownavDistilled),
            "navidiffusor" => Ok(Self::Navidiffusor),
            "navdp" => Ok(Self::Navdp),
            "navibridger" => Ok(Self::Navibridger),
            other => Err(Error::config(
                "methods",
                format!(
                    "unknown method `{other}`: expected one of {}",
                    Self::NAMES.join(", ")
                ),
            )),
        }
    }
}

/// Everything a `navigate` run depends on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NavigateConfig {
    /// Policy checkpoint (`None`: the caller's default, e.g. the shipped one).
    pub checkpoint: Option<PathBuf>,
    /// Compute device: flex, ndarray, `cuda[:N]`, wgpu.
    pub device: String,
    /// Run the policy's backbones folded ([`RoamFlowPolicy::for_inference`]). Default true;
    /// false runs burn's ops (for timing comparisons).
    pub folded_backbones: bool,
    /// The agents, in order.
    pub methods: Vec<Method>,
    /// The episodes and the protocol.
    pub benchmark: BenchmarkConfig,
    /// The learned agent (its navigator and controller serve the straight agent too).
    pub agent: LearnedConfig,
}

impl Default for NavigateConfig {
    fn default() -> Self {
        Self {
            checkpoint: None,
            device: "flex".into(),
            folded_backbones: true,
            methods: vec![Method::Roamflow],
            benchmark: BenchmarkConfig {
                episodes: 20,
                ..BenchmarkConfig::default()
            },
            agent: LearnedConfig::default(),
        }
    }
}

/// Runs `config` and writes its outputs into `out` (created); `progress` is called after
/// each episode with the method's name and the episode's result. Returns one summary per
/// method. The policy's image size overrides the benchmark's, and the configuration written
/// says so.
pub fn evaluate(
    config: &NavigateConfig,
    out: &Path,
    progress: impl FnMut(&str, &super::EpisodeResult),
) -> Result<Vec<Summary>> {
    evaluate_with(config, out, None, progress)
}

/// Where the `roamflow` method's candidates come from when they are not the policy's own
/// deterministic samples ([`evaluate_with`]).
pub struct CustomProposer<'a> {
    /// Added to the method's label in the results (`roamflow_rl` becomes
    /// `roamflow_rl_sampled`, say), so that they are not taken for deployment's.
    pub label_suffix: String,
    /// Builds the proposer from the loaded policy (its weights, device and configuration).
    #[allow(clippy::type_complexity)]
    pub make: Box<dyn Fn(&RoamFlowPolicy) -> Result<Box<dyn Propose>> + 'a>,
}

/// [`evaluate`], with the `roamflow` method's candidates from `proposer` when given (the
/// sampled transport of Stage II's rollouts, for example: `crate::stage2::sampled`). Only
/// `roamflow` may run beside a proposer.
pub fn evaluate_with(
    config: &NavigateConfig,
    out: &Path,
    proposer: Option<&CustomProposer<'_>>,
    mut progress: impl FnMut(&str, &super::EpisodeResult),
) -> Result<Vec<Summary>> {
    if proposer.is_some() && config.methods.iter().any(|m| *m != Method::Roamflow) {
        return Err(Error::config(
            "methods",
            "a custom proposer drives the `roamflow` method only: run the others separately",
        ));
    }
    if config.methods.is_empty() {
        return Err(Error::config("methods", "name at least one"));
    }
    let mut config = config.clone();
    let policy = if config.methods.iter().any(Method::needs_policy) {
        let path = config
            .checkpoint
            .clone()
            .ok_or_else(|| Error::config("checkpoint", "the methods need a policy checkpoint"))?;
        let device = DeviceSpec::parse(&config.device)?.device(false)?;
        let policy = RoamFlowPolicy::load(&path, &device)?;
        config.benchmark.image_size = policy.config.image_size()[0];
        Some((policy, policy_stage(&path)?))
    } else {
        None
    };
    // Every learned method runs the one checkpoint: it must hold that method's generator.
    if let Some((p, _)) = &policy {
        let held = p.config.method.method_name();
        for method in config.methods.iter().filter(|m| m.needs_policy()) {
            let wanted = method.policy_method().expect("a learned method");
            if held != wanted {
                return Err(Error::config(
                    "methods",
                    format!(
                        "method {} needs a {wanted} checkpoint, but {} holds a {} generator \
                         ({held}): name that method instead",
                        method.name(),
                        path_of(&config),
                        p.config.method.kind(),
                    ),
                ));
            }
        }
    }
    // The privileged selection reads the truth, which only these methods hand on.
    let privileged_selection = matches!(
        config.agent.selection,
        Selection::OracleProgress | Selection::OracleGoalPose
    );
    if privileged_selection
        && let Some(other) = config.methods.iter().find(|m| {
            !matches!(
                m,
                Method::Roamflow | Method::RoamflowOracle | Method::RoamflowShadow
            )
        })
    {
        return Err(Error::config(
            "selection",
            format!(
                "{} selection needs the truth, which method {} does not get: \
                 run it with roamflow, roamflow-oracle or roamflow-shadow",
                config.agent.selection.name(),
                other.name()
            ),
        ));
    }
    // The method and the stage name the results (`roamflow_il`, `roamflow_rl`, `nomad_il`;
    // the agent adds its selection where it is not the paper's evaluator:
    // `_consensus_selection` by default, `_random_selection` for the random ablation).
    let learned_label = match &policy {
        Some((p, stage)) => format!(
            "{}_{}",
            p.config.method.method_name(),
            if *stage == 2 { "rl" } else { "il" }
        ),
        None => "roamflow_il".to_string(),
    };
    let policy = policy.map(|(p, _)| p);
    let inference = match &policy {
        Some(p) if config.folded_backbones => Some(p.for_inference()?),
        Some(p) => Some(p.unfolded()),
        None => None,
    };
    let bench = Benchmark::new(config.benchmark.clone())?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    crate::config_file::save(&config, &out.join("config.toml"))?;
    // Closed-loop results repeat on one machine only; `compare` checks this file.
    crate::machine::MachineInfo::current().write(out)?;
    let mut agents: Vec<Box<dyn PrivilegedAgent + '_>> = Vec::new();
    for method in &config.methods {
        agents.push(match method {
            Method::Roamflow => {
                let agent = LearnedAgent::new(
                    inference.as_ref().expect("loaded above"),
                    config.agent.clone(),
                )?;
                let agent = match proposer {
                    Some(p) => agent
                        .with_proposer((p.make)(policy.as_ref().expect("loaded above"))?)
                        .with_label(format!("{learned_label}{}", p.label_suffix)),
                    None => agent.with_label(learned_label.clone()),
                };
                if privileged_selection {
                    Box::new(TruthForSelection(agent))
                } else {
                    Box::new(agent)
                }
            }
            Method::RoamflowOracle => Box::new(
                LearnedAgent::oracle(
                    inference.as_ref().expect("loaded above"),
                    config.agent.clone(),
                )?
                .with_label(learned_label.clone()),
            ),
            Method::RoamflowShadow => Box::new(ShadowAgent::new(
                ExpertAgent::new(config.benchmark.route.expert.clone()),
                LearnedAgent::oracle(
                    inference.as_ref().expect("loaded above"),
                    config.agent.clone(),
                )?
                .with_label(learned_label.clone()),
            )),
            Method::Nomad | Method::Flownav | Method::NomadDistilled | Method::FlownavDistilled => {
                Box::new(
                    LearnedAgent::new(
                        inference.as_ref().expect("loaded above"),
                        LearnedConfig {
                            selection: Selection::Random,
                            ..config.agent.clone()
                        },
                    )?
                    .with_label(learned_label.clone()),
                )
            }
            // The policy's own choice is NaviDiffusor's (the lowest guidance cost).
            Method::Navidiffusor => Box::new(
                LearnedAgent::new(
                    inference.as_ref().expect("loaded above"),
                    LearnedConfig {
                        selection: Selection::Evaluator,
                        ..config.agent.clone()
                    },
                )?
                .with_label(learned_label.clone()),
            ),
            // NavDP samples 16 candidates (its `sample_num`) and executes the critic's best.
            Method::Navdp => Box::new(
                LearnedAgent::new(
                    inference.as_ref().expect("loaded above"),
                    LearnedConfig {
                        selection: Selection::Evaluator,
                        candidates: NAVDP_CANDIDATES,
                        ..config.agent.clone()
                    },
                )?
                .with_label(learned_label.clone()),
            ),
            // One candidate: there is nothing to select (the evaluator's pick of one is it).
            Method::Navibridger => Box::new(
                LearnedAgent::new(
                    inference.as_ref().expect("loaded above"),
                    LearnedConfig {
                        selection: Selection::Evaluator,
                        candidates: NAVIBRIDGER_CANDIDATES,
                        ..config.agent.clone()
                    },
                )?
                .with_label(learned_label.clone()),
            ),
            Method::Expert => Box::new(ExpertAgent::new(config.benchmark.route.expert.clone())),
            Method::Straight => Box::new(StraightAgent::new(
                config.agent.navigator,
                config.agent.tracker,
                config.agent.localize_every,
            )?),
        });
    }
    let labels: Vec<String> = agents.iter().map(|a| a.label()).collect();
    let jsonl_path = out.join("episodes.jsonl");
    let mut jsonl = std::fs::File::create(&jsonl_path).map_err(|e| Error::io(&jsonl_path, e))?;
    let mut write_error = None;
    let mut refs: Vec<&mut dyn PrivilegedAgent> =
        agents.iter_mut().map(|a| &mut **a as _).collect();
    // Each episode is written as it finishes, so a stopped run keeps what it did.
    let results = bench.run(&mut refs, Some(&out.join("figures")), |a, r| {
        progress(&labels[a], r);
        let line = serde_json::to_string(r).map_err(std::io::Error::other);
        if let Err(e) = line.and_then(|l| writeln!(jsonl, "{l}")) {
            write_error.get_or_insert(e);
        }
    })?;
    if let Some(e) = write_error {
        return Err(Error::io(&jsonl_path, e));
    }
    let summaries: Vec<Summary> = labels
        .iter()
        .zip(&results)
        .map(|(label, r)| Summary::of(label, r, bench.config.success.distance_m))
        .collect();
    let summary_path = out.join("summary.json");
    let text = serde_json::to_string_pretty(&summaries)
        .map_err(|e| Error::config("summary", e.to_string()))?;
    crate::atomic::write_atomic(&summary_path, text.as_bytes())
        .map_err(|(p, e)| Error::io(&p, e))?;
    Ok(summaries)
}

/// The checkpoint a run loads, for messages.
fn path_of(config: &NavigateConfig) -> String {
    config
        .checkpoint
        .as_ref()
        .map_or_else(|| "the checkpoint".into(), |p| p.display().to_string())
}
