//! The tokens' sinusoidal positions.

use burn::tensor::{Device, Tensor, TensorData};

/// Sinusoidal positions `[n, d]` (Vaswani et al.; NoMaD's `PositionalEncoding`).
pub fn sinusoidal_positions(n: usize, d: usize, device: &Device) -> Tensor<2> {
    let mut v = vec![0.0f32; n * d];
    for p in 0..n {
        for i in 0..d {
            let k = (i / 2 * 2) as f32;
            let angle = p as f32 / 10000f32.powf(k / d as f32);
            v[p * d + i] = if i % 2 == 0 { angle.sin() } else { angle.cos() };
        }
    }
    Tensor::from_data(TensorData::new(v, [n, d]), device)
}
