//! Offline metrics of a policy checkpoint on held-out demonstrations: the validation the
//! Stage I trainer runs at each epoch end, for any checkpoint.
//!
//! ```sh
//! cargo run --release --example evaluate_offline -- --checkpoint checkpoints/roamflow-small-il.rfp \
//!     --val out/data/val64b
//! ```
//!
//! Prints the metrics as JSON (see `roamflow::stage1::OfflineMetrics`), computed on the
//! held-out samples whose goals the expert's waypoints lead to.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow::RoamFlowPolicy;
use roamflow::dataset::Dataset;
use roamflow::device::DeviceSpec;
use roamflow::stage1::{Stage1Config, distance_fields, evaluate, validation_samples};

#[derive(Parser, Debug)]
#[command(about = "Offline metrics of a policy on held-out demonstrations")]
struct Args {
    /// Policy checkpoint.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Held-out dataset (written by the `collect` example).
    #[arg(long)]
    val: PathBuf,
    /// Held-out samples.
    #[arg(long, default_value_t = 256)]
    samples: usize,
    /// Candidates per sample.
    #[arg(long, default_value_t = 8)]
    candidates: usize,
    /// Seed of the samples' goals and of the sampling noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Compute device: flex, ndarray, cuda[:N], wgpu.
    #[arg(long, default_value = "flex")]
    device: String,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let device = DeviceSpec::parse(&args.device)?.device(false)?;
    let policy = RoamFlowPolicy::load(&args.checkpoint, &device)?;
    let config = Stage1Config {
        policy: policy.config.clone(),
        val_samples: args.samples,
        seed: args.seed,
        ..Stage1Config::default()
    };
    let val = Dataset::load_resized(&args.val, policy.config.image_size())?;
    let samples: Vec<_> = validation_samples(&val, &config)?
        .into_iter()
        .filter(|s| s.kind.imitated())
        .collect();
    let metrics = evaluate(
        &policy,
        &val,
        &distance_fields(&val)?,
        &samples,
        args.candidates,
        &config.target,
        config.robot_radius,
        32,
        &mut ChaCha8Rng::seed_from_u64(args.seed),
    )?;
    println!("{}", serde_json::to_string_pretty(&metrics)?);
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
