//! Stage II: PPO fine-tuning of the MeanFlow generator in closed loop on train scenes,
//! from a Stage I policy (the encoder and evaluator stay frozen).
//!
//! ```sh
//! cargo run --release --example train_rl -- --init checkpoints/roamflow-small-il.rfp \
//!     --out out/runs/rl
//! # interrupted? the same command with --resume continues from out/runs/rl/checkpoint/
//!
//! # the paper's "w/o IL Stage" row: the generator from random weights, on the Stage I
//! # encoder and evaluator
//! cargo run --release --example train_rl -- --from-scratch --out out/runs/rl-scratch
//!
//! # the critic on the simulator's state instead of C_t (not in the paper): in a --config file,
//! #   [critic]
//! #   inputs = "simulator"
//!
//! # then, on val episodes:
//! cargo run --release --example navigate -- --checkpoint out/runs/rl/policy.rfp --split val
//! ```
//!
//! Writes `config.toml` (the effective `Stage2Config`: `--config config.toml` runs it again),
//! `checkpoint/` (resumable: the weights as a policy file, the heads, the optimizer states
//! and `state.json`), `policy.rfp` (weights, marked Stage II), `rl.csv` (one row per
//! iteration: return and each reward term, SR, CR, losses, KL, clip fraction, σ, decisions
//! per second) and `rewards.png` (and `.svg`) into `--out`; with `--snapshot-every N`, also
//! the policy every N iterations under `snapshots/`; with `--dump-rollouts DIR`, each
//! rollout's transitions as the critic saw them.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::RoamFlowPolicy;
use roamflow::cli::choice;
use roamflow::config_file;
use roamflow::device::DeviceSpec;
use roamflow::progress::Bar;
use roamflow::stage2::{Execute, Stage2Config, Stage2Trainer};
use roamflow_world::SceneFamily;

#[derive(Parser, Debug)]
#[command(about = "Fine-tune the RoamFlow policy with PPO in closed loop (Stage II)")]
struct Args {
    /// The Stage I policy to start from.
    #[arg(long, default_value = "checkpoints/roamflow-small-il.rfp")]
    init: PathBuf,
    /// A settings file (TOML or JSON of `Stage2Config`, as the `config.toml` a run writes);
    /// the flags below override it. Default: the paper's settings.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "out/runs/rl")]
    out: PathBuf,
    /// Continue from `<out>/checkpoint/` (or the `checkpoint.rfp` of a run started before
    /// session 15) with its own configuration (`--iterations` may extend it).
    #[arg(long)]
    resume: bool,
    /// Compute device of the update: flex, ndarray, cuda[:N], wgpu.
    #[arg(long, default_value = "flex")]
    device: String,
    /// PPO iterations in total.
    #[arg(long)]
    iterations: Option<usize>,
    /// Decisions per rollout.
    #[arg(long)]
    decisions: Option<usize>,
    /// What a decision executes: `sampled` (Algorithm 1), `evaluator_choice` (the chosen
    /// chain's density as the ratio) or `evaluator_choice_joint` (the ratio of the whole
    /// tuple of candidates, the evaluator part of the environment).
    #[arg(long, value_parser = choice::<Execute>(Execute::NAMES))]
    execute: Option<Execute>,
    /// Reinitialise the generator (the paper's "w/o IL Stage").
    #[arg(long)]
    from_scratch: bool,
    /// Families to train on, in turn (apartment, office).
    #[arg(long, value_delimiter = ',', value_parser = choice::<SceneFamily>(SceneFamily::NAMES))]
    families: Option<Vec<SceneFamily>>,
    /// Step limit of an episode.
    #[arg(long)]
    max_steps: Option<usize>,
    /// Learning rate of the generator and noise head.
    #[arg(long)]
    actor_lr: Option<f64>,
    /// Seed of the run.
    #[arg(long)]
    seed: Option<u64>,
    /// Weight of the arrival-heading reward: turning toward the goal's heading within
    /// `reward.arrival_radius_m` (default 1 m) of the goal (not in the paper; 0, the
    /// default, is the paper's reward).
    #[arg(long)]
    arrival_heading: Option<f32>,
    /// Also keep the policy every this many iterations as
    /// `snapshots/policy-iter-NNNNNN.rfp` (weights only, marked Stage II), to judge an
    /// iteration other than the last afterwards. Does not change the run; `--resume` takes
    /// it too. Default: the run's own (0, none, for a new run).
    #[arg(long)]
    snapshot_every: Option<usize>,
    /// Also write each rollout's transitions (rewards, the simulator's state, values,
    /// returns, advantages, and `C_t` as raw `f32`) into this folder, for studying the
    /// critic offline. Does not change the run.
    #[arg(long)]
    dump_rollouts: Option<PathBuf>,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let device = DeviceSpec::parse(&args.device)?.device(true)?;
    let checkpoint = roamflow::checkpoint::resumable_in(&args.out);
    let mut trainer = if args.resume {
        if args.config.is_some()
            || args.decisions.is_some()
            || args.execute.is_some()
            || args.from_scratch
            || args.families.is_some()
            || args.max_steps.is_some()
            || args.actor_lr.is_some()
            || args.seed.is_some()
            || args.arrival_heading.is_some()
        {
            eprintln!(
                "warning: --resume continues with the run's own configuration (its config.toml); \
                 only --iterations extends it (and --snapshot-every keeps other snapshots), and \
                 --config, --decisions, --execute, --from-scratch, --families, --max-steps, \
                 --actor-lr, --seed and --arrival-heading are ignored"
            );
        }
        let saved: Stage2Config = config_file::load(&args.out.join("config.toml"))?;
        let expected = Stage2Config {
            iterations: args.iterations.unwrap_or(saved.iterations),
            snapshot_every: args.snapshot_every.unwrap_or(saved.snapshot_every),
            ..saved
        };
        let t = Stage2Trainer::resume(&checkpoint, Some(&expected), &device)?;
        println!(
            "resumed from {} at iteration {}",
            checkpoint.display(),
            t.iteration()
        );
        t
    } else {
        let mut config = match &args.config {
            Some(path) => config_file::load(path)?,
            None => Stage2Config::default(),
        };
        if let Some(n) = args.iterations {
            config.iterations = n;
        }
        if let Some(n) = args.decisions {
            config.decisions_per_iteration = n;
        }
        if let Some(e) = args.execute {
            config.execute = e;
        }
        if let Some(f) = args.families.clone() {
            config.families = f;
        }
        if let Some(n) = args.max_steps {
            config.episodes.max_steps = n;
        }
        if let Some(lr) = args.actor_lr {
            config.actor_lr = lr;
        }
        if let Some(w) = args.arrival_heading {
            config.reward.arrival_heading = w;
        }
        if let Some(s) = args.seed {
            config.seed = s;
        }
        if let Some(n) = args.snapshot_every {
            config.snapshot_every = n;
        }
        config.from_scratch |= args.from_scratch;
        let stage1 = RoamFlowPolicy::load(&args.init, &device.clone().inner())?;
        println!(
            "from {} ({}), {} iterations of {} decisions, executing {:?}",
            args.init.display(),
            if config.from_scratch {
                "its encoder and evaluator; the generator from random weights"
            } else {
                "all of it"
            },
            config.iterations,
            config.decisions_per_iteration,
            config.execute
        );
        std::fs::create_dir_all(&args.out)?;
        config_file::save(&config, &args.out.join("config.toml"))?;
        Stage2Trainer::new(config, stage1, &device)?
    };
    if let Some(dir) = &args.dump_rollouts {
        trainer = trainer.dump_rollouts_to(dir);
    }
    if let Some(resumed) = roamflow::machine::record_run_machine(&args.out)? {
        eprintln!("warning: {resumed}");
    }
    trainer.run(&args.out, &Bar::new("iterations").log_every(1))?;
    if let Some(last) = trainer.history().last() {
        println!(
            "iteration {}: return {:.3}, SR {:.1}%, CR {:.1}%, {:.0} decisions/s; wrote {}",
            last.iteration,
            last.mean_return,
            100.0 * last.sr,
            100.0 * last.cr,
            last.decisions_per_s,
            args.out.join("policy.rfp").display()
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
