//! A laser-scan-like summary of a depth image, for the evaluator.
//!
//! The paper's evaluator scores a trajectory given the observation and the latent,
//! `s_φ(o, τ | Z)`. Its target (Eqs. 5–7) is about clearance, so what it needs from `o` is
//! where the obstacles are relative to the robot. `C_t` is shaped by imitation only (the
//! evaluator's regression does not reach the encoder), and an evaluator given `C_t` alone
//! learned the level of the scores but not their order (Spearman ≈ 0 in the first small
//! run). A depth scan states the geometry directly: every depth pixel is lifted to a 3-D
//! point with the camera's pinhole model, the floor and ceiling are dropped (points below
//! [`DepthScanConfig::min_height_m`] or above [`DepthScanConfig::max_height_m`]), and for
//! each of [`DepthScanConfig::bins`] column bins the nearest horizontal range is kept,
//! divided by [`DepthScanConfig::max_range_m`] and clipped to 1 (1 = free that far).
//!
//! The camera model is the simulator's (`roamflow_world::camera`): planar depth `z`, focal
//! length `f = (W / 2) / tan(hfov / 2)`, column `i` at lateral offset
//! `(i + 0.5 - W / 2) z / f` to the right, row `j` at height `h_cam - (j + 0.5 - H / 2) z / f`.
//!
//! ```
//! use roamflow::scan::DepthScanConfig;
//!
//! let config = DepthScanConfig { bins: 4, ..DepthScanConfig::default() };
//! // A wall 1.5 m ahead fills a 4x4 image: every bin reads 1.5 / 3 m up to the lateral offset.
//! let depth = vec![1.5f32; 16];
//! let scan = config.scan(&depth, 4, 4).unwrap();
//! assert_eq!(scan.len(), 4);
//! assert!(scan.iter().all(|&r| r > 0.5 && r < 0.71));
//! ```

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How a depth image becomes a scan. `bins = 0` means no scan (the paper's `C_t`-only
/// evaluator; the checkpoints written before the scan existed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DepthScanConfig {
    /// Column bins (bearings) of the scan; 0 disables it. Default 0.
    pub bins: usize,
    /// Horizontal field of view of the camera, degrees. Default 90 (the simulator's).
    pub hfov_deg: f32,
    /// Camera height above the floor, metres. Default 1.25 (the simulator's).
    pub camera_height_m: f32,
    /// Points lower than this are floor. Default 0.15 m (a pixel row spans 9 cm of height
    /// at 3 m on a 64-pixel image).
    pub min_height_m: f32,
    /// Points higher than this are ceiling or above the robot. Default 2.0 m.
    pub max_height_m: f32,
    /// Ranges are divided by this and clipped to 1. Default 3 m (beyond the 2 m horizon
    /// of a trajectory).
    pub max_range_m: f32,
}

impl Default for DepthScanConfig {
    fn default() -> Self {
        Self {
            bins: 0,
            hfov_deg: 90.0,
            camera_height_m: 1.25,
            min_height_m: 0.15,
            max_height_m: 2.0,
            max_range_m: 3.0,
        }
    }
}

impl DepthScanConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        let positive = |v: f32| v.is_finite() && v > 0.0;
        if !(positive(self.hfov_deg) && self.hfov_deg < 180.0) {
            return Err(Error::config("depth_scan.hfov_deg", "must be in (0, 180)"));
        }
        if !(positive(self.camera_height_m)
            && positive(self.max_range_m)
            && self.min_height_m.is_finite()
            && self.max_height_m.is_finite()
            && self.min_height_m < self.max_height_m)
        {
            return Err(Error::config(
                "depth_scan",
                "needs a positive camera height and range, and min_height_m < max_height_m",
            ));
        }
        Ok(())
    }

    /// The scan of one `height x width` depth image (planar depth in metres, row 0 at the
    /// top): `bins` values in `[0, 1]`, left to right as the image is. A NaN depth or a
    /// wrong size is an error.
    pub fn scan(&self, depth: &[f32], height: usize, width: usize) -> Result<Vec<f32>> {
        if depth.len() != height * width || width < self.bins || self.bins == 0 {
            return Err(Error::Input {
                what: "depth scan",
                reason: format!(
                    "{} depths for a {height}x{width} image and {} bins (need one per pixel \
                     and 1 <= bins <= width)",
                    depth.len(),
                    self.bins
                ),
            });
        }
        let mut scan = vec![1.0f32; self.bins];
        for (i, nearest) in self.columns(depth, height, width)?.into_iter().enumerate() {
            if let Some((range, _)) = nearest {
                let bin = i * self.bins / width;
                scan[bin] = scan[bin].min((range / self.max_range_m).min(1.0));
            }
        }
        Ok(scan)
    }

    /// The nearest obstacle point of each image column within [`Self::max_range_m`], in
    /// the robot frame (x forward, y left; `None` where the column sees none): the local
    /// obstacle map of one depth image, what NaviDiffusor's guidance cost reads
    /// ([`crate::guidance`]). Floor and ceiling are dropped as in [`Self::scan`]; a NaN
    /// depth or a wrong size is an error.
    pub fn obstacle_points(
        &self,
        depth: &[f32],
        height: usize,
        width: usize,
    ) -> Result<Vec<[f32; 2]>> {
        if depth.len() != height * width || width == 0 {
            return Err(Error::Input {
                what: "depth image",
                reason: format!("{} depths for a {height}x{width} image", depth.len()),
            });
        }
        Ok(self
            .columns(depth, height, width)?
            .into_iter()
            .flatten()
            .filter(|(range, _)| *range <= self.max_range_m)
            .map(|(_, p)| p)
            .collect())
    }

    /// Per column, the point of smallest horizontal range that is neither floor nor
    /// ceiling: that range and the point in the robot frame. The sizes are the caller's
    /// to check.
    #[allow(clippy::type_complexity)]
    fn columns(
        &self,
        depth: &[f32],
        height: usize,
        width: usize,
    ) -> Result<Vec<Option<(f32, [f32; 2])>>> {
        let f = (width as f32 / 2.0) / (self.hfov_deg.to_radians() / 2.0).tan();
        let mut nearest: Vec<Option<(f32, [f32; 2])>> = vec![None; width];
        for (j, row) in depth.chunks_exact(width).enumerate() {
            let dy = j as f32 + 0.5 - height as f32 / 2.0;
            for (i, &z) in row.iter().enumerate() {
                if z.is_nan() {
                    return Err(Error::Input {
                        what: "depth scan",
                        reason: format!("NaN depth at row {j}, column {i}"),
                    });
                }
                if z <= 0.0 {
                    continue; // nothing seen
                }
                let h = self.camera_height_m - dy * z / f;
                if h < self.min_height_m || h > self.max_height_m {
                    continue;
                }
                // Columns grow to the right; the robot frame's y to the left.
                let lateral = (i as f32 + 0.5 - width as f32 / 2.0) * z / f;
                let range = (z * z + lateral * lateral).sqrt();
                if range.is_nan() {
                    continue; // an infinite depth at the centre column: nothing usable
                }
                if nearest[i].is_none_or(|(r, _)| range < r) {
                    nearest[i] = Some((range, [z, -lateral]));
                }
            }
        }
        Ok(nearest)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(bins: usize) -> DepthScanConfig {
        DepthScanConfig {
            bins,
            ..DepthScanConfig::default()
        }
    }

    #[test]
    fn floor_only_reads_free() {
        // A 64x64 image of an empty floor: row j below the horizon sees the floor at
        // z = h_cam * f / dy; rows above see nothing (depth 0).
        let (h, w) = (64usize, 64usize);
        let f = 32.0f32; // 90° hfov
        let mut depth = vec![0.0f32; h * w];
        for j in h / 2..h {
            let dy = j as f32 + 0.5 - 32.0;
            for i in 0..w {
                depth[j * w + i] = 1.25 * f / dy;
            }
        }
        let scan = config(8).scan(&depth, h, w).unwrap();
        assert!(scan.iter().all(|&r| r == 1.0), "{scan:?}");
    }

    #[test]
    fn an_obstacle_on_the_left_shows_in_the_left_bins_at_its_range() {
        let (h, w) = (64usize, 64usize);
        let mut depth = vec![0.0f32; h * w];
        // A box 1.2 m ahead filling columns 0..16 from the floor to 0.8 m high: rows where
        // the computed height is in [0, 0.8] at z = 1.2 (f = 32).
        for j in 0..h {
            let dy = j as f32 + 0.5 - 32.0;
            let height = 1.25 - dy * 1.2 / 32.0;
            if (0.0..=0.8).contains(&height) {
                for i in 0..16 {
                    depth[j * w + i] = 1.2;
                }
            }
        }
        let scan = config(4).scan(&depth, h, w).unwrap();
        // Bin 0 (columns 0..16): nearest point is the box's inner edge column 15, lateral
        // (15.5 - 32) * 1.2 / 32 = -0.62 m, range sqrt(1.44 + 0.38) = 1.35 m.
        let lateral: f32 = (15.5 - 32.0) * 1.2 / 32.0;
        let want = (1.44f32 + lateral * lateral).sqrt() / 3.0;
        assert!((scan[0] - want).abs() < 1e-5, "{} vs {want}", scan[0]);
        assert_eq!(&scan[1..], &[1.0, 1.0, 1.0]);
    }

    #[test]
    fn bad_input_is_an_error() {
        let c = config(4);
        assert!(c.scan(&[1.0; 15], 4, 4).is_err());
        let mut d = vec![1.0f32; 16];
        d[5] = f32::NAN;
        assert!(c.scan(&d, 4, 4).is_err());
        assert!(config(0).scan(&[1.0; 16], 4, 4).is_err());
        assert!(config(5).scan(&[1.0; 16], 4, 4).is_err());
        assert!(
            DepthScanConfig {
                min_height_m: 3.0,
                ..config(4)
            }
            .validate()
            .is_err()
        );
    }
}
