//! Closed-loop image-goal navigation on the test split: SR, SPL, CR and inference time.
//!
//! ```sh
//! cargo run --release --example navigate -- --family apartment --split test --episodes 20 --out out/navigate
//! ```
//!
//! Without `--checkpoint` it uses the small Stage I policy shipped in `checkpoints/`.
//! Writes `episodes.jsonl`, `summary.json` and top-down figures into `--out`; the last line
//! printed is the summary JSON of the first method.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use roamflow::RoamFlowPolicy;
use roamflow::device::DeviceSpec;
use roamflow::navigation::{
    Benchmark, GraphConfig, HarnessConfig, Method, Selection, StopRule, SuccessCriterion, Summary,
    read_episodes, replay_stop_rule,
};
use roamflow_world::{SceneFamily, Split};

/// The policy shipped with the repository (see `checkpoints/README.md`).
const SHIPPED: &str = "checkpoints/roamflow-small-il.rfp";

#[derive(Parser, Debug)]
#[command(about = "Evaluate RoamFlow-rs in closed loop on a topological graph")]
struct Args {
    /// Policy checkpoint (default: the shipped small Stage I policy).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Scene family (`apartment` or `office`).
    #[arg(long, default_value = "apartment")]
    family: String,
    /// Seed split (`train`, `val` or `test`).
    #[arg(long, default_value = "test")]
    split: String,
    /// Number of episodes.
    #[arg(long, default_value_t = 20)]
    episodes: usize,
    /// Seed of the episodes, graphs and sampling noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long, default_value = "out/navigate")]
    out: PathBuf,
    /// Compute device: flex, ndarray, cuda[:N], wgpu.
    #[arg(long, default_value = "flex")]
    device: String,
    /// Candidate trajectories per decision.
    #[arg(long, default_value_t = 8)]
    candidates: usize,
    /// `evaluator` (the paper's) or `random` (its ablation).
    #[arg(long, default_value = "evaluator")]
    selection: String,
    /// Localize by the true position (diagnostic: separates localization from control).
    #[arg(long)]
    oracle_localization: bool,
    /// Stop when the distance head puts the goal image within this many strides.
    #[arg(long, default_value_t = 3.0)]
    stop_distance: f32,
    /// Stop only once this many decisions in a row put the goal within `--stop-distance`.
    #[arg(long, default_value_t = 1)]
    stop_confirmations: usize,
    /// When to test for Stop: `goal-node` (once the navigator reached the goal's node) or
    /// `every-decision` (the goal image is also compared at every decision).
    #[arg(long, default_value = "every-decision")]
    stop_rule: String,
    /// With `--stop-rule every-decision`: head for the goal image itself once the distance
    /// head puts it within this many strides (0: only at the goal's node).
    #[arg(long, default_value_t = 5.0)]
    approach_distance: f32,
    /// Before Stop, turn once in place and face where the goal image matches best
    /// (`--align-before-stop false` stops as it is).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    align_before_stop: bool,
    /// Turn in place looking for the goal when a decision puts it within this many strides
    /// (but beyond `--stop-distance`); stop facing it if the best view is near enough
    /// (0: never).
    #[arg(long, default_value_t = 0.0)]
    look_around_distance: f32,
    /// Look around once the navigator has reached the goal's node, and stop
    /// facing the goal if it is near enough (`--look-around-at-goal-node false`: do not).
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set)]
    look_around_at_goal_node: bool,
    /// Also look around while the robot is localized within this many graph hops of the
    /// goal's node (0: at the goal's node; `off`: never).
    #[arg(long, default_value = "0")]
    look_around_within_hops: String,
    /// Comma-separated methods: `policy`, `expert`, `straight`.
    #[arg(long, default_value = "policy")]
    methods: String,
    /// Top-down figures for this many episodes.
    #[arg(long, default_value_t = 6)]
    figures: usize,
    /// Run the backbones through burn's ops instead of folded (for timing comparisons).
    #[arg(long)]
    unfolded: bool,
    /// Coverage tours of the graph after its random tours (0: random tours only).
    #[arg(long, default_value_t = 8)]
    coverage_tours: usize,
    /// Write the pose every this many steps into `episodes.jsonl` (`visited`), for
    /// `collect --starts` to relabel with the expert (0: off).
    #[arg(long, default_value_t = 0)]
    visit_every: usize,
    /// Instead of running episodes: replay Stop rules (2–5 strides, 1–4 decisions in a row)
    /// on the `goal_estimates` of this `episodes.jsonl`, from a run with Stop disabled
    /// (`--stop-distance=-1e9 --align-before-stop false --look-around-at-goal-node false
    /// --look-around-within-hops off`), and print what each would have done.
    #[arg(long)]
    replay_stops: Option<PathBuf>,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    if let Some(path) = &args.replay_stops {
        return replay_stops(path);
    }
    let device = DeviceSpec::parse(&args.device)?.device(false)?;
    let methods: Vec<&str> = args.methods.split(',').map(str::trim).collect();
    let policy = if methods.contains(&"policy") {
        let path = args
            .checkpoint
            .clone()
            .unwrap_or_else(|| PathBuf::from(SHIPPED));
        Some(RoamFlowPolicy::load(&path, &device)?)
    } else {
        None
    };
    let image_size = policy.as_ref().map_or(64, |p| p.config.image_size()[0]);
    let config = HarnessConfig {
        family: SceneFamily::parse(&args.family)?,
        split: Split::parse(&args.split)?,
        episodes: args.episodes,
        seed: args.seed,
        image_size,
        figures: args.figures,
        stop_distance: args.stop_distance,
        stop_confirmations: args.stop_confirmations,
        stop_rule: StopRule::parse(&args.stop_rule)?,
        approach_distance: args.approach_distance,
        align_before_stop: args.align_before_stop,
        look_around_distance: args.look_around_distance,
        look_around_at_goal_node: args.look_around_at_goal_node,
        look_around_within_hops: match args.look_around_within_hops.as_str() {
            "off" => None,
            n => Some(n.parse().map_err(|_| {
                format!("--look-around-within-hops: expected a number or `off`, got `{n}`")
            })?),
        },
        folded_backbones: !args.unfolded,
        visit_every: args.visit_every,
        graph: GraphConfig {
            max_coverage_tours: args.coverage_tours,
            ..GraphConfig::default()
        },
        ..HarnessConfig::default()
    };
    let bench = Benchmark::prepare(config)?;
    let nodes: usize = bench.scenes.iter().map(|s| s.graph.map.len()).sum();
    eprintln!(
        "{} episodes in {} scenes, graphs of {:.0} nodes on average",
        bench.episodes.len(),
        bench.scenes.len(),
        nodes as f64 / bench.scenes.len().max(1) as f64
    );
    std::fs::create_dir_all(&args.out)?;
    let mut jsonl = std::fs::File::create(args.out.join("episodes.jsonl"))?;
    let mut summaries = Vec::new();
    for name in &methods {
        let method = match *name {
            "policy" => Method::Policy {
                policy: policy.as_ref().expect("loaded above"),
                candidates: args.candidates,
                selection: Selection::parse(&args.selection)?,
                oracle_localization: args.oracle_localization,
            },
            "expert" => Method::Expert,
            "straight" => Method::Straight,
            other => {
                return Err(format!(
                    "unknown method `{other}`: expected policy, expert or straight"
                )
                .into());
            }
        };
        let bar = indicatif::ProgressBar::new(bench.episodes.len() as u64);
        let mut successes = 0;
        let mut write_error = None;
        // Each episode is written as it finishes, so a stopped run keeps what it did.
        let results = bench.run(&method, Some(&args.out.join("figures")), |r| {
            successes += usize::from(r.success);
            bar.set_message(format!("{}: {successes} successes", r.method));
            bar.inc(1);
            let line = serde_json::to_string(r).map_err(std::io::Error::other);
            if let Err(e) = line.and_then(|l| writeln!(jsonl, "{l}")) {
                write_error.get_or_insert(e);
            }
        })?;
        bar.finish_and_clear();
        if let Some(e) = write_error {
            return Err(e.into());
        }
        let summary = Summary::of(&method.name(), &results, bench.config.success.distance_m);
        eprintln!("{}", serde_json::to_string(&summary)?);
        summaries.push(summary);
    }
    std::fs::write(
        args.out.join("summary.json"),
        serde_json::to_string_pretty(&summaries)?,
    )?;
    println!("{}", serde_json::to_string(&summaries[0])?);
    Ok(())
}

fn main() -> ExitCode {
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
    for tenths in (20..=50).step_by(5) {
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
    Ok(())
}
