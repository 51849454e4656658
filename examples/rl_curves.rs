//! The reward curves of several Stage II runs in one picture (the paper's Fig. 3).
//!
//! ```sh
//! cargo run --release --example rl_curves -- \
//!     --run "from Stage I=out/runs/rl/rl.csv" --run "w/o IL=out/runs/rl-scratch/rl.csv" \
//!     --out docs/figures/stage2-rewards.png
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::stage2::{comparison_figure, read_curves};

#[derive(Parser, Debug)]
#[command(about = "Plot the rl.csv of Stage II runs side by side")]
struct Args {
    /// `name=path/to/rl.csv`, once per run.
    #[arg(long, required = true)]
    run: Vec<String>,
    /// Moving average over this many iterations.
    #[arg(long, default_value_t = 5)]
    window: usize,
    /// The PNG to write.
    #[arg(long, default_value = "out/rl-curves.png")]
    out: PathBuf,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let mut runs = Vec::new();
    for spec in &args.run {
        let (name, path) = spec
            .split_once('=')
            .ok_or_else(|| format!("--run `{spec}`: expected name=path/to/rl.csv"))?;
        runs.push((name.to_string(), read_curves(path.as_ref())?));
    }
    comparison_figure(&runs, args.window).save_png_and_svg(&args.out)?;
    println!("wrote {}", args.out.display());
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
