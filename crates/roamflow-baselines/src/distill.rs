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

impl<T: VelocityModel> ProgressiveDistillation<T> {
    /// The student's noise target for `z: [B, T, D]` (untracked) whose row `r` sits at the
    /// start of student interval `interval[r]`: the teacher walks each row down its
    /// interval, and the target is the noise from which one DDIM jump lands there.
    fn noise_target(&self, z: Tensor<3>, cond: Tensor<2>, interval: &[usize]) -> Tensor<3> {
        let b = interval.len();
        let device = z.device();
        let schedule = self.ddpm.schedule();
        let steps = self.student_levels.len() - 1;
        let from = |row: usize| self.student_levels[interval[row]];
        let to = |row: usize| self.student_levels[interval[row] + 1];
        let alpha = |level: usize| schedule.alpha_bar(level).sqrt();
        let sigma = |level: usize| (1.0 - schedule.alpha_bar(level)).sqrt();
        let column = |f: &dyn Fn(usize) -> f64| {
            let v: Vec<f32> = (0..b).map(|row| f(row) as f32).collect();
            tensor_from(v, [b], &device).reshape([b, 1, 1])
        };

        // The teacher's landing point, rows grouped so that each group walks one path.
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
            let idx =
                Tensor::<1, Int>::from_data(TensorData::new(rows.clone(), [rows.len()]), &device);
            let mut zg = z.clone().select(0, idx.clone());
            let cg = cond.clone().select(0, idx);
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
        let inverse = Tensor::<1, Int>::from_data(TensorData::new(inverse, [b]), &device);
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
        let x_target = (z_target - z.clone() * column(&ratio)) / column(&denominator);
        (z - x_target * column(&|r| alpha(from(r)))) / column(&|r| sigma(from(r)))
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
        let column = |f: &dyn Fn(usize) -> f64| {
            let v: Vec<f32> = (0..b).map(|row| f(row) as f32).collect();
            tensor_from(v, [b], &device)
        };
        let alpha = |level: usize| schedule.alpha_bar(level).sqrt();
        let sigma = |level: usize| (1.0 - schedule.alpha_bar(level)).sqrt();
        let eps = randn(rng, [b, h, d], &device);
        let z = x * column(&|r| alpha(from(r))).reshape([b, 1, 1])
            + eps * column(&|r| sigma(from(r))).reshape([b, 1, 1]);

        let eps_target = self.noise_target(z.clone().inner(), cond.clone().inner(), &interval);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ddpm::DdpmConfig;
    use burn::module::Module;
    use burn::tensor::Device;
    use roamflow_meanflow::ModelShape;
    use roamflow_meanflow::util::to_vec;

    /// A deliberately inexact teacher whose estimate depends on the level, so that the
    /// path matters: the noise `value + t` (`t = k / K`, the timestep's time input).
    #[derive(Module, Debug)]
    struct LevelNoise {
        value: f32,
    }

    impl VelocityModel for LevelNoise {
        fn shape(&self) -> ModelShape {
            ModelShape {
                horizon: 1,
                action_dim: 1,
                cond_dim: 1,
            }
        }

        fn forward(&self, z: Tensor<3>, _r: Tensor<1>, t: Tensor<1>, _c: Tensor<2>) -> Tensor<3> {
            let b = z.dims()[0];
            z.zeros_like() + t.reshape([b, 1, 1]).add_scalar(self.value)
        }
    }

    /// The same target worked out on scalars: the teacher's DDIM steps along `path`
    /// (clipped clean estimates, the teacher's noise `0.3 + (level - 1) / 10`), then the
    /// one-jump inversion.
    fn by_hand(ddpm: &Ddpm, z: f64, path: &[usize]) -> f64 {
        let s = ddpm.schedule();
        let alpha = |l: usize| s.alpha_bar(l).sqrt();
        let sigma = |l: usize| (1.0 - s.alpha_bar(l)).sqrt();
        let noise = |l: usize| 0.3 + (l - 1) as f64 / 10.0;
        let mut zt = z;
        for w in path.windows(2) {
            let eps = noise(w[0]);
            let x = ((zt - sigma(w[0]) * eps) / alpha(w[0])).clamp(-1.0, 1.0);
            zt = if w[1] == 0 {
                x
            } else {
                alpha(w[1]) * x + sigma(w[1]) * eps
            };
        }
        let (a, b) = (path[0], path[path.len() - 1]);
        let x_target = if b == 0 {
            zt
        } else {
            let ratio = sigma(b) / sigma(a);
            (zt - ratio * z) / (alpha(b) - ratio * alpha(a))
        };
        (z - alpha(a) * x_target) / sigma(a)
    }

    #[test]
    fn targets_follow_the_teachers_own_path() {
        let device = Device::flex();
        let ddpm = Ddpm::new(DdpmConfig::default()).unwrap();
        // Teacher levels [10, 6, 2, 0]; student [10, 2, 0]: interval 0 walks 10 -> 6 -> 2,
        // interval 1 is the single step 2 -> 0.
        let round =
            ProgressiveDistillation::new(&ddpm, LevelNoise { value: 0.3 }, vec![10, 6, 2, 0])
                .unwrap();
        assert_eq!(round.student_levels(), [10, 2, 0]);
        let zs = [0.7f32, -0.2, 0.1];
        let interval = [0usize, 1, 0];
        let z = Tensor::<3>::from_data(TensorData::new(zs.to_vec(), [3, 1, 1]), &device);
        let cond = Tensor::<2>::zeros([3, 1], &device);
        let got = to_vec(round.noise_target(z, cond, &interval)).unwrap();
        for (r, (&zr, &i)) in zs.iter().zip(&interval).enumerate() {
            let path: &[usize] = if i == 0 { &[10, 6, 2] } else { &[2, 0] };
            let expected = by_hand(&ddpm, zr as f64, path) as f32;
            assert!(
                (got[r] - expected).abs() < 1e-4 * expected.abs().max(1.0),
                "row {r}: {} vs {expected}",
                got[r]
            );
        }
        // A path that skipped the teacher's level 6 gives another target: the test sees it.
        let skipped = by_hand(&ddpm, 0.7, &[10, 2]) as f32;
        assert!((got[0] - skipped).abs() > 1e-3, "{} vs {skipped}", got[0]);
    }
}
