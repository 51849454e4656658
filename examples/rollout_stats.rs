//! What makes up the Stage II return: reads the rollouts `train_rl --dump-rollouts DIR`
//! wrote and prints, per family, each reward term's share of the variance of the
//! discounted return from a decision, and how much the previous decision's contact says
//! of the collisions to come.
//!
//! ```sh
//! cargo run --release --example train_rl -- --iterations 24 --out out/runs/rl-dump \
//!     --dump-rollouts out/runs/rl-dump/rollouts
//! cargo run --release --example rollout_stats -- --dump out/runs/rl-dump/rollouts
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::stage2::{read_rollout_dumps, return_breakdown};
use roamflow_world::SceneFamily;

#[derive(Parser, Debug)]
#[command(about = "Break the Stage II return down by reward term (from train_rl --dump-rollouts)")]
struct Args {
    /// The folder `train_rl --dump-rollouts` wrote.
    #[arg(long)]
    dump: PathBuf,
    /// Discount per decision (GAE's γ).
    #[arg(long, default_value_t = 0.99)]
    gamma: f64,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let rollouts = read_rollout_dumps(&args.dump)?;
    for family in [SceneFamily::Apartment, SceneFamily::Office] {
        let picked: Vec<_> = rollouts.iter().filter(|r| r.family == family).collect();
        let Some(b) = return_breakdown(&picked, args.gamma)? else {
            continue;
        };
        println!(
            "\n{}: {} rollouts, {} decisions (raw rewards, γ = {})\n",
            family.name(),
            picked.len(),
            b.decisions,
            args.gamma
        );
        println!("| term | mean return | sd | share of the variance |");
        println!("| --- | --- | --- | --- |");
        for t in &b.terms {
            println!(
                "| {} | {:+.3} | {:.3} | {:+.2} |",
                t.term, t.mean, t.sd, t.share
            );
        }
        let shown = |x: Option<f64>| x.map_or("none".to_string(), |x| format!("{x:+.2}"));
        let (after, otherwise) = b.collision_return_after_contact;
        println!(
            "\n{:.0}% of decisions follow one with a step in contact; their collision return \
             {}, the others' {}",
            100.0 * b.after_contact,
            shown(after),
            shown(otherwise)
        );
    }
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
