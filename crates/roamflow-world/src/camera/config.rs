//! Camera intrinsics, mounting and sensor noise settings ([`CameraConfig`],
//! [`CameraNoise`]) and their validation.

use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError};

/// Sensor noise. Absent from a [`CameraConfig`] means a noise-free camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CameraNoise {
    /// Standard deviation of additive Gaussian noise on each colour channel, in `u8`
    /// units (0–255). Default 0.
    pub rgb_std: f32,
    /// Standard deviation of multiplicative Gaussian depth noise: a depth `d` becomes
    /// `d * (1 + depth_std * n)` with `n ~ N(0, 1)`, so `0.01` is 1 cm at 1 m and 5 cm at
    /// 5 m (proportional, like stereo and time-of-flight sensors). Pixels reading 0 stay
    /// 0 and results are clipped to `[0, max_depth]`. Default 0.
    pub depth_std: f32,
}

impl Default for CameraNoise {
    fn default() -> Self {
        Self {
            rgb_std: 0.0,
            depth_std: 0.0,
        }
    }
}

/// Camera intrinsics and mounting.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CameraConfig {
    /// Image width in pixels. Default 96.
    pub width: usize,
    /// Image height in pixels. Default 96.
    pub height: usize,
    /// Horizontal field of view in degrees, in (0, 180). Default 90 (Habitat's default);
    /// the vertical field of view follows from the square pixels (90 for a square image).
    pub hfov_deg: f32,
    /// Height of the optical centre above the floor in metres; must be below the scene's
    /// wall height. Default 1.25 (Habitat's default sensor height).
    pub height_m: f32,
    /// Depth is clipped to `[0, max_depth]` metres. Default 10 (Habitat's default).
    pub max_depth: f32,
    /// Sensor noise used by [`Camera::render_noisy`](super::Camera::render_noisy).
    /// Default `None`.
    pub noise: Option<CameraNoise>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 96,
            height: 96,
            hfov_deg: 90.0,
            height_m: 1.25,
            max_depth: 10.0,
            noise: None,
        }
    }
}

impl CameraConfig {
    /// Checks the ranges that do not depend on a scene.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| WorldError::InvalidConfig { field, reason };
        if self.width == 0 || self.height == 0 || self.width > 16_384 || self.height > 16_384 {
            return Err(bad(
                "camera.width/height",
                format!(
                    "image size must be 1..=16384 pixels each way, got {} x {}",
                    self.width, self.height
                ),
            ));
        }
        if !(self.hfov_deg.is_finite() && self.hfov_deg > 0.0 && self.hfov_deg < 180.0) {
            return Err(bad(
                "camera.hfov_deg",
                format!("must lie in (0, 180) degrees, got {}", self.hfov_deg),
            ));
        }
        if !(self.height_m.is_finite() && self.height_m > 0.0) {
            return Err(bad(
                "camera.height_m",
                format!("must be positive and finite, got {}", self.height_m),
            ));
        }
        if !(self.max_depth.is_finite() && self.max_depth > 0.0) {
            return Err(bad(
                "camera.max_depth",
                format!("must be positive and finite, got {}", self.max_depth),
            ));
        }
        if let Some(n) = self.noise {
            for (field, v) in [
                ("camera.noise.rgb_std", n.rgb_std),
                ("camera.noise.depth_std", n.depth_std),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(field, format!("must be finite and >= 0, got {v}")));
                }
            }
        }
        Ok(())
    }

    /// Focal length in pixels, `(width / 2) / tan(hfov / 2)`.
    pub fn focal_length(&self) -> f32 {
        (self.width as f32 * 0.5) / (self.hfov_deg.to_radians() * 0.5).tan()
    }

    /// Vertical field of view in degrees implied by the square pixels.
    pub fn vfov_deg(&self) -> f32 {
        2.0 * ((self.height as f32 * 0.5) / self.focal_length())
            .atan()
            .to_degrees()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_serde_defaults() {
        let c: CameraConfig = serde_json::from_str("{\"width\": 64}").unwrap();
        assert_eq!(c.width, 64);
        assert_eq!(c.height, 96);
        assert_eq!(c.hfov_deg, 90.0);
        assert_eq!(c.height_m, 1.25);
        assert_eq!(c.max_depth, 10.0);
        assert!(c.noise.is_none());
        let back: CameraConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        assert!((CameraConfig::default().focal_length() - 48.0).abs() < 1e-4);
        assert!((CameraConfig::default().vfov_deg() - 90.0).abs() < 1e-3);
    }
}
