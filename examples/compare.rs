//! `navigate` runs on the same episodes, compared pair by pair against a reference run:
//! success, collision, reaching the goal's surroundings and (where both runs logged their
//! localizations) leaving the route, each with the difference and its 95% interval. With several `--b` runs it prints one table of them all (the layout of
//! the paper's Table I: SR, SPL, CR and time per decision, each rate with its Wilson 95%
//! interval, and the paired differences against `--a`).
//!
//! ```sh
//! cargo run --release --example navigate -- --split val --episodes 100 --out out/val-il
//! cargo run --release --example navigate -- --split val --episodes 100 \
//!     --checkpoint out/runs/rl/policy.rfp --out out/val-rl
//! cargo run --release --example compare -- --a out/val-il --b out/val-rl
//! cargo run --release --example compare -- --a out/val-il --b out/val-nomad --b out/val-flownav
//! ```
//!
//! A side may be several runs of one agent on other seeds, joined by commas (so a folder
//! name cannot hold one) and listed in the same seed order on every side; their episodes are
//! pooled (the `k`-th run's episode `i` becomes `100 k + i` where every index is below 100,
//! `200 k + i` below 200, and so on):
//!
//! ```sh
//! cargo run --release --example compare -- --a out/val-il-s0,out/val-il-s1 \
//!     --b out/val-rl-s0,out/val-rl-s1
//! ```
//!
//! Every comparison checks that its pairs are the same episodes (scene, start and goal) and
//! stops with an error naming the first that differ. It also stops when two of its runs were
//! made on different machines (their `machine.json`: another CPU or instruction set), since a
//! closed loop does not repeat across machines and the differences would mix the machines'
//! with the agents'; `--across-machines` compares them anyway. Runs without the file (made
//! before it was written) are not checked.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::machine::mismatched_machines;
use roamflow::navigation::{
    DEPARTURE_M, EpisodeResult, PlanSummary, RouteDepartures, Summary, left_route,
    mismatched_episodes, paired_difference, pool_runs, pool_stride, read_episodes, wilson95,
};

#[derive(Parser, Debug)]
#[command(about = "Compare two navigate runs on identical episodes")]
struct Args {
    /// The reference run's folder (its `episodes.jsonl`); several folders joined by commas
    /// (other seeds) are pooled into one run.
    #[arg(long, value_parser = run_folders)]
    a: Folders,
    /// The compared run's folder, or folders joined by commas as for `--a` (the same seeds
    /// in the same order); repeat it for a table of several runs against `--a`.
    #[arg(long, required = true, value_parser = run_folders)]
    b: Vec<Folders>,
    /// Only this method's episodes of each run (default: the first method in each file).
    #[arg(long)]
    method: Option<String>,
    /// "Reached" means passing within this many metres of the goal.
    #[arg(long, default_value_t = 1.0)]
    reach_m: f32,
    /// Compare runs made on different machines (their `machine.json` differ), whose closed
    /// loops do not repeat one another even with the same weights.
    #[arg(long)]
    across_machines: bool,
}

/// One side of a comparison: a run's folder, or several runs' folders to pool.
#[derive(Clone, Debug)]
struct Folders(Vec<PathBuf>);

fn run_folders(value: &str) -> Result<Folders, String> {
    let folders: Vec<PathBuf> = value.split(',').map(PathBuf::from).collect();
    if folders.iter().any(|f| f.as_os_str().is_empty()) {
        return Err(format!("`{value}`: an empty folder name"));
    }
    Ok(Folders(folders))
}

/// The name a side goes by in the output: its folder, or its folders joined by `+`.
fn label(folders: &[PathBuf], full: bool) -> String {
    let name = |f: &PathBuf| {
        if full {
            f.display().to_string()
        } else {
            f.file_name()
                .map_or_else(|| f.display().to_string(), |n| n.to_string_lossy().into())
        }
    };
    folders.iter().map(name).collect::<Vec<_>>().join("+")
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

/// Every side's episodes, each side's folders pooled with one stride for all sides.
fn load_sides(
    sides: &[&Folders],
    method: Option<&str>,
) -> Result<Vec<Vec<EpisodeResult>>, Box<dyn std::error::Error>> {
    let seeds = sides[0].0.len();
    if let Some(other) = sides.iter().find(|s| s.0.len() != seeds) {
        return Err(format!(
            "`{}` pools {seeds} runs but `{}` pools {}: list the same seeds, in the same \
             order, on every side",
            label(&sides[0].0, true),
            label(&other.0, true),
            other.0.len()
        )
        .into());
    }
    let mut loaded = Vec::with_capacity(sides.len());
    for side in sides {
        let runs = side
            .0
            .iter()
            .map(|dir| episodes(dir, method))
            .collect::<Result<Vec<_>, _>>()?;
        loaded.push(runs);
    }
    for (side, runs) in sides.iter().zip(&loaded) {
        let method = &runs[0][0].method;
        if let Some((dir, other)) = side
            .0
            .iter()
            .zip(runs)
            .find(|(_, r)| &r[0].method != method)
        {
            return Err(format!(
                "`{}` holds method `{}` but `{}` holds `{method}`: pool one method (see --method)",
                dir.display(),
                other[0].method,
                side.0[0].display()
            )
            .into());
        }
    }
    let too_large = || "episode indices too large to pool".to_string();
    let max_episode = loaded.iter().flatten().flatten().map(|r| r.episode).max();
    let stride = pool_stride(max_episode.unwrap_or(0)).ok_or_else(too_large)?;
    let mut pooled = Vec::with_capacity(loaded.len());
    for runs in loaded {
        pooled.push(pool_runs(runs, stride).ok_or_else(too_large)?);
    }
    Ok(pooled)
}

/// Stops when two of the runs were made on machines whose kernels round differently, unless
/// `across_machines`; prints a note when it goes on anyway.
fn check_same_machine(
    sides: &[&Folders],
    across_machines: bool,
) -> Result<(), Box<dyn std::error::Error>> {
    let folders: Vec<&PathBuf> = sides.iter().flat_map(|s| &s.0).collect();
    match mismatched_machines(&folders)? {
        None => Ok(()),
        Some(m) if across_machines => {
            eprintln!("note: {m} (compared anyway: --across-machines)");
            Ok(())
        }
        Some(m) => Err(format!(
            "{m}: a closed loop does not repeat across machines, so the differences would \
             mix the machines' with the agents'; rerun the reference on this machine, or pass \
             --across-machines"
        )
        .into()),
    }
}

/// Stops when a pair is not the same episode: another scene, start or goal.
fn check_same_episodes(
    a_folders: &[PathBuf],
    a: &[EpisodeResult],
    b_folders: &[PathBuf],
    b: &[EpisodeResult],
) -> Result<(), Box<dyn std::error::Error>> {
    let mismatched = mismatched_episodes(a, b);
    if mismatched.is_empty() {
        return Ok(());
    }
    let shown: Vec<String> = mismatched.iter().take(5).map(usize::to_string).collect();
    Err(format!(
        "`{}` and `{}` pair {} episodes that differ in scene, start or goal (pooled \
         indices {}{}): they were not run on the same episodes (another split, family, seed \
         or seed order)",
        label(a_folders, true),
        label(b_folders, true),
        mismatched.len(),
        shown.join(", "),
        if mismatched.len() > shown.len() {
            ", ..."
        } else {
            ""
        }
    )
    .into())
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let sides: Vec<&Folders> = std::iter::once(&args.a).chain(&args.b).collect();
    check_same_machine(&sides, args.across_machines)?;
    let mut loaded = load_sides(&sides, args.method.as_deref())?.into_iter();
    let a = loaded.next().expect("the reference side");
    let mut runs = vec![(label(&args.a.0, false), a)];
    for (folders, b) in args.b.iter().zip(loaded) {
        check_same_episodes(&args.a.0, &runs[0].1, &folders.0, &b)?;
        runs.push((label(&folders.0, false), b));
    }
    if let [(_, a), (_, b)] = runs.as_slice() {
        return compare_pair(&args, a, &args.b[0].0, b);
    }
    table(&runs, args.reach_m);
    Ok(())
}

/// One row per run: its rates with their Wilson intervals and its paired differences
/// against the first run (on the episodes both ran).
fn table(runs: &[(String, Vec<EpisodeResult>)], reach_m: f32) {
    let reference = &runs[0].1;
    println!(
        "| run | method | episodes | SR [95%] | SPL | CR [95%] | reached | pose reached | ms per decision (mean / p95) | paired with ref | SR - ref [95%] | CR - ref [95%] |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    let rate = |k: usize, n: usize| {
        let [lo, hi] = wilson95(k, n);
        format!(
            "{:.0}% [{:.0}, {:.0}]",
            100.0 * k as f64 / n.max(1) as f64,
            100.0 * lo,
            100.0 * hi
        )
    };
    let diff = |b: &[EpisodeResult], outcome: fn(&EpisodeResult) -> bool| {
        let d = paired_difference(reference, b, outcome);
        format!(
            "{:+.0} [{:+.1}, {:+.1}]",
            100.0 * d.difference,
            100.0 * d.ci95[0],
            100.0 * d.ci95[1]
        )
    };
    for (i, (name, run)) in runs.iter().enumerate() {
        let s = Summary::of(&run[0].method, run, reach_m);
        let n = run.len();
        let successes = run.iter().filter(|r| r.success).count();
        let collided = run.iter().filter(|r| r.collisions > 0).count();
        let paired = paired_difference(reference, run, |r| r.success).n;
        let (dsr, dcr) = if i == 0 {
            ("(reference)".to_string(), "(reference)".to_string())
        } else {
            (diff(run, |r| r.success), diff(run, |r| r.collisions > 0))
        };
        println!(
            "| {name} | {} | {n} | {} | {:.3} | {} | {:.0}% | {:.0}% | {:.1} / {:.1} | {paired} | {dsr} | {dcr} |",
            s.method,
            rate(successes, n),
            s.spl,
            rate(collided, n),
            100.0 * s.reached_rate,
            100.0 * s.reached_pose_rate,
            s.inference_ms_mean,
            s.inference_ms_p95,
        );
    }
}

fn compare_pair(
    args: &Args,
    a: &[EpisodeResult],
    b_folders: &[PathBuf],
    b: &[EpisodeResult],
) -> Result<(), Box<dyn std::error::Error>> {
    println!(
        "a = {} ({}), b = {} ({})",
        label(&args.a.0, true),
        a[0].method,
        label(b_folders, true),
        b[0].method
    );
    let reach = args.reach_m;
    type Outcome = Box<dyn Fn(&EpisodeResult) -> bool>;
    let mut rows: Vec<(&str, Outcome)> = vec![
        ("SR", Box::new(|r: &EpisodeResult| r.success)),
        ("CR", Box::new(|r: &EpisodeResult| r.collisions > 0)),
        (
            "reached",
            Box::new(move |r: &EpisodeResult| r.closest_distance_m <= reach),
        ),
        // Within the success distance and heading at some step: a perfect Stop's SR.
        ("pose reached", Box::new(|r: &EpisodeResult| r.reached_pose)),
    ];
    // Runs that logged their localizations: leaving the route by more than DEPARTURE_M.
    let logged = |run: &[EpisodeResult]| run.iter().any(|r| !r.localization_log.is_empty());
    if logged(a) && logged(b) {
        rows.push(("left the route", Box::new(left_route)));
    }
    println!("| metric | episodes | a | b | b - a [95%] | only a / only b |");
    println!("| --- | --- | --- | --- | --- | --- |");
    for (name, outcome) in rows {
        let d = paired_difference(a, b, outcome);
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
    // Where the runs logged their localizations: how often right, and when and how
    // episodes left their route.
    for (name, run) in [("a", a), ("b", b)] {
        let accuracy = Summary::of(&run[0].method, run, reach).localization_accuracy;
        if accuracy.is_finite() {
            let n: usize = run.iter().map(|r| r.localizations).sum();
            println!(
                "{name}: {:.1}% of {n} localizations right",
                100.0 * accuracy
            );
        }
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
        if let Some(p) = PlanSummary::of(run.iter().flat_map(|r| &r.plan_errors)) {
            println!(
                "{name}: {} plans against the path driven after them: ADE mean {:.3} m \
                 (median {:.3}), FDE {:.3} m, best candidate's ADE {:.3} m; direction off \
                 median {:.0} deg, {:.0}% more than 30 deg",
                p.plans,
                p.ade_m_mean,
                p.ade_m_median,
                p.fde_m_mean,
                p.best_ade_m_mean,
                p.direction_off_deg_median.unwrap_or(f64::NAN),
                100.0 * p.direction_off_30_share.unwrap_or(f64::NAN)
            );
            // Split by the path's turn, for the decisions of the first 2 s and the later
            // ones (episodes begin facing a random way: the hard turns are there).
            let errors = || run.iter().flat_map(|r| &r.plan_errors);
            for (when, early) in [("first 20 steps", true), ("later", false)] {
                let part = errors().filter(|e| (e.step < EARLY_STEPS) == early);
                for (lo, hi, t) in PlanSummary::by_turn(part) {
                    println!(
                        "{name}:   {when}, path turning {lo:.0}-{hi:.0} deg by the middle \
                         waypoint: {} plans, ADE {:.3} m, best {:.3} m, {:.0}% more than 30 deg off",
                        t.plans,
                        t.ade_m_mean,
                        t.best_ade_m_mean,
                        100.0 * t.direction_off_30_share.unwrap_or(f64::NAN)
                    );
                }
            }
        }
    }
    Ok(())
}

/// Decisions before this control step count as an episode's start in the plan breakdown.
const EARLY_STEPS: usize = 20;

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
