//! Set-ups shared by the integration tests (each test file uses a part of them).
#![allow(dead_code)]

use burn::tensor::{Device, Tensor};
use rand::Rng;
use roamflow_meanflow::util::randn;
use roamflow_meanflow::{ConditionalUnet1D, UnetConfig};

/// The tiny UNet, initialised from `seed`.
pub fn tiny_unet(seed: u64, device: &Device) -> ConditionalUnet1D {
    UnetConfig {
        seed,
        ..UnetConfig::tiny()
    }
    .init(device)
    .expect("the tiny configuration is valid")
}

/// `b` trajectories `[b, 8, 2]` and conditions `[b, 16]` of standard normal noise: the
/// tiny UNet's inputs.
pub fn tiny_inputs(rng: &mut impl Rng, b: usize, device: &Device) -> (Tensor<3>, Tensor<2>) {
    let z = randn(rng, [b, 8, 2], device);
    let cond = randn(rng, [b, 16], device);
    (z, cond)
}
