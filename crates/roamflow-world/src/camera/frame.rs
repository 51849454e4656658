//! The RGB-D image ([`RgbdFrame`]): pixel access, normalised depth, conversion to
//! `image` pictures and PNG output.

use std::path::Path;

use crate::error::{Result, WorldError};

/// One RGB-D image.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdFrame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The depth range the frame was clipped to (metres); scales [`Self::save_depth_png`].
    pub max_depth: f32,
    /// Colour, sRGB, `height x width x 3` (HWC), row-major, row 0 at the top.
    pub rgb: Vec<u8>,
    /// Planar depth in metres, `height x width`, row-major, row 0 at the top; 0 where
    /// nothing was seen.
    pub depth: Vec<f32>,
}

impl RgbdFrame {
    /// A black frame with zero depth.
    pub fn new(width: usize, height: usize, max_depth: f32) -> Self {
        Self {
            width,
            height,
            max_depth,
            rgb: vec![0; width * height * 3],
            depth: vec![0.0; width * height],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The colour buffer (HWC, row 0 at the top).
    pub fn rgb(&self) -> &[u8] {
        &self.rgb
    }

    /// The depth buffer in metres (row 0 at the top).
    pub fn depth(&self) -> &[f32] {
        &self.depth
    }

    /// The colour of pixel (`x`, `y`), `y = 0` at the top. Panics when out of range.
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) out of range"
        );
        let k = (y * self.width + x) * 3;
        [self.rgb[k], self.rgb[k + 1], self.rgb[k + 2]]
    }

    /// The depth of pixel (`x`, `y`) in metres, `y = 0` at the top. Panics when out of
    /// range.
    pub fn depth_at(&self, x: usize, y: usize) -> f32 {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) out of range"
        );
        self.depth[y * self.width + x]
    }

    /// Depth divided by `max_depth`, in [0, 1] (Habitat's normalised depth), written
    /// into `out` (resized to `width * height`).
    pub fn normalized_depth_into(&self, out: &mut Vec<f32>) {
        let inv = if self.max_depth > 0.0 {
            1.0 / self.max_depth
        } else {
            0.0
        };
        out.clear();
        out.extend(self.depth.iter().map(|d| (d * inv).clamp(0.0, 1.0)));
    }

    /// The colour image as an [`image::RgbImage`].
    pub fn to_rgb_image(&self) -> image::RgbImage {
        image::RgbImage::from_raw(self.width as u32, self.height as u32, self.rgb.clone())
            .expect("the buffer matches the frame size")
    }

    /// An 8-bit grey picture of the depth for people: near is bright, the farthest surface
    /// in the frame is dark grey (`255 - 225 * d / d_far`), and pixels that saw nothing are
    /// black. (Datasets store metric depth instead; this is only for looking at.)
    pub fn depth_visualisation(&self) -> image::GrayImage {
        // Scale to the farthest surface in this frame, not to the sensor range: indoor
        // frames rarely see past a few metres, and a fixed 10 m scale washes them out.
        let far = self
            .depth
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .fold(0.0f32, f32::max);
        let inv = if far > 0.0 { 1.0 / far } else { 0.0 };
        let grey = self
            .depth
            .iter()
            .map(|&d| {
                if d > 0.0 {
                    (255.0 - 225.0 * (d * inv).clamp(0.0, 1.0)).round() as u8
                } else {
                    0
                }
            })
            .collect();
        image::GrayImage::from_raw(self.width as u32, self.height as u32, grey)
            .expect("the buffer matches the frame size")
    }

    /// Writes the colour image as a PNG file.
    pub fn save_rgb_png(&self, path: impl AsRef<Path>) -> Result<()> {
        save_png(path.as_ref(), &self.to_rgb_image())
    }

    /// Writes [`Self::depth_visualisation`] as a PNG file.
    pub fn save_depth_png(&self, path: impl AsRef<Path>) -> Result<()> {
        save_png(path.as_ref(), &self.depth_visualisation())
    }
}

/// Saves an image as PNG, mapping failures to [`WorldError`] with the path.
pub(crate) fn save_png<P, C>(path: &Path, image: &image::ImageBuffer<P, C>) -> Result<()>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    image
        .save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| match source {
            image::ImageError::IoError(source) => WorldError::Io {
                path: path.to_path_buf(),
                source,
            },
            source => WorldError::Image {
                path: path.to_path_buf(),
                source,
            },
        })
}

// ----------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::super::fixtures::hall_with_wall;
    use super::*;
    use crate::math::Pose2;

    #[test]
    fn pngs_are_written() {
        let cam = hall_with_wall();
        let frame = cam.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        let dir = std::env::temp_dir();
        let rgb = dir.join(format!("roamflow_camera_rgb_{}.png", std::process::id()));
        let depth = dir.join(format!("roamflow_camera_depth_{}.png", std::process::id()));
        frame.save_rgb_png(&rgb).unwrap();
        frame.save_depth_png(&depth).unwrap();
        let back = image::open(&rgb).unwrap().to_rgb8();
        assert_eq!(back.as_raw(), &frame.rgb);
        let grey = image::open(&depth).unwrap().to_luma8();
        // Near (floor at the bottom row) is brighter than the wall.
        assert!(grey.get_pixel(48, 95).0[0] > grey.get_pixel(48, 48).0[0]);
        let _ = std::fs::remove_file(rgb);
        let _ = std::fs::remove_file(depth);
        let bad = frame.save_rgb_png("/nonexistent-dir/x.png");
        assert!(matches!(
            bad,
            Err(WorldError::Io { .. } | WorldError::Image { .. })
        ));
    }
}
