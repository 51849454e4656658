//! The distilled baselines of the paper's Table I: students that start from a trained
//! teacher's weights and learn to do in fewer network passes what the teacher does in
//! many.
//!
//! - [`ProgressiveDistillation`] (NoMaD + distillation; Salimans and Ho 2022): a student
//!   of `S` DDIM steps is trained so that each of its steps lands where the teacher's DDIM
//!   steps over the same interval land. From a state `z` at level `a`, the teacher walks
//!   its own levels down to the student's next level `b` (two steps when `S` halves the
//!   teacher's count) to `z_b`; the student's target is the clean sample `x̃` from which
//!   one DDIM jump `a → b` gives `z_b`: `x̃ = (z_b - (σ_b/σ_a) z) / (α_b - (σ_b/σ_a) α_a)`
//!   (`x̃ = z_b` at `b = 0`), written as a noise target `ε̃ = (z - α_a x̃) / σ_a` because the
//!   student keeps the teacher's noise prediction. Rounds repeat with the student as the
//!   next teacher, each student's levels every other level of its teacher's
//!   ([`halve_levels`], [`progressive_rounds`]: 10 → 5 → 3 → 2 → 1 steps), so that a
//!   teacher is only ever asked at the levels it was trained or distilled at (evenly
//!   spaced grids do not nest: a 2-step student of a 3-step teacher would query it at a
//!   level it never learned; on the toy that round lost half its quality).
//! - [`OneStepDistillation`] (FlowNav + distillation): the student regresses its one Euler
//!   step `e - u(e, 1, 1)` onto the teacher's `K`-step Euler solution from the same noise
//!   `e` (rectified flow's one-step distillation). **Not the paper's method**: the paper
//!   distills flow matching by score distillation (Zhou et al.); this simpler regression is
//!   the reference notes' "minimal action-chunk baseline", chosen to have a one-step
//!   student at all, and named as such in every table.
//!
//! Loss weighting: plain MSE on the noise (progressive) or the velocity (one step).
//! Salimans and Ho also weigh by a truncated signal-to-noise ratio, in `x`-space; for a
//! noise-predicting student that multiplies the top level's error by `σ²/α²`, about
//! `4·10⁴` on NoMaD's schedule. Not tried.

use burn::tensor::{Int, Tensor, TensorData};
use rand::Rng;
use roamflow_meanflow::util::{randn, tensor_from};
use roamflow_meanflow::{MeanFlowLoss, Objective, Sampler, VelocityModel};

use crate::ddpm::{Ddpm, DdpmSampler, check_batch, regression_loss};
use crate::error::{BaselineError, Result};
use crate::flow_matching::FlowMatching;
use crate::schedule::NoiseSchedule;

/// Every other level of `levels` (a grid from `K` to 0), keeping the clean end: one
/// student step per two teacher steps, the last one single where the count is odd.
pub fn halve_levels(levels: &[usize]) -> Vec<usize> {
    let mut out: Vec<usize> = levels.iter().copied().step_by(2).collect();
    if out.last() != levels.last()
        && let Some(&last) = levels.last()
    {
        out.push(last);
    }
    out
}

/// The level grids of progressive distillation from `teacher_steps` evenly spaced DDIM
/// steps of `schedule` down to `target` steps, one per round ([`halve_levels`]): from 10
/// to 1, `[10, 8, 6, 4, 2, 0]`, `[10, 6, 2, 0]`, `[10, 2, 0]`, `[10, 0]`.
pub fn progressive_rounds(
    schedule: &NoiseSchedule,
    teacher_steps: usize,
    target: usize,
) -> Result<Vec<Vec<usize>>> {
    if target == 0 || target >= teacher_steps {
        return Err(BaselineError::config(
            "target_steps",
            format!(
                "must be between 1 and {} (below the teacher's), got {target}",
                teacher_steps.saturating_sub(1)
            ),
        ));
    }
    let mut rounds = Vec::new();
    let mut levels = schedule.levels(teacher_steps)?;
    while levels.len() - 1 > target {
        levels = halve_levels(&levels);
        rounds.push(levels.clone());
    }
    Ok(rounds)
}

/// One round of progressive distillation of a DDIM teacher (see the [module docs](self)):
/// the [`Objective`] of a student of `student_steps` DDIM steps.
pub struct ProgressiveDistillation<T: VelocityModel> {
    ddpm: Ddpm,
    teacher: T,
    teacher_levels: Vec<usize>,
    student_levels: Vec<usize>,
}

impl<T: VelocityModel> ProgressiveDistillation<T> {
    /// A round: `teacher` (a model without autodiff, e.g. `trained.valid()`) sampled by
    /// DDIM through `teacher_levels` of `ddpm`'s schedule, distilled into a student on
    /// every other one of them ([`halve_levels`]).
    pub fn new(ddpm: &Ddpm, teacher: T, teacher_levels: Vec<usize>) -> Result<Self> {
        let schedule = ddpm.schedule();
        let teacher_levels = DdpmSampler::DdimLevels(teacher_levels).levels(schedule)?;
        if teacher_levels.len() < 3 {
            return Err(BaselineError::config(
                "teacher_levels",
                "a one-step teacher has nothing to distill",
            ));
        }
        Ok(Self {
            student_levels: halve_levels(&teacher_levels),
            teacher_levels,
            ddpm: ddpm.clone(),
            teacher,
        })
    }

    /// The student's levels.
    pub fn student_levels(&self) -> &[usize] {
        &self.student_levels
    }

    /// The student's generator: the same schedule and clipping, DDIM through its levels.
    pub fn student(&self) -> Result<Ddpm> {
        self.ddpm
            .with_sampler(DdpmSampler::DdimLevels(self.student_levels.clone()))
    }

    /// The teacher's path from level `a` down to `b`: its own levels strictly between,
    /// then `b`.
    fn teacher_path(&self, a: usize, b: usize) -> Vec<usize> {
        std::iter::once(a)
            .chain(
                self.teacher_levels
                    .iter()
                    .copied()
                    .filter(|&l| l < a && l > b),
            )
            .chain(std::iter::once(b))
            .collect()
    }
}

impl<T: VelocityModel> Objective for ProgressiveDistillation<T> {
    fn loss<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        rng: &mut impl Rng,
    ) -> roamflow_meanflow::Result<MeanFlowLoss> {
        let b = check_batch(model, &x, &cond)?;
        check_same_shape(&self.teacher, model)?;
        let [_, h, d] = x.dims();
        let device = x.device();
        let schedule = self.ddpm.schedule();
        let steps = self.student_levels.len() - 1;
        let interval: Vec<usize> = (0..b).map(|_| rng.random_range(0..steps)).collect();
        let from = |row: usize| self.student_levels[interval[row]];
        let to = |row: usize| self.student_levels[interval[row] + 1];
        let column = |f: &dyn Fn(usize) -> f64| {
            let v: Vec<f32> = (0..b).map(|row| f(row) as f32).collect();
            tensor_from(v, [b], &device)
        };
        let alpha = |level: usize| schedule.alpha_bar(level).sqrt();
        let sigma = |level: usize| (1.0 - schedule.alpha_bar(level)).sqrt();
        let eps = randn(rng, [b, h, d], &device);
        let z = x * column(&|r| alpha(from(r))).reshape([b, 1, 1])
            + eps * column(&|r| sigma(from(r))).reshape([b, 1, 1]);

        // The teacher's landing point, per interval (rows grouped so that each group walks
        // one path), untracked.
        let z_in = z.clone().inner();
        let cond_in = cond.clone().inner();
        let mut order = Vec::with_capacity(b);
        let mut landed = Vec::new();
        for i in 0..steps {
            let rows: Vec<i64> = (0..b)
                .filter(|&r| interval[r] == i)
                .map(|r| r as i64)
                .collect();
            if rows.is_empty() {
                continue;
            }
            let idx = Tensor::<1, Int>::from_data(
                TensorData::new(rows.clone(), [rows.len()]),
                &z_in.device(),
            );
            let mut zg = z_in.clone().select(0, idx.clone());
            let cg = cond_in.clone().select(0, idx);
            let path = self.teacher_path(self.student_levels[i], self.student_levels[i + 1]);
            for w in path.windows(2) {
                zg = self
                    .ddpm
                    .ddim_step(&self.teacher, zg, w[0], w[1], cg.clone(), 1);
            }
            order.extend(rows.iter().map(|&r| r as usize));
            landed.push(zg);
        }
        // Back to the batch's row order.
        let mut inverse = vec![0i64; b];
        for (pos, &row) in order.iter().enumerate() {
            inverse[row] = pos as i64;
        }
        let inverse = Tensor::<1, Int>::from_data(TensorData::new(inverse, [b]), &z_in.device());
        let z_target = Tensor::cat(landed, 0).select(0, inverse);

        // x̃ from the landing point, then the noise target; at b = 0 the landing point is x̃.
        let ratio = |r: usize| {
            if to(r) == 0 {
                0.0
            } else {
                sigma(to(r)) / sigma(from(r))
            }
        };
        let denominator = |r: usize| {
            if to(r) == 0 {
                1.0
            } else {
                alpha(to(r)) - ratio(r) * alpha(from(r))
            }
        };
        let col_in = |f: &dyn Fn(usize) -> f64| column(f).inner().reshape([b, 1, 1]);
        let x_target = (z_target - z_in.clone() * col_in(&ratio)) / col_in(&denominator);
        let eps_target =
            (z_in - x_target * col_in(&|r| alpha(from(r)))) / col_in(&|r| sigma(from(r)));

        let t = column(&|r| schedule.time_input(from(r) - 1) as f64);
        let pred = model.forward(z, t.clone(), t, cond);
        Ok(regression_loss(pred, Tensor::from_inner(eps_target)))
    }
}

/// One-step distillation of a flow-matching teacher (see the [module docs](self)): the
/// [`Objective`] of a student sampled by one Euler step.
pub struct OneStepDistillation<T: VelocityModel> {
    teacher: T,
    teacher_sampler: Sampler,
}

impl<T: VelocityModel> OneStepDistillation<T> {
    /// `teacher` (a model without autodiff) is integrated as `flow_matching` samples it.
    pub fn new(flow_matching: &FlowMatching, teacher: T) -> Result<Self> {
        if flow_matching.config().steps < 2 {
            return Err(BaselineError::config(
                "teacher steps",
                "a one-step teacher has nothing to distill",
            ));
        }
        Ok(Self {
            teacher,
            teacher_sampler: flow_matching.sampler(),
        })
    }

    /// The student's generator: one Euler step.
    pub fn student() -> FlowMatching {
        FlowMatching::new(crate::flow_matching::FlowMatchingConfig { steps: 1 })
            .expect("one step is a valid configuration")
    }
}

impl<T: VelocityModel> Objective for OneStepDistillation<T> {
    fn loss<M: VelocityModel>(
        &self,
        model: &M,
        x: Tensor<3>,
        cond: Tensor<2>,
        rng: &mut impl Rng,
    ) -> roamflow_meanflow::Result<MeanFlowLoss> {
        // The data only sets the batch; the target is the teacher's solution.
        let b = check_batch(model, &x, &cond)?;
        check_same_shape(&self.teacher, model)?;
        let [_, h, d] = x.dims();
        let device = x.device();
        let e = randn(rng, [b, h, d], &device);
        let solved =
            self.teacher_sampler
                .run(&self.teacher, e.clone().inner(), cond.clone().inner())?;
        let target = e.clone().inner() - solved;
        let one = Tensor::<1>::ones([b], &device);
        let pred = model.forward(e, one.clone(), one, cond);
        Ok(regression_loss(pred, Tensor::from_inner(target)))
    }
}

/// A teacher and its student must have the same sizes (the student starts from the
/// teacher's weights).
fn check_same_shape<T: VelocityModel, M: VelocityModel>(
    teacher: &T,
    student: &M,
) -> roamflow_meanflow::Result<()> {
    let (t, s) = (teacher.shape(), student.shape());
    if t == s {
        Ok(())
    } else {
        Err(roamflow_meanflow::MeanFlowError::config(
            "teacher",
            format!("the teacher's sizes {t:?} differ from the student's {s:?}"),
        ))
    }
}
