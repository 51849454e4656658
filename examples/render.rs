//! Renders a scene: a top-down map with an expert path between a sampled start and goal,
//! and the RGB and depth frames the robot sees from the start pose.
//!
//! ```sh
//! cargo run --release --example render -- --family apartment --seed 7 --out out/render
//! cargo run --release --example render -- --scene my-scene.json --out out/render
//! ```
//!
//! Writes `topdown.png`, `rgb.png` and `depth.png` into `--out`. A scene file that does not
//! parse is reported as an error with exit code 1.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow_world::SceneFamily;
use roamflow_world::preview::{PreviewRequest, SceneSource, render_preview};

#[derive(Parser, Debug)]
#[command(
    about = "Render a RoamFlow-rs scene: top-down map with an expert path, RGB and depth from the start pose"
)]
struct Args {
    /// Scene family to generate.
    #[arg(long, default_value = "apartment", value_parser = roamflow::cli::choice::<SceneFamily>(SceneFamily::NAMES))]
    family: SceneFamily,
    /// Generator seed; also seeds the episode sampler.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Load this scene JSON file instead of generating one.
    #[arg(long)]
    scene: Option<PathBuf>,
    /// Output folder (created if missing).
    #[arg(long, default_value = "out/render")]
    out: PathBuf,
}

fn main() -> ExitCode {
    roamflow::cli::init_logging();
    let args = Args::parse();
    let source = match args.scene {
        Some(path) => SceneSource::File(path),
        None => SceneSource::Generated {
            family: args.family,
            seed: args.seed,
        },
    };
    match render_preview(&PreviewRequest {
        source,
        episode_seed: args.seed,
        out: args.out,
    }) {
        Ok(summary) => {
            println!("{summary}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
