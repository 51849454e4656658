//! Closed-loop image-goal navigation: SR, SPL, CR and inference time.
//!
//! ```sh
//! cargo run --release --example navigate -- --family apartment --split test --graph route --episodes 20 --out out/navigate
//! cargo run --release --example navigate -- --config my-run.toml --episodes 5
//! ```
//!
//! Settings come from the defaults, then `--config FILE` (TOML, or JSON for `.json`: a
//! [`NavigateConfig`], as the `config.toml` every run writes), then the flags. Without a
//! checkpoint it uses the small Stage I policy shipped in `checkpoints/`. Writes
//! `config.toml`, `episodes.jsonl`, `summary.json` and top-down figures into `--out`; the
//! last line printed is the summary JSON of the first method.
//!
//! `--sampled RUN|fresh` is a diagnostic, not the deployment: the `roamflow` method then
//! executes what Stage II's rollouts execute (the stochastic transport with a run's noise
//! head, or a fresh one), so that a run's training curves can be checked on val scenes.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use roamflow::cli::choice;
use roamflow::config_file;
use roamflow::navigation::{
    CustomProposer, GoalPoseTruth, GraphKind, Method, NavigateConfig, Selection, StopConfig,
    StopRule, SuccessCriterion, evaluate_with, goal_estimate_bins, read_episodes, replay_stop_rule,
};
use roamflow::progress::{Bar, Progress};
use roamflow::stage2::{Execute, SampledFrom, sampled_proposer};
use roamflow_world::{SceneFamily, Split};

/// The policy shipped with the repository (see `checkpoints/README.md`).
const SHIPPED: &str = "checkpoints/roamflow-small-il.rfp";

#[derive(Parser, Debug)]
#[command(about = "Evaluate RoamFlow-rs in closed loop on a topological graph")]
struct Args {
    /// Settings file (TOML or JSON, the `config.toml` a run writes); flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Policy checkpoint (default: the shipped small Stage I policy).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Scene family.
    #[arg(long, value_parser = choice::<SceneFamily>(SceneFamily::NAMES))]
    family: Option<SceneFamily>,
    /// Seed split.
    #[arg(long, value_parser = choice::<Split>(Split::NAMES))]
    split: Option<Split>,
    /// The protocol: `route` (a chain recorded along each episode's route, NoMaD's
    /// deployment; the default) or `coverage` (one graph of the whole scene).
    #[arg(long, value_parser = choice::<GraphKind>(GraphKind::NAMES))]
    graph: Option<GraphKind>,
    /// Number of episodes (default 20).
    #[arg(long)]
    episodes: Option<usize>,
    /// Seed of the episodes, graphs, start offsets and sampling noise.
    #[arg(long)]
    seed: Option<u64>,
    /// Output folder.
    #[arg(long, default_value = "out/navigate")]
    out: PathBuf,
    /// Compute device: flex, ndarray, cuda[:N], wgpu.
    #[arg(long)]
    device: Option<String>,
    /// Candidate trajectories per decision.
    #[arg(long)]
    candidates: Option<usize>,
    /// For a policy that predicts waypoint headings (`train_il --heading`, not in the
    /// paper): a plan whose tracked waypoint lies within this many metres of where the
    /// plan was made turns the robot in place toward that waypoint's heading (0: never).
    #[arg(long)]
    turn_radius_m: Option<f32>,
    /// How a candidate is chosen (the paper's evaluator, or random: its ablation; or
    /// `oracle-progress`, a privileged diagnostic for `roamflow`, `roamflow-oracle` and `roamflow-shadow`:
    /// the clear candidate that ends nearest the goal by geodesic distance; or `goal-pose`,
    /// not in the paper: the evaluator's score less `agent.goal_pose_miss_weight` points per
    /// metre the candidate passes from the target the goal pose and distance heads estimate;
    /// or `oracle-goal-pose`, a privileged diagnostic: `goal-pose` with the true position of
    /// the image steered to; or `consensus`, the default since session 28, not in the paper:
    /// the medoid of the `--consensus-keep` best scored; `evaluator` is the paper's rule).
    #[arg(long, value_parser = choice::<Selection>(Selection::NAMES))]
    selection: Option<Selection>,
    /// With `--selection consensus`: how many of the best-scored candidates the medoid is
    /// taken among (default 4).
    #[arg(long)]
    consensus_keep: Option<usize>,
    /// With `--selection oracle-goal-pose` (a diagnostic): which part of the target's
    /// position is the truth, the rest the heads' estimate (default position: both).
    #[arg(long, value_parser = choice::<GoalPoseTruth>(GoalPoseTruth::NAMES))]
    oracle_goal_pose_truth: Option<GoalPoseTruth>,
    /// With `--selection consensus` (not in the paper): only candidates that keep this many
    /// metres from the obstacles the depth frame shows can be chosen (default 0.25; `off`:
    /// no such filter).
    #[arg(long, value_parser = clearance)]
    consensus_clearance_m: Option<Clearance>,
    /// With `--consensus-clearance-m`: the obstacles of this many earlier decisions' depth
    /// frames count too, moved by odometry (default 10).
    #[arg(long)]
    consensus_memory: Option<usize>,
    /// Comma-separated methods.
    #[arg(long, value_delimiter = ',', value_parser = choice::<Method>(Method::NAMES))]
    methods: Option<Vec<Method>>,
    /// Start from the Stop heuristics that were the defaults until 2026-12-16 (none is in
    /// the paper: the goal image tested at every decision, a turn before Stop, a look
    /// around at the goal's node); the flags below still apply on top.
    #[arg(long)]
    stop_heuristics: bool,
    /// When to test for Stop: `goal-node` (the paper's) or `every-decision` (not in the
    /// paper).
    #[arg(long, value_parser = choice::<StopRule>(StopRule::NAMES))]
    stop_rule: Option<StopRule>,
    /// Stop when the distance head puts the goal image within this many strides.
    #[arg(long)]
    stop_distance: Option<f32>,
    /// Stop only once this many decisions in a row put the goal within `--stop-distance`
    /// (not in the paper).
    #[arg(long)]
    stop_confirmations: Option<usize>,
    /// With `--stop-rule every-decision`: head for the goal image once the distance head
    /// puts it within this many strides (0: only at the goal's node; not in the paper).
    #[arg(long)]
    approach_distance: Option<f32>,
    /// Before Stop, turn once in place and face where the goal image matches best (not in
    /// the paper; on by default since 2026-12-24, when 400 val episodes showed it helps:
    /// `false` gives the paper's Stop rule alone).
    #[arg(long, action = clap::ArgAction::Set)]
    align_before_stop: Option<bool>,
    /// Look around in place when a decision puts the goal within this many strides (0:
    /// never; not in the paper).
    #[arg(long)]
    look_around_distance: Option<f32>,
    /// Look around once the navigator has reached the goal's node (not in the paper).
    #[arg(long, action = clap::ArgAction::Set)]
    look_around_at_goal_node: Option<bool>,
    /// Look around while localized within this many hops of the goal's node (`off`:
    /// never; not in the paper).
    #[arg(long)]
    look_around_within_hops: Option<String>,
    /// Top-down figures for this many episodes.
    #[arg(long)]
    figures: Option<usize>,
    /// Run the backbones through burn's ops instead of folded (for timing comparisons).
    #[arg(long)]
    unfolded: bool,
    /// Coverage graphs: coverage tours after the random tours (0: random tours only).
    #[arg(long)]
    coverage_tours: Option<usize>,
    /// Route graphs: the agent starts at most this far (metres) from the recorded start.
    #[arg(long)]
    start_offset_m: Option<f32>,
    /// Write the pose every this many steps into `episodes.jsonl` (`visited`), for
    /// `collect --starts` to relabel with the expert (0: off).
    #[arg(long)]
    visit_every: Option<usize>,
    /// Diagnostic, not the deployment: candidates from the sampled transport of Stage II's
    /// rollouts, with the noise head of this `train_rl` run folder (then `--checkpoint` must
    /// be its `policy.rfp`) or `fresh` (the head a new run starts with, on the checkpoint's
    /// generator). Results are labelled `..._sampled`; the setting is written to
    /// `sampled.json`.
    #[arg(long)]
    sampled: Option<String>,
    /// With `--sampled` (and, unless `--selection` is given, the paper's selection, whatever
    /// `--config` says): execute the one sampled chain (`sampled`, Algorithm 1) or the
    /// evaluator's choice of `--candidates` chains (`evaluator_choice`, and
    /// `evaluator_choice_joint`, which executes the same).
    #[arg(long, value_parser = choice::<Execute>(Execute::NAMES), default_value = "sampled")]
    sampled_execute: Execute,
    /// Instead of running episodes: replay Stop rules (1–5 strides, 1–4 decisions in a row)
    /// on the `goal_estimates` of this `episodes.jsonl`, from a run with Stop disabled
    /// (`--stop-distance=-1e9`; with `--stop-rule every-decision` for estimates at every
    /// decision), print what each would have done, and the estimates by where they were
    /// made.
    #[arg(long)]
    replay_stops: Option<PathBuf>,
}

/// `--consensus-clearance-m`: metres, or `off` (`None`).
#[derive(Clone, Copy, Debug)]
struct Clearance(Option<f32>);

fn clearance(text: &str) -> Result<Clearance, String> {
    match text {
        "off" => Ok(Clearance(None)),
        n => n
            .parse()
            .map(|m| Clearance(Some(m)))
            .map_err(|_| format!("expected metres or `off`, got `{n}`")),
    }
}

/// The defaults, then the file, then the flags.
fn settings(args: &Args) -> Result<NavigateConfig, Box<dyn std::error::Error>> {
    let mut c: NavigateConfig = match &args.config {
        Some(path) => config_file::load(path)?,
        None => NavigateConfig::default(),
    };
    if let Some(v) = &args.checkpoint {
        c.checkpoint = Some(v.clone());
    }
    if c.checkpoint.is_none() {
        c.checkpoint = Some(PathBuf::from(SHIPPED));
    }
    let b = &mut c.benchmark;
    macro_rules! set {
        ($flag:expr => $field:expr) => {
            if let Some(v) = $flag.clone() {
                $field = v;
            }
        };
    }
    set!(args.family => b.family);
    set!(args.split => b.split);
    set!(args.graph => b.graph);
    set!(args.episodes => b.episodes);
    set!(args.seed => b.seed);
    set!(args.figures => b.figures);
    set!(args.visit_every => b.visit_every);
    set!(args.coverage_tours => b.coverage.max_coverage_tours);
    set!(args.start_offset_m => b.route.start_offset_m);
    set!(args.device => c.device);
    set!(args.methods => c.methods);
    if let Some(seed) = args.seed {
        c.agent.seed = seed;
    }
    if args.unfolded {
        c.folded_backbones = false;
    }
    let a = &mut c.agent;
    set!(args.candidates => a.candidates);
    set!(args.turn_radius_m => a.turn_radius_m);
    set!(args.selection => a.selection);
    set!(args.consensus_keep => a.consensus_keep);
    set!(args.oracle_goal_pose_truth => a.oracle_goal_pose_truth);
    set!(args.consensus_memory => a.consensus_memory);
    if let Some(Clearance(m)) = args.consensus_clearance_m {
        a.consensus_clearance_m = m;
    }
    // What a `--sampled` proposer executes is its own choice (Stage II's rollouts use the
    // paper's selection), unless `--selection` asks for another: this overrides the
    // file's selection, and the run's `config.toml` says so.
    if args.sampled.is_some() && args.selection.is_none() {
        let paper = roamflow::navigation::LearnedConfig::paper_selection();
        a.selection = paper.selection;
        a.consensus_clearance_m = paper.consensus_clearance_m;
        a.consensus_memory = paper.consensus_memory;
    }
    if args.stop_heuristics {
        a.stop = StopConfig::heuristics();
    }
    let s = &mut a.stop;
    set!(args.stop_rule => s.rule);
    set!(args.stop_distance => s.stop_distance);
    set!(args.stop_confirmations => s.confirmations);
    set!(args.approach_distance => s.approach_distance);
    set!(args.align_before_stop => s.align_before_stop);
    set!(args.look_around_distance => s.look_around_distance);
    set!(args.look_around_at_goal_node => s.look_around_at_goal_node);
    if let Some(hops) = &args.look_around_within_hops {
        s.look_around_within_hops = match hops.as_str() {
            "off" => None,
            n => Some(n.parse().map_err(|_| {
                format!("--look-around-within-hops: expected a number or `off`, got `{n}`")
            })?),
        };
    }
    Ok(c)
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    if let Some(path) = &args.replay_stops {
        return replay_stops(path);
    }
    let config = settings(&args)?;
    let bar = Bar::new("episodes").log_every(10);
    bar.start((config.benchmark.episodes * config.methods.len()) as u64, 0);
    let proposer = match &args.sampled {
        Some(text) => {
            let from = SampledFrom::parse(text);
            let execute = args.sampled_execute;
            std::fs::create_dir_all(&args.out)?;
            let record = serde_json::json!({ "from": from.to_string(), "execute": execute });
            std::fs::write(
                args.out.join("sampled.json"),
                serde_json::to_string_pretty(&record)?,
            )?;
            Some(CustomProposer {
                label_suffix: match execute {
                    Execute::Sampled => "_sampled".into(),
                    // The same execution: the joint tuple differs only in training.
                    Execute::EvaluatorChoice | Execute::EvaluatorChoiceJoint => {
                        "_sampled_choice".into()
                    }
                },
                make: Box::new(move |policy| {
                    Ok(Box::new(sampled_proposer(&from, policy, execute)?) as _)
                }),
            })
        }
        None => None,
    };
    let mut successes = std::collections::BTreeMap::<String, usize>::new();
    let summaries = evaluate_with(&config, &args.out, proposer.as_ref(), |method, r| {
        let n = successes.entry(method.to_string()).or_default();
        *n += usize::from(r.success);
        bar.advance(bar.position() + 1, &format!("{method}: {n} successes"));
    })?;
    bar.finish();
    for s in &summaries {
        eprintln!("{}", serde_json::to_string(s)?);
    }
    println!("{}", serde_json::to_string(&summaries[0])?);
    Ok(())
}

fn main() -> ExitCode {
    roamflow::cli::init_logging();
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn replay_stops(path: &Path) -> Result<(), Box<dyn std::error::Error>> {
    let results = read_episodes(path)?;
    let criterion = SuccessCriterion::default();
    println!("stop_distance confirmations    sr  stops  stops_beyond_1m");
    let mut rows = Vec::new();
    for tenths in (10..=50).step_by(5) {
        for confirmations in 1..=4 {
            let r = replay_stop_rule(&results, tenths as f32 / 10.0, confirmations, &criterion)?;
            println!(
                "{:>13.1} {:>13} {:>5.1}% {:>6} {:>16}",
                r.stop_distance,
                r.confirmations,
                100.0 * r.sr(),
                r.stops,
                r.stops_beyond
            );
            rows.push(r);
        }
    }
    println!("{}", serde_json::to_string(&rows)?);
    let stop_distance = StopConfig::default().stop_distance;
    let (bins, stoppable) = goal_estimate_bins(&results, &criterion, stop_distance);
    println!(
        "{stoppable} of {} episodes have an estimate made within {} m and {} deg of the goal pose",
        results.len(),
        criterion.distance_m,
        criterion.heading_deg
    );
    println!("distance      facing  estimates  median    p10    p90  below {stop_distance}");
    for b in &bins {
        println!(
            "{:<12} {:>7} {:>10} {:>7.1} {:>6.1} {:>6.1} {:>7.0}%",
            b.distance,
            b.facing,
            b.count,
            b.median,
            b.p10,
            b.p90,
            100.0 * b.share_below
        );
    }
    Ok(())
}
