//! Every generator on eight Gaussians, at the same training budget: the toy problem of
//! `roamflow_meanflow::toy` (the same data, the same network, the same optimizer and data
//! batches), with NoMaD's DDPM, FlowNav's flow matching and NaviBridger's bridge beside
//! MeanFlow, each sampled at its own step count and at one step, and the distilled
//! students of the two baselines (progressive distillation of DDPM down to one step,
//! one-step distillation of flow matching; [`crate::distill`]) beside their teachers at
//! the students' step counts.
//!
//! Quality is the sliced Wasserstein-2 distance to held-out data; two independent data
//! sets of the same size give the floor.

use burn::module::Module as _;
use burn::tensor::{Device, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use roamflow_meanflow::Objective;
use roamflow_meanflow::toy::{EightGaussians, check_setup, train_toy};
use roamflow_meanflow::util::to_vec;
use roamflow_meanflow::{
    MeanFlowConfig, MlpVelocity, MlpVelocityConfig, TrainerConfig, sliced_wasserstein,
};
use serde::{Deserialize, Serialize};

use crate::bridge::{Bridge, BridgeConfig, TrajectoryPrior};
use crate::ddpm::{DdpmConfig, DdpmSampler};
use crate::distill::{OneStepDistillation, ProgressiveDistillation, progressive_rounds};
use crate::error::{BaselineError, Result};
use crate::flow_matching::{FlowMatching, FlowMatchingConfig};
use crate::generator::{AnyGenerator, Generator, GeneratorConfig, MeanFlowGenerator};

/// Configuration of the comparison.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GeneratorToyConfig {
    /// The data.
    pub data: EightGaussians,
    /// The network every generator trains (horizon 1, 2 dims, no condition).
    pub model: MlpVelocityConfig,
    /// Optimizer (learning rate 1e-3).
    pub trainer: TrainerConfig,
    /// Training steps of each generator.
    pub train_steps: usize,
    /// Training steps of each distillation round (each student).
    pub distill_steps: usize,
    /// Network passes of the last progressive-distillation student: the rounds halve the
    /// teacher's 10, rounding up (10, 5, 3, 2, 1), until at most this many remain.
    pub distill_to: usize,
    /// Batch size.
    pub batch_size: usize,
    /// Samples drawn for each evaluation (and held-out data points).
    pub eval_samples: usize,
    /// Random projections of the sliced Wasserstein distance.
    pub projections: usize,
    /// Seed of the data stream, the evaluation noise and the projections (the weights and
    /// the training noise take `model.seed` and `trainer.seed`; `baselines_toy --seed` sets
    /// all three).
    pub seed: u64,
}

impl Default for GeneratorToyConfig {
    fn default() -> Self {
        Self {
            data: EightGaussians::default(),
            model: MlpVelocityConfig::default(),
            trainer: TrainerConfig {
                learning_rate: 1e-3,
                ..TrainerConfig::default()
            },
            train_steps: 3000,
            distill_steps: 1500,
            distill_to: 1,
            batch_size: 256,
            eval_samples: 5000,
            projections: 128,
            seed: 0,
        }
    }
}

impl GeneratorToyConfig {
    /// A budget of seconds per generator, for tests.
    pub fn tiny() -> Self {
        Self {
            model: MlpVelocityConfig {
                hidden: vec![64, 64, 64],
                ..MlpVelocityConfig::default()
            },
            train_steps: 800,
            distill_steps: 400,
            batch_size: 128,
            eval_samples: 1000,
            projections: 64,
            ..Self::default()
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
        if self.distill_steps == 0 {
            return Err(BaselineError::config("distill_steps", "must be >= 1"));
        }
        // Checked before any training (the rounds halve, rounding up: 4 gives 5 then 3).
        progressive_rounds(
            &crate::schedule::NoiseSchedule::squared_cosine(10)?,
            10,
            self.distill_to,
        )?;
        Ok(self.trainer.validate()?)
    }

    /// The generators compared, as trained: MeanFlow, DDPM (NoMaD's schedule, its clean
    /// estimates clipped to `[-2.5, 2.5]`, the toy's data range (radius 2 plus five standard
    /// deviations), as NoMaD clips to its normalized `[-1, 1]`), flow matching.
    pub fn generators() -> Vec<(&'static str, GeneratorConfig)> {
        vec![
            (
                "MeanFlow",
                GeneratorConfig::MeanFlow {
                    objective: MeanFlowConfig::default(),
                    steps: 1,
                },
            ),
            (
                "DDPM",
                GeneratorConfig::Ddpm(DdpmConfig {
                    clip_range: 2.5,
                    ..DdpmConfig::default()
                }),
            ),
            (
                "FlowMatching",
                GeneratorConfig::FlowMatching(FlowMatchingConfig::default()),
            ),
            (
                // The toy has no trajectory to put a prior on: the prior is N(0, 1), so the
                // toy measures the bridge and its sampler, not the prior. Clipped to the
                // data range as DDPM is.
                "Bridge",
                GeneratorConfig::Bridge(BridgeConfig {
                    prior: TrajectoryPrior {
                        mean: Vec::new(),
                        std: 1.0,
                    },
                    clip_range: 2.5,
                    ..BridgeConfig::default()
                }),
            ),
        ]
    }
}

/// One trained generator sampled one way.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneratorToyRow {
    /// The generator as trained ("MeanFlow", "DDPM", "FlowMatching").
    pub generator: String,
    /// How it was sampled, for example "ancestral, 10 steps".
    pub sampler: String,
    /// Network passes per sample.
    pub passes: usize,
    /// Sliced Wasserstein-2 distance to held-out data.
    pub distance: f64,
}

/// The comparison's outcome.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GeneratorToyReport {
    /// Every generator at every sampler.
    pub rows: Vec<GeneratorToyRow>,
    /// Distance between the held-out data and a fresh draw of the same size (the floor).
    pub data_vs_data: f64,
    /// Seconds of training, per generator in the order of [`GeneratorToyReport::rows`]'
    /// generators.
    pub train_seconds: Vec<(String, f64)>,
}

impl GeneratorToyReport {
    /// The distance of `generator` sampled with `passes` network passes.
    pub fn distance(&self, generator: &str, passes: usize) -> Option<f64> {
        self.rows
            .iter()
            .find(|r| r.generator == generator && r.passes == passes)
            .map(|r| r.distance)
    }

    /// A text table.
    pub fn table(&self) -> String {
        let mut s = String::from("generator     sampler                  passes  sliced W2\n");
        for r in &self.rows {
            s.push_str(&format!(
                "{:<13} {:<24} {:>6}  {:.4}\n",
                r.generator, r.sampler, r.passes, r.distance
            ));
        }
        s.push_str(&format!(
            "{:<13} {:<24} {:>6}  {:.4}\n",
            "(data)", "held-out vs fresh", "", self.data_vs_data
        ));
        s
    }
}

/// Trains every generator of [`GeneratorToyConfig::generators`] on the same data stream and
/// evaluates each at its own step count and at one step; `progress(generator, step, loss)`
/// is called every 100 steps.
pub fn compare_generators(
    config: &GeneratorToyConfig,
    device: &Device,
    progress: &mut dyn FnMut(&str, usize, f64),
) -> Result<GeneratorToyReport> {
    config.validate()?;
    let device = device.clone().without_autodiff();
    let mut eval_rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0xE7A1);
    let held_out = config.data.sample(config.eval_samples, &mut eval_rng);
    let fresh = config.data.sample(config.eval_samples, &mut eval_rng);
    let data_vs_data = sliced_wasserstein(&fresh, &held_out, 2, config.projections, config.seed)?;

    let mut rows = Vec::new();
    let mut train_seconds = Vec::new();
    let evaluate = |generator: &AnyGenerator, model: &MlpVelocity| -> Result<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x5EED);
        let cond = Tensor::<2>::zeros([1, 0], &device);
        let samples = to_vec(generator.generate(model, cond, config.eval_samples, &mut rng)?)?;
        Ok(sliced_wasserstein(
            &samples,
            &held_out,
            2,
            config.projections,
            config.seed,
        )?)
    };
    for (name, generator) in GeneratorToyConfig::generators() {
        let generator = generator.build()?;
        let start = std::time::Instant::now();
        let initial = config.model.init(&device.clone().autodiff())?;
        let trained = train(
            config,
            initial,
            generator.clone(),
            config.train_steps,
            name,
            progress,
        )?;
        train_seconds.push((name.to_string(), start.elapsed().as_secs_f64()));
        let model = trained.clone().valid();
        for (sampler, sampled) in samplers(&generator, config)? {
            rows.push(GeneratorToyRow {
                generator: name.to_string(),
                sampler,
                passes: sampled.network_passes(),
                distance: evaluate(&sampled, &model)?,
            });
        }
        // The distilled students, each from its teacher's weights.
        match &generator {
            AnyGenerator::Ddpm(ddpm) => {
                let label = format!("{name} distilled");
                let start = std::time::Instant::now();
                let k = ddpm.schedule().steps();
                let (mut teacher, mut teacher_levels) = (trained, ddpm.schedule().levels(k)?);
                for levels in progressive_rounds(ddpm.schedule(), k, config.distill_to)? {
                    let steps = levels.len() - 1;
                    let round = ProgressiveDistillation::new(
                        ddpm,
                        teacher.clone().valid(),
                        teacher_levels,
                    )?;
                    let student_generator = AnyGenerator::Ddpm(round.student()?);
                    let student = train(
                        config,
                        teacher,
                        round,
                        config.distill_steps,
                        &label,
                        progress,
                    )?;
                    rows.push(GeneratorToyRow {
                        generator: label.clone(),
                        sampler: ddim_label(steps),
                        passes: steps,
                        distance: evaluate(&student_generator, &student.clone().valid())?,
                    });
                    (teacher, teacher_levels) = (student, levels);
                }
                train_seconds.push((label, start.elapsed().as_secs_f64()));
            }
            AnyGenerator::FlowMatching(fm) => {
                let label = format!("{name} distilled");
                let start = std::time::Instant::now();
                let objective = OneStepDistillation::new(fm, trained.clone().valid())?;
                let student = train(
                    config,
                    trained,
                    objective,
                    config.distill_steps,
                    &label,
                    progress,
                )?;
                train_seconds.push((label.clone(), start.elapsed().as_secs_f64()));
                rows.push(GeneratorToyRow {
                    generator: label,
                    sampler: "Euler, 1 step".into(),
                    passes: 1,
                    distance: evaluate(
                        &AnyGenerator::FlowMatching(OneStepDistillation::<MlpVelocity>::student()),
                        &student.valid(),
                    )?,
                });
            }
            AnyGenerator::MeanFlow(_) | AnyGenerator::Bridge(_) => {}
        }
    }
    Ok(GeneratorToyReport {
        rows,
        data_vs_data,
        train_seconds,
    })
}

/// The samplers a trained generator is evaluated with: its own, and one step.
fn samplers(
    generator: &AnyGenerator,
    config: &GeneratorToyConfig,
) -> Result<Vec<(String, AnyGenerator)>> {
    Ok(match generator {
        AnyGenerator::MeanFlow(g) => vec![
            ("MeanFlow, 1 step".into(), generator.clone()),
            (
                "MeanFlow, 2 steps".into(),
                AnyGenerator::MeanFlow(MeanFlowGenerator::new(g.config().clone(), 2)?),
            ),
        ],
        AnyGenerator::Ddpm(g) => {
            // Its own sampler, DDIM over every step, and DDIM at each distilled student's
            // step count (the teacher at the student's budget).
            let k = g.schedule().steps();
            let mut out = vec![(format!("ancestral, {k} steps"), generator.clone())];
            let grids = std::iter::once(g.schedule().levels(k)?).chain(progressive_rounds(
                g.schedule(),
                k,
                config.distill_to,
            )?);
            for levels in grids {
                out.push((
                    ddim_label(levels.len() - 1),
                    AnyGenerator::Ddpm(g.with_sampler(DdpmSampler::DdimLevels(levels))?),
                ));
            }
            out
        }
        AnyGenerator::FlowMatching(g) => vec![
            (
                format!("Euler, {} steps", g.config().steps),
                generator.clone(),
            ),
            (
                "Euler, 1 step".into(),
                AnyGenerator::FlowMatching(FlowMatching::new(FlowMatchingConfig { steps: 1 })?),
            ),
        ],
        AnyGenerator::Bridge(g) => vec![
            (
                format!("bridge, {} steps", g.config().steps),
                generator.clone(),
            ),
            (
                "bridge, 1 step".into(),
                AnyGenerator::Bridge(Bridge::new(BridgeConfig {
                    steps: 1,
                    ..g.config().clone()
                })?),
            ),
        ],
    })
}

/// The toy's shared training loop (`roamflow_meanflow::toy::train_toy`: the same data
/// stream for every generator) at `steps`, reporting the loss under `name`.
fn train<O: Objective>(
    config: &GeneratorToyConfig,
    model: MlpVelocity,
    objective: O,
    steps: usize,
    name: &str,
    progress: &mut dyn FnMut(&str, usize, f64),
) -> Result<MlpVelocity> {
    let (model, _) = train_toy(
        model,
        objective,
        &config.trainer,
        &config.data,
        (steps, config.batch_size),
        config.seed,
        &mut |step, diag| progress(name, step, diag.loss),
    )?;
    Ok(model)
}

/// "DDIM, 1 step" / "DDIM, N steps".
fn ddim_label(steps: usize) -> String {
    format!("DDIM, {steps} step{}", if steps == 1 { "" } else { "s" })
}
