//! One round of distillation of a baseline's policy (NoMaD + distillation, FlowNav +
//! distillation; `roamflow::stage1::distill`): the student starts from the teacher's
//! weights and trains its generator on the teacher's frozen conditions.
//!
//! ```sh
//! cargo run --release --example distill_il -- --teacher out/runs/nomad-small/policy.rfp \
//!     --data out/data/train64x6 --steps 2000 --out out/runs/nomad-distilled-5
//! # the next round from that student: 5 -> 3 passes (then 2, then 1)
//! cargo run --release --example distill_il -- --teacher out/runs/nomad-distilled-5/policy.rfp \
//!     --data out/data/train64x6 --steps 2000 --out out/runs/nomad-distilled-3
//! ```
//!
//! Writes `config.toml` (the `DistillConfig`), `distill.csv` (the loss of every step) and
//! `policy.rfp` (the student) into `--out`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::RoamFlowPolicy;
use roamflow::config_file;
use roamflow::dataset::Dataset;
use roamflow::device::DeviceSpec;
use roamflow::progress::{Bar, Progress};
use roamflow::stage1::{DistillConfig, distill, student_method};

#[derive(Parser, Debug)]
#[command(about = "Distil a baseline's generator into a student with fewer network passes")]
struct Args {
    /// The teacher policy (a `nomad`, `nomad-distilled` or `flownav` checkpoint).
    #[arg(long)]
    teacher: PathBuf,
    /// Training dataset (written by the `collect` example).
    #[arg(long)]
    data: PathBuf,
    /// More training datasets, appended to `--data`.
    #[arg(long)]
    extra_data: Vec<PathBuf>,
    /// Settings file (TOML or JSON of `DistillConfig`); the flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Optimizer steps.
    #[arg(long)]
    steps: Option<usize>,
    /// Samples per step.
    #[arg(long)]
    batch_size: Option<usize>,
    /// Learning rate.
    #[arg(long)]
    lr: Option<f64>,
    /// Seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Compute device: flex, ndarray, cuda[:N], wgpu.
    #[arg(long, default_value = "flex")]
    device: String,
    /// Output folder.
    #[arg(long, default_value = "out/runs/distilled")]
    out: PathBuf,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let spec = DeviceSpec::parse(&args.device)?;
    let mut config: DistillConfig = match &args.config {
        Some(path) => config_file::load(path)?,
        None => DistillConfig::default(),
    };
    if let Some(v) = args.steps {
        config.steps = v;
    }
    if let Some(v) = args.batch_size {
        config.batch_size = v;
    }
    if let Some(v) = args.lr {
        config.learning_rate = v;
    }
    if let Some(v) = args.seed {
        config.seed = v;
    }
    let teacher = RoamFlowPolicy::load(&args.teacher, &spec.device(false)?)?;
    let student = student_method(&teacher.config.method)?;
    let size = teacher.config.image_size();
    let mut data = Dataset::load_resized(&args.data, size)?;
    for extra in &args.extra_data {
        data.append(Dataset::load_resized(extra, size)?)?;
    }
    println!(
        "teacher {} ({}), student {}; {} trajectories, {} frames",
        args.teacher.display(),
        teacher.config.method.method_name(),
        student.method_name(),
        data.trajectories.len(),
        data.frames()
    );
    std::fs::create_dir_all(&args.out)?;
    config_file::save(&config, &args.out.join("config.toml"))?;
    let bar = Bar::new("steps").log_every(100);
    bar.start(config.steps as u64, 0);
    let (policy, records) = distill(&teacher, &data, &config, &spec.device(true)?, |r| {
        bar.advance(r.step as u64, &format!("loss {:.4}", r.loss));
    })?;
    bar.finish();
    roamflow::table::write_csv(&args.out.join("distill.csv"), &records)?;
    let path = args.out.join("policy.rfp");
    policy.save(&path)?;
    let last = records.last().map_or(f64::NAN, |r| r.loss);
    println!(
        "{} steps, last loss {last:.4}; wrote {}",
        records.len(),
        path.display()
    );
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
