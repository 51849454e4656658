//! End to end at the `tiny` scale: collect demonstrations, train the policy by imitation,
//! check that it learns, that checkpoints round-trip, and that a resumed run is the
//! uninterrupted one.

mod common;

use std::path::Path;

use burn::module::Module;
use burn::tensor::Device;
use common::TempDir;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow::dataset::{CollectConfig, Dataset, collect};
use roamflow::policy::{Action, GeneratorMethod, Observation, PolicyConfig, RoamFlowPolicy};
use roamflow::progress::{Progress, Silent};
use roamflow::stage1::{
    DistillConfig, Stage1Config, Stage1Trainer, StepRecord, distill, snapshot_path,
};
use roamflow_baselines::{DdpmConfig, DdpmSampler, FlowMatchingConfig};
use roamflow_world::{CameraConfig, Split};

fn collect_tiny(dir: &Path, split: Split, episodes: usize) -> Dataset {
    let config = CollectConfig {
        split,
        episodes,
        episodes_per_scene: 2,
        seed: 11,
        camera: CameraConfig {
            width: 32,
            height: 32,
            ..CameraConfig::default()
        },
        ..CollectConfig::default()
    };
    collect(&config, dir, &Silent).expect("collection succeeds");
    Dataset::load(dir).expect("the dataset loads")
}

/// Dropout and stochastic depth draw from the device's generator, which is one per
/// process: two trainers stepping at the same time in one process (two tests on two test
/// threads) interleave their draws and neither run is reproducible any more. The training
/// tests take turns.
static DEVICE_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// What a training test starts from: its turn on the device's generator, a temporary
/// folder named `name`, `episodes` tiny train episodes collected into it, and the
/// autodiff device.
fn tiny_run(
    name: &str,
    episodes: usize,
) -> (std::sync::MutexGuard<'static, ()>, TempDir, Dataset, Device) {
    let turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = TempDir::new(name);
    let train = collect_tiny(&tmp.path().join("train"), Split::Train, episodes);
    (turn, tmp, train, Device::flex().autodiff())
}

/// What a job told its [`Progress`].
#[derive(Debug, PartialEq)]
enum Event {
    Start(u64, u64),
    Advance(u64),
    Note(String),
    Finish,
}

/// A watcher that keeps every report, as an embedding application would.
#[derive(Default)]
struct Recorder(std::sync::Mutex<Vec<Event>>);

impl Progress for Recorder {
    fn start(&self, total: u64, done: u64) {
        self.0.lock().unwrap().push(Event::Start(total, done));
    }
    fn advance(&self, done: u64, _message: &str) {
        self.0.lock().unwrap().push(Event::Advance(done));
    }
    fn note(&self, line: &str) {
        self.0.lock().unwrap().push(Event::Note(line.to_string()));
    }
    fn finish(&self) {
        self.0.lock().unwrap().push(Event::Finish);
    }
}

/// `policy`'s action with the draw every compared policy gets (seed 5), so that two
/// policies with the same weights must agree exactly.
fn act_seeded(policy: &RoamFlowPolicy, obs: &Observation<'_>, goal: &[u8], n: usize) -> Action {
    policy
        .act(obs, goal, n, &mut ChaCha8Rng::seed_from_u64(5))
        .unwrap()
}

/// A dataset frame's colour and its depth in metres (the dataset keeps millimetres).
struct FrameView<'a> {
    rgb: &'a [u8],
    depth: Vec<f32>,
}

impl FrameView<'_> {
    fn observation(&self) -> Observation<'_> {
        Observation {
            rgb: self.rgb,
            depth: &self.depth,
        }
    }
}

/// Frame `k` of trajectory `t` of `data`, to be seen as an observation, with that
/// trajectory's goal image.
fn frame_and_goal(data: &Dataset, t: usize, k: usize) -> (FrameView<'_>, &[u8]) {
    let trajectory = &data.trajectories[t];
    let frame = &trajectory.frames[k];
    let goal = &trajectory
        .goal_frame()
        .expect("a trajectory with frames")
        .rgb;
    (
        FrameView {
            rgb: &frame.rgb,
            depth: frame.depth_m(),
        },
        goal,
    )
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// The tiny configuration stopped after `steps` steps, and a policy trained from scratch
/// under it into `dir`.
fn tiny_trained(
    train: &Dataset,
    device: &Device,
    dir: &Path,
    steps: usize,
) -> (Stage1Config, RoamFlowPolicy) {
    let base = Stage1Config {
        max_steps: Some(steps),
        ..Stage1Config::tiny()
    };
    let mut first = Stage1Trainer::new(base.clone(), train, None, device).unwrap();
    first.run(dir, &Silent).unwrap();
    (base, first.into_policy())
}

/// 24 held-out samples of `train` whose goals the demonstration reaches, for a policy of
/// `policy`'s configuration.
fn imitated_val_samples(
    train: &Dataset,
    policy: &PolicyConfig,
) -> Vec<roamflow::stage1::samples::Sample> {
    let config = Stage1Config {
        policy: policy.clone(),
        val_samples: 24,
        ..Stage1Config::tiny()
    };
    roamflow::stage1::validation_samples(train, &config)
        .unwrap()
        .into_iter()
        .filter(|s| s.kind.imitated())
        .collect()
}

/// The offline metrics of `policy` on `samples` (2 candidates, a fixed seed).
fn offline_metrics(
    policy: &RoamFlowPolicy,
    train: &Dataset,
    samples: &[roamflow::stage1::samples::Sample],
) -> roamflow::stage1::OfflineMetrics {
    let config = Stage1Config::tiny();
    roamflow::stage1::evaluate(
        policy,
        train,
        &roamflow::stage1::distance_fields(train).unwrap(),
        samples,
        2,
        &config.target,
        config.robot_radius,
        8,
        &mut ChaCha8Rng::seed_from_u64(4),
    )
    .unwrap()
}

/// Trains `start` under `config` into `dir` and returns the trainer.
fn fit_from<'a>(
    config: Stage1Config,
    start: RoamFlowPolicy,
    train: &'a Dataset,
    device: &Device,
    dir: &Path,
) -> Stage1Trainer<'a> {
    let mut fit = Stage1Trainer::from_policy(config, start, train, None, device).unwrap();
    fit.run(dir, &Silent).unwrap();
    fit
}

/// Asserts that `loss` averaged over the steps from `late` on is below `factor` times its
/// average over the first `early` steps.
fn assert_falls(
    steps: &[StepRecord],
    loss: impl Fn(&StepRecord) -> f64,
    what: &str,
    [early, late]: [usize; 2],
    factor: f64,
) {
    let average = |r: &[StepRecord]| mean(&r.iter().map(&loss).collect::<Vec<_>>());
    let (before, after) = (average(&steps[..early]), average(&steps[late..]));
    assert!(after < factor * before, "{what} {before} -> {after}");
}

#[test]
fn tiny_stage1_learns_and_checkpoints_round_trip() {
    let (_turn, tmp, train, _) = tiny_run("e2e", 4);
    let val = collect_tiny(&tmp.path().join("val"), Split::Val, 2);

    let config = Stage1Config {
        max_steps: Some(60),
        val_samples: 16,
        ..Stage1Config::tiny()
    };
    let device = Device::flex().autodiff();
    let mut trainer = Stage1Trainer::new(config, &train, Some(&val), &device).unwrap();
    let out = tmp.path().join("run");
    let watcher = Recorder::default();
    let summary = trainer.run(&out, &watcher).unwrap();
    assert_eq!(summary.steps, 60);
    // The run reported its size, every step in order, the validation and its end.
    let events = watcher.0.into_inner().unwrap();
    assert_eq!(events.first(), Some(&Event::Start(60, 0)));
    let steps: Vec<u64> = events
        .iter()
        .filter_map(|e| match e {
            Event::Advance(done) => Some(*done),
            _ => None,
        })
        .collect();
    assert_eq!(steps, (1..=60).collect::<Vec<_>>());
    assert!(
        events
            .iter()
            .any(|e| matches!(e, Event::Note(l) if l.contains("val mf")))
    );
    assert_eq!(events.last(), Some(&Event::Finish));

    // The losses fall: the first ten steps against the last ten.
    let steps = &trainer.history().steps;
    let late = steps.len() - 10;
    assert_falls(steps, |s| s.loss, "total loss", [10, late], 0.6);
    assert_falls(steps, |s| s.meanflow_mse, "meanflow mse", [10, late], 0.9);
    // Validation ran at the end and its metrics are finite.
    let e = trainer
        .history()
        .epochs
        .last()
        .expect("a validation record");
    // Trajectory metrics on the held-out samples whose goals are imitated (most of 16).
    assert!(
        (8..=16).contains(&e.metrics.samples),
        "{} samples",
        e.metrics.samples
    );
    assert!(e.metrics.chosen_ade_m.is_finite() && e.metrics.best_ade_m <= e.metrics.chosen_ade_m);
    // The held-out MeanFlow error is the rows' mean over both target kinds, so it lies
    // between the fixed-target (r = t) part and the model-dependent (r != t) part.
    let (mf, fixed, dependent) = (
        e.val_meanflow_mse,
        e.val_meanflow_mse_fixed_target,
        e.val_meanflow_mse_model_target,
    );
    assert!(fixed.is_finite() && fixed > 0.0, "{fixed}");
    if dependent > 0.0 {
        let (lo, hi) = (fixed.min(dependent), fixed.max(dependent));
        assert!(
            mf >= lo * (1.0 - 1e-5) && mf <= hi * (1.0 + 1e-5),
            "{mf} outside [{lo}, {hi}]"
        );
    } else {
        assert!((mf - fixed).abs() <= 1e-5 * fixed, "{mf} vs {fixed}");
    }
    for f in [
        "checkpoint/model.bpk",
        "checkpoint/state.json",
        "checkpoint/optimizer.bin",
        "checkpoint/evaluator_optimizer.bin",
        "policy.rfp",
        "train.csv",
        "val.csv",
        "curves.png",
        "metrics.json",
    ] {
        assert!(out.join(f).is_file(), "{f} written");
    }
    let csv = std::fs::read_to_string(out.join("train.csv")).unwrap();
    assert_eq!(csv.lines().count(), 61, "a header and one row per step");
    // The tables read back as the records they were written from.
    let rows: Vec<StepRecord> = roamflow::table::read_csv(&out.join("train.csv")).unwrap();
    assert_eq!(&rows, &trainer.history().steps);
    let val: Vec<roamflow::stage1::ValRow> =
        roamflow::table::read_csv(&out.join("val.csv")).unwrap();
    assert_eq!(val.len(), trainer.history().epochs.len());
    assert_eq!(
        val.last().map(|r| (r.step, r.chosen_ade_m)),
        Some((e.step, e.metrics.chosen_ade_m))
    );

    // Checkpoint round trip: the same seed gives identical actions.
    let policy = trainer.into_policy();
    let path = tmp.path().join("policy.rfp");
    policy.save(&path).unwrap();
    let loaded = RoamFlowPolicy::load(&path, &Device::flex()).unwrap();
    let (view, goal) = frame_and_goal(&train, 0, 0);
    let obs = view.observation();
    let frame = &train.trajectories[0].frames[0];
    let a = act_seeded(&policy, &obs, goal, 8);
    let b = act_seeded(&loaded, &obs, goal, 8);
    assert_eq!(a, b);
    assert_eq!(a.candidates.len(), 8);
    assert!(
        a.candidates
            .iter()
            .flatten()
            .flatten()
            .all(|v| v.is_finite())
    );
    // The training checkpoint also loads as a policy, with the same weights, and so does
    // its model file alone (a burnpack policy file).
    let from_training = RoamFlowPolicy::load(out.join("checkpoint"), &Device::flex()).unwrap();
    let model_file =
        RoamFlowPolicy::load(out.join("checkpoint/model.bpk"), &Device::flex()).unwrap();
    for policy in [&from_training, &model_file] {
        let c = act_seeded(policy, &obs, goal, 8);
        assert_eq!(a, c);
    }
    // Prepared for inference (folded backbones): the same action up to float rounding.
    let fast = loaded.for_inference().unwrap();
    assert!(fast.is_folded());
    let f = fast
        .act(&obs, goal, 8, &mut ChaCha8Rng::seed_from_u64(5))
        .unwrap();
    assert_eq!(f.chosen, a.chosen);
    let close = |x: f32, y: f32| (x - y).abs() <= 1e-4 * (1.0 + y.abs());
    let (fc, ac) = (f.candidates.iter().flatten(), a.candidates.iter().flatten());
    assert!(
        fc.zip(ac)
            .all(|(p, q)| close(p[0], q[0]) && close(p[1], q[1]))
    );
    assert!(f.scores.iter().zip(&a.scores).all(|(x, y)| close(*x, *y)));
    assert!(close(f.distance, a.distance));
    let many = [goal, frame.rgb.as_slice()];
    let want = loaded.distances_to_many(&obs, &many).unwrap();
    let got = fast.distances_to_many(&obs, &many).unwrap();
    assert!(got.iter().zip(&want).all(|(x, y)| close(*x, *y)));

    // A checkpoint of another configuration is refused, naming what differs.
    let err = RoamFlowPolicy::load_expecting(&path, &PolicyConfig::small(), &Device::flex())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("encoder") && err.contains("policy.rfp"),
        "{err}"
    );
    // The policy file is burnpack: burn's own record reader loads it into a fresh policy of
    // the configuration its header names, with the same weights.
    let record = burn::store::ModuleRecord::load(&path).unwrap();
    let via_burn = loaded
        .config
        .init(&Device::flex())
        .unwrap()
        .try_load_record(record)
        .unwrap();
    // (Compared by name, shape and data: a load keeps the module's own parameter ids.)
    let tensors = |p: &RoamFlowPolicy| -> Vec<(String, Vec<usize>, Vec<u8>)> {
        let bytes = burn::tensor::Bytes::from_bytes_vec(p.weight_bytes().unwrap());
        burn_pack::Reader::from_bytes(bytes)
            .unwrap()
            .into_tensors()
            .unwrap()
            .into_iter()
            .map(|t| {
                (
                    t.name.clone(),
                    t.shape.to_vec(),
                    t.to_bytes().unwrap().to_vec(),
                )
            })
            .collect()
    };
    assert!(
        tensors(&via_burn) == tensors(&loaded),
        "burn's loader gives other weights"
    );
    // A damaged checkpoint is an error naming the file, not a panic.
    let mut bytes = std::fs::read(&path).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0xff;
    let broken = tmp.path().join("broken.rfp");
    std::fs::write(&broken, &bytes).unwrap();
    let err = RoamFlowPolicy::load(&broken, &Device::flex())
        .unwrap_err()
        .to_string();
    assert!(err.contains("broken.rfp"), "{err}");
    std::fs::write(&broken, &bytes[..n / 3]).unwrap();
    assert!(RoamFlowPolicy::load(&broken, &Device::flex()).is_err());
    // Weights-only checkpoints cannot be resumed.
    let err = Stage1Trainer::resume(&path, &train, None, &device)
        .err()
        .expect("refused")
        .to_string();
    assert!(err.contains("not resumable"), "{err}");

    // Bad observations are errors.
    let short = vec![0u8; 10];
    assert!(
        loaded
            .act(
                &Observation {
                    rgb: &short,
                    depth: &frame.depth_m()
                },
                goal,
                4,
                &mut ChaCha8Rng::seed_from_u64(0)
            )
            .is_err()
    );
    let mut nan_depth = frame.depth_m();
    nan_depth[3] = f32::NAN;
    assert!(
        loaded
            .act(
                &Observation {
                    rgb: &frame.rgb,
                    depth: &nan_depth
                },
                goal,
                4,
                &mut ChaCha8Rng::seed_from_u64(0)
            )
            .is_err()
    );
}

#[test]
fn snapshots_keep_the_weights_every_n_steps_and_the_last_is_the_final_policy() {
    let (_turn, tmp, train, device) = tiny_run("snapshots", 2);
    let config = Stage1Config {
        max_steps: Some(5),
        snapshot_every: 2,
        ..Stage1Config::tiny()
    };
    let mut trainer = Stage1Trainer::new(config, &train, None, &device).unwrap();
    let out = tmp.path().join("run");
    trainer.run(&out, &Silent).unwrap();
    // Steps 2 and 4 of 5, named so that they sort by step.
    let mut names: Vec<String> = std::fs::read_dir(out.join("snapshots"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["policy-step-000002.rfp", "policy-step-000004.rfp"]);
    assert_eq!(
        snapshot_path(&out, 4),
        out.join("snapshots/policy-step-000004.rfp")
    );
    let load = |p: std::path::PathBuf| RoamFlowPolicy::load(p, &Device::flex()).unwrap();
    let (two, four) = (load(snapshot_path(&out, 2)), load(snapshot_path(&out, 4)));
    // Each snapshot holds the weights of its step: training moved them in between.
    assert!(action_difference(&two, &four, &train) > 1e-4);

    // The snapshot of the last step is the final policy; a run without snapshots writes
    // none and reaches the same weights (snapshots do not change the run).
    let tmp2 = TempDir::new("snapshots-last");
    let config = Stage1Config {
        max_steps: Some(4),
        snapshot_every: 2,
        ..Stage1Config::tiny()
    };
    let mut with = Stage1Trainer::new(config.clone(), &train, None, &device).unwrap();
    with.run(tmp2.path().join("with"), &Silent).unwrap();
    let mut without = Stage1Trainer::new(
        Stage1Config {
            snapshot_every: 0,
            ..config
        },
        &train,
        None,
        &device,
    )
    .unwrap();
    without.run(tmp2.path().join("without"), &Silent).unwrap();
    assert!(!tmp2.path().join("without/snapshots").exists());
    let last = load(snapshot_path(tmp2.path().join("with"), 4));
    let final_policy = load(tmp2.path().join("with/policy.rfp"));
    assert_eq!(action_difference(&last, &final_policy, &train), 0.0);
    assert!(action_difference(without.policy(), &final_policy, &train) < 1e-4);
    // The first run's step-4 snapshot is this run's final policy too (same seed and data).
    assert!(action_difference(&four, &final_policy, &train) < 1e-4);
}

#[test]
fn resumed_run_equals_uninterrupted_run() {
    let (_turn, tmp, train, _) = tiny_run("resume", 2);
    for shards in [1, 2] {
        resumed_run_equals_uninterrupted_run_with(
            shards,
            &tmp.path().join(format!("{shards}")),
            &train,
        );
    }
}

fn resumed_run_equals_uninterrupted_run_with(shards: usize, tmp: &Path, train: &Dataset) {
    let config = Stage1Config {
        // Crosses an epoch boundary (a new sample order) after the resume point.
        max_steps: None,
        epochs: 2,
        shards,
        ..Stage1Config::tiny()
    };
    let device = Device::flex().autodiff();

    let mut straight = Stage1Trainer::new(config.clone(), train, None, &device).unwrap();
    let spe = straight.steps_per_epoch();
    let total = (spe + 4).min(straight.total_steps());
    let stop = spe - 3;
    assert!(stop > 0 && total > spe, "{spe} steps per epoch");
    straight.set_max_steps(Some(total));
    straight.run(tmp.join("straight"), &Silent).unwrap();

    let mut first = Stage1Trainer::new(config, train, None, &device).unwrap();
    first.set_max_steps(Some(stop));
    first.run(tmp.join("split"), &Silent).unwrap();
    let mut second =
        Stage1Trainer::resume(tmp.join("split/checkpoint"), train, None, &device).unwrap();
    drop(first);
    assert_eq!(second.steps_done(), stop);
    second.set_max_steps(Some(total));
    let watcher = Recorder::default();
    second.run(tmp.join("split"), &watcher).unwrap();
    // The resumed run reports where it started from.
    let events = watcher.0.into_inner().unwrap();
    assert_eq!(events[0], Event::Start(total as u64, stop as u64));
    assert_eq!(events[1], Event::Advance(stop as u64 + 1));

    // Same weights: identical actions from every part of the network (ParamIds differ
    // between the two runs, so the burnpack bytes are not compared).
    // Measured 0 in every run since the tests take turns on the device generator (before
    // that, concurrent tests gave differences up to 1.6). The bound leaves room for float
    // rounding only: a lost optimizer state, RNG stream, sample order or BatchNorm
    // statistic gives >= 1e-3.
    let max_diff = action_difference(straight.policy(), second.policy(), train);
    eprintln!("largest difference between the resumed and the uninterrupted run: {max_diff:e}");
    assert!(
        max_diff < 1e-4,
        "{shards} shard(s): resumed weights differ from the uninterrupted run by {max_diff}"
    );
    // The same curve. Flex's parallel reductions may round a reported loss differently in
    // the last bit from one run to the next (the weights above are bit-identical).
    let (x, y) = (&straight.history().steps, &second.history().steps);
    assert_eq!(x.len(), y.len());
    for (a, b) in x.iter().zip(y) {
        assert_eq!(a.step, b.step);
        assert!(
            (a.loss - b.loss).abs() <= 1e-6 * a.loss.abs().max(1.0),
            "step {}: {} vs {}",
            a.step,
            a.loss,
            b.loss
        );
    }
}

#[test]
fn a_decay_added_when_resuming_equals_a_run_planned_with_it() {
    let (_turn, tmp, train, device) = tiny_run("decay", 2);
    let (total, decay, stop) = (6, 3, 3);
    let config = Stage1Config {
        max_steps: Some(total),
        shards: 1,
        ..Stage1Config::tiny()
    };
    let lr = config.learning_rate;

    let mut planned = Stage1Trainer::new(
        Stage1Config {
            decay_steps: decay,
            ..config.clone()
        },
        &train,
        None,
        &device,
    )
    .unwrap();
    planned.run(tmp.path().join("planned"), &Silent).unwrap();
    // Constant, then from the full rate down to lr / 3 over the last three steps.
    let rates: Vec<f64> = planned
        .history()
        .steps
        .iter()
        .map(|s| s.learning_rate)
        .collect();
    let expected = [lr, lr, lr, lr, lr * 2.0 / 3.0, lr / 3.0];
    assert_eq!(rates.len(), expected.len());
    for (r, e) in rates.iter().zip(expected) {
        assert!(
            (r - e).abs() <= 1e-12 * e,
            "rates {rates:?}, expected {expected:?}"
        );
    }

    // Trained at a constant rate up to `stop`, then resumed with the decay.
    let mut first = Stage1Trainer::new(
        Stage1Config {
            max_steps: Some(stop),
            ..config.clone()
        },
        &train,
        None,
        &device,
    )
    .unwrap();
    first.run(tmp.path().join("split"), &Silent).unwrap();
    // What `train_il --resume` reads first, to load the data at the run's image size; a
    // policy file without the optimizers' state is not resumable.
    assert_eq!(
        Stage1Trainer::resumable_config(tmp.path().join("split/checkpoint")).unwrap(),
        *first.config()
    );
    assert!(Stage1Trainer::resumable_config(tmp.path().join("split/policy.rfp")).is_err());
    drop(first);
    let mut resumed =
        Stage1Trainer::resume(tmp.path().join("split/checkpoint"), &train, None, &device).unwrap();
    resumed.set_max_steps(Some(total));
    resumed.set_decay_steps(decay);
    resumed.run(tmp.path().join("split"), &Silent).unwrap();
    let diff = action_difference(planned.policy(), resumed.policy(), &train);
    assert!(
        diff < 1e-4,
        "the resumed decay differs from the planned one by {diff}"
    );
    // The decay is kept in the run's checkpoint, for a later resume.
    let again =
        Stage1Trainer::resume(tmp.path().join("split/checkpoint"), &train, None, &device).unwrap();
    assert_eq!(again.config().decay_steps, decay);

    // And it changed the run: the same steps at a constant rate end elsewhere.
    let mut constant = Stage1Trainer::new(config, &train, None, &device).unwrap();
    constant.run(tmp.path().join("constant"), &Silent).unwrap();
    let moved = action_difference(planned.policy(), constant.policy(), &train);
    assert!(
        moved > 1e-4,
        "the decay did not change the weights ({moved})"
    );
}

#[test]
fn evaluator_only_fits_a_depth_scan_evaluator_and_freezes_the_rest() {
    let (_turn, tmp, train, device) = tiny_run("evaluator-only", 4);
    let (base, trained) = tiny_trained(&train, &device, &tmp.path().join("first"), 10);

    // Only the evaluator and the scan may change on a trained policy.
    let scan = trained.config.clone().with_depth_scan(8);
    assert_eq!(scan.evaluator.cond_dim, trained.config.encoder.d_model + 8);
    let mut other = scan.clone();
    other.sampler_steps = 2;
    assert!(trained.clone().with_new_evaluator(other).is_err());
    let start = trained.clone().with_new_evaluator(scan.clone()).unwrap();

    let config = Stage1Config {
        policy: scan.clone(),
        evaluator_only: true,
        max_steps: Some(40),
        ..base
    };
    // The starting policy must match the configuration.
    assert!(
        Stage1Trainer::from_policy(config.clone(), trained.clone(), &train, None, &device).is_err()
    );
    let fit = fit_from(config, start, &train, &device, &tmp.path().join("fit"));
    let steps = &fit.history().steps;
    assert_falls(steps, |s| s.evaluator_loss, "evaluator loss", [10, 30], 0.7);
    assert!(
        steps
            .iter()
            .all(|s| s.meanflow_mse == 0.0 && s.distance_loss == 0.0)
    );
    let fitted = fit.into_policy();

    // Encoder and generator are untouched: the same candidates and distance, new scores.
    let (view, goal) = frame_and_goal(&train, 1, 4);
    let obs = view.observation();
    let a = trained
        .act(&obs, goal, 6, &mut ChaCha8Rng::seed_from_u64(3))
        .unwrap();
    let b = fitted
        .act(&obs, goal, 6, &mut ChaCha8Rng::seed_from_u64(3))
        .unwrap();
    assert_eq!(a.candidates, b.candidates);
    assert_eq!(a.distance, b.distance);
    assert_ne!(a.scores, b.scores);
    // The scan configuration travels with the checkpoint.
    let path = tmp.path().join("scan.rfp");
    fitted.save(&path).unwrap();
    let loaded = RoamFlowPolicy::load(&path, &Device::flex()).unwrap();
    assert_eq!(loaded.config.depth_scan.bins, 8);
    let c = loaded
        .act(&obs, goal, 6, &mut ChaCha8Rng::seed_from_u64(3))
        .unwrap();
    assert_eq!(b, c);
}

#[test]
fn goal_pose_target_trains_the_added_head_and_travels_with_the_checkpoint() {
    let (_turn, tmp, train, device) = tiny_run("goal-pose", 4);
    let base = Stage1Config {
        max_steps: Some(5),
        ..Stage1Config::tiny()
    };
    let mut first = Stage1Trainer::new(base.clone(), &train, None, &device).unwrap();
    first.run(tmp.path().join("first"), &Silent).unwrap();
    // Without the head (weight 0) no goal pose loss is recorded.
    assert!(
        first
            .history()
            .steps
            .iter()
            .all(|s| s.goal_pose_loss == 0.0)
    );
    let trained = first.into_policy();

    // A positive weight needs the head.
    // The goal mix before 2026-12-19 (half of the goals the final frame, a fixed target
    // per trajectory): the head's target is learnable in 60 tiny steps. With today's mix of
    // near subgoals the same drop takes longer; what this test checks is that the added
    // head trains and travels, not how fast a mix is learned.
    let without = Stage1Config {
        goal_pose_weight: 1.0,
        max_steps: Some(60),
        samples: roamflow::stage1::SampleConfig {
            final_goal_prob: 0.5,
            max_goal_strides: 20,
            ..base.samples.clone()
        },
        ..base
    };
    assert!(without.validate().is_err());
    let start = trained.clone().with_goal_pose_head();
    assert!(start.config.encoder.goal_pose_head);
    let (view, goal) = frame_and_goal(&train, 1, 4);
    let obs = view.observation();
    // Adding the head changes nothing else.
    let a = act_seeded(&trained, &obs, goal, 4);
    let b = act_seeded(&start, &obs, goal, 4);
    assert_eq!(a, b);
    assert!(trained.goal_poses(&[obs], &[goal]).is_err());

    let config = Stage1Config {
        policy: start.config.clone(),
        ..without
    };
    let fit = fit_from(config, start, &train, &device, &tmp.path().join("fit"));
    let steps = &fit.history().steps;
    assert_falls(steps, |s| s.goal_pose_loss, "goal pose loss", [10, 45], 0.7);
    let fitted = fit.into_policy();
    let path = tmp.path().join("goal-pose.rfp");
    fitted.save(&path).unwrap();
    let loaded = RoamFlowPolicy::load(&path, &Device::flex()).unwrap();
    assert!(loaded.config.encoder.goal_pose_head);
    assert_eq!(
        loaded.goal_poses(&[obs], &[goal]).unwrap(),
        fitted.clone().valid().goal_poses(&[obs], &[goal]).unwrap()
    );

    // The offline bearing figures: the guesses "straight ahead", "the expert's last
    // waypoint" and "the true heading of the goal view", by hand, over the goals at least
    // a tenth of the head's range away; the policy's own estimates are angles.
    let samples = imitated_val_samples(&train, &fitted.config);
    let m = offline_metrics(&fitted.valid(), &train, &samples);
    let gap = |a: f32, b: f32| {
        let d = (a - b).rem_euclid(std::f32::consts::TAU);
        d.min(std::f32::consts::TAU - d).to_degrees() as f64
    };
    let (mut ahead, mut expert, mut true_heading) = (vec![], vec![], vec![]);
    for s in &samples {
        let Some(t) = s.goal_pose else { continue };
        if t[0].hypot(t[1]) < 0.1 {
            continue;
        }
        let bearing = t[1].atan2(t[0]);
        let w = s.waypoints.last().unwrap();
        ahead.push(gap(0.0, bearing));
        expert.push(gap(w[1].atan2(w[0]), bearing));
        true_heading.push(gap(t[3].atan2(t[2]), bearing));
    }
    assert!(!ahead.is_empty(), "some goals are away from the robot");
    for (figure, by_hand) in [
        (m.goal_bearing_error_ahead_deg, mean(&ahead)),
        (m.goal_bearing_from_expert_deg, mean(&expert)),
        (m.goal_bearing_from_true_heading_deg, mean(&true_heading)),
    ] {
        assert!(
            (figure - by_hand).abs() < 1e-3,
            "{figure} vs {by_hand}: {m:?}"
        );
    }
    for estimate in [
        m.goal_bearing_error_deg,
        m.goal_bearing_from_heading_deg,
        m.goal_bearing_from_plans_deg,
        m.goal_bearing_from_mean_plan_deg,
    ] {
        assert!((0.0..=180.0).contains(&estimate), "{m:?}");
    }
}

#[test]
fn waypoint_headings_train_from_a_trained_policy_and_travel_with_the_checkpoint() {
    let (_turn, tmp, train, device) = tiny_run("headings", 4);
    let (base, trained) = tiny_trained(&train, &device, &tmp.path().join("first"), 5);
    let (view, goal) = frame_and_goal(&train, 1, 4);
    let obs = view.observation();
    let plain = trained.clone().valid();
    let plain = plain.act(&obs, goal, 2, &mut ChaCha8Rng::seed_from_u64(1));
    assert!(plain.unwrap().headings.is_none());

    let start = trained.clone().with_headings().unwrap();
    assert!(start.config.actions.heading);
    assert_eq!(start.config.generator.action_dim, 4);
    let config = Stage1Config {
        policy: start.config.clone(),
        max_steps: Some(100),
        ..base
    };
    let fit = fit_from(config, start, &train, &device, &tmp.path().join("fit"));
    // The heading channels start at zero, so the first one-step samples' headings are
    // the noise's; after training they follow the expert's.
    let fitted = fit.into_policy().valid();
    let error = |policy: &RoamFlowPolicy| {
        let trajectory = &train.trajectories[1];
        let actions = &policy.config.actions;
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let frames: Vec<usize> = (0..trajectory.poses.len() - 1).step_by(3).collect();
        let total: f32 = frames
            .iter()
            .map(|&k| {
                let (view, goal) = frame_and_goal(&train, 1, k);
                let obs = view.observation();
                let action = policy.act(&obs, goal, 1, &mut rng).unwrap();
                let expert = actions.future_headings(&trajectory.poses, k).unwrap();
                let predicted = action.chosen_headings().unwrap();
                predicted
                    .iter()
                    .zip(&expert)
                    .map(|(p, e)| roamflow_world::wrap_angle(p - e).abs())
                    .sum::<f32>()
                    / expert.len() as f32
            })
            .sum();
        total / frames.len() as f32
    };
    let before = error(&trained.clone().with_headings().unwrap().valid());
    let after = error(&fitted);
    assert!(
        after < 0.85 * before,
        "heading error {before} -> {after} rad"
    );
    let action = act_seeded(&fitted, &obs, goal, 3);
    let headings = action
        .headings
        .as_ref()
        .expect("a heading policy predicts headings");
    assert_eq!(headings.len(), 3);
    assert!(headings.iter().all(|h| {
        h.len() == 8
            && h.iter()
                .all(|a| a.is_finite() && a.abs() <= std::f32::consts::PI)
    }));
    assert_eq!(
        action.chosen_headings(),
        Some(headings[action.chosen].as_slice())
    );
    assert!(action.candidates.iter().all(|c| c.len() == 8));

    // The offline metrics score the headings against the expert's and against the
    // guess "no turn"; a policy without headings gets NaN.
    let samples = imitated_val_samples(&train, &fitted.config);
    let offline = |policy: &RoamFlowPolicy| offline_metrics(policy, &train, &samples);
    let m = offline(&fitted);
    // The "no turn" guess is the mean size of the expert's heading change, by hand.
    let expert: Vec<f64> = samples
        .iter()
        .flat_map(|s| {
            let poses = &train.trajectories[s.index.trajectory].poses;
            fitted
                .config
                .actions
                .future_headings(poses, s.index.frame)
                .unwrap()
        })
        .map(|h| h.abs().to_degrees() as f64)
        .collect();
    assert!(
        (m.waypoint_heading_error_still_deg - mean(&expert)).abs() < 1e-3,
        "{m:?}"
    );
    let turned: Vec<f64> = expert.iter().copied().filter(|&h| h > 30.0).collect();
    assert!(!turned.is_empty(), "the tiny demonstrations turn");
    assert_eq!(m.turned_waypoints, turned.len());
    assert!((m.turned_heading_error_still_deg - mean(&turned)).abs() < 1e-3);
    // The trained headings beat the noise they started from (their error, not the guess).
    assert!(m.waypoint_heading_error_deg < 80.0, "{m:?}");
    assert!(
        offline(&trained.clone().valid())
            .waypoint_heading_error_deg
            .is_nan()
    );

    let path = tmp.path().join("headings.rfp");
    fitted.save(&path).unwrap();
    let loaded = RoamFlowPolicy::load(&path, &Device::flex()).unwrap();
    assert!(loaded.config.actions.heading);
    assert_eq!(act_seeded(&loaded, &obs, goal, 3), action);

    // Headings are RoamFlow's only: a baseline's configuration with them is an error.
    let ddpm = PolicyConfig::tiny()
        .with_method(GeneratorMethod::Ddpm(DdpmConfig::default()))
        .with_headings();
    let err = ddpm.validate().unwrap_err().to_string();
    assert!(err.contains("heading"), "{err}");
}

#[test]
fn global_gradient_clipping_is_an_option_that_changes_the_steps() {
    let (_turn, _tmp, train, device) = tiny_run("clip", 2);
    let run = |global: bool| {
        let config = Stage1Config {
            max_steps: Some(3),
            grad_clip_norm: Some(0.05),
            grad_clip_global: global,
            ..Stage1Config::tiny()
        };
        let mut trainer = Stage1Trainer::new(config, &train, None, &device).unwrap();
        let losses: Vec<f64> = (0..3).map(|_| trainer.step().unwrap().loss).collect();
        assert!(losses.iter().all(|l| l.is_finite()), "{losses:?}");
        losses
    };
    let per_tensor = run(false);
    let global = run(true);
    // The first loss comes before any update; the later ones see the clipped steps.
    assert_eq!(per_tensor[0], global[0]);
    assert_ne!(per_tensor[2], global[2]);
    // Not set, it reads as off: old checkpoints' configurations keep their behaviour.
    let old: Stage1Config = serde_json::from_str("{}").unwrap();
    assert!(!old.grad_clip_global);
}

/// The encoder's training kernels (`roamflow_encoder::training_ops`) are a faster path to
/// the same numbers: a few tiny Stage I steps give burn's losses within float tolerance.
#[test]
fn training_kernels_give_the_losses_of_burns_ops() {
    let (_turn, _tmp, train, device) = tiny_run("kernels", 2);
    let run = |burn_ops: bool| {
        let config = Stage1Config {
            max_steps: Some(4),
            ..Stage1Config::tiny()
        };
        let mut trainer = Stage1Trainer::new(config, &train, None, &device).unwrap();
        let mut step = || {
            let r = trainer.step().unwrap();
            [r.loss, r.meanflow_loss, r.distance_loss, r.evaluator_loss]
        };
        (0..4)
            .map(|_| {
                if burn_ops {
                    roamflow_encoder::training_ops::with_burn_ops(&mut step)
                } else {
                    step()
                }
            })
            .collect::<Vec<_>>()
    };
    let (kernels, reference) = (run(false), run(true));
    for (i, (k, r)) in kernels.iter().zip(&reference).enumerate() {
        for (a, b) in k.iter().zip(r) {
            assert!(
                (a - b).abs() <= 2e-3 * (1.0 + b.abs()),
                "step {i}: {k:?} against burn's {r:?}"
            );
        }
    }
}

/// The goal image reaches the imitation target through the goal backbone: one step of the
/// MeanFlow loss alone (every other loss weighted 0) moves that backbone's weights.
#[test]
fn meanflow_loss_alone_trains_the_goal_backbone() {
    let (_turn, _tmp, train, device) = tiny_run("goal-grad", 2);
    let config = Stage1Config {
        max_steps: Some(1),
        distance_weight: 0.0,
        evaluator_weight: 0.0,
        evaluator_ranking_weight: 0.0,
        goal_pose_weight: 0.0,
        // Weight decay would move every weight with or without a gradient.
        weight_decay: 0.0,
        ..Stage1Config::tiny()
    };
    let mut trainer = Stage1Trainer::new(config, &train, None, &device).unwrap();
    let weights = |t: &Stage1Trainer| -> Vec<f32> {
        let goal = &t.policy().encoder.goal;
        [goal.stem.conv.weight.val(), goal.head.conv.weight.val()]
            .into_iter()
            .flat_map(|w| w.into_data().convert::<f32>().try_to_vec::<f32>().unwrap())
            .collect()
    };
    let before = weights(&trainer);
    let step = trainer.step().unwrap();
    assert!(step.meanflow_loss > 0.0 && step.meanflow_loss.is_finite());
    let after = weights(&trainer);
    let moved = before.iter().zip(&after).filter(|(a, b)| a != b).count();
    assert!(
        moved * 2 > before.len(),
        "{moved} of {} goal-backbone weights moved",
        before.len()
    );
}

#[test]
fn baseline_generators_train_through_stage1_and_their_checkpoints_name_them() {
    let (_turn, tmp, train, _) = tiny_run("baselines", 2);
    let (view, goal) = frame_and_goal(&train, 0, 0);
    let obs = view.observation();
    for name in ["nomad", "flownav"] {
        let method: GeneratorMethod = name.parse().unwrap();
        let mut config = Stage1Config {
            max_steps: Some(4),
            ..Stage1Config::tiny()
        };
        config.policy.method = method.clone();
        let device = Device::flex().autodiff();
        let mut trainer = Stage1Trainer::new(config, &train, None, &device).unwrap();
        let out = tmp.path().join(name);
        trainer.run(&out, &Silent).unwrap();
        // The generator's loss is the baseline's own: a regression onto the noise (DDPM)
        // or the velocity (flow matching), of order one at the start.
        for s in &trainer.history().steps {
            assert!(
                s.meanflow_mse.is_finite() && s.meanflow_mse > 0.05,
                "{name}: generator mse {}",
                s.meanflow_mse
            );
        }
        let loaded = RoamFlowPolicy::load(out.join("policy.rfp"), &Device::flex()).unwrap();
        assert_eq!(
            loaded.config.method, method,
            "{name}: the checkpoint names it"
        );
        let a = loaded
            .act(&obs, goal, 4, &mut ChaCha8Rng::seed_from_u64(3))
            .unwrap();
        assert_eq!(a.candidates.len(), 4);
        assert!(
            a.candidates
                .iter()
                .flatten()
                .flatten()
                .all(|v| v.is_finite())
        );

        // One distillation round from it: the student's method, deterministic by seed.
        let config = DistillConfig {
            steps: 2,
            batch_size: 4,
            ..DistillConfig::default()
        };
        let device = Device::flex().autodiff();
        let (student, records) = distill(&loaded, &train, &config, &device, |_| {}).unwrap();
        assert_eq!(records.len(), 2);
        assert!(records.iter().all(|r| r.loss.is_finite()));
        let expected = match name {
            "nomad" => GeneratorMethod::DdpmDistilled(DdpmConfig {
                sampler: DdpmSampler::DdimLevels(vec![10, 8, 6, 4, 2, 0]),
                ..DdpmConfig::default()
            }),
            _ => GeneratorMethod::FlowMatchingDistilled(FlowMatchingConfig { steps: 1 }),
        };
        assert_eq!(student.config.method, expected, "{name}'s student");
        let (again, _) = distill(&loaded, &train, &config, &device, |_| {}).unwrap();
        let act = |p: &RoamFlowPolicy| {
            p.act(&obs, goal, 4, &mut ChaCha8Rng::seed_from_u64(3))
                .unwrap()
        };
        let b = act(&student);
        assert_eq!(
            b,
            act(&again),
            "{name}: the same seed gives the same student"
        );
        assert!(
            b.candidates
                .iter()
                .flatten()
                .flatten()
                .all(|v| v.is_finite())
        );
        // Only the generator trains: the encoder's distance head reads the same.
        assert_eq!(
            b.distance, a.distance,
            "{name}: the encoder is the teacher's"
        );
        // A student is not trained by Stage I's objective.
        let mut stage1 = Stage1Config::tiny();
        stage1.policy = student.config.clone();
        assert!(stage1.validate().is_err());
    }
    // MeanFlow has nothing to distill.
    let meanflow = PolicyConfig::tiny().init(&Device::flex()).unwrap();
    let err = distill(
        &meanflow,
        &train,
        &DistillConfig::default(),
        &Device::flex().autodiff(),
        |_| {},
    )
    .map(|_| ())
    .expect_err("a one-step generator is refused")
    .to_string();
    assert!(err.contains("nothing to distill"), "{err}");
    // A configuration written before the field existed is RoamFlow's MeanFlow.
    let mut value = serde_json::to_value(PolicyConfig::tiny()).unwrap();
    value.as_object_mut().unwrap().remove("method");
    let old: PolicyConfig = serde_json::from_value(value).unwrap();
    assert_eq!(old.method, GeneratorMethod::MeanFlow);
    assert!("diffusion".parse::<GeneratorMethod>().is_err());
}

#[test]
fn navdp_trains_a_goal_blind_critic_on_its_own_labels() {
    let (_turn, tmp, train, _) = tiny_run("navdp", 2);
    let mut config = Stage1Config {
        max_steps: Some(3),
        ..Stage1Config::tiny()
    };
    config.policy = config.policy.clone().with_method("navdp".parse().unwrap());
    // A negative yaw out of range is a configuration error, not a panic in training.
    let mut bad = config.policy.clone();
    if let GeneratorMethod::NavDp(c) = &mut bad.method {
        c.negative_max_yaw_deg = f32::INFINITY;
    }
    let err = bad.validate().unwrap_err();
    assert!(err.to_string().contains("negative_max_yaw_deg"), "{err}");
    // The critic sees the depth scan (32 bins where none was asked for) and no C_t.
    assert_eq!(config.policy.depth_scan.bins, 32);
    assert_eq!(config.policy.evaluator.cond_dim, 32);
    let device = Device::flex().autodiff();
    let mut trainer = Stage1Trainer::new(config, &train, None, &device).unwrap();
    let out = tmp.path().join("run");
    trainer.run(&out, &Silent).unwrap();
    for s in &trainer.history().steps {
        assert!(
            s.evaluator_loss.is_finite() && s.evaluator_loss > 0.0,
            "{s:?}"
        );
        assert_eq!(
            s.evaluator_ranking_loss, 0.0,
            "NavDP's critic loss is the MSE alone"
        );
    }
    let policy = RoamFlowPolicy::load(out.join("policy.rfp"), &Device::flex()).unwrap();
    assert_eq!(policy.config.method.method_name(), "navdp");
    // Goal-blind: the same observation and trajectories score the same whatever the goal.
    let (view, _) = frame_and_goal(&train, 0, 0);
    let obs = view.observation();
    let inference = policy.unfolded();
    let goals = [
        &train.trajectories[0].goal_frame().unwrap().rgb,
        &train.trajectories[1].frames[3].rgb,
    ];
    let trajectories = burn::tensor::Tensor::<4>::ones([1, 3, 8, 2], &Device::flex());
    let scores: Vec<Vec<f32>> = goals
        .iter()
        .map(|g| {
            let context = inference.context(&[obs], &[g.as_slice()]).unwrap();
            policy
                .score_candidates(context, &[obs], trajectories.clone())
                .unwrap()
        })
        .collect();
    assert_eq!(scores[0], scores[1]);
    let a = policy
        .act(&obs, goals[0], 4, &mut ChaCha8Rng::seed_from_u64(1))
        .unwrap();
    assert_eq!(
        a.chosen,
        roamflow_evaluator::select_best(&a.scores).unwrap().index
    );
}

#[test]
fn navidiffusor_trains_exactly_as_nomads_ddpm_on_the_rgbd_encoder() {
    // Its guidance acts at inference only: NoMaD's DDPM on the same (RGB-D) encoder, with
    // the same data and seed, gives the same run.
    let (_turn, tmp, train, _) = tiny_run("navidiffusor", 2);
    let losses = |name: &str, depth: bool| {
        let mut config = Stage1Config {
            max_steps: Some(3),
            ..Stage1Config::tiny()
        };
        config.policy = config.policy.clone().with_method(name.parse().unwrap());
        config.policy.encoder.depth = depth;
        let device = Device::flex().autodiff();
        let mut trainer = Stage1Trainer::new(config, &train, None, &device).unwrap();
        trainer.run(tmp.path().join(name), &Silent).unwrap();
        trainer
            .history()
            .steps
            .iter()
            .map(|s| (s.loss, s.meanflow_mse, s.evaluator_loss))
            .collect::<Vec<_>>()
    };
    let nomad_rgbd = losses("nomad", true);
    assert_eq!(nomad_rgbd.len(), 3);
    assert_eq!(losses("navidiffusor", true), nomad_rgbd);
}

#[test]
fn navibridger_trains_its_bridge_from_a_straight_line_ahead_on_rgb_only() {
    let (_turn, tmp, train, _) = tiny_run("navibridger", 2);
    let mut config = Stage1Config {
        max_steps: Some(3),
        ..Stage1Config::tiny()
    };
    config.policy = config
        .policy
        .clone()
        .with_method("navibridger".parse().unwrap());
    assert!(!config.policy.encoder.depth);
    // The prior is the straight line ahead in the policy's own action units: decoded, its
    // mean is 0.75 spacings forward per waypoint and nothing sideways.
    let GeneratorMethod::NaviBridger(bridge) = &config.policy.method else {
        panic!("{:?}", config.policy.method)
    };
    let mean = bridge.prior.mean.clone();
    let actions = &config.policy.actions;
    let line = actions.decode(&mean.repeat(actions.horizon)).unwrap();
    let step = roamflow::policy::NAVIBRIDGER_PRIOR_SPEED * actions.spacing_m;
    for (k, p) in line.iter().enumerate() {
        assert!((p[0] - (k + 1) as f32 * step).abs() < 1e-5, "{line:?}");
        assert!(p[1].abs() < 1e-6, "{line:?}");
    }
    let device = Device::flex().autodiff();
    let mut trainer = Stage1Trainer::new(config, &train, None, &device).unwrap();
    let out = tmp.path().join("run");
    trainer.run(&out, &Silent).unwrap();
    assert!(
        trainer
            .history()
            .steps
            .iter()
            .all(|s| s.meanflow_mse.is_finite())
    );
    let policy = RoamFlowPolicy::load(out.join("policy.rfp"), &Device::flex()).unwrap();
    assert_eq!(policy.config.method.method_name(), "navibridger");
    let (view, goal) = frame_and_goal(&train, 0, 0);
    let obs = view.observation();
    let a = policy
        .act(&obs, goal, 1, &mut ChaCha8Rng::seed_from_u64(1))
        .unwrap();
    assert_eq!(a.candidates.len(), 1);
    assert!(
        a.candidates[0]
            .iter()
            .all(|p| p[0].is_finite() && p[1].is_finite())
    );
}

#[test]
fn nomad_runs_on_rgb_only_and_older_checkpoints_keep_their_depth_backbone() {
    // Building a policy draws from the device RNG too: take turns with the training tests.
    let _turn = DEVICE_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let tmp = TempDir::new("no-depth");
    let config = PolicyConfig::tiny().with_method("nomad".parse().unwrap());
    assert!(!config.encoder.depth);
    assert!(
        PolicyConfig::tiny()
            .with_method("flownav".parse().unwrap())
            .encoder
            .depth
    );
    let policy = config.init(&Device::flex()).unwrap();
    let counts = policy.encoder.param_counts();
    assert_eq!(counts.depth_backbone, 0);
    assert!(counts.rgb_backbone > 0);
    let [h, w] = config.image_size();
    let rgb = vec![120u8; h * w * 3];
    let goal = vec![60u8; h * w * 3];
    let near = vec![0.5f32; h * w];
    let far = vec![4.0f32; h * w];
    // The depth image changes nothing: on burn's ops and on the folded backbones alike.
    for inference in [policy.unfolded(), policy.for_inference().unwrap()] {
        let context = |depth: &[f32]| {
            let obs = Observation { rgb: &rgb, depth };
            roamflow_meanflow::util::to_vec(inference.context(&[obs], &[&goal]).unwrap()).unwrap()
        };
        assert_eq!(context(&near), context(&far));
    }
    // The RGB-D encoder does see it.
    let rgbd = PolicyConfig::tiny().init(&Device::flex()).unwrap();
    let context = |depth: &[f32]| {
        let obs = Observation { rgb: &rgb, depth };
        roamflow_meanflow::util::to_vec(rgbd.unfolded().context(&[obs], &[&goal]).unwrap()).unwrap()
    };
    assert_ne!(context(&near), context(&far));
    // It round-trips.
    let path = tmp.path().join("nomad.rfp");
    policy.save(&path).unwrap();
    let back = RoamFlowPolicy::load(&path, &Device::flex()).unwrap();
    assert!(!back.config.encoder.depth && back.encoder.depth.is_none());
    // A file as the checkpoint shipped until session 19 was: the older container layout
    // (not burnpack), written before the encoder's `depth`, the generator's `method` and the
    // actions' `heading` existed. It loads with its depth backbone, as MeanFlow, without
    // headings.
    let old = tmp.path().join("before-the-fields.rfp");
    rgbd.save(&old).unwrap();
    let file = roamflow::checkpoint::read(&old).unwrap();
    let mut header: serde_json::Value = serde_json::from_str(&file.header).unwrap();
    let mut remove = |part: &str, field: &str| {
        let object = if part.is_empty() {
            &mut header["config"]
        } else {
            &mut header["config"][part]
        };
        let removed = object
            .as_object_mut()
            .expect("a configuration is a JSON object")
            .remove(field);
        assert!(removed.is_some(), "the header has no config.{part}.{field}");
    };
    remove("encoder", "depth");
    remove("", "method");
    remove("actions", "heading");
    roamflow::checkpoint::write(&old, &header.to_string(), &[&rgbd.weight_bytes().unwrap()])
        .unwrap();
    assert!(std::fs::read(&old).unwrap().starts_with(b"RFLOWCKP"));
    let loaded = RoamFlowPolicy::load(&old, &Device::flex()).unwrap();
    assert!(loaded.config.encoder.depth && loaded.encoder.depth.is_some());
    assert_eq!(loaded.config, rgbd.config);
}

#[test]
fn branch_goal_use_compares_the_plans_toward_sibling_goals_from_one_view() {
    use roamflow::stage1::branch_goal_use;
    let (_turn, _tmp, mut train, _device) = tiny_run("branch-goal-use", 2);
    let policy = PolicyConfig::tiny().init(&Device::flex()).unwrap().valid();
    // No shared start, no figure.
    assert!(branch_goal_use(&policy, &train, 3, 0).unwrap().is_none());
    // A sibling of trajectory 0 along the same poses: with the same goal as well, the goal
    // changes nothing (the same noise toward both).
    let twin = train.trajectories[0].clone();
    train.trajectories.push(twin);
    let same = branch_goal_use(&policy, &train, 3, 0).unwrap().unwrap();
    assert_eq!((same.branch_points, same.demonstrations), (1, 2));
    assert_eq!(same.own_goal_ade_m, same.sibling_goal_ade_m);
    assert_eq!((same.plan_spread_m, same.expert_spread_m), (0.0, 0.0));
    assert!(same.own_goal_ade_m > 0.0);
    // With another goal image (trajectory 1's last frame), the same view's plans move.
    let last = train.trajectories[1].frames.last().unwrap().clone();
    *train
        .trajectories
        .last_mut()
        .unwrap()
        .frames
        .last_mut()
        .unwrap() = last;
    let moved = branch_goal_use(&policy, &train, 3, 0).unwrap().unwrap();
    assert_eq!(moved.expert_spread_m, 0.0, "the same demonstrated path");
    assert!(moved.plan_spread_m > 0.0, "{moved:?}");
    assert_ne!(moved.own_goal_ade_m, moved.sibling_goal_ade_m);
    // The same seed, the same figures.
    assert_eq!(
        branch_goal_use(&policy, &train, 3, 0).unwrap().unwrap(),
        moved
    );
    // A sibling that goes another way (trajectory 1's path from trajectory 0's first
    // pose and view): the demonstrations' spread is their waypoints' ADE, by hand.
    train.trajectories.pop();
    let mut other = train.trajectories[1].clone();
    other.poses[0] = train.trajectories[0].poses[0];
    other.frames[0] = train.trajectories[0].frames[0].clone();
    train.trajectories.push(other);
    let apart = branch_goal_use(&policy, &train, 3, 0).unwrap().unwrap();
    let actions = &policy.config.actions;
    let a = actions
        .future_waypoints(&train.trajectories[0].poses, 0)
        .unwrap();
    let b = actions
        .future_waypoints(&train.trajectories.last().unwrap().poses, 0)
        .unwrap();
    let by_hand = a
        .iter()
        .zip(&b)
        .map(|(p, q)| ((p[0] - q[0]) as f64).hypot((p[1] - q[1]) as f64))
        .sum::<f64>()
        / a.len() as f64;
    assert!(by_hand > 0.05, "the paths differ: {by_hand}");
    assert!(
        (apart.expert_spread_m - by_hand).abs() < 1e-5,
        "{apart:?} vs {by_hand}"
    );
}

#[test]
fn branch_repeats_draw_the_frames_near_a_shared_start_more_often_and_only_them() {
    use roamflow::stage1::samples::{SampleConfig, sample_indices, training_indices};
    let (_turn, _tmp, mut train, _device) = tiny_run("branch-repeats", 2);
    let stride = 5;
    let on = SampleConfig {
        branch_repeats: 3,
        branch_strides: 1,
        ..SampleConfig::default()
    };
    // The tiny demonstrations start apart: nothing repeats.
    assert_eq!(
        training_indices(&train, &on, stride),
        sample_indices(&train)
    );
    // A second trajectory from the first one's start (as `collect --nearby-goals-from`
    // writes them): the first stride of both is drawn 1 + 3 times, nothing else more.
    let copy = train.trajectories[0].clone();
    train.trajectories.push(copy);
    let branched = [0, train.trajectories.len() - 1];
    let drawn = training_indices(&train, &on, stride);
    for index in sample_indices(&train) {
        let copies = drawn.iter().filter(|&&d| d == index).count();
        let near_start = branched.contains(&index.trajectory) && index.frame < stride;
        assert_eq!(copies, if near_start { 4 } else { 1 }, "{index:?}");
    }
    assert_eq!(drawn.len(), sample_indices(&train).len() + 2 * stride * 3);
}

#[test]
fn turn_repeats_draw_the_turning_frames_more_often_and_only_them() {
    use roamflow::stage1::samples::{
        SampleConfig, TURN_LOOKAHEAD_STRIDES, sample_indices, training_indices,
    };
    let (_turn, _tmp, train, device) = tiny_run("turn-repeats", 2);
    let stride = 5;
    let off = SampleConfig::default();
    assert_eq!(
        training_indices(&train, &off, stride),
        sample_indices(&train)
    );
    let on = SampleConfig {
        turn_repeats: 2,
        ..SampleConfig::default()
    };
    let drawn = training_indices(&train, &on, stride);
    let mut turning = 0;
    for index in sample_indices(&train) {
        let poses = &train.trajectories[index.trajectory].poses;
        let later = poses[(index.frame + stride * TURN_LOOKAHEAD_STRIDES).min(poses.len() - 1)];
        let turn = roamflow_world::wrap_angle(later.yaw - poses[index.frame].yaw)
            .abs()
            .to_degrees();
        let copies = drawn.iter().filter(|&&d| d == index).count();
        assert_eq!(
            copies,
            if turn > 45.0 { 3 } else { 1 },
            "{index:?} turns {turn}°"
        );
        turning += usize::from(turn > 45.0);
    }
    // The expert turns in place at the start of its episodes: some frames turn.
    assert!(turning > 0);
    assert_eq!(drawn.len(), sample_indices(&train).len() + 2 * turning);
    // The trainer's epoch is the repeated set.
    let config = Stage1Config {
        samples: on,
        ..Stage1Config::tiny()
    };
    let trainer = Stage1Trainer::new(config.clone(), &train, None, &device).unwrap();
    assert_eq!(trainer.steps_per_epoch(), drawn.len() / config.batch_size);
    // A bad threshold is refused.
    let bad = SampleConfig {
        turn_threshold_deg: 200.0,
        ..SampleConfig::default()
    };
    assert!(bad.validate().is_err());
    let too_many = SampleConfig {
        turn_repeats: usize::MAX,
        ..SampleConfig::default()
    };
    assert!(too_many.validate().is_err());
}

/// The largest difference between two policies' actions (candidates and scores) on one
/// frame with the same noise.
fn action_difference(a: &RoamFlowPolicy, b: &RoamFlowPolicy, data: &Dataset) -> f32 {
    let (view, goal) = frame_and_goal(data, 1, 5);
    let obs = view.observation();
    let act = |p: &RoamFlowPolicy| {
        p.clone()
            .valid()
            .act(&obs, goal, 8, &mut ChaCha8Rng::seed_from_u64(3))
            .unwrap()
    };
    let (a, b) = (act(a), act(b));
    a.candidates
        .iter()
        .flatten()
        .flatten()
        .zip(b.candidates.iter().flatten().flatten())
        .map(|(x, y)| (x - y).abs())
        .chain(a.scores.iter().zip(&b.scores).map(|(x, y)| (x - y).abs()))
        .fold(0.0f32, f32::max)
}

/// Every float tensor of `policy` (parameters and BatchNorm running averages), in module
/// order.
fn all_weights(policy: &RoamFlowPolicy) -> Vec<Vec<f32>> {
    struct Collect(Vec<Vec<f32>>);
    impl burn::module::ModuleVisitor for Collect {
        fn visit_float<const D: usize>(
            &mut self,
            param: &burn::module::Param<burn::tensor::Tensor<D>>,
        ) {
            self.0.push(
                param
                    .val()
                    .into_data()
                    .convert::<f32>()
                    .try_to_vec::<f32>()
                    .unwrap(),
            );
        }
    }
    let mut c = Collect(Vec::new());
    policy.clone().valid().visit(&mut c);
    c.0
}

/// A policy trained at one resolution carries every weight to another (its backbones pool
/// globally), runs there and only there, and fine-tunes on data of the new size.
#[test]
fn a_trained_policy_moves_to_another_image_size_and_fine_tunes_there() {
    let (_turn, tmp, train, device) = tiny_run("image-size", 4);
    let (base, trained) = tiny_trained(&train, &device, &tmp.path().join("first"), 3);
    assert_eq!(base.policy.image_size(), [32, 32]);

    let larger = trained.clone().with_image_size([48, 48]).unwrap();
    assert_eq!(larger.config.image_size(), [48, 48]);
    assert_eq!(all_weights(&larger), all_weights(&trained));
    assert!(trained.clone().with_image_size([0, 48]).is_err());

    let mut train48 = train.clone();
    train48.resize([48, 48]).unwrap();
    let (view32, goal32) = frame_and_goal(&train, 1, 4);
    let (view48, goal48) = frame_and_goal(&train48, 1, 4);
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    assert!(
        larger
            .act(&view48.observation(), goal48, 2, &mut rng)
            .is_ok()
    );
    assert!(
        larger
            .act(&view32.observation(), goal32, 2, &mut rng)
            .is_err()
    );
    assert!(
        trained
            .act(&view48.observation(), goal48, 2, &mut rng)
            .is_err()
    );

    // Fine-tuning at the new size: data of the old size is refused, the new size trains,
    // and the checkpoint keeps the size.
    let config = Stage1Config {
        policy: larger.config.clone(),
        ..base
    };
    assert!(
        Stage1Trainer::from_policy(config.clone(), larger.clone(), &train, None, &device).is_err()
    );
    let mut tuned =
        Stage1Trainer::from_policy(config, larger.clone(), &train48, None, &device).unwrap();
    let summary = tuned.run(tmp.path().join("tuned"), &Silent).unwrap();
    assert!(tuned.history().steps.iter().all(|s| s.loss.is_finite()));
    let loaded = RoamFlowPolicy::load(&summary.policy_path, &Device::flex()).unwrap();
    assert_eq!(loaded.config.image_size(), [48, 48]);
    assert_ne!(all_weights(&loaded), all_weights(&larger));
}

/// Two shards on two threads: the same seed gives the same weights bit for bit (BatchNorm's
/// running averages, dropout and stochastic depth included), and the shards' losses add up
/// to the whole batch's where nothing random enters them.
#[test]
fn two_shard_steps_are_reproducible_and_add_up_to_the_whole_batch() {
    let (_turn, _tmp, train, device) = tiny_run("shards", 2);
    // BatchNorm, dropout and stochastic depth on (depth 0.5: the tiny encoder's one block
    // per stage has no residual to drop), so that every shared state is exercised.
    let mut config = Stage1Config {
        max_steps: Some(5),
        shards: 2,
        ..Stage1Config::tiny()
    };
    config.policy.encoder.dropout = 0.1;
    config.policy.encoder.stochastic_depth = 0.2;
    config.policy.encoder.depth_mult = 0.5;
    let run = |config: &Stage1Config| {
        let mut trainer = Stage1Trainer::new(config.clone(), &train, None, &device).unwrap();
        let records = (0..5)
            .map(|_| {
                let r = trainer.step().unwrap();
                [
                    r.loss,
                    r.meanflow_loss,
                    r.meanflow_mse,
                    r.distance_loss,
                    r.evaluator_loss,
                    r.evaluator_ranking_loss,
                    r.goal_pose_loss,
                    r.target_mean,
                ]
            })
            .collect::<Vec<_>>();
        (trainer.into_policy(), records)
    };
    let (a, ra) = run(&config);
    let (b, rb) = run(&config);
    assert_eq!(
        ra, rb,
        "two runs of the same two-shard config report other losses"
    );
    let (wa, wb) = (all_weights(&a), all_weights(&b));
    assert_eq!(wa.len(), wb.len());
    for (k, (x, y)) in wa.iter().zip(&wb).enumerate() {
        assert!(x == y, "tensor {k} differs between two runs of one config");
    }
    assert_eq!(action_difference(&a, &b, &train), 0.0);
    // One shard is another run (other noise streams, BatchNorm by shard).
    let (c, _) = run(&Stage1Config {
        shards: 1,
        ..config.clone()
    });
    assert!(action_difference(&a, &c, &train) > 1e-4);

    // Without BatchNorm and dropout a sample's distance and goal pose predictions do not
    // depend on the rest of its batch, so those losses of the first step (before any
    // update) are the same whether the batch is cut or not.
    let mut deterministic = Stage1Config {
        max_steps: Some(1),
        goal_pose_weight: 1.0,
        ..Stage1Config::tiny()
    };
    deterministic.policy.encoder.norm = roamflow_encoder::NormKind::Group;
    deterministic.policy.encoder.goal_pose_head = true;
    let first = |shards: usize| {
        let config = Stage1Config {
            shards,
            ..deterministic.clone()
        };
        let mut trainer = Stage1Trainer::new(config, &train, None, &device).unwrap();
        trainer.step().unwrap()
    };
    let (one, two) = (first(1), first(2));
    for (name, x, y) in [
        ("distance", one.distance_loss, two.distance_loss),
        ("goal pose", one.goal_pose_loss, two.goal_pose_loss),
    ] {
        assert!(x > 0.0, "{name} loss {x}");
        assert!(
            (x - y).abs() <= 1e-5 * x,
            "{name} loss {x} whole, {y} summed over two shards"
        );
    }
}

#[test]
fn shard_counts_are_checked_and_older_configurations_read_as_one_shard() {
    let bad = |config: Stage1Config| {
        let err = config.validate().unwrap_err().to_string();
        assert!(
            err.contains("shards") || err.contains("batch_size"),
            "{err}"
        );
        err
    };
    for shards in [0, 3] {
        let err = bad(Stage1Config {
            shards,
            ..Stage1Config::tiny()
        });
        assert!(err.contains("shards"), "{err}");
    }
    let err = bad(Stage1Config {
        shards: 2,
        batch_size: 3,
        ..Stage1Config::tiny()
    });
    assert!(
        err.contains("batch_size") && err.contains("per shard"),
        "{err}"
    );
    assert_eq!(Stage1Config::small().shards, 2);

    let mut json = serde_json::to_value(Stage1Config::small()).unwrap();
    json.as_object_mut().unwrap().remove("shards").unwrap();
    let old: Stage1Config = serde_json::from_value(json).unwrap();
    assert_eq!(old.shards, 1);
}
