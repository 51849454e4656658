//! The time derivative MeanFlow's target needs, without reverse-mode autodiff.
//!
//! MeanFlow's identity `u(z_t, r, t) = v - (t - r) du/dt` uses the total derivative along
//! the flow, `du/dt = v · ∂u/∂z + ∂u/∂t` with `r` held fixed: the Jacobian-vector product of
//! `u(z, r, t)` with the tangent `(dz, dr, dt) = (v, 0, 1)`. It sits inside the
//! stop-gradient target, so no gradient flows through it and it can be computed on a
//! non-autodiff copy of the model:
//!
//! - [`JvpMethod::Exact`] pushes the tangent through the network in one forward-mode pass
//!   ([`crate::dual`]); exact up to f32 rounding. In the training loss the same pass also
//!   yields the prediction `u` (its primal is bit-for-bit the forward pass), so a MeanFlow
//!   step costs one tangent pass plus the backward pass: on the paper-size UNet at batch 64
//!   about 1.3x a flow-matching step, against 1.5x for the finite difference.
//! - [`JvpMethod::FiniteDifference`] is the central difference
//!   `(u(z + εv, r, t + ε) - u(z - εv, r, t - ε)) / 2ε`: two forward passes, works with any
//!   [`VelocityModel`], error `O(ε²)` from curvature plus `O(f32 eps / ε)` from rounding.
//! - [`JvpMethod::AlphaFlow`] is not a derivative but a discrete target (α-Flow), handled by
//!   the objective.

use burn::tensor::Tensor;
use serde::{Deserialize, Serialize};

use crate::dual::Dual;
use crate::error::{MeanFlowError, Result};
use crate::model::{VelocityModel, check_inputs};
use crate::util::check_dims;

/// How the MeanFlow objective obtains its target.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum JvpMethod {
    /// Exact forward-mode JVP through the model's tangent pass (the default; needs a model
    /// whose [`forward_dual`](VelocityModel::forward_dual) returns `Some`).
    #[default]
    Exact,
    /// Central finite difference with step `eps` in time (and `eps · v` in `z`), in f32.
    FiniteDifference {
        /// The step. 3e-3 (≈ 2^(-25/3), the value public ports use) is a good default.
        eps: f32,
    },
    /// α-Flow's discrete target `u_tgt = α v + (1 - α) u(z_t - α(t - r) v, r, t - α(t - r))`
    /// (stop-gradient), which needs no derivative at all: α = 1 is trajectory flow
    /// matching, α -> 0 recovers MeanFlow. Rows with `r = t` use `v`.
    AlphaFlow {
        /// α in `(0, 1]`.
        alpha: f32,
    },
}

impl JvpMethod {
    /// The finite difference with the recommended step (3e-3).
    pub fn finite_difference() -> Self {
        Self::FiniteDifference { eps: 3e-3 }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        match *self {
            Self::Exact => Ok(()),
            Self::FiniteDifference { eps } => {
                if eps.is_finite() && eps > 0.0 && eps < 0.5 {
                    Ok(())
                } else {
                    Err(MeanFlowError::config(
                        "jvp.eps",
                        format!("must be in (0, 0.5), got {eps}"),
                    ))
                }
            }
            Self::AlphaFlow { alpha } => {
                if alpha.is_finite() && alpha > 0.0 && alpha <= 1.0 {
                    Ok(())
                } else {
                    Err(MeanFlowError::config(
                        "jvp.alpha",
                        format!("must be in (0, 1], got {alpha}"),
                    ))
                }
            }
        }
    }
}

/// `du/dt = v · ∂u/∂z + ∂u/∂t` at `(z, r, t | cond)` (`r` fixed), by `method`, without
/// gradient tracking: the model is evaluated as [`valid()`](burn::module::Module::valid)
/// and the result carries no autodiff graph.
///
/// `method` must be [`JvpMethod::Exact`] or [`JvpMethod::FiniteDifference`].
pub fn time_derivative<M: VelocityModel>(
    model: &M,
    z: Tensor<3>,
    r: Tensor<1>,
    t: Tensor<1>,
    cond: Tensor<2>,
    v: Tensor<3>,
    method: JvpMethod,
) -> Result<Tensor<3>> {
    method.validate()?;
    check_inputs(model.shape(), &z, &r, &t, &cond)?;
    check_dims("v", &v, z.dims().map(Some))?;
    let frozen = model.valid();
    let (z, r, t, cond, v) = (z.inner(), r.inner(), t.inner(), cond.inner(), v.inner());
    match method {
        JvpMethod::Exact => {
            let dt = t.ones_like();
            let out = frozen
                .forward_dual(Dual::new(z, v), Dual::constant(r), Dual::new(t, dt), cond)
                .ok_or_else(|| {
                    MeanFlowError::Unsupported(
                        "JvpMethod::Exact needs a model with a tangent pass; use \
                         JvpMethod::FiniteDifference"
                            .into(),
                    )
                })?;
            Ok(out.tangent.unwrap_or_else(|| out.primal.zeros_like()))
        }
        JvpMethod::FiniteDifference { eps } => {
            let dz = v.mul_scalar(eps);
            let plus = frozen.forward(
                z.clone() + dz.clone(),
                r.clone(),
                t.clone().add_scalar(eps),
                cond.clone(),
            );
            let minus = frozen.forward(z - dz, r, t.sub_scalar(eps), cond);
            Ok((plus - minus).div_scalar(2.0 * eps))
        }
        JvpMethod::AlphaFlow { .. } => Err(MeanFlowError::Unsupported(
            "JvpMethod::AlphaFlow defines a target, not a derivative".into(),
        )),
    }
}
