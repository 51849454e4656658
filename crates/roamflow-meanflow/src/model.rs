//! The [`VelocityModel`] trait: what the MeanFlow objective, the samplers and the stochastic
//! transport need from a network.

use burn::module::Module;
use burn::tensor::Tensor;

use crate::dual::Dual;
use crate::error::{MeanFlowError, Result};
use crate::util::{check_dims, repeat_rows};

/// The tensor sizes a velocity model works with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ModelShape {
    /// T, the number of steps of an action sequence.
    pub horizon: usize,
    /// D, the dimensions of one action.
    pub action_dim: usize,
    /// C, the width of the condition vector (C_t).
    pub cond_dim: usize,
}

/// A network predicting MeanFlow's average velocity `u(z, r, t | cond)`.
///
/// Shapes: `z: [B, T, D]`, `r, t: [B]`, `cond: [B, C]`, output `[B, T, D]`. Times follow
/// MeanFlow's convention (data at `t = 0`, noise at `t = 1`, `0 <= r <= t <= 1`); with
/// `r = t` the output is the instantaneous flow-matching velocity.
///
/// Implementors provide the plain forward pass and, where they can, an exact forward-mode
/// tangent pass ([`forward_dual`](VelocityModel::forward_dual)), which the objective's
/// [`JvpMethod::Exact`](crate::JvpMethod::Exact) uses. Both implementations in this crate
/// ([`ConditionalUnet1D`](crate::ConditionalUnet1D), [`MlpVelocity`](crate::MlpVelocity))
/// have one.
pub trait VelocityModel: Module {
    /// The sizes this model was built for.
    fn shape(&self) -> ModelShape;

    /// `u(z, r, t | cond)`. Inputs are assumed to have the shapes above: call
    /// [`try_forward`](VelocityModel::try_forward) for a checked call.
    fn forward(&self, z: Tensor<3>, r: Tensor<1>, t: Tensor<1>, cond: Tensor<2>) -> Tensor<3>;

    /// The forward pass carrying tangents of `z`, `r` and `t` (the condition is held
    /// fixed): returns `u` and its directional derivative, or `None` when the model has no
    /// tangent pass (the default).
    fn forward_dual(&self, z: Dual<3>, r: Dual<1>, t: Dual<1>, cond: Tensor<2>) -> Option<Dual<3>> {
        let _ = (z, r, t, cond);
        None
    }

    /// `u` for `candidates` samples per condition: `z: [B * candidates, T, D]` with the
    /// samples of condition `b` in rows `b * candidates .. (b + 1) * candidates`, and
    /// `r, t: [B]`, `cond: [B, C]` shared by them. The same numbers as
    /// [`forward`](VelocityModel::forward) on the repeated times and conditions; the default
    /// does exactly that, and a model may override it to compute its condition path once
    /// per condition (the UNet does).
    fn forward_candidates(
        &self,
        z: Tensor<3>,
        r: Tensor<1>,
        t: Tensor<1>,
        cond: Tensor<2>,
        candidates: usize,
    ) -> Tensor<3> {
        if candidates == 1 {
            return self.forward(z, r, t, cond);
        }
        let repeat = |x: Tensor<1>| {
            let b = x.dims()[0];
            x.unsqueeze_dim::<2>(1)
                .repeat_dim(1, candidates)
                .reshape([b * candidates])
        };
        self.forward(z, repeat(r), repeat(t), repeat_rows(cond, candidates))
    }

    /// [`forward`](VelocityModel::forward) after checking the input shapes.
    fn try_forward(
        &self,
        z: Tensor<3>,
        r: Tensor<1>,
        t: Tensor<1>,
        cond: Tensor<2>,
    ) -> Result<Tensor<3>> {
        check_inputs(self.shape(), &z, &r, &t, &cond)?;
        Ok(self.forward(z, r, t, cond))
    }

    /// The exact Jacobian-vector product: `u` and `du = ∂u/∂z dz + ∂u/∂r dr + ∂u/∂t dt`.
    ///
    /// Fails with [`MeanFlowError::Unsupported`] for a model without a tangent pass.
    #[allow(clippy::too_many_arguments)]
    fn jvp(
        &self,
        z: Tensor<3>,
        r: Tensor<1>,
        t: Tensor<1>,
        cond: Tensor<2>,
        dz: Tensor<3>,
        dr: Tensor<1>,
        dt: Tensor<1>,
    ) -> Result<(Tensor<3>, Tensor<3>)> {
        check_inputs(self.shape(), &z, &r, &t, &cond)?;
        check_dims("dz", &dz, z.dims().map(Some))?;
        check_dims("dr", &dr, [Some(r.dims()[0])])?;
        check_dims("dt", &dt, [Some(t.dims()[0])])?;
        let out = self
            .forward_dual(Dual::new(z, dz), Dual::new(r, dr), Dual::new(t, dt), cond)
            .ok_or_else(|| {
                MeanFlowError::Unsupported(
                    "this velocity model has no exact tangent pass; use JvpMethod::FiniteDifference"
                        .into(),
                )
            })?;
        let tangent = match out.tangent {
            Some(t) => t,
            None => out.primal.zeros_like(),
        };
        Ok((out.primal, tangent))
    }
}

/// Checks a request for `candidates` samples under `cond: [B, C]` (at least one
/// candidate, a non-empty batch of the model's width, finite values); returns `B`.
pub fn check_condition(shape: ModelShape, cond: &Tensor<2>, candidates: usize) -> Result<usize> {
    if candidates == 0 {
        return Err(MeanFlowError::config("candidates", "must be >= 1"));
    }
    check_dims("cond", cond, [None, Some(shape.cond_dim)])?;
    let b = cond.dims()[0];
    if b == 0 {
        return Err(MeanFlowError::shape(
            "cond",
            "a batch of at least one",
            &cond.dims(),
        ));
    }
    crate::util::check_finite("cond", cond)?;
    Ok(b)
}

/// Checks `z: [B, T, D]`, `r, t: [B]`, `cond: [B, C]` against `shape`; returns `B`.
pub fn check_inputs(
    shape: ModelShape,
    z: &Tensor<3>,
    r: &Tensor<1>,
    t: &Tensor<1>,
    cond: &Tensor<2>,
) -> Result<usize> {
    check_dims("z", z, [None, Some(shape.horizon), Some(shape.action_dim)])?;
    let b = z.dims()[0];
    if b == 0 {
        return Err(MeanFlowError::shape(
            "z",
            "a batch of at least one",
            &z.dims(),
        ));
    }
    check_dims("r", r, [Some(b)])?;
    check_dims("t", t, [Some(b)])?;
    check_dims("cond", cond, [Some(b), Some(shape.cond_dim)])?;
    Ok(b)
}
