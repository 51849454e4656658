//! Offline metrics of a policy checkpoint on held-out demonstrations: the validation the
//! Stage I trainer runs at each epoch end, for any checkpoint.
//!
//! ```sh
//! cargo run --release --example evaluate_offline -- --checkpoint checkpoints/roamflow-small-il.rfp \
//!     --val out/data/val64b
//! ```
//!
//! Prints the metrics as JSON: `trajectories` (see `roamflow::stage1::OfflineMetrics`),
//! computed on the held-out samples whose goals the expert's waypoints lead to, and
//! `route_localization` (`roamflow::stage1::route_localization`: the distance head
//! localizing the robot on route graphs laid along the held-out trajectories); with
//! `--out DIR` also
//! writes them, and the settings (`config.toml`, which `--config` reads back), there. The
//! goal-use figures are `random_ade_m` against `shuffled_goal_ade_m` (all samples) and
//! `near_goal_ade_m` against `near_shuffled_goal_ade_m` (goals within the action horizon),
//! and, on held-out data with branch points (`collect --nearby-goals-from`: one view,
//! several goals), `branch_goal_use` (`roamflow::stage1::BranchGoalUse`: the plans toward
//! each goal against the same plans toward a sibling's).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow::RoamFlowPolicy;
use roamflow::config_file;
use roamflow::dataset::Dataset;
use roamflow::device::DeviceSpec;
use roamflow::stage1::{
    LocalizationConfig, SampleConfig, Stage1Config, branch_goal_use, distance_fields, evaluate,
    route_localization, scene_worlds, validation_samples,
};
use serde::{Deserialize, Serialize};

/// What an offline evaluation depends on (the `config.toml` a run with `--out` writes).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
struct OfflineConfig {
    /// Policy checkpoint.
    checkpoint: PathBuf,
    /// Held-out dataset (written by the `collect` example).
    val: PathBuf,
    /// Held-out samples.
    samples: usize,
    /// Candidates per sample.
    candidates: usize,
    /// Seed of the samples' goals and of the sampling noise.
    seed: u64,
    /// Compute device: flex, ndarray, cuda[:N], wgpu.
    device: String,
    /// How the held-out goals are drawn (default `SampleConfig::offline_benchmark`, fixed
    /// apart from the training defaults).
    goals: SampleConfig,
    /// The route graphs of the offline localization (`route_localization` in the output).
    localization: LocalizationConfig,
}

impl Default for OfflineConfig {
    fn default() -> Self {
        Self {
            checkpoint: PathBuf::from("checkpoints/roamflow-small-il.rfp"),
            val: PathBuf::from("out/data/val64b"),
            samples: 256,
            candidates: 8,
            seed: 0,
            device: "flex".into(),
            goals: SampleConfig::offline_benchmark(),
            localization: LocalizationConfig::default(),
        }
    }
}

#[derive(Parser, Debug)]
#[command(about = "Offline metrics of a policy on held-out demonstrations")]
struct Args {
    /// Settings file (TOML or JSON); the flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Policy checkpoint (default: the shipped one).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Held-out dataset (default `out/data/val64b`).
    #[arg(long)]
    val: Option<PathBuf>,
    /// Held-out samples (default 256).
    #[arg(long)]
    samples: Option<usize>,
    /// Candidates per sample (default 8).
    #[arg(long)]
    candidates: Option<usize>,
    /// Seed of the samples' goals and of the sampling noise (default 0).
    #[arg(long)]
    seed: Option<u64>,
    /// Compute device: flex, ndarray, cuda[:N], wgpu.
    #[arg(long)]
    device: Option<String>,
    /// Also write `config.toml` and `metrics.json` into this folder.
    #[arg(long)]
    out: Option<PathBuf>,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let mut c: OfflineConfig = match &args.config {
        Some(path) => config_file::load(path)?,
        None => OfflineConfig::default(),
    };
    if let Some(v) = args.checkpoint {
        c.checkpoint = v;
    }
    if let Some(v) = args.val {
        c.val = v;
    }
    if let Some(v) = args.samples {
        c.samples = v;
    }
    if let Some(v) = args.candidates {
        c.candidates = v;
    }
    if let Some(v) = args.seed {
        c.seed = v;
    }
    if let Some(v) = args.device {
        c.device = v;
    }
    c.goals.validate()?;
    let device = DeviceSpec::parse(&c.device)?.device(false)?;
    let policy = RoamFlowPolicy::load(&c.checkpoint, &device)?;
    let config = Stage1Config {
        policy: policy.config.clone(),
        val_samples: c.samples,
        seed: c.seed,
        samples: c.goals.clone(),
        ..Stage1Config::default()
    };
    let val = Dataset::load_resized(&c.val, policy.config.image_size())?;
    let samples: Vec<_> = validation_samples(&val, &config)?
        .into_iter()
        .filter(|s| s.kind.imitated())
        .collect();
    let metrics = evaluate(
        &policy,
        &val,
        &distance_fields(&val)?,
        &samples,
        c.candidates,
        &config.target,
        config.robot_radius,
        32,
        &mut ChaCha8Rng::seed_from_u64(c.seed),
    )?;
    let localization = route_localization(
        &policy,
        &val,
        scene_worlds(&val)?.as_slice(),
        &c.localization,
    )?;
    // Only where the held-out data has branch points (`collect --nearby-goals-from`).
    let branches = branch_goal_use(&policy, &val, c.candidates, c.seed)?;
    let text = serde_json::to_string_pretty(&serde_json::json!({
        "trajectories": metrics,
        "route_localization": localization,
        "branch_goal_use": branches,
    }))?;
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out)?;
        config_file::save(&c, &out.join("config.toml"))?;
        std::fs::write(out.join("metrics.json"), &text)?;
    }
    println!("{text}");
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
