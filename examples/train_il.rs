//! Stage I: trains the RoamFlow policy by imitation of the Hybrid A* expert.
//!
//! ```sh
//! cargo run --release --example collect -- --split train --episodes 80 --image-size 64 --out out/data/train
//! cargo run --release --example collect -- --split val --episodes 10 --image-size 64 --out out/data/val
//! cargo run --release --example train_il -- --data out/data/train --val out/data/val \
//!     --config small --out out/runs/small
//! # interrupted? the same command with --resume continues from out/runs/small/checkpoint/
//! # trained at a constant rate to step 6,000? go on to 8,000, decaying toward zero over the last 2,000:
//! cargo run --release --example train_il -- --data out/data/train --val out/data/val \
//!     --out out/runs/small --resume --max-steps 8000 --decay-steps 2000
//!
//! # add the auxiliary relative goal pose target and fine-tune everything, with nearer goals:
//! cargo run --release --example train_il -- --data out/data/train --val out/data/val \
//!     --config small --init out/runs/small/policy.rfp --goal-pose-weight 1 \
//!     --final-goal-prob 0.1 --max-steps 1200 --out out/runs/small-goal
//!
//! # fit an evaluator that also sees a 32-bin depth scan on the trained policy:
//! cargo run --release --example train_il -- --data out/data/train --val out/data/val \
//!     --config small --init out/runs/small/policy.rfp --depth-scan 32 --evaluator-only \
//!     --max-steps 600 --out out/runs/small-scan
//! ```
//!
//! Writes `config.toml` (the effective `Stage1Config`: `--config config.toml` runs it
//! again), `checkpoint/` (resumable: the weights as a policy file, the optimizer states and
//! `state.json`), `train.csv`, `val.csv`, `curves.png` (and `.svg`), and at the end
//! `policy.rfp` (weights and configuration) and `metrics.json` into `--out`; with
//! `--snapshot-every N`, also the weights every N steps as `snapshots/policy-step-NNNNNN.rfp`,
//! each a policy file that `navigate --checkpoint` reads, to choose among in closed loop.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use roamflow::RoamFlowPolicy;
use roamflow::cli::ScaleOrFile;
use roamflow::config_file;
use roamflow::dataset::Dataset;
use roamflow::device::DeviceSpec;
use roamflow::policy::GeneratorMethod;
use roamflow::progress::Bar;
use roamflow::stage1::{DistanceLabel, Stage1Config, Stage1Trainer};

#[derive(Parser, Debug)]
#[command(about = "Train the RoamFlow policy by imitation (Stage I)")]
struct Args {
    /// Training dataset (written by the `collect` example).
    #[arg(long)]
    data: PathBuf,
    /// More training datasets, appended to `--data` (same image size and world settings).
    #[arg(long)]
    extra_data: Vec<PathBuf>,
    /// Validation dataset on held-out scenes (optional).
    #[arg(long)]
    val: Option<PathBuf>,
    /// Scale (`tiny`, `small` or `paper`), or a settings file (TOML or JSON of
    /// `Stage1Config`, as the `config.toml` a run writes); the flags below override it.
    /// Default `small`.
    #[arg(long)]
    config: Option<ScaleOrFile>,
    /// Output folder.
    #[arg(long, default_value = "out/runs/stage1")]
    out: PathBuf,
    /// Continue from `<out>/checkpoint/` (or the `checkpoint.rfp` of a run started before
    /// session 15).
    #[arg(long)]
    resume: bool,
    /// Compute device: flex, ndarray, cuda[:N], wgpu.
    #[arg(long, default_value = "flex")]
    device: String,
    /// Override the number of epochs (also when resuming: extends a finished run).
    #[arg(long)]
    epochs: Option<usize>,
    /// Stop after this many steps in total.
    #[arg(long)]
    max_steps: Option<usize>,
    /// Override the batch size.
    #[arg(long)]
    batch_size: Option<usize>,
    /// Override the learning rate.
    #[arg(long)]
    lr: Option<f64>,
    /// Not in the paper: decay the learning rate linearly toward zero over the run's last
    /// this many steps (0: constant). Also when resuming, so that a run trained at a
    /// constant rate ends with a decay and keeps its optimizer state
    #[arg(long)]
    decay_steps: Option<usize>,
    /// Seed of the run.
    #[arg(long)]
    seed: Option<u64>,
    /// Start from this policy's weights (its configuration replaces `--config`'s policy).
    #[arg(long)]
    init: Option<PathBuf>,
    /// Condition the evaluator on a depth scan of this many bearings as well as on C_t
    /// (with `--init`: a fresh evaluator on the trained encoder and generator).
    #[arg(long)]
    depth_scan: Option<usize>,
    /// Train the evaluator only (encoder and generator frozen).
    #[arg(long)]
    evaluator_only: bool,
    /// Train on N x N images (the datasets are resampled if theirs differ); with `--init`,
    /// the checkpoint's weights carry over to the new size, since its backbones pool
    /// globally.
    #[arg(long)]
    image_size: Option<usize>,
    /// Not in the paper: weight of a goal-progress term in the evaluator's target, per metre
    /// of geodesic distance to the goal that a candidate gains (0, the default: the paper's
    /// clearance and smoothness target alone).
    #[arg(long)]
    evaluator_progress_weight: Option<f32>,
    /// Weight of the auxiliary relative goal pose target (adds the head to the policy,
    /// also to an `--init` policy that has none).
    #[arg(long)]
    goal_pose_weight: Option<f32>,
    /// Override the share of imitated goals that are the episode's final frame.
    #[arg(long)]
    final_goal_prob: Option<f64>,
    /// Override the farthest subgoal, in waypoint strides.
    #[arg(long)]
    max_goal_strides: Option<usize>,
    /// Not in the paper: draw each frame where the expert turns more than 45° within 2 s
    /// this many extra times per epoch (0, the default: every frame once).
    #[arg(long)]
    turn_repeats: Option<usize>,
    /// Not in the paper: draw each frame within 2 strides of a branch point (a start pose
    /// that several trajectories share, as `collect --nearby-goals-from` writes them: the
    /// same view, different goals, different actions) this many extra times per epoch.
    #[arg(long)]
    branch_repeats: Option<usize>,
    /// Label imitated goals with the strides elapsed along the demonstration, as every run
    /// before 2026-12-19 did, instead of the pose distance that every other goal gets.
    #[arg(long)]
    temporal_distance_label: bool,
    /// Also keep the weights every this many steps in `<out>/snapshots/` (policy files, for
    /// choosing a run's checkpoint in closed loop afterwards; does not change the run, and
    /// applies when resuming too).
    #[arg(long)]
    snapshot_every: Option<usize>,
    /// Cut each batch into this many shards, a thread each (1 or 2; default 2, or the
    /// configuration file's). A run's curve depends on it.
    #[arg(long)]
    shards: Option<usize>,
    /// Not in the paper (GNM and ViNT's 4-D waypoints): predict the heading at every
    /// waypoint as well as its position; with `--init`, the checkpoint's generator grows
    /// the two channels, zero-initialised.
    #[arg(long)]
    heading: bool,
    /// The generator to train on the policy's network: `roamflow` (MeanFlow, the
    /// default), `nomad` (DDPM) or `flownav` (flow matching), each with its paper's
    /// settings. With `--init` it must be the checkpoint's own.
    #[arg(long)]
    method: Option<GeneratorMethod>,
}

fn run(args: Args) -> Result<(), Box<dyn std::error::Error>> {
    let device = DeviceSpec::parse(&args.device)?.device(true)?;
    let mut config = match &args.config {
        None => Stage1Config::named("small")?,
        Some(ScaleOrFile::Scale(scale)) => Stage1Config::named(scale.name())?,
        Some(ScaleOrFile::File(path)) => config_file::load(path)?,
    };
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    if let Some(e) = args.epochs {
        config.epochs = e;
    }
    if let Some(b) = args.batch_size {
        config.batch_size = b;
    }
    if let Some(lr) = args.lr {
        config.learning_rate = lr;
    }
    if let Some(d) = args.decay_steps {
        config.decay_steps = d;
    }
    config.max_steps = args.max_steps.or(config.max_steps);
    config.evaluator_only |= args.evaluator_only;
    if let Some(p) = args.final_goal_prob {
        config.samples.final_goal_prob = p;
    }
    if let Some(k) = args.branch_repeats {
        config.samples.branch_repeats = k;
    }
    if let Some(k) = args.turn_repeats {
        config.samples.turn_repeats = k;
    }
    if let Some(w) = args.evaluator_progress_weight {
        config.evaluator_progress_weight = w;
    }
    if let Some(k) = args.shards {
        config.shards = k;
    }
    if let Some(k) = args.snapshot_every {
        config.snapshot_every = k;
    }
    if let Some(k) = args.max_goal_strides {
        config.samples.max_goal_strides = k;
    }
    if args.temporal_distance_label {
        config.samples.distance_label = DistanceLabel::Temporal;
    }
    let goal_pose = args.goal_pose_weight.filter(|&w| w > 0.0);
    if let Some(w) = args.goal_pose_weight {
        config.goal_pose_weight = w;
    }
    let start = match &args.init {
        Some(path) => {
            let policy = RoamFlowPolicy::load(path, &device.clone().inner())?;
            let target = match args.depth_scan {
                Some(bins) => policy.config.clone().with_depth_scan(bins),
                None => policy.config.clone(),
            };
            let policy = if target == policy.config {
                policy
            } else {
                policy.with_new_evaluator(target)?
            };
            let policy = if goal_pose.is_some() {
                policy.with_goal_pose_head()
            } else {
                policy
            };
            let policy = if args.heading {
                policy.with_headings()?
            } else {
                policy
            };
            let policy = match args.image_size {
                Some(n) => policy.with_image_size([n, n])?,
                None => policy,
            };
            if let Some(method) = &args.method
                && method.method_name() != policy.config.method.method_name()
            {
                return Err(format!(
                    "--method {} ({} generator) does not match {}, which holds {} ({} \
                     generator): --init continues a checkpoint's own method",
                    method.method_name(),
                    method.kind(),
                    path.display(),
                    policy.config.method.method_name(),
                    policy.config.method.kind(),
                )
                .into());
            }
            config.policy = policy.config.clone();
            Some(policy)
        }
        None => {
            if let Some(bins) = args.depth_scan {
                config.policy = config.policy.with_depth_scan(bins);
            }
            config.policy.encoder.goal_pose_head |= goal_pose.is_some();
            if let Some(method) = &args.method {
                config.policy = config.policy.clone().with_method(method.clone());
            }
            if args.heading {
                config.policy = config.policy.clone().with_headings();
            }
            if let Some(n) = args.image_size {
                config.policy.encoder.image_size = [n, n];
            }
            None
        }
    };
    // A resumed run loads its data at its checkpoint's image size, whatever `--config` says.
    let size = if args.resume {
        Stage1Trainer::resumable_config(roamflow::checkpoint::resumable_in(&args.out))?
            .policy
            .image_size()
    } else {
        config.policy.image_size()
    };
    let mut train = Dataset::load_resized(&args.data, size)?;
    for extra in &args.extra_data {
        train.append(Dataset::load_resized(extra, size)?)?;
    }
    let val = args
        .val
        .as_ref()
        .map(|v| Dataset::load_resized(v, size))
        .transpose()?;
    println!(
        "train: {} trajectories, {} frames; val: {}",
        train.trajectories.len(),
        train.frames(),
        val.as_ref()
            .map_or("none".to_string(), |v| format!("{} frames", v.frames()))
    );
    let mut trainer = if args.resume {
        let path = roamflow::checkpoint::resumable_in(&args.out);
        if args.config.is_some()
            || args.goal_pose_weight.is_some()
            || args.lr.is_some()
            || args.batch_size.is_some()
            || args.seed.is_some()
            || args.final_goal_prob.is_some()
            || args.max_goal_strides.is_some()
            || args.turn_repeats.is_some()
            || args.branch_repeats.is_some()
            || args.evaluator_progress_weight.is_some()
            || args.shards.is_some()
            || args.temporal_distance_label
            || args.init.is_some()
            || args.method.is_some()
            || args.heading
            || args.image_size.is_some()
            || args.depth_scan.is_some()
            || args.evaluator_only
        {
            eprintln!(
                "warning: --resume continues with the checkpoint's configuration; \
                 --config, --init, --method, --image-size, --depth-scan, --evaluator-only, \
                 --heading, --lr, --batch-size, --seed, --goal-pose-weight, \
                 --final-goal-prob, --max-goal-strides, \
                 --turn-repeats, --branch-repeats, --evaluator-progress-weight, --shards and \
                 --temporal-distance-label are ignored"
            );
        }
        let mut t = Stage1Trainer::resume(&path, &train, val.as_ref(), &device)?;
        println!("resumed from {} at step {}", path.display(), t.steps_done());
        if args.max_steps.is_some() {
            t.set_max_steps(args.max_steps);
        }
        if let Some(e) = args.epochs {
            t.set_epochs(e)?;
        }
        if let Some(k) = args.snapshot_every {
            t.set_snapshot_every(k);
        }
        if let Some(d) = args.decay_steps {
            t.set_decay_steps(d);
        }
        t
    } else if let Some(policy) = start {
        Stage1Trainer::from_policy(config, policy, &train, val.as_ref(), &device)?
    } else {
        Stage1Trainer::new(config, &train, val.as_ref(), &device)?
    };
    if let Some(resumed) = roamflow::machine::record_run_machine(&args.out)? {
        eprintln!("warning: {resumed}");
    }
    println!(
        "{} steps per epoch, {} steps in total",
        trainer.steps_per_epoch(),
        trainer.total_steps()
    );
    std::fs::create_dir_all(&args.out)?;
    config_file::save(trainer.config(), &args.out.join("config.toml"))?;
    let summary = trainer.run(&args.out, &Bar::new("steps").log_every(50))?;
    println!("{}", serde_json::to_string_pretty(&summary)?);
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
