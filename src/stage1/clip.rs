//! Gradient clipping by the global norm: all of a module's gradients scaled by one factor,
//! so that their joint L2 norm is at most the limit (burn's `GradientClippingConfig::Norm`
//! clips each tensor on its own, which changes the update's direction).

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

/// Sums the squares of the gradients of the visited parameters.
struct SquaredNorm<'a> {
    grads: &'a GradientsParams,
    sum: Option<Tensor<1>>,
}

impl ModuleVisitor for SquaredNorm<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let s = g.square().sum();
            self.sum = Some(match self.sum.take() {
                Some(acc) => acc + s,
                None => s,
            });
        }
    }
}

/// Multiplies the gradients of the visited parameters by `scale`.
struct Scale<'a> {
    grads: &'a mut GradientsParams,
    scale: f32,
}

impl ModuleVisitor for Scale<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.scale));
        }
    }
}

/// The global L2 norm of the gradients in `grads` of `module`'s parameters (those of its
/// parameters without a gradient there do not count).
pub fn global_norm<M: Module>(module: &M, grads: &GradientsParams) -> f32 {
    let mut visitor = SquaredNorm { grads, sum: None };
    module.visit(&mut visitor);
    visitor
        .sum
        .map_or(0.0, |s| s.into_scalar::<f32>().max(0.0).sqrt())
}

/// Scales the gradients in `grads` of `module`'s parameters by one factor so that their
/// global norm is at most `max_norm`; returns the norm before clipping. A non-finite norm
/// is left alone (the trainer's finiteness check reports it).
pub fn clip_global_norm<M: Module>(module: &M, grads: &mut GradientsParams, max_norm: f32) -> f32 {
    let norm = global_norm(module, grads);
    if norm.is_finite() && norm > max_norm && norm > 0.0 {
        let mut visitor = Scale {
            grads,
            scale: max_norm / norm,
        };
        module.visit(&mut visitor);
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::{Linear, LinearConfig};
    use burn::tensor::Device;

    #[test]
    fn the_global_norm_is_clipped_as_one_vector() {
        let device = Device::flex().autodiff();
        let linear: Linear = LinearConfig::new(3, 2).init(&device);
        let x = Tensor::<2>::from_floats([[1.0, -2.0, 3.0], [0.5, 0.0, -1.0]], &device);
        let loss = linear.forward(x).sum().mul_scalar(10.0);
        let mut raw = loss.backward();
        let mut grads = GradientsParams::from_module(&mut raw, &linear);
        let weight = grads.get::<2>(linear.weight.id).unwrap();
        let bias = grads.get::<1>(linear.bias.as_ref().unwrap().id).unwrap();
        let by_hand = (weight.clone().square().sum().into_scalar::<f32>()
            + bias.clone().square().sum().into_scalar::<f32>())
        .sqrt();
        let norm = global_norm(&linear, &grads);
        assert!(
            (norm - by_hand).abs() < 1e-4 * by_hand,
            "{norm} vs {by_hand}"
        );
        // Above the limit: one factor for every tensor, the joint norm at the limit.
        let before = clip_global_norm(&linear, &mut grads, 1.0);
        assert!((before - by_hand).abs() < 1e-4 * by_hand);
        assert!((global_norm(&linear, &grads) - 1.0).abs() < 1e-4);
        let w2 = grads.get::<2>(linear.weight.id).unwrap();
        let ratio = (w2.div(weight).mean().into_scalar::<f32>() - 1.0 / by_hand).abs();
        assert!(ratio < 1e-4, "the direction is kept");
        // Below the limit: nothing changes.
        clip_global_norm(&linear, &mut grads, 10.0);
        assert!((global_norm(&linear, &grads) - 1.0).abs() < 1e-4);
    }
}
