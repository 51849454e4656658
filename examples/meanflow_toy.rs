//! MeanFlow against flow matching on a 2-D toy distribution (eight Gaussians on a circle),
//! for the same training budget: prints the sliced Wasserstein-2 distance between generated
//! and held-out samples for MeanFlow with 1 and 2 steps and flow matching with 1 and 10
//! Euler steps, and writes a SVG scatter plot of each.
//!
//! ```sh
//! cargo run --release --example meanflow_toy -- --out out/meanflow_toy
//! cargo run --release --example meanflow_toy -- --steps 500 --jvp fd --out out/toy_fd
//! ```
//!
//! Writes `data.svg`, `meanflow_1step.svg`, `meanflow_2step.svg`,
//! `flow_matching_1step.svg`, `flow_matching_10step.svg`, `curves.csv` (training loss every
//! 50 steps) and `report.json` into `--out`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::device::DeviceSpec;
use roamflow::progress::{Bar, Progress};
use roamflow_meanflow::JvpMethod;
use roamflow_meanflow::toy::{ToyConfig, run_comparison, write_outputs};

#[derive(Parser, Debug)]
#[command(about = "MeanFlow vs flow matching on eight 2-D Gaussians: distances and scatter plots")]
struct Args {
    /// Settings file (TOML or JSON of `ToyConfig`, as the `config.toml` a run writes;
    /// default: `ToyConfig::small()`); the flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Training steps of each model.
    #[arg(long)]
    steps: Option<usize>,
    /// Batch size.
    #[arg(long)]
    batch: Option<usize>,
    /// Share of each MeanFlow batch with r != t.
    #[arg(long)]
    ratio: Option<f64>,
    /// How MeanFlow's du/dt is computed: `exact`, `fd` (central difference, eps 3e-3) or
    /// `alpha:A` (the alpha-Flow target with alpha = A).
    #[arg(long)]
    jvp: Option<String>,
    /// Seed of weights, data, noise and evaluation.
    #[arg(long)]
    seed: Option<u64>,
    /// Compute device (`flex`, `ndarray`, `cuda[:N]`, `wgpu`).
    #[arg(long, default_value = "flex")]
    device: String,
    /// Output directory.
    #[arg(long, default_value = "out/meanflow_toy")]
    out: PathBuf,
}

fn parse_jvp(s: &str) -> Result<JvpMethod, String> {
    match s {
        "exact" => Ok(JvpMethod::Exact),
        "fd" => Ok(JvpMethod::finite_difference()),
        _ => s
            .strip_prefix("alpha:")
            .and_then(|a| a.parse().ok())
            .map(|alpha| JvpMethod::AlphaFlow { alpha })
            .ok_or_else(|| format!("unknown --jvp `{s}`: use exact, fd or alpha:A")),
    }
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let device = DeviceSpec::parse(&args.device)?.device(false)?;
    let mut config: ToyConfig = match &args.config {
        Some(path) => roamflow::config_file::load(path)?,
        None => ToyConfig::small(),
    };
    if let Some(v) = args.steps {
        config.train_steps = v;
    }
    if let Some(v) = args.batch {
        config.batch_size = v;
    }
    if let Some(v) = args.ratio {
        config.meanflow.ratio_r_neq_t = v;
    }
    if let Some(v) = &args.jvp {
        config.meanflow.jvp = parse_jvp(v)?;
    }
    if let Some(seed) = args.seed {
        config.seed = seed;
        config.model.seed = seed;
        config.trainer.seed = seed;
    }
    std::fs::create_dir_all(&args.out)?;
    roamflow::config_file::save(&config, &args.out.join("config.toml"))?;

    let steps = config.train_steps as u64;
    let bar = Bar::new("steps");
    bar.start(2 * steps, 0);
    let report = run_comparison(&config, &device, &mut |name, step, diag| {
        let offset = if name == "MeanFlow" { 0 } else { steps };
        bar.advance(
            offset + step as u64,
            &format!("{name} loss {:.4}", diag.loss),
        );
    })?;
    bar.finish();

    println!(
        "eight Gaussians (radius {}, std {}); {} steps at batch {} per model; MeanFlow with {:.0}% r != t, du/dt {:?}",
        config.data.radius,
        config.data.std,
        config.train_steps,
        config.batch_size,
        100.0 * config.meanflow.ratio_r_neq_t,
        config.meanflow.jvp
    );
    println!(
        "distance: sliced Wasserstein-2 over {} random directions, {} generated vs {} held-out points",
        config.projections, config.eval_samples, config.eval_samples
    );
    print!("{}", report.table());
    println!(
        "training time: MeanFlow {:.1} s, flow matching {:.1} s",
        report.train_seconds.0, report.train_seconds.1
    );
    let written = write_outputs(&args.out, &config, &report)?;
    println!("wrote {} files to {}", written.len(), args.out.display());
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
