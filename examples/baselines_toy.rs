//! Every generator of the comparison (RoamFlow's MeanFlow, NoMaD's DDPM, FlowNav's flow
//! matching) on eight 2-D Gaussians at the same training budget: prints the sliced
//! Wasserstein-2 distance to held-out data of each at its own step count and at one step.
//!
//! ```sh
//! cargo run --release --example baselines_toy -- --out out/baselines_toy
//! cargo run --release --example baselines_toy -- --tiny --seed 3 --out out/baselines_toy_tiny
//! ```
//!
//! Writes `config.toml` and `report.json` into `--out`.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::device::DeviceSpec;
use roamflow::progress::{Bar, Progress};
use roamflow_baselines::toy::{GeneratorToyConfig, compare_generators};

#[derive(Parser, Debug)]
#[command(about = "MeanFlow, DDPM and flow matching on eight 2-D Gaussians at one budget")]
struct Args {
    /// Settings file (TOML or JSON of `GeneratorToyConfig`, as the `config.toml` a run
    /// writes; default: the full budget); the flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The test's budget (`GeneratorToyConfig::tiny()`).
    #[arg(long)]
    tiny: bool,
    /// Training steps of each generator.
    #[arg(long)]
    steps: Option<usize>,
    /// Seed of weights, data, noise and evaluation.
    #[arg(long)]
    seed: Option<u64>,
    /// Compute device (`flex`, `ndarray`, `cuda[:N]`, `wgpu`).
    #[arg(long, default_value = "flex")]
    device: String,
    /// Output directory.
    #[arg(long, default_value = "out/baselines_toy")]
    out: PathBuf,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let device = DeviceSpec::parse(&args.device)?.device(false)?;
    let mut config: GeneratorToyConfig = match (&args.config, args.tiny) {
        (Some(path), _) => roamflow::config_file::load(path)?,
        (None, true) => GeneratorToyConfig::tiny(),
        (None, false) => GeneratorToyConfig::default(),
    };
    if let Some(v) = args.steps {
        config.train_steps = v;
    }
    if let Some(seed) = args.seed {
        config.seed = seed;
        config.model.seed = seed;
        config.trainer.seed = seed;
    }
    std::fs::create_dir_all(&args.out)?;
    roamflow::config_file::save(&config, &args.out.join("config.toml"))?;

    let generators = GeneratorToyConfig::generators();
    let steps = config.train_steps as u64;
    let bar = Bar::new("steps");
    bar.start(generators.len() as u64 * steps, 0);
    // The distilled students' rounds come after their teachers: the bar shows each
    // generator's own training, and the message names whatever is training.
    let report = compare_generators(&config, &device, &mut |name, step, loss| {
        // A student's round has no bar of its own: it shows at its teacher's end.
        let done = generators
            .iter()
            .position(|(n, _)| *n == name)
            .map_or(bar.position(), |index| index as u64 * steps + step as u64);
        bar.advance(done, &format!("{name} loss {loss:.4}"));
    })?;
    bar.finish();

    println!(
        "eight Gaussians (radius {}, std {}); {} steps at batch {} per generator, seed {}",
        config.data.radius, config.data.std, config.train_steps, config.batch_size, config.seed
    );
    print!("{}", report.table());
    let json = serde_json::to_string_pretty(&report)?;
    roamflow::atomic::write_atomic(&args.out.join("report.json"), json.as_bytes())
        .map_err(|(path, e)| format!("{}: {e}", path.display()))?;
    println!("wrote {}", args.out.join("report.json").display());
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
