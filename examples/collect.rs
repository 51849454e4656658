//! Collects an expert-demonstration dataset for imitation learning.
//!
//! ```sh
//! cargo run --release --example collect -- --family apartment --split train \
//!     --episodes 100 --image-size 96 --out out/dataset
//! ```
//!
//! With `--starts out/navigate/episodes.jsonl` (a `navigate --visit-every N` run on the
//! same family and split) the expert demonstrates from the states the policy visited
//! instead of drawing episodes (DAgger-style relabelling, not in the paper); with
//! `--toward route` (a run on route graphs) it demonstrates toward the route nodes ahead
//! of each state instead of the episode's goal.
//!
//! With `--nearby-goals-from out/data/train64x6` the expert demonstrates from states of
//! that dataset to goals drawn nearby in several directions, so that one view has several
//! imitation targets that only its goal tells apart (not in the paper).
//!
//! Settings come from the defaults, then `--config FILE`, then the flags; the effective
//! settings are written to `config.toml` beside the data (and into `dataset.json`). The
//! output folder must be new or empty. Prints the summary; any error is printed with exit
//! code 1.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::cli::choice;
use roamflow::config_file;
use roamflow::dataset::{CollectConfig, Dataset, NearbyGoalConfig, collect, nearby_goal_starts};
use roamflow::navigation::{Relabel, RelabelGoal, read_visited_starts};
use roamflow::progress::Bar;
use roamflow_world::{SceneFamily, Split};

#[derive(Parser, Debug)]
#[command(about = "Collect RoamFlow-rs expert demonstrations (Hybrid A* + RGB-D frames)")]
struct Args {
    /// Settings file (TOML or JSON of `CollectConfig`, as the `config.toml` a run writes);
    /// the flags below override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Scene family (default apartment).
    #[arg(long, value_parser = choice::<SceneFamily>(SceneFamily::NAMES))]
    family: Option<SceneFamily>,
    /// Seed split (default train).
    #[arg(long, value_parser = choice::<Split>(Split::NAMES))]
    split: Option<Split>,
    /// Total number of trajectories (default 100).
    #[arg(long)]
    episodes: Option<usize>,
    /// Trajectories per scene (default 2).
    #[arg(long)]
    episodes_per_scene: Option<usize>,
    /// Seeds the choice of scenes and episodes (default 0).
    #[arg(long)]
    seed: Option<u64>,
    /// Width and height of the square camera in pixels (default 96).
    #[arg(long)]
    image_size: Option<usize>,
    /// Worker threads (0, the default: all cores).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Share of episodes that start next to a wall, facing it (recovery demonstrations;
    /// not in the paper).
    #[arg(long)]
    recovery_starts: Option<f32>,
    /// Demonstrate from the visited states of a `navigate --visit-every` run (its
    /// `episodes.jsonl`) instead of drawing episodes.
    #[arg(long)]
    starts: Option<PathBuf>,
    /// With `--starts`: demonstrate toward the episode's goal, or toward the route nodes
    /// ahead of each state (a run on route graphs; the subgoals the agent is handed there).
    #[arg(long, default_value = "episode", value_parser = choice::<RelabelGoal>(RelabelGoal::NAMES))]
    toward: RelabelGoal,
    /// With `--starts`: leave out states whose goal is farther than this, metres in a
    /// straight line (default: keep all).
    #[arg(long)]
    max_target_m: Option<f32>,
    /// Demonstrate from states of this collected dataset to goals drawn nearby in several
    /// directions (goal-dependent imitation targets; not in the paper), instead of drawing
    /// episodes. Family and split come from the dataset.
    #[arg(long)]
    nearby_goals_from: Option<PathBuf>,
    /// With `--nearby-goals-from`: a state every this many frames (default 40).
    #[arg(long)]
    frame_every: Option<usize>,
    /// With `--nearby-goals-from`: goals per state (default 3).
    #[arg(long)]
    goals_per_state: Option<usize>,
    /// With `--nearby-goals-from`: the nearest goal, in waypoint strides (default 2).
    #[arg(long)]
    nearby_min_strides: Option<f32>,
    /// With `--nearby-goals-from`: the farthest goal, in waypoint strides (default 10).
    #[arg(long)]
    nearby_max_strides: Option<f32>,
    /// With `--nearby-goals-from`: how far a goal's heading may turn from the direction
    /// toward it, degrees (default 30, as a route's subgoal faces; 180 draws any heading,
    /// as an episode's final goal has).
    #[arg(long)]
    nearby_heading_spread_deg: Option<f32>,
    /// Output folder (created; must be new or empty).
    #[arg(long, default_value = "out/dataset")]
    out: PathBuf,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let mut config: CollectConfig = match &args.config {
        Some(path) => config_file::load(path)?,
        None => CollectConfig::default(),
    };
    if let Some(v) = args.family {
        config.family = v;
    }
    if let Some(v) = args.split {
        config.split = v;
    }
    if let Some(v) = args.episodes {
        config.episodes = v;
    }
    if let Some(v) = args.episodes_per_scene {
        config.episodes_per_scene = v;
    }
    if let Some(v) = args.seed {
        config.seed = v;
    }
    if let Some(size) = args.image_size {
        config.camera.width = size;
        config.camera.height = size;
    }
    if let Some(v) = args.recovery_starts {
        config.recovery_starts = v;
    }
    if let Some(path) = &args.starts {
        let relabel = Relabel {
            toward: args.toward,
            max_target_m: args.max_target_m,
        };
        config.starts = read_visited_starts(path, config.family, relabel)?;
        eprintln!(
            "{} visited states toward the {}",
            config.starts.len(),
            args.toward.name()
        );
    }
    if let Some(path) = &args.nearby_goals_from {
        // Only the poses and scenes are needed: tiny frames keep the load light.
        let source = Dataset::load_resized(path, [8, 8])?;
        config.family = source.info.config.family;
        config.split = source.info.config.split;
        let mut nearby = NearbyGoalConfig {
            seed: config.seed,
            ..NearbyGoalConfig::default()
        };
        if let Some(v) = args.frame_every {
            nearby.frame_every = v;
        }
        if let Some(v) = args.goals_per_state {
            nearby.goals_per_state = v;
        }
        if let Some(v) = args.nearby_min_strides {
            nearby.min_strides = v;
        }
        if let Some(v) = args.nearby_max_strides {
            nearby.max_strides = v;
        }
        if let Some(v) = args.nearby_heading_spread_deg {
            nearby.heading_spread_deg = v;
        }
        config.starts = nearby_goal_starts(&source, &nearby)?;
        eprintln!(
            "{} nearby goals from {} trajectories",
            config.starts.len(),
            source.trajectories.len()
        );
    }
    config.threads = args.threads;
    let s = collect(&config, &args.out, &Bar::new("trajectories").log_every(100))?;
    // Written last: the folder must be empty when the collection starts.
    config_file::save(&config, &args.out.join("config.toml"))?;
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
    roamflow::cli::init_logging();
    match run(Args::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
