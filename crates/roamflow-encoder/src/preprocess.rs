//! Turning camera frames into network inputs.
//!
//! - RGB: `u8` HWC (row-major, channels last, as cameras and `image` deliver them) to `f32`
//!   NCHW, scaled to `[0, 1]` and normalised with the ImageNet mean and standard deviation
//!   (what torchvision's B0 weights expect).
//! - Depth: metres to `[0, 1]` by dividing by the camera's maximum range and clamping;
//!   readings beyond the range (or `+inf`, "no return") become 1, NaN is an error.
//!
//! Both take a batch of frames of one size and return one `[B, C, H, W]` tensor.

use burn::tensor::{Device, Tensor, TensorData};

use crate::error::{EncoderError, Result, shape_err};

/// ImageNet channel means (RGB), torchvision's normalisation.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet channel standard deviations (RGB).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// Normalises RGB frames (`u8`, HWC, each `height * width * 3` bytes) to a
/// `[B, 3, height, width]` tensor.
pub fn rgb_to_tensor(
    frames: &[&[u8]],
    height: usize,
    width: usize,
    device: &Device,
) -> Result<Tensor<4>> {
    if frames.is_empty() || height == 0 || width == 0 {
        return Err(shape_err(
            "RGB batch",
            "at least one frame of positive size",
            format!("{} frames of {height}x{width}", frames.len()),
        ));
    }
    let hw = height * width;
    let mut out = vec![0.0f32; frames.len() * 3 * hw];
    for (i, frame) in frames.iter().enumerate() {
        if frame.len() != hw * 3 {
            return Err(shape_err(
                format!("RGB frame {i}"),
                format!("{} bytes ({height}x{width}x3)", hw * 3),
                format!("{} bytes", frame.len()),
            ));
        }
        let base = i * 3 * hw;
        for (p, px) in frame.chunks_exact(3).enumerate() {
            for c in 0..3 {
                out[base + c * hw + p] =
                    (px[c] as f32 / 255.0 - IMAGENET_MEAN[c]) / IMAGENET_STD[c];
            }
        }
    }
    Ok(Tensor::from_data(
        TensorData::new(out, [frames.len(), 3, height, width]),
        device,
    ))
}

/// Scales depth frames (metres, row-major, each `height * width` values) to a
/// `[B, 1, height, width]` tensor in `[0, 1]`, dividing by `max_range_m`.
pub fn depth_to_tensor(
    frames: &[&[f32]],
    height: usize,
    width: usize,
    max_range_m: f32,
    device: &Device,
) -> Result<Tensor<4>> {
    if !(max_range_m.is_finite() && max_range_m > 0.0) {
        return Err(EncoderError::InvalidConfig(format!(
            "max_range_m must be positive and finite, got {max_range_m}"
        )));
    }
    if frames.is_empty() || height == 0 || width == 0 {
        return Err(shape_err(
            "depth batch",
            "at least one frame of positive size",
            format!("{} frames of {height}x{width}", frames.len()),
        ));
    }
    let hw = height * width;
    let mut out = Vec::with_capacity(frames.len() * hw);
    for (i, frame) in frames.iter().enumerate() {
        if frame.len() != hw {
            return Err(shape_err(
                format!("depth frame {i}"),
                format!("{hw} values ({height}x{width})"),
                format!("{} values", frame.len()),
            ));
        }
        for &d in frame.iter() {
            if d.is_nan() {
                return Err(EncoderError::NonFinite {
                    what: format!("depth frame {i}"),
                });
            }
            out.push((d / max_range_m).clamp(0.0, 1.0));
        }
    }
    Ok(Tensor::from_data(
        TensorData::new(out, [frames.len(), 1, height, width]),
        device,
    ))
}
