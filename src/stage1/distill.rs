//! The distilled baselines of the paper's Table I (NoMaD + distillation, FlowNav +
//! distillation): a student generator trained from a teacher policy's generator, on the
//! teacher's own conditions.
//!
//! The student starts from the teacher's weights (the whole policy: encoder, evaluator and
//! generator); only the generator trains. The encoder stays the teacher's, frozen, so that
//! teacher and student see the same `C_t` (computed as the navigation loop computes it,
//! folded backbones), and the teacher's generator is the frozen target. One call is one
//! round:
//!
//! - a DDPM teacher (`nomad`, or a `nomad-distilled` student of an earlier round): one
//!   round of progressive distillation ([`roamflow_baselines::ProgressiveDistillation`]),
//!   the student on every other DDIM level of its teacher (10 → 5 → 3 → 2 → 1 passes over
//!   four rounds, each from the previous round's student);
//! - a flow-matching teacher (`flownav`): the one-step regression student
//!   ([`roamflow_baselines::OneStepDistillation`]; not the paper's score distillation).
//!
//! The data are Stage I's imitated samples (observation, goal image, the expert's
//! normalized trajectory), drawn with [`SampleConfig`] from a seeded stream: the same seed,
//! teacher and data give the same student.

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roamflow_baselines::{
    Ddpm, DdpmConfig, DdpmSampler, FlowMatching, FlowMatchingConfig, OneStepDistillation,
    ProgressiveDistillation, halve_levels,
};
use roamflow_meanflow::{
    ConditionalUnet1D, MeanFlowLoss, Objective, Trainer, TrainerConfig, VelocityModel,
};
use serde::{Deserialize, Serialize};

use super::samples::{SampleConfig, batch_images, draw_sample, sample_indices};
use super::trainer::scene_worlds;
use crate::checkpoint::{module_bytes, with_module_bytes};
use crate::dataset::Dataset;
use crate::error::{Error, Result};
use crate::policy::{GeneratorMethod, RoamFlowPolicy};

/// Settings of one distillation round.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DistillConfig {
    /// Optimizer steps. Default 2,000.
    pub steps: usize,
    /// Imitated samples per step. Default 32 (the shipped Stage I run's batch).
    pub batch_size: usize,
    /// AdamW learning rate. Default 1e-4 (Stage I's).
    pub learning_rate: f64,
    /// How goals are drawn for the observations (the imitated ones are used). Default:
    /// Stage I's.
    pub samples: SampleConfig,
    /// Seed of the samples and of the noise. Default 0.
    pub seed: u64,
}

impl Default for DistillConfig {
    fn default() -> Self {
        Self {
            steps: 2000,
            batch_size: 32,
            learning_rate: 1e-4,
            samples: SampleConfig::default(),
            seed: 0,
        }
    }
}

impl DistillConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.steps == 0 || self.batch_size == 0 {
            return Err(Error::config("steps / batch_size", "must be >= 1"));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err(Error::config("learning_rate", "must be positive"));
        }
        self.samples.validate()
    }
}

/// One step of a distillation round (a row of `distill.csv`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DistillRecord {
    /// Step, from 1.
    pub step: usize,
    /// The student's loss (plain MSE onto the teacher's target).
    pub loss: f64,
}

/// The method a student of `teacher` is: a DDPM teacher's student has every other DDIM
/// level of it, a flow-matching teacher's takes one Euler step. An error for a generator
/// with nothing left to distill (MeanFlow, or a one-step student).
pub fn student_method(teacher: &GeneratorMethod) -> Result<GeneratorMethod> {
    match teacher {
        GeneratorMethod::Ddpm(c) | GeneratorMethod::DdpmDistilled(c) => {
            let ddpm = Ddpm::new(c.clone())?;
            let levels = c.sampler.levels(ddpm.schedule())?;
            if levels.len() < 3 {
                return Err(nothing_to_distill(teacher));
            }
            Ok(GeneratorMethod::DdpmDistilled(DdpmConfig {
                sampler: DdpmSampler::DdimLevels(halve_levels(&levels)),
                ..c.clone()
            }))
        }
        GeneratorMethod::FlowMatching(c) if c.steps > 1 => {
            Ok(GeneratorMethod::FlowMatchingDistilled(FlowMatchingConfig {
                steps: 1,
            }))
        }
        _ => Err(nothing_to_distill(teacher)),
    }
}

fn nothing_to_distill(teacher: &GeneratorMethod) -> Error {
    Error::config(
        "teacher",
        format!(
            "a {} generator ({}) has nothing to distill: the teacher must be a multi-step \
             nomad or flownav policy",
            teacher.kind(),
            teacher.method_name()
        ),
    )
}

/// The two distillation objectives behind one type, for the trainer.
enum RoundObjective {
    Progressive(ProgressiveDistillation<ConditionalUnet1D>),
    OneStep(OneStepDistillation<ConditionalUnet1D>),
}

impl Objective for RoundObjective {
    fn loss<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        rng: &mut impl Rng,
    ) -> roamflow_meanflow::Result<MeanFlowLoss> {
        match self {
            Self::Progressive(o) => o.loss(model, x, cond, rng),
            Self::OneStep(o) => o.loss(model, x, cond, rng),
        }
    }
}

/// One distillation round of `teacher` (a policy on a plain device, as
/// [`RoamFlowPolicy::load`] gives it) on `data`, the student's generator trained on
/// `device` (an autodiff device); `progress` sees every step. Returns the student policy
/// (on the teacher's device, its configuration naming the student's method) and the
/// loss of every step.
pub fn distill(
    teacher: &RoamFlowPolicy,
    data: &Dataset,
    config: &DistillConfig,
    device: &Device,
    mut progress: impl FnMut(&DistillRecord),
) -> Result<(RoamFlowPolicy, Vec<DistillRecord>)> {
    config.validate()?;
    if !device.is_autodiff() {
        return Err(Error::config(
            "device",
            "training needs an autodiff device (Device::flex().autodiff())",
        ));
    }
    let method = student_method(&teacher.config.method)?;
    let frozen = teacher.generator.clone().valid();
    let objective = match (&teacher.config.method, &method) {
        (
            GeneratorMethod::Ddpm(c) | GeneratorMethod::DdpmDistilled(c),
            GeneratorMethod::DdpmDistilled(_),
        ) => {
            let ddpm = Ddpm::new(c.clone())?;
            let levels = c.sampler.levels(ddpm.schedule())?;
            RoundObjective::Progressive(ProgressiveDistillation::new(&ddpm, frozen, levels)?)
        }
        (GeneratorMethod::FlowMatching(c), _) => RoundObjective::OneStep(OneStepDistillation::new(
            &FlowMatching::new(c.clone())?,
            frozen,
        )?),
        _ => return Err(nothing_to_distill(&teacher.config.method)),
    };
    // The student from the teacher's weights, with parameters made on the training device.
    let start = with_module_bytes(
        teacher.config.generator.init(device)?,
        module_bytes(&teacher.generator)?,
        std::path::Path::new("<teacher>"),
        "generator",
    )?;
    let mut trainer = Trainer::new(
        start,
        objective,
        TrainerConfig {
            learning_rate: config.learning_rate,
            seed: config.seed,
            ..TrainerConfig::default()
        },
    )?;

    let inference = teacher.for_inference()?;
    let worlds = scene_worlds(data)?;
    let indices = sample_indices(data);
    if indices.is_empty() {
        return Err(Error::config("data", "the dataset has no samples"));
    }
    let actions = &teacher.config.actions;
    let t = actions.horizon;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x0D15_7111);
    let mut records = Vec::with_capacity(config.steps);
    for step in 1..=config.steps {
        // Imitated samples only: their expert trajectory leads to their goal.
        let mut batch = Vec::with_capacity(config.batch_size);
        let mut draws = 0usize;
        while batch.len() < config.batch_size {
            draws += 1;
            if draws > 100 * config.batch_size {
                return Err(Error::config(
                    "samples",
                    "no imitated goals are drawn with these settings",
                ));
            }
            let index = indices[rng.random_range(0..indices.len())];
            let sample = draw_sample(
                data,
                actions,
                &config.samples,
                worlds.as_slice(),
                index,
                &mut rng,
            )?;
            if sample.kind.imitated() {
                batch.push(sample);
            }
        }
        let images = batch_images(data, &batch, None, &mut rng);
        let (observations, goals) = images.views();
        let context = inference.context(&observations, &goals)?.autodiff();
        let expert: Vec<f32> = batch
            .iter()
            .flat_map(|s| s.normalized.iter().copied())
            .collect();
        let dims = actions.dims();
        let x = Tensor::<3>::from_data(TensorData::new(expert, [batch.len(), t, dims]), device);
        let diagnostics = trainer.step(x, context)?;
        let record = DistillRecord {
            step,
            loss: diagnostics.loss,
        };
        if !record.loss.is_finite() {
            return Err(Error::Input {
                what: "distillation loss",
                reason: format!("not finite at step {step}"),
            });
        }
        progress(&record);
        records.push(record);
    }

    let mut student_config = teacher.config.clone();
    student_config.method = method;
    let teacher_device = teacher
        .generator
        .devices()
        .into_iter()
        .next()
        .unwrap_or_else(Device::flex);
    let mut student = student_config
        .init(&teacher_device)?
        .with_weight_bytes(teacher.weight_bytes()?, std::path::Path::new("<teacher>"))?;
    student.generator = with_module_bytes(
        student.generator,
        module_bytes(trainer.model())?,
        std::path::Path::new("<student>"),
        "generator",
    )?;
    Ok((student, records))
}
