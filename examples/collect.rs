//! Collects an expert-demonstration dataset for imitation learning.
//!
//! ```sh
//! cargo run --release --example collect -- --family apartment --split train \
//!     --episodes 100 --image-size 96 --out out/dataset
//! ```
//!
//! With `--starts out/navigate/episodes.jsonl` (a `navigate --visit-every N` run on the
//! same family and split) the expert demonstrates from the states the policy visited
//! instead of drawing episodes (DAgger-style relabelling, not in the paper).
//!
//! The output folder must be new or empty. Prints the summary; any error is printed
//! with exit code 1.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::dataset::{CollectConfig, collect};
use roamflow::navigation::read_visited_starts;
use roamflow_world::{CameraConfig, SceneFamily, Split};

#[derive(Parser, Debug)]
#[command(about = "Collect RoamFlow-rs expert demonstrations (Hybrid A* + RGB-D frames)")]
struct Args {
    /// Scene family (`apartment` or `office`).
    #[arg(long, default_value = "apartment")]
    family: String,
    /// Seed split (`train`, `val` or `test`).
    #[arg(long, default_value = "train")]
    split: String,
    /// Total number of trajectories.
    #[arg(long, default_value_t = 100)]
    episodes: usize,
    /// Trajectories per scene.
    #[arg(long, default_value_t = 2)]
    episodes_per_scene: usize,
    /// Seeds the choice of scenes and episodes.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Width and height of the square camera in pixels.
    #[arg(long, default_value_t = 96)]
    image_size: usize,
    /// Worker threads (0: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Share of episodes that start next to a wall, facing it (recovery demonstrations;
    /// not in the paper).
    #[arg(long, default_value_t = 0.0)]
    recovery_starts: f32,
    /// Demonstrate from the visited states of a `navigate --visit-every` run (its
    /// `episodes.jsonl`) instead of drawing episodes.
    #[arg(long)]
    starts: Option<PathBuf>,
    /// Output folder (created; must be new or empty).
    #[arg(long, default_value = "out/dataset")]
    out: PathBuf,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let family = SceneFamily::parse(&args.family)?;
    let starts = match &args.starts {
        Some(path) => read_visited_starts(path, family)?,
        None => Vec::new(),
    };
    let config = CollectConfig {
        family,
        split: Split::parse(&args.split)?,
        episodes: args.episodes,
        episodes_per_scene: args.episodes_per_scene,
        seed: args.seed,
        camera: CameraConfig {
            width: args.image_size,
            height: args.image_size,
            ..CameraConfig::default()
        },
        threads: args.threads,
        recovery_starts: args.recovery_starts,
        starts,
        progress: true,
        ..CollectConfig::default()
    };
    let s = collect(&config, &args.out)?;
    println!("wrote {}", args.out.display());
    println!("trajectories: {}", s.trajectories);
    println!("frames:       {}", s.frames);
    println!("scenes:       {}", s.scenes);
    println!("rejected:     {}", s.rejected_episodes);
    println!("seconds:      {:.1}", s.seconds);
    println!("frames/s:     {:.0}", s.frames as f64 / s.seconds.max(1e-9));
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
