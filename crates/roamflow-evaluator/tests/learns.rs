//! The evaluator head learns to rank: trained by regression on synthetic corridor scenes
//! for a few hundred steps, it orders held-out candidates like the target score does.

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_evaluator::*;

const HORIZON: usize = 8;
const CANDIDATES: usize = 16;
const COND_DIM: usize = 32;
const FEATURES: usize = 5;

/// A corridor along +x, possibly with a box obstacle, in the robot's frame.
#[derive(Clone, Copy)]
struct CorridorScene {
    half_width: f32,
    center: f32,
    obstacle: Option<[f32; 2]>,
}

impl CorridorScene {
    fn random(rng: &mut impl Rng) -> Self {
        let half_width = rng.random_range(0.45..1.0);
        let center = rng.random_range(-0.25..0.25);
        let obstacle = (rng.random::<f32>() < 0.5)
            .then(|| [rng.random_range(0.8..1.6), rng.random_range(-0.3..0.3)]);
        Self {
            half_width,
            center,
            obstacle,
        }
    }

    fn clearance(&self, p: [f32; 2]) -> f32 {
        let walls = self.half_width - (p[1] - self.center).abs();
        match self.obstacle {
            None => walls,
            Some([bx, by]) => {
                let (dx, dy) = ((p[0] - bx).abs() - 0.15, (p[1] - by).abs() - 0.15);
                let d = if dx > 0.0 || dy > 0.0 {
                    dx.max(0.0).hypot(dy.max(0.0))
                } else {
                    dx.max(dy)
                };
                walls.min(d)
            }
        }
    }

    /// What a perception stack would hand the evaluator: here the scene's parameters.
    fn features(&self) -> [f32; FEATURES] {
        let [bx, by] = self.obstacle.unwrap_or([0.0, 0.0]);
        [
            self.half_width,
            self.center,
            bx,
            by,
            if self.obstacle.is_some() { 1.0 } else { 0.0 },
        ]
    }
}

/// Smooth random candidates, some with a zig-zag.
fn candidate(rng: &mut impl Rng) -> Vec<f32> {
    let (a, b) = (
        rng.random_range(-0.5..0.5f32),
        rng.random_range(-0.25..0.25f32),
    );
    let zig = if rng.random::<f32>() < 0.3 {
        rng.random_range(0.0..0.12f32)
    } else {
        0.0
    };
    (1..=HORIZON)
        .flat_map(|k| {
            let s = 0.25 * k as f32;
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            [s, a * s + b * s * s + zig * sign]
        })
        .collect()
}

/// A fixed random projection of the scene features to a C_t-like vector.
struct Projection(Vec<f32>);

impl Projection {
    fn new(rng: &mut impl Rng) -> Self {
        Self(
            (0..FEATURES * COND_DIM)
                .map(|_| rng.random_range(-1.5..1.5))
                .collect(),
        )
    }
    fn apply(&self, f: &[f32; FEATURES]) -> Vec<f32> {
        (0..COND_DIM)
            .map(|j| {
                (0..FEATURES)
                    .map(|i| f[i] * self.0[i * COND_DIM + j])
                    .sum::<f32>()
                    .tanh()
            })
            .collect()
    }
}

struct Batch {
    cond: Vec<f32>,
    trajectories: Vec<f32>,
    targets: Vec<f32>,
    scenes: usize,
}

fn batch(scenes: usize, projection: &Projection, rng: &mut impl Rng) -> Batch {
    let config = TargetConfig::default();
    let (mut cond, mut trajectories, mut targets) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..scenes {
        let scene = CorridorScene::random(rng);
        cond.extend(projection.apply(&scene.features()));
        let flat: Vec<f32> = (0..CANDIDATES).flat_map(|_| candidate(rng)).collect();
        targets.extend(target_scores(&flat, HORIZON, &|p| scene.clearance(p), &config).unwrap());
        trajectories.extend(flat);
    }
    Batch {
        cond,
        trajectories,
        targets,
        scenes,
    }
}

fn tensors(b: &Batch, mean: f32, std: f32, device: &Device) -> (Tensor<2>, Tensor<4>, Tensor<2>) {
    let cond = Tensor::<2>::from_data(
        TensorData::new(b.cond.clone(), [b.scenes, COND_DIM]),
        device,
    );
    let trajectories = Tensor::<4>::from_data(
        TensorData::new(b.trajectories.clone(), [b.scenes, CANDIDATES, HORIZON, 2]),
        device,
    );
    let normalized: Vec<f32> = b.targets.iter().map(|t| (t - mean) / std).collect();
    let targets =
        Tensor::<2>::from_data(TensorData::new(normalized, [b.scenes, CANDIDATES]), device);
    (cond, trajectories, targets)
}

#[test]
fn head_ranks_held_out_candidates_like_the_target() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let projection = Projection::new(&mut rng);
    // Target statistics from a calibration batch, so the regression sees unit scale.
    let calibration = batch(64, &projection, &mut rng);
    let n = calibration.targets.len() as f32;
    let mean = calibration.targets.iter().sum::<f32>() / n;
    let std = (calibration
        .targets
        .iter()
        .map(|t| (t - mean).powi(2))
        .sum::<f32>()
        / n)
        .sqrt()
        .max(1e-3);

    let device = Device::flex().autodiff();
    let config = EvaluatorConfig {
        cond_dim: COND_DIM,
        hidden: vec![128, 128],
        ..EvaluatorConfig::default()
    };
    let mut head = config.init(&device).unwrap();
    let mut optim = AdamWConfig::new().init();
    let mut first_loss = None;
    let mut last_loss = 0.0;
    for _step in 0..400 {
        let b = batch(16, &projection, &mut rng);
        let (cond, trajectories, targets) = tensors(&b, mean, std, &device);
        let loss = head.loss(cond, trajectories, targets).unwrap();
        last_loss = loss.clone().into_scalar::<f32>();
        first_loss.get_or_insert(last_loss);
        let grads = GradientsParams::from_grads(loss.backward(), &head);
        head = optim.step(1e-3, head, grads);
    }

    let head = head.valid();
    let eval_device = Device::flex();
    let held_out = batch(50, &projection, &mut rng);
    let (cond, trajectories, _) = tensors(&held_out, mean, std, &eval_device);
    let scores = head
        .forward(cond, trajectories)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let mut correlations = Vec::new();
    let mut best_hits = 0;
    for s in 0..held_out.scenes {
        let range = s * CANDIDATES..(s + 1) * CANDIDATES;
        correlations
            .push(spearman(&scores[range.clone()], &held_out.targets[range.clone()]).unwrap());
        let chosen = select_best(&scores[range.clone()]).unwrap().index;
        let truth = select_best(&held_out.targets[range.clone()]).unwrap().index;
        // The chosen candidate's target is within 10% of the target spread of the best.
        let t = &held_out.targets[range];
        let spread =
            t.iter().cloned().fold(f32::MIN, f32::max) - t.iter().cloned().fold(f32::MAX, f32::min);
        if t[truth] - t[chosen] <= 0.1 * spread {
            best_hits += 1;
        }
    }
    let mean_rho = correlations.iter().sum::<f32>() / correlations.len() as f32;
    eprintln!(
        "evaluator: loss {:.3} -> {last_loss:.3}; held-out mean Spearman {mean_rho:.3}; near-best choice in {best_hits}/{} scenes",
        first_loss.unwrap(),
        held_out.scenes
    );
    assert!(
        last_loss < first_loss.unwrap() * 0.5,
        "the loss did not fall"
    );
    assert!(mean_rho > 0.8, "mean rank correlation {mean_rho}");
}

#[test]
fn wrong_shapes_and_nan_are_errors() {
    let device = Device::flex();
    let head = EvaluatorConfig {
        cond_dim: 4,
        hidden: vec![8],
        ..EvaluatorConfig::default()
    }
    .init(&device)
    .unwrap();
    let cond = Tensor::<2>::zeros([2, 4], &device);
    assert!(
        head.forward(cond.clone(), Tensor::<4>::zeros([2, 3, 8, 2], &device))
            .is_ok()
    );
    assert!(matches!(
        head.forward(
            Tensor::<2>::zeros([2, 5], &device),
            Tensor::<4>::zeros([2, 3, 8, 2], &device)
        ),
        Err(EvaluatorError::Shape { .. })
    ));
    assert!(matches!(
        head.forward(cond.clone(), Tensor::<4>::zeros([2, 3, 7, 2], &device)),
        Err(EvaluatorError::Shape { .. })
    ));
    assert!(matches!(
        head.forward(cond.clone(), Tensor::<4>::zeros([1, 3, 8, 2], &device)),
        Err(EvaluatorError::Shape { .. })
    ));
    let nan = Tensor::<4>::zeros([2, 3, 8, 2], &device) / 0.0;
    assert!(matches!(
        head.forward(cond.clone(), nan),
        Err(EvaluatorError::NonFinite { .. })
    ));
    let targets = Tensor::<2>::zeros([2, 4], &device);
    assert!(matches!(
        head.loss(cond, Tensor::<4>::zeros([2, 3, 8, 2], &device), targets),
        Err(EvaluatorError::Shape { .. })
    ));
    assert!(
        EvaluatorConfig {
            hidden: vec![0],
            ..EvaluatorConfig::default()
        }
        .init(&device)
        .is_err()
    );
}
