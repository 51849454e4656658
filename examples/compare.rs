//! Two `navigate` runs on the same episodes, compared pair by pair: success, collision and
//! reaching the goal's surroundings, each with the difference and its 95% interval.
//!
//! ```sh
//! cargo run --release --example navigate -- --split val --episodes 100 --out out/val-il
//! cargo run --release --example navigate -- --split val --episodes 100 \
//!     --checkpoint out/runs/rl/policy.rfp --out out/val-rl
//! cargo run --release --example compare -- --a out/val-il --b out/val-rl
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::navigation::{
    DEPARTURE_M, EpisodeResult, RouteDepartures, paired_difference, read_episodes,
};

#[derive(Parser, Debug)]
#[command(about = "Compare two navigate runs on identical episodes")]
struct Args {
    /// The first run's folder (its `episodes.jsonl`).
    #[arg(long)]
    a: PathBuf,
    /// The second run's folder.
    #[arg(long)]
    b: PathBuf,
    /// Only this method's episodes of each run (default: the first method in each file).
    #[arg(long)]
    method: Option<String>,
    /// "Reached" means passing within this many metres of the goal.
    #[arg(long, default_value_t = 1.0)]
    reach_m: f32,
}

fn episodes(
    dir: &std::path::Path,
    method: Option<&str>,
) -> Result<Vec<EpisodeResult>, Box<dyn std::error::Error>> {
    let all = read_episodes(&dir.join("episodes.jsonl"))?;
    let first = all.first().map(|r| r.method.clone()).unwrap_or_default();
    let wanted = method.map_or(first, str::to_string);
    let chosen: Vec<EpisodeResult> = all.into_iter().filter(|r| r.method == wanted).collect();
    if chosen.is_empty() {
        return Err(format!("{}: no episode of method `{wanted}`", dir.display()).into());
    }
    Ok(chosen)
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let a = episodes(&args.a, args.method.as_deref())?;
    let b = episodes(&args.b, args.method.as_deref())?;
    println!(
        "a = {} ({}), b = {} ({})",
        args.a.display(),
        a[0].method,
        args.b.display(),
        b[0].method
    );
    let reach = args.reach_m;
    type Outcome = Box<dyn Fn(&EpisodeResult) -> bool>;
    let rows: [(&str, Outcome); 3] = [
        ("SR", Box::new(|r: &EpisodeResult| r.success)),
        ("CR", Box::new(|r: &EpisodeResult| r.collisions > 0)),
        (
            "reached",
            Box::new(move |r: &EpisodeResult| r.closest_distance_m <= reach),
        ),
    ];
    println!("| metric | episodes | a | b | b - a [95%] | only a / only b |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for (name, outcome) in rows {
        let d = paired_difference(&a, &b, outcome);
        println!(
            "| {name} | {} | {:.1}% | {:.1}% | {:+.1} [{:+.1}, {:+.1}] points | {} / {} |",
            d.n,
            100.0 * d.rate_a,
            100.0 * d.rate_b,
            100.0 * d.difference,
            100.0 * d.ci95[0],
            100.0 * d.ci95[1],
            d.only_a,
            d.only_b
        );
    }
    // Where the runs logged their localizations: when and how episodes left their route.
    for (name, run) in [("a", &a), ("b", &b)] {
        if let Some(d) = RouteDepartures::of(run) {
            println!(
                "{name}: {} of {} episodes left the route by more than {DEPARTURE_M} m (median \
                 step {}); before leaving {:.1}% of {} localizations right; heading off at the \
                 last one before: median {:.0} deg; {} departures with a wrong pick among the \
                 three before",
                d.left,
                d.episodes,
                d.median_step.map_or("-".into(), |s| s.to_string()),
                100.0 * d.correct_before as f64 / d.localizations_before.max(1) as f64,
                d.localizations_before,
                d.median_heading_off_deg.unwrap_or(f32::NAN),
                d.with_wrong_pick_before
            );
        }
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
