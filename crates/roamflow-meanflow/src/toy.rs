//! The 2-D toy comparison behind `examples/meanflow_toy.rs`: MeanFlow against plain flow
//! matching on eight Gaussians on a circle, for the same training budget.
//!
//! Both models are the same [`MlpVelocity`] trained by the same [`Trainer`] on the same
//! data batches; flow matching is the MeanFlow objective with no row `r != t`
//! ([`MeanFlowConfig::flow_matching`]). Sample quality is the sliced Wasserstein-2 distance
//! ([`sliced_wasserstein`]) to held-out data, next to the distance between two independent
//! data sets of the same size (the floor a perfect model reaches).

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module as _;
use burn::tensor::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::error::{MeanFlowError, Result};
use crate::metrics::sliced_wasserstein;
use crate::mlp::{MlpVelocity, MlpVelocityConfig};
use crate::objective::{Diagnostics, MeanFlow, MeanFlowConfig, Objective};
use crate::sampler::Sampler;
use crate::train::{Trainer, TrainerConfig};
use crate::util::{randn, tensor_from, to_vec};

/// A mixture of `modes` isotropic Gaussians with centres evenly spaced on a circle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EightGaussians {
    /// Number of modes. Default 8.
    pub modes: usize,
    /// Radius of the circle of centres. Default 2.
    pub radius: f32,
    /// Standard deviation of each mode. Default 0.1.
    pub std: f32,
}

impl Default for EightGaussians {
    fn default() -> Self {
        Self {
            modes: 8,
            radius: 2.0,
            std: 0.1,
        }
    }
}

impl EightGaussians {
    /// `n` points, row-major `[x0, y0, x1, y1, ...]`.
    pub fn sample(&self, n: usize, rng: &mut impl Rng) -> Vec<f32> {
        let mut out = Vec::with_capacity(2 * n);
        for _ in 0..n {
            let k = rng.random_range(0..self.modes.max(1));
            let angle = std::f32::consts::TAU * k as f32 / self.modes.max(1) as f32;
            let nx: f32 = StandardNormal.sample(rng);
            let ny: f32 = StandardNormal.sample(rng);
            out.push(self.radius * angle.cos() + self.std * nx);
            out.push(self.radius * angle.sin() + self.std * ny);
        }
        out
    }
}

/// Checks a toy set-up: a 2-D unconditional model of horizon 1, a non-empty budget and a
/// valid data distribution (shared with the baselines' version of this comparison).
pub fn check_setup(
    model: &MlpVelocityConfig,
    data: &EightGaussians,
    train_steps: usize,
    batch_size: usize,
    eval_samples: usize,
) -> Result<()> {
    if model.horizon != 1 || model.action_dim != 2 || model.cond_dim != 0 {
        return Err(MeanFlowError::config(
            "model",
            "the toy model must have horizon 1, action_dim 2 and cond_dim 0",
        ));
    }
    if train_steps == 0 || batch_size == 0 || eval_samples == 0 {
        return Err(MeanFlowError::config(
            "train_steps/batch_size/eval_samples",
            "must all be >= 1",
        ));
    }
    if data.modes == 0 || !(data.std >= 0.0 && data.radius.is_finite()) {
        return Err(MeanFlowError::config(
            "data",
            "needs >= 1 mode and a finite size",
        ));
    }
    model.validate()
}

/// Configuration of the comparison.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ToyConfig {
    /// The data distribution.
    pub data: EightGaussians,
    /// The network trained by both objectives (horizon 1, 2 dims, no condition).
    pub model: MlpVelocityConfig,
    /// The MeanFlow objective; flow matching is the same with `ratio_r_neq_t = 0`.
    pub meanflow: MeanFlowConfig,
    /// Optimiser (learning rate 1e-3 here).
    pub trainer: TrainerConfig,
    /// Training steps of each model.
    pub train_steps: usize,
    /// Batch size.
    pub batch_size: usize,
    /// Held-out points and generated points per method.
    pub eval_samples: usize,
    /// Random directions of the sliced Wasserstein distance.
    pub projections: usize,
    /// Seed of data, noise and evaluation.
    pub seed: u64,
}

impl Default for ToyConfig {
    fn default() -> Self {
        Self::small()
    }
}

impl ToyConfig {
    /// The example's budget: 3,000 steps at batch 256 (tens of seconds per model here).
    pub fn small() -> Self {
        Self {
            data: EightGaussians::default(),
            model: MlpVelocityConfig::default(),
            meanflow: MeanFlowConfig::default(),
            trainer: TrainerConfig {
                learning_rate: 1e-3,
                ..TrainerConfig::default()
            },
            train_steps: 3000,
            batch_size: 256,
            eval_samples: 5000,
            projections: 128,
            seed: 0,
        }
    }

    /// A budget for tests: 800 steps at batch 128 of a 64-wide network (about 2 s of
    /// training per model here).
    pub fn tiny() -> Self {
        Self {
            model: MlpVelocityConfig {
                hidden: vec![64, 64, 64],
                ..MlpVelocityConfig::default()
            },
            train_steps: 800,
            batch_size: 128,
            eval_samples: 1000,
            projections: 64,
            ..Self::small()
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        check_setup(
            &self.model,
            &self.data,
            self.train_steps,
            self.batch_size,
            self.eval_samples,
        )?;
        self.meanflow.validate()?;
        self.trainer.validate()
    }
}

/// One trained model under one sampler.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ToyResult {
    /// `MeanFlow` or `FlowMatching`.
    pub objective: String,
    /// The sampler.
    pub sampler: Sampler,
    /// Sliced Wasserstein-2 distance to the held-out data.
    pub distance: f64,
    /// The generated points, row-major.
    pub samples: Vec<f32>,
}

/// What a comparison produced.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ToyReport {
    /// MeanFlow 1 and 2 steps, flow matching 1 and 10 Euler steps, in that order.
    pub results: Vec<ToyResult>,
    /// Distance between two independent data sets of `eval_samples` points.
    pub data_vs_data: f64,
    /// The held-out data, row-major.
    pub held_out: Vec<f32>,
    /// Training diagnostics `(step, meanflow, flow matching)` every 50 steps and at the end.
    pub curves: Vec<(usize, Diagnostics, Diagnostics)>,
    /// Wall-clock training time of each model, seconds (MeanFlow, flow matching).
    pub train_seconds: (f64, f64),
}

impl ToyReport {
    /// The result of `objective` with `sampler`, if present.
    pub fn get(&self, objective: &str, sampler: Sampler) -> Option<&ToyResult> {
        self.results
            .iter()
            .find(|r| r.objective == objective && r.sampler == sampler)
    }

    /// A plain-text table of the distances.
    pub fn table(&self) -> String {
        let mut s =
            String::from("objective     sampler               sliced W2 to held-out data\n");
        for r in &self.results {
            let sampler = match r.sampler {
                Sampler::MeanFlow { steps } => format!("MeanFlow, {steps} step(s)"),
                Sampler::Euler { steps } => format!("Euler, {steps} step(s)"),
            };
            s.push_str(&format!(
                "{:<13} {:<21} {:.4}\n",
                r.objective, sampler, r.distance
            ));
        }
        s.push_str(&format!(
            "{:<13} {:<21} {:.4}\n",
            "(data)", "held-out vs fresh", self.data_vs_data
        ));
        s
    }
}

/// Progress of [`run_comparison`]: `(objective, step, diagnostics)`.
pub type Progress<'a> = &'a mut dyn FnMut(&str, usize, &Diagnostics);

/// A trained model, its training curve and its training time in seconds.
type Trained = (MlpVelocity, Vec<(usize, Diagnostics)>, f64);

fn train(
    config: &ToyConfig,
    objective: MeanFlowConfig,
    name: &str,
    device: &Device,
    progress: &mut dyn FnMut(&str, usize, &Diagnostics),
) -> Result<Trained> {
    let model = config.model.init(&device.clone().autodiff())?;
    let start = Instant::now();
    let (model, curve) = train_toy(
        model,
        MeanFlow::new(objective)?,
        &config.trainer,
        &config.data,
        (config.train_steps, config.batch_size),
        config.seed,
        &mut |step, diag| progress(name, step, diag),
    )?;
    let seconds = start.elapsed().as_secs_f64();
    Ok((model.valid(), curve, seconds))
}

/// Trains a toy `model` (on an autodiff device) with any `objective` on `data`:
/// `budget = (steps, batch_size)`, the data stream seeded by `seed` alone, so that every
/// objective trained with the same seed sees the same batches. `progress(step,
/// diagnostics)` runs every 50 steps and at the last, whose diagnostics are also returned.
/// The model comes back on the autodiff device (for a student to start from).
pub fn train_toy<O: Objective>(
    model: MlpVelocity,
    objective: O,
    trainer: &TrainerConfig,
    data: &EightGaussians,
    budget: (usize, usize),
    seed: u64,
    progress: &mut dyn FnMut(usize, &Diagnostics),
) -> Result<(MlpVelocity, Vec<(usize, Diagnostics)>)> {
    let (steps, b) = budget;
    let ad = model
        .devices()
        .into_iter()
        .next()
        .ok_or_else(|| MeanFlowError::config("model", "has no parameters"))?;
    let mut trainer = Trainer::new(model, objective, trainer.clone())?;
    let mut data_rng = ChaCha8Rng::seed_from_u64(seed ^ 0xDA7A);
    let cond = Tensor::<2>::zeros([b, 0], &ad);
    let mut curve = Vec::new();
    for step in 1..=steps {
        let x = tensor_from(data.sample(b, &mut data_rng), [b, 1, 2], &ad);
        let diag = trainer.step(x, cond.clone())?;
        if step % 50 == 0 || step == steps {
            progress(step, &diag);
            curve.push((step, diag));
        }
    }
    Ok((trainer.into_model(), curve))
}

fn evaluate(
    model: &MlpVelocity,
    sampler: Sampler,
    objective: &str,
    config: &ToyConfig,
    held_out: &[f32],
    device: &Device,
) -> Result<ToyResult> {
    let n = config.eval_samples;
    let mut noise_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x5EED);
    let noise = randn(&mut noise_rng, [n, 1, 2], device);
    let cond = Tensor::<2>::zeros([n, 0], device);
    let samples = to_vec(sampler.run(model, noise, cond)?)?;
    let distance = sliced_wasserstein(&samples, held_out, 2, config.projections, config.seed)?;
    Ok(ToyResult {
        objective: objective.into(),
        sampler,
        distance,
        samples,
    })
}

/// Trains both models and measures every sampler (see the [module docs](self)).
///
/// `device` is the plain device (for example `Device::flex()`); training runs on its
/// autodiff version. `progress` is called every 50 steps.
pub fn run_comparison(
    config: &ToyConfig,
    device: &Device,
    progress: Progress<'_>,
) -> Result<ToyReport> {
    config.validate()?;
    let device = device.clone().without_autodiff();
    let (mf, mf_curve, mf_secs) = train(
        config,
        config.meanflow.clone(),
        "MeanFlow",
        &device,
        &mut *progress,
    )?;
    let fm_config = MeanFlowConfig {
        ratio_r_neq_t: 0.0,
        ..config.meanflow.clone()
    };
    let (fm, fm_curve, fm_secs) = train(config, fm_config, "FlowMatching", &device, progress)?;

    let mut eval_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0xE7A1);
    let held_out = config.data.sample(config.eval_samples, &mut eval_rng);
    let fresh = config.data.sample(config.eval_samples, &mut eval_rng);
    let data_vs_data = sliced_wasserstein(&fresh, &held_out, 2, config.projections, config.seed)?;

    let results = vec![
        evaluate(
            &mf,
            Sampler::MeanFlow { steps: 1 },
            "MeanFlow",
            config,
            &held_out,
            &device,
        )?,
        evaluate(
            &mf,
            Sampler::MeanFlow { steps: 2 },
            "MeanFlow",
            config,
            &held_out,
            &device,
        )?,
        evaluate(
            &fm,
            Sampler::Euler { steps: 1 },
            "FlowMatching",
            config,
            &held_out,
            &device,
        )?,
        evaluate(
            &fm,
            Sampler::Euler { steps: 10 },
            "FlowMatching",
            config,
            &held_out,
            &device,
        )?,
    ];
    let curves = mf_curve
        .into_iter()
        .zip(fm_curve)
        .map(|((s, a), (_, b))| (s, a, b))
        .collect();
    Ok(ToyReport {
        results,
        data_vs_data,
        held_out,
        curves,
        train_seconds: (mf_secs, fm_secs),
    })
}

/// Writes the outputs of a comparison into `dir` (created if missing): `data.svg`,
/// `meanflow_1step.svg`, `meanflow_2step.svg`, `flow_matching_1step.svg`,
/// `flow_matching_10step.svg` (generated points in blue over the held-out data in grey),
/// `curves.csv` (training diagnostics) and `report.json` (configuration and distances).
/// Returns the files written.
pub fn write_outputs(
    dir: impl AsRef<Path>,
    config: &ToyConfig,
    report: &ToyReport,
) -> Result<Vec<PathBuf>> {
    let dir = dir.as_ref();
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| MeanFlowError::Io { path, source }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let mut written = Vec::new();
    let extent = 1.6 * config.data.radius + 0.5;
    let path = dir.join("data.svg");
    write_scatter_svg(&path, &report.held_out, &[], extent, 512)?;
    written.push(path);
    for result in &report.results {
        let name = match result.sampler {
            Sampler::MeanFlow { steps } => format!("meanflow_{steps}step.svg"),
            Sampler::Euler { steps } => format!("flow_matching_{steps}step.svg"),
        };
        let path = dir.join(name);
        write_scatter_svg(&path, &result.samples, &report.held_out, extent, 512)?;
        written.push(path);
    }

    let path = dir.join("curves.csv");
    let csv_error = |e: csv::Error| MeanFlowError::Io {
        path: path.clone(),
        source: std::io::Error::other(e.to_string()),
    };
    let mut writer = csv::Writer::from_path(&path).map_err(csv_error)?;
    for (step, mf, fm) in &report.curves {
        writer
            .serialize(CurveRow {
                step: *step,
                meanflow_loss: mf.loss,
                meanflow_mse: mf.mse,
                flow_matching_loss: fm.loss,
                flow_matching_mse: fm.mse,
            })
            .map_err(csv_error)?;
    }
    writer.flush().map_err(io(&path))?;
    written.push(path);

    let summary = serde_json::json!({
        "config": config,
        "distance": "sliced Wasserstein-2 to held-out data",
        "data_vs_data": report.data_vs_data,
        "results": report.results.iter().map(|r| serde_json::json!({
            "objective": r.objective,
            "sampler": r.sampler,
            "distance": r.distance,
        })).collect::<Vec<_>>(),
        "train_seconds": [report.train_seconds.0, report.train_seconds.1],
    });
    let path = dir.join("report.json");
    let text = serde_json::to_string_pretty(&summary).expect("plain data serialises");
    std::fs::write(&path, text).map_err(io(&path))?;
    written.push(path);
    Ok(written)
}

/// One line of `curves.csv`: both models' training diagnostics at a step.
#[derive(Serialize)]
struct CurveRow {
    step: usize,
    meanflow_loss: f64,
    meanflow_mse: f64,
    flow_matching_loss: f64,
    flow_matching_mse: f64,
}

/// Writes a `size x size` SVG scatter plot (plotters) of `points` (blue) over `reference`
/// (grey), both row-major 2-D, on the square `[-extent, extent]²`. Non-finite points are
/// left out.
pub fn write_scatter_svg(
    path: impl AsRef<Path>,
    points: &[f32],
    reference: &[f32],
    extent: f32,
    size: u32,
) -> Result<()> {
    use plotters::prelude::*;
    let path = path.as_ref();
    if size < 8 || !(extent.is_finite() && extent > 0.0) {
        return Err(MeanFlowError::config(
            "size/extent",
            "need size >= 8 and extent > 0",
        ));
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (size, size)).into_drawing_area();
        let draw = || -> std::result::Result<(), String> {
            let e = f64::from(extent);
            root.fill(&WHITE).map_err(|e| e.to_string())?;
            let mut chart = ChartBuilder::on(&root)
                .build_cartesian_2d(-e..e, -e..e)
                .map_err(|e| e.to_string())?;
            let axis = RGBColor(225, 225, 225);
            for line in [[(-e, 0.0), (e, 0.0)], [(0.0, -e), (0.0, e)]] {
                chart
                    .draw_series(std::iter::once(PathElement::new(line, axis)))
                    .map_err(|e| e.to_string())?;
            }
            for (pts, colour) in [
                (reference, RGBColor(190, 190, 190)),
                (points, RGBColor(31, 100, 200)),
            ] {
                let dots = pts
                    .chunks_exact(2)
                    .filter(|p| p[0].is_finite() && p[1].is_finite())
                    .map(|p| Circle::new((f64::from(p[0]), f64::from(p[1])), 1.5, colour.filled()));
                chart.draw_series(dots).map_err(|e| e.to_string())?;
            }
            root.present().map_err(|e| e.to_string())
        };
        draw().map_err(|reason| MeanFlowError::Plot {
            path: path.to_path_buf(),
            reason,
        })?;
    }
    std::fs::write(path, svg).map_err(|source| MeanFlowError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scatter_svg_draws_every_finite_point() {
        let dir = std::env::temp_dir().join(format!("roamflow-toy-svg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.svg");
        let points = [0.5, 0.5, f32::NAN, 1.0, -1.0, 0.25];
        let reference = [0.0, 0.0, 1.0, 1.0, 2.0, 2.0];
        write_scatter_svg(&path, &points, &reference, 2.5, 64).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.contains("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(
            svg.matches("<circle").count(),
            2 + 3,
            "the NaN point is left out"
        );
        assert!(write_scatter_svg(&path, &points, &reference, 0.0, 64).is_err());
        assert!(write_scatter_svg(&path, &points, &reference, 1.0, 4).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
