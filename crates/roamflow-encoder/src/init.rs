//! Seeded weight initialisation.
//!
//! burn initialises layers from its device RNG; RoamFlow wants the same seed to give the same
//! network, so every module of this crate is re-initialised after construction by
//! [`SeededInit`], a [`ModuleMapper`] that walks the parameters in their fixed order:
//!
//! - 4-D tensors (convolution kernels `[c_out, c_in / groups, kh, kw]`): Kaiming normal with
//!   `fan_in = (c_in / groups) * kh * kw`. (torchvision uses `fan_out = c_out * kh * kw`,
//!   which gives a depthwise kernel `1 / c` of the fan-in variance; with fresh BatchNorm
//!   statistics an untrained B0 in inference mode then outputs features around 1e-12.)
//! - 2-D tensors (burn `Linear` weights, `[d_in, d_out]`): uniform in `±1 / sqrt(d_in)`,
//!   PyTorch's default;
//! - 1-D tensors named `bias`: zero; other 1-D tensors (norm scales and shifts) keep their
//!   deterministic `1` / `0` initialisation.

use burn::module::{ModuleMapper, Param};
use burn::tensor::{Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Re-initialises every float parameter from a seeded ChaCha8 stream.
pub(crate) struct SeededInit {
    rng: ChaCha8Rng,
    path: Vec<String>,
}

impl SeededInit {
    pub(crate) fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed),
            path: Vec::new(),
        }
    }

    fn normal(&mut self) -> f32 {
        // Box-Muller.
        let u1: f32 = self.rng.random_range(f32::EPSILON..1.0);
        let u2: f32 = self.rng.random();
        (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
    }
}

impl ModuleMapper for SeededInit {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let dims = param.shape().dims::<D>();
        let n: usize = dims.iter().product();
        let values: Option<Vec<f32>> = match D {
            4 => {
                let std = (2.0 / (dims[1] * dims[2] * dims[3]).max(1) as f32).sqrt();
                Some((0..n).map(|_| self.normal() * std).collect())
            }
            2 => {
                let bound = 1.0 / (dims[0].max(1) as f32).sqrt();
                Some(
                    (0..n)
                        .map(|_| self.rng.random_range(-bound..=bound))
                        .collect(),
                )
            }
            1 if self.path.last().map(String::as_str) == Some("bias") => Some(vec![0.0; n]),
            _ => None,
        };
        match values {
            Some(values) => param.map(|t| {
                let device = t.device();
                let require_grad = t.is_require_grad();
                Tensor::from_data(TensorData::new(values, dims), &device)
                    .set_require_grad(require_grad)
            }),
            None => param,
        }
    }
}
