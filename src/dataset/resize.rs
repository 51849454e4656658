//! Resampling frames to another size: area averaging when shrinking by whole factors,
//! bilinear interpolation (pixel centres aligned) otherwise. Depth is resampled in metres
//! exactly like a colour channel, then rounded back to the stored millimetre.

use super::error::DatasetError;
use super::load::Frame;

/// Resamples an `[h, w]` frame to `to = [h', w']`.
///
/// Errors: a zero target size, or buffers that do not match `from`.
pub fn resize_frame(
    frame: &Frame,
    from: [usize; 2],
    to: [usize; 2],
) -> Result<Frame, DatasetError> {
    check_size(to)?;
    let pixels = from[0] * from[1];
    if frame.rgb.len() != pixels * 3 || frame.depth_mm.len() != pixels {
        return Err(DatasetError::Config {
            field: "frame".into(),
            reason: format!(
                "{} colour bytes and {} depths do not make a {}x{} frame",
                frame.rgb.len(),
                frame.depth_mm.len(),
                from[0],
                from[1]
            ),
        });
    }
    if from == to {
        return Ok(frame.clone());
    }
    let rgb: Vec<f32> = frame.rgb.iter().map(|&c| c as f32).collect();
    let rgb = resample(&rgb, from, to, 3)
        .into_iter()
        .map(|c| c.round().clamp(0.0, 255.0) as u8)
        .collect();
    let depth = resample(&frame.depth_m(), from, to, 1);
    Ok(Frame::from_metres(rgb, &depth))
}

pub(crate) fn check_size(size: [usize; 2]) -> Result<(), DatasetError> {
    if size[0] == 0 || size[1] == 0 || size[0] > 16_384 || size[1] > 16_384 {
        return Err(DatasetError::Config {
            field: "image size".into(),
            reason: format!(
                "must be 1..=16384 pixels each way, got {}x{}",
                size[0], size[1]
            ),
        });
    }
    Ok(())
}

/// Resamples an interleaved `[h, w, channels]` image.
fn resample(src: &[f32], from: [usize; 2], to: [usize; 2], channels: usize) -> Vec<f32> {
    let [h, w] = from;
    let [th, tw] = to;
    let mut out = vec![0.0; th * tw * channels];
    if h % th == 0 && w % tw == 0 {
        // Whole-factor shrink: every output pixel is the mean of its block.
        let (fy, fx) = (h / th, w / tw);
        let inv = 1.0 / (fy * fx) as f32;
        for y in 0..th {
            for x in 0..tw {
                let o = (y * tw + x) * channels;
                for sy in y * fy..(y + 1) * fy {
                    for sx in x * fx..(x + 1) * fx {
                        let s = (sy * w + sx) * channels;
                        for c in 0..channels {
                            out[o + c] += src[s + c];
                        }
                    }
                }
                for v in &mut out[o..o + channels] {
                    *v *= inv;
                }
            }
        }
        return out;
    }
    let axis = |i: usize, n: usize, tn: usize| {
        let p = ((i as f32 + 0.5) * n as f32 / tn as f32 - 0.5).clamp(0.0, (n - 1) as f32);
        let i0 = p.floor() as usize;
        (i0, (i0 + 1).min(n - 1), p - i0 as f32)
    };
    for y in 0..th {
        let (y0, y1, wy) = axis(y, h, th);
        for x in 0..tw {
            let (x0, x1, wx) = axis(x, w, tw);
            let o = (y * tw + x) * channels;
            for c in 0..channels {
                let at = |yy: usize, xx: usize| src[(yy * w + xx) * channels + c];
                let top = at(y0, x0) * (1.0 - wx) + at(y0, x1) * wx;
                let bottom = at(y1, x0) * (1.0 - wx) + at(y1, x1) * wx;
                out[o + c] = top * (1.0 - wy) + bottom * wy;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whole_factor_shrink_averages_blocks() {
        // 2x4 depth, 2x2 blocks.
        let frame = Frame::from_metres(
            (0..24).map(|v| v as u8 * 10).collect(),
            &[1.0, 2.0, 5.0, 5.0, 3.0, 4.0, 5.0, 7.0],
        );
        let small = resize_frame(&frame, [2, 4], [1, 2]).unwrap();
        assert_eq!(small.depth_mm, vec![2500, 5500]);
        // Red of pixels 0, 1, 4, 5: 0, 30, 120, 150 -> 75.
        assert_eq!(small.rgb[0], 75);
        assert_eq!(small.rgb.len(), 6);
    }

    #[test]
    fn bilinear_keeps_constants_and_interpolates() {
        let frame = Frame::from_metres(
            vec![100; 3 * 3 * 3],
            &[0.0, 1.0, 2.0, 0.0, 1.0, 2.0, 0.0, 1.0, 2.0],
        );
        let big = resize_frame(&frame, [3, 3], [2, 5]).unwrap();
        assert!(big.rgb.iter().all(|&c| c == 100));
        assert_eq!(big.depth_mm.len(), 10);
        // Row is a ramp 0..2 sampled at x = (i + 0.5) * 3/5 - 0.5, clamped.
        let expected = [0, 400, 1000, 1600, 2000];
        assert_eq!(big.depth_mm[..5], expected);
    }

    #[test]
    fn bad_sizes_are_errors() {
        let frame = Frame {
            rgb: vec![0; 12],
            depth_mm: vec![0; 4],
        };
        assert!(resize_frame(&frame, [2, 2], [0, 2]).is_err());
        assert!(resize_frame(&frame, [3, 2], [1, 1]).is_err());
    }
}
