//! The evaluator head: an MLP that scores each candidate trajectory given the latent C_t.

use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::mish;
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::{EvaluatorError, Result};

/// Sizes of the evaluator head.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EvaluatorConfig {
    /// Width of C_t.
    pub cond_dim: usize,
    /// Waypoints per trajectory (T).
    pub horizon: usize,
    /// Dimensions per waypoint (D, 2 for x and y).
    pub action_dim: usize,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Factor applied to waypoint coordinates before the MLP (trajectories are a few
    /// metres long; the default 1.0 keeps metres).
    pub trajectory_scale: f32,
}

impl Default for EvaluatorConfig {
    fn default() -> Self {
        Self {
            cond_dim: 256,
            horizon: 8,
            action_dim: 2,
            hidden: vec![256, 256],
            trajectory_scale: 1.0,
        }
    }
}

impl EvaluatorConfig {
    /// Checks the sizes.
    pub fn validate(&self) -> Result<()> {
        if self.cond_dim == 0 || self.horizon == 0 || self.action_dim == 0 {
            return Err(EvaluatorError::Config {
                field: "cond_dim/horizon/action_dim",
                reason: "must be positive".into(),
            });
        }
        if self.hidden.contains(&0) {
            return Err(EvaluatorError::Config {
                field: "hidden",
                reason: "layer widths must be positive".into(),
            });
        }
        if !(self.trajectory_scale.is_finite() && self.trajectory_scale > 0.0) {
            return Err(EvaluatorError::Config {
                field: "trajectory_scale",
                reason: "must be positive".into(),
            });
        }
        Ok(())
    }

    /// Builds the head with freshly initialised weights on `device`.
    pub fn init(&self, device: &Device) -> Result<EvaluatorHead> {
        self.validate()?;
        let mut layers = Vec::new();
        let mut width = self.cond_dim + self.horizon * self.action_dim;
        for &h in &self.hidden {
            layers.push(LinearConfig::new(width, h).init(device));
            width = h;
        }
        let output = LinearConfig::new(width, 1).init(device);
        Ok(EvaluatorHead {
            layers,
            output,
            cond_dim: self.cond_dim,
            horizon: self.horizon,
            action_dim: self.action_dim,
            trajectory_scale: self.trajectory_scale,
        })
    }
}

/// Scores candidate trajectories: `s_φ(C_t, τ)`.
#[derive(Module, Debug)]
pub struct EvaluatorHead {
    layers: Vec<Linear>,
    output: Linear,
    #[module(skip)]
    cond_dim: usize,
    #[module(skip)]
    horizon: usize,
    #[module(skip)]
    action_dim: usize,
    #[module(skip)]
    trajectory_scale: f32,
}

fn shape_error(what: &'static str, expected: String, got: &[usize]) -> EvaluatorError {
    EvaluatorError::Shape {
        what,
        expected,
        got: format!("{got:?}"),
    }
}

impl EvaluatorHead {
    /// Scores `trajectories` `[B, N, T, D]` under conditions `cond` `[B, C]`: returns
    /// `[B, N]`. Shape mismatches and NaN inputs are errors.
    pub fn forward(&self, cond: Tensor<2>, trajectories: Tensor<4>) -> Result<Tensor<2>> {
        let [b, c] = cond.dims();
        let [tb, n, t, d] = trajectories.dims();
        if c != self.cond_dim {
            return Err(shape_error(
                "condition",
                format!("[B, {}]", self.cond_dim),
                &[b, c],
            ));
        }
        if tb != b || t != self.horizon || d != self.action_dim || n == 0 {
            return Err(shape_error(
                "trajectories",
                format!("[{b}, N >= 1, {}, {}]", self.horizon, self.action_dim),
                &[tb, n, t, d],
            ));
        }
        if cond.clone().contains_nan().into_scalar::<bool>() {
            return Err(EvaluatorError::NonFinite { what: "condition" });
        }
        if trajectories.clone().contains_nan().into_scalar::<bool>() {
            return Err(EvaluatorError::NonFinite {
                what: "trajectories",
            });
        }
        Ok(self.forward_unchecked(cond, trajectories))
    }

    /// [`Self::forward`] without the checks, for inner loops whose inputs are known good.
    pub fn forward_unchecked(&self, cond: Tensor<2>, trajectories: Tensor<4>) -> Tensor<2> {
        let [b, n, t, d] = trajectories.dims();
        let flat = trajectories.reshape([b, n, t * d]) * self.trajectory_scale;
        let cond = cond.unsqueeze_dim::<3>(1).expand([b, n, self.cond_dim]);
        let mut x = Tensor::cat(vec![cond, flat], 2);
        for layer in &self.layers {
            x = mish(layer.forward(x));
        }
        self.output.forward(x).reshape([b, n])
    }

    /// The regression loss of the paper's Eq. 8: mean squared error between the head's
    /// scores and the target scores `[B, N]`.
    pub fn loss(
        &self,
        cond: Tensor<2>,
        trajectories: Tensor<4>,
        targets: Tensor<2>,
    ) -> Result<Tensor<1>> {
        Ok(self.loss_terms(cond, trajectories, targets)?.mse)
    }

    /// Eq. 8's mean squared error and a ranking term next to it: the mean squared error
    /// of the scores and targets after each row (one observation's `N` candidates) is
    /// centred on its own mean. The plain regression is dominated by how good an
    /// observation's candidates are on the whole; selection only uses the differences
    /// within a row, which the centred term isolates. It is zero for scores that equal
    /// the targets up to a per-row offset.
    pub fn loss_terms(
        &self,
        cond: Tensor<2>,
        trajectories: Tensor<4>,
        targets: Tensor<2>,
    ) -> Result<EvaluatorLoss> {
        let scores = self.forward(cond, trajectories)?;
        if scores.dims() != targets.dims() {
            return Err(shape_error(
                "targets",
                format!("{:?}", scores.dims()),
                &targets.dims(),
            ));
        }
        if targets.clone().contains_nan().into_scalar::<bool>() {
            return Err(EvaluatorError::NonFinite { what: "targets" });
        }
        let error = scores - targets;
        let centred = error.clone() - error.clone().mean_dim(1);
        Ok(EvaluatorLoss {
            mse: error.powi_scalar(2).mean(),
            ranking: centred.powi_scalar(2).mean(),
        })
    }

    /// Number of trainable parameters.
    pub fn num_parameters(&self) -> usize {
        self.num_params()
    }
}

/// The two terms of [`EvaluatorHead::loss_terms`], one element each.
#[derive(Clone, Debug)]
pub struct EvaluatorLoss {
    /// Eq. 8: mean squared error of scores and targets.
    pub mse: Tensor<1>,
    /// Mean squared error after centring each row: how well the head ranks one
    /// observation's candidates.
    pub ranking: Tensor<1>,
}

#[cfg(test)]
mod tests {
    use burn::tensor::{Device, Tensor, TensorData};

    use super::*;

    #[test]
    fn ranking_term_ignores_a_per_row_offset_and_sees_a_swap() {
        let device = Device::flex();
        let head = EvaluatorConfig {
            cond_dim: 4,
            horizon: 2,
            ..EvaluatorConfig::default()
        }
        .init(&device)
        .unwrap();
        let cond = Tensor::<2>::from_data(TensorData::new(vec![0.3f32; 8], [2, 4]), &device);
        let traj: Vec<f32> = (0..2 * 3 * 2 * 2).map(|k| 0.1 * k as f32).collect();
        let traj = Tensor::<4>::from_data(TensorData::new(traj, [2, 3, 2, 2]), &device);
        let scores: Vec<f32> = head
            .forward(cond.clone(), traj.clone())
            .unwrap()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let value = |t: &Tensor<1>| t.clone().into_scalar::<f32>();
        // Targets = scores + a different constant per row: MSE > 0, ranking = 0.
        let shifted: Vec<f32> = scores
            .iter()
            .enumerate()
            .map(|(k, s)| s + if k < 3 { 5.0 } else { -2.0 })
            .collect();
        let targets = Tensor::<2>::from_data(TensorData::new(shifted, [2, 3]), &device);
        let l = head
            .loss_terms(cond.clone(), traj.clone(), targets)
            .unwrap();
        assert!(
            (value(&l.mse) - (25.0 + 4.0) / 2.0).abs() < 1e-3,
            "{}",
            value(&l.mse)
        );
        assert!(value(&l.ranking) < 1e-8, "{}", value(&l.ranking));
        // Swapping two targets of a row changes the ranking term by the hand value.
        let mut swapped = scores.clone();
        swapped.swap(0, 1);
        let d = scores[0] - scores[1];
        let targets = Tensor::<2>::from_data(TensorData::new(swapped, [2, 3]), &device);
        let l = head.loss_terms(cond, traj, targets).unwrap();
        // Row 0 errors: (d, -d, 0), centred the same; mean over 6 entries.
        let expected = 2.0 * d * d / 6.0;
        assert!((value(&l.ranking) - expected).abs() < 1e-5 * (1.0 + expected));
        assert!((value(&l.mse) - expected).abs() < 1e-5 * (1.0 + expected));
    }
}
