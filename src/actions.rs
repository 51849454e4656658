//! The action representation: `T` future waypoints `(x, y)` in metres in the robot frame
//! (x forward, y left), and the normalized form the generator works in.
//!
//! With [`ActionSpace::heading`] each waypoint also carries the robot's heading there (in
//! the same frame), as GNM and ViNT's 4-D waypoints `(x, y, cos ψ, sin ψ)` do. Not in the
//! paper, which (like NoMaD, `learn_angle: False`) predicts positions only: with positions
//! alone an in-place turn is a trajectory that stays at the origin, and says neither which
//! way nor how far to turn.
//!
//! As in NoMaD, the generator sees per-step *deltas* (waypoint `k` minus waypoint `k - 1`,
//! the robot at the origin before the first), divided by a metric spacing and min-max
//! scaled to `[-1, 1]`; decoding clips to `[-1, 1]`, un-scales and sums the deltas back.
//! NoMaD's range (`dx ∈ [-2.5, 5]`, `dy ∈ [-4, 4]` spacings) suits datasets of fast,
//! jerky robots; our unicycle moves at most `v_max · stride · dt` = 0.25 m per waypoint,
//! so the default range is fitted to it (`dx ∈ [-0.5, 1]`, `dy ∈ [-1, 1]` spacings) and the
//! data fill the interval the network outputs.
//!
//! ```
//! use roamflow::actions::ActionSpace;
//!
//! let space = ActionSpace::default();
//! let waypoints: Vec<[f32; 2]> = (1..=8).map(|k| [0.2 * k as f32, 0.01 * k as f32]).collect();
//! let normalized = space.encode(&waypoints)?;
//! assert!(normalized.iter().all(|v| (-1.0..=1.0).contains(v)));
//! let back = space.decode(&normalized)?;
//! assert!((back[7][0] - 1.6).abs() < 1e-5);
//! # Ok::<(), roamflow::Error>(())
//! ```

use burn::tensor::Tensor;
use roamflow_world::Pose2;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// How trajectories are sampled from demonstrations and normalized for the generator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ActionSpace {
    /// Waypoints per trajectory (T). Default 8 (NoMaD, the paper).
    pub horizon: usize,
    /// Control steps (10 Hz frames) between consecutive waypoints. Default 5: a waypoint
    /// every 0.5 s, so the horizon covers 4 s.
    pub waypoint_stride: usize,
    /// Metres per normalized unit before min-max scaling (NoMaD's
    /// `metric_waypoint_spacing`). Default 0.25 = `v_max · stride · dt`.
    pub spacing_m: f32,
    /// Lower end of the per-step delta `(dx, dy)` in spacings, mapped to -1.
    pub delta_min: [f32; 2],
    /// Upper end of the per-step delta `(dx, dy)` in spacings, mapped to +1.
    pub delta_max: [f32; 2],
    /// Whether each waypoint also carries the heading there, as `(cos ψ, sin ψ)` after the
    /// position delta (not in the paper; see the [module docs](self)). Default false.
    pub heading: bool,
}

impl Default for ActionSpace {
    fn default() -> Self {
        Self {
            horizon: 8,
            waypoint_stride: 5,
            spacing_m: 0.25,
            delta_min: [-0.5, -1.0],
            delta_max: [1.0, 1.0],
            heading: false,
        }
    }
}

impl ActionSpace {
    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.horizon == 0 || self.waypoint_stride == 0 {
            return Err(Error::config(
                "actions.horizon / waypoint_stride",
                "must be >= 1",
            ));
        }
        if !(self.spacing_m.is_finite() && self.spacing_m > 0.0) {
            return Err(Error::config(
                "actions.spacing_m",
                format!("must be positive, got {}", self.spacing_m),
            ));
        }
        for d in 0..2 {
            if !(self.delta_min[d].is_finite()
                && self.delta_max[d].is_finite()
                && self.delta_max[d] > self.delta_min[d])
            {
                return Err(Error::config(
                    "actions.delta_min / delta_max",
                    format!(
                        "need finite delta_min < delta_max, got {:?} and {:?}",
                        self.delta_min, self.delta_max
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Values per waypoint in the normalized form: 2, or 4 with [`heading`](Self::heading).
    pub fn dims(&self) -> usize {
        if self.heading { 4 } else { 2 }
    }

    /// Normalized deltas (`horizon * 2` values in `[-1, 1]`, row-major `[T, 2]`) of
    /// waypoints in metres. Deltas outside the range are clipped. A space with headings
    /// takes [`encode_with_headings`](Self::encode_with_headings) instead.
    pub fn encode(&self, waypoints: &[[f32; 2]]) -> Result<Vec<f32>> {
        if self.heading {
            return Err(Error::Input {
                what: "waypoints",
                reason: "this action space predicts headings: use encode_with_headings".into(),
            });
        }
        self.encode_parts(waypoints, None)
    }

    /// [`encode`](Self::encode) for a space with [`heading`](Self::heading): `horizon * 4`
    /// values, row-major `[T, 4]`, each waypoint's delta followed by `(cos ψ, sin ψ)` of
    /// its heading `ψ` (radians, robot frame). A space without headings checks them and
    /// leaves them out.
    pub fn encode_with_headings(
        &self,
        waypoints: &[[f32; 2]],
        headings: &[f32],
    ) -> Result<Vec<f32>> {
        if headings.len() != waypoints.len() {
            return Err(Error::Input {
                what: "headings",
                reason: format!(
                    "expected one per waypoint ({}), got {}",
                    waypoints.len(),
                    headings.len()
                ),
            });
        }
        if let Some(h) = headings.iter().find(|h| !h.is_finite()) {
            return Err(Error::Input {
                what: "headings",
                reason: format!("non-finite heading {h}"),
            });
        }
        self.encode_parts(waypoints, self.heading.then_some(headings))
    }

    fn encode_parts(&self, waypoints: &[[f32; 2]], headings: Option<&[f32]>) -> Result<Vec<f32>> {
        if waypoints.len() != self.horizon {
            return Err(Error::Input {
                what: "waypoints",
                reason: format!(
                    "expected {} waypoints, got {}",
                    self.horizon,
                    waypoints.len()
                ),
            });
        }
        let mut out = Vec::with_capacity(self.horizon * self.dims());
        let mut previous = [0.0f32; 2];
        for (k, w) in waypoints.iter().enumerate() {
            if !(w[0].is_finite() && w[1].is_finite()) {
                return Err(Error::Input {
                    what: "waypoints",
                    reason: "non-finite coordinate".into(),
                });
            }
            for d in 0..2 {
                let delta = (w[d] - previous[d]) / self.spacing_m;
                let unit = (delta - self.delta_min[d]) / (self.delta_max[d] - self.delta_min[d]);
                out.push((2.0 * unit - 1.0).clamp(-1.0, 1.0));
            }
            if let Some(h) = headings {
                let (sin, cos) = h[k].sin_cos();
                out.extend([cos, sin]);
            }
            previous = *w;
        }
        Ok(out)
    }

    /// Waypoints in metres from normalized deltas (`horizon * dims()` values, clipped to
    /// `[-1, 1]` first, as NoMaD's `clip_sample`). Headings, if any, are left out.
    pub fn decode(&self, normalized: &[f32]) -> Result<Vec<[f32; 2]>> {
        let dims = self.check_len(normalized)?;
        let mut out = Vec::with_capacity(self.horizon);
        let mut position = [0.0f32; 2];
        for step in normalized.chunks_exact(dims) {
            for d in 0..2 {
                position[d] += self.delta_metres(step[d], d);
            }
            out.push(position);
        }
        Ok(out)
    }

    /// The heading at each waypoint (radians in `[-π, π]`, robot frame) from a normalized
    /// trajectory of a space with [`heading`](Self::heading); `None` without headings.
    pub fn decode_headings(&self, normalized: &[f32]) -> Result<Option<Vec<f32>>> {
        let dims = self.check_len(normalized)?;
        if !self.heading {
            return Ok(None);
        }
        Ok(Some(
            normalized
                .chunks_exact(dims)
                .map(|step| step[3].atan2(step[2]))
                .collect(),
        ))
    }

    fn check_len(&self, normalized: &[f32]) -> Result<usize> {
        let dims = self.dims();
        if normalized.len() != self.horizon * dims {
            return Err(Error::Input {
                what: "normalized trajectory",
                reason: format!(
                    "expected {} values, got {}",
                    self.horizon * dims,
                    normalized.len()
                ),
            });
        }
        Ok(dims)
    }

    fn delta_metres(&self, normalized: f32, d: usize) -> f32 {
        let unit = (normalized.clamp(-1.0, 1.0) + 1.0) * 0.5;
        (self.delta_min[d] + unit * (self.delta_max[d] - self.delta_min[d])) * self.spacing_m
    }

    /// [`decode`](Self::decode) on a tensor `[..., T, dims()]` of rank `R` (the last two
    /// axes are the trajectory): the positions, `[..., T, 2]`, in metres.
    pub fn decode_tensor<const R: usize>(&self, normalized: Tensor<R>) -> Tensor<R> {
        let device = normalized.device();
        let normalized = if self.heading {
            normalized.narrow(R - 1, 0, 2)
        } else {
            normalized
        };
        let mut bshape = [1usize; R];
        bshape[R - 1] = 2;
        let lo = Tensor::<1>::from_floats(
            [
                self.delta_min[0] * self.spacing_m,
                self.delta_min[1] * self.spacing_m,
            ],
            &device,
        )
        .reshape(bshape);
        let span = Tensor::<1>::from_floats(
            [
                (self.delta_max[0] - self.delta_min[0]) * self.spacing_m,
                (self.delta_max[1] - self.delta_min[1]) * self.spacing_m,
            ],
            &device,
        )
        .reshape(bshape);
        let unit = normalized.clamp(-1.0, 1.0).add_scalar(1.0).mul_scalar(0.5);
        (unit * span + lo).cumsum(R - 2)
    }

    /// The headings of every trajectory in `normalized` (`[..., T, dims()]`, the
    /// generator's output), in row-major order, as lists of `T` angles (radians in
    /// `[-π, π]`); `None`, without reading the tensor, for a space without headings.
    pub fn headings_of<const R: usize>(
        &self,
        normalized: Tensor<R>,
    ) -> Result<Option<Vec<Vec<f32>>>> {
        if !self.heading {
            return Ok(None);
        }
        let shape = normalized.dims();
        if R < 2 || shape[R - 1] != self.dims() || shape[R - 2] != self.horizon {
            return Err(Error::Input {
                what: "normalized trajectories",
                reason: format!(
                    "shape {shape:?} is not [..., {}, {}]",
                    self.horizon,
                    self.dims()
                ),
            });
        }
        let cos_sin = crate::policy::to_vec(normalized.narrow(R - 1, 2, 2))?;
        Ok(Some(
            cos_sin
                .chunks_exact(2 * self.horizon)
                .map(|t| t.chunks_exact(2).map(|c| c[1].atan2(c[0])).collect())
                .collect(),
        ))
    }

    /// The expert's next `horizon` waypoints from frame `i` of a demonstration with
    /// `poses` at 10 Hz, in metres in the robot frame at `poses[i]`. Past the end of the
    /// demonstration the final pose repeats (the robot has stopped at its goal).
    pub fn future_waypoints(&self, poses: &[Pose2], i: usize) -> Result<Vec<[f32; 2]>> {
        Ok(self
            .future_poses(poses, i)?
            .map(|p| to_robot_frame(poses[i], p))
            .collect())
    }

    /// The robot's heading at each of [`future_waypoints`](Self::future_waypoints)'
    /// waypoints, relative to its heading at `poses[i]` (radians in `[-π, π]`).
    pub fn future_headings(&self, poses: &[Pose2], i: usize) -> Result<Vec<f32>> {
        Ok(self
            .future_poses(poses, i)?
            .map(|p| roamflow_world::wrap_angle(p.yaw - poses[i].yaw))
            .collect())
    }

    /// The poses one stride, two strides, ... `horizon` strides after frame `i`, the
    /// final pose repeated past the end.
    fn future_poses<'a>(
        &self,
        poses: &'a [Pose2],
        i: usize,
    ) -> Result<impl Iterator<Item = Pose2> + 'a> {
        if i >= poses.len() {
            return Err(Error::Input {
                what: "frame index",
                reason: format!("{i} is past the {} poses", poses.len()),
            });
        }
        let (last, stride) = (poses.len() - 1, self.waypoint_stride);
        Ok((1..=self.horizon).map(move |k| poses[(i + k * stride).min(last)]))
    }

    /// [`encode`](Self::encode) or [`encode_with_headings`](Self::encode_with_headings),
    /// whichever the space takes, of the expert's next waypoints from frame `i`.
    pub fn encode_future(&self, poses: &[Pose2], i: usize) -> Result<(Vec<[f32; 2]>, Vec<f32>)> {
        let waypoints = self.future_waypoints(poses, i)?;
        let normalized = if self.heading {
            self.encode_with_headings(&waypoints, &self.future_headings(poses, i)?)?
        } else {
            self.encode(&waypoints)?
        };
        Ok((waypoints, normalized))
    }
}

/// The position of `target` in the frame of `origin` (x forward, y left), metres.
pub fn to_robot_frame(origin: Pose2, target: Pose2) -> [f32; 2] {
    let p = origin.to_local(target.position());
    [p.x, p.y]
}

/// The world position of the robot-frame point `p` seen from `origin`.
pub fn to_world_frame(origin: Pose2, p: [f32; 2]) -> [f32; 2] {
    // Written out rather than through `Pose2::to_world`, which adds in another order: the
    // last bit of a waypoint changes the closed loop's course (a chaotic system), and every
    // benchmark row since session 2 was measured with this order.
    let (s, c) = origin.yaw.sin_cos();
    [
        origin.x + c * p[0] - s * p[1],
        origin.y + s * p[0] + c * p[1],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    #[test]
    fn encode_decode_round_trip() {
        let space = ActionSpace::default();
        let w: Vec<[f32; 2]> = (1..=8)
            .map(|k| [0.2 * k as f32, -0.05 * (k * k) as f32 * 0.1])
            .collect();
        let n = space.encode(&w).unwrap();
        let back = space.decode(&n).unwrap();
        for (a, b) in w.iter().zip(&back) {
            assert!(
                (a[0] - b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5,
                "{a:?} {b:?}"
            );
        }
        // Standing still is dx = 0 -> normalized -1/3 with the default range.
        let still = space.encode(&[[0.0, 0.0]; 8]).unwrap();
        assert!((still[0] + 1.0 / 3.0).abs() < 1e-6 && still[1].abs() < 1e-6);
    }

    #[test]
    fn tensor_decode_matches_host_decode() {
        let space = ActionSpace::default();
        let values: Vec<f32> = (0..32)
            .map(|i| ((i * 37 % 17) as f32 / 8.0) - 1.0)
            .collect();
        let t = Tensor::<4>::from_data(
            TensorData::new(values.clone(), [2, 1, 8, 2]),
            &Device::flex(),
        );
        let m = space
            .decode_tensor(t)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        for b in 0..2 {
            let host = space.decode(&values[b * 16..(b + 1) * 16]).unwrap();
            for k in 0..8 {
                for d in 0..2 {
                    assert!((host[k][d] - m[b * 16 + k * 2 + d]).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn frames_round_trip_and_waypoints_pad() {
        let origin = Pose2::new(1.0, 2.0, 0.7);
        let p = to_world_frame(origin, [0.5, -0.3]);
        let back = to_robot_frame(origin, Pose2::new(p[0], p[1], 0.0));
        assert!((back[0] - 0.5).abs() < 1e-5 && (back[1] + 0.3).abs() < 1e-5);

        let poses: Vec<Pose2> = (0..12)
            .map(|k| Pose2::new(0.05 * k as f32, 0.0, 0.0))
            .collect();
        let space = ActionSpace::default();
        let w = space.future_waypoints(&poses, 0).unwrap();
        assert!((w[0][0] - 0.25).abs() < 1e-6);
        assert!((w[1][0] - 0.5).abs() < 1e-6);
        assert!((w[7][0] - 0.55).abs() < 1e-6, "padded with the final pose");
        assert!(space.future_waypoints(&poses, 12).is_err());
        assert!(space.encode(&w[..3]).is_err());
    }

    #[test]
    fn headings_encode_decode_and_turns_in_place_are_visible() {
        let space = ActionSpace {
            heading: true,
            ..ActionSpace::default()
        };
        assert_eq!(space.dims(), 4);
        // A turn in place by 0.5 rad a stride, then straight on: the positions alone are
        // zero for the first three waypoints, the headings are not.
        let poses: Vec<Pose2> = (0..60)
            .map(|k| {
                let yaw = (0.1 * k as f32).min(1.5);
                let run = (k as f32 - 15.0).max(0.0) * 0.05;
                Pose2::new(run * 1.5f32.cos(), run * 1.5f32.sin(), yaw)
            })
            .collect();
        let (w, n) = space.encode_future(&poses, 0).unwrap();
        assert_eq!(n.len(), 8 * 4);
        assert!(w[1][0].abs() < 1e-6 && w[1][1].abs() < 1e-6);
        let h = space.decode_headings(&n).unwrap().unwrap();
        assert!(
            (h[0] - 0.5).abs() < 1e-5 && (h[1] - 1.0).abs() < 1e-5,
            "{h:?}"
        );
        assert!((h[7] - 1.5).abs() < 1e-5);
        let back = space.decode(&n).unwrap();
        for (a, b) in w.iter().zip(&back) {
            assert!((a[0] - b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5);
        }
        // The tensor decode gives positions only, equal to the host decode.
        let t = Tensor::<3>::from_data(TensorData::new(n.clone(), [1, 8, 4]), &Device::flex());
        let m = space.decode_tensor(t);
        assert_eq!(m.dims(), [1, 8, 2]);
        let m = m.into_data().try_to_vec::<f32>().unwrap();
        for k in 0..8 {
            assert!((m[2 * k] - back[k][0]).abs() < 1e-5);
            assert!((m[2 * k + 1] - back[k][1]).abs() < 1e-5);
        }
        let two = Tensor::<3>::from_data(
            TensorData::new([n.clone(), n.clone()].concat(), [2, 8, 4]),
            &Device::flex(),
        );
        let all = space.headings_of(two.clone()).unwrap().unwrap();
        assert_eq!(all.len(), 2);
        assert_eq!(all[1], h);
        // Wrong entry points and bad input are errors.
        assert!(space.encode(&w).is_err());
        assert!(space.encode_with_headings(&w, &h[..7]).is_err());
        let mut bad = h.clone();
        bad[2] = f32::NAN;
        assert!(space.encode_with_headings(&w, &bad).is_err());
        assert!(space.decode(&n[..16]).is_err());
        assert!(space.headings_of(two.clone().narrow(2, 0, 2)).is_err());
        // A space without headings ignores them and decodes none.
        let plain = ActionSpace::default();
        let (_, n2) = plain.encode_future(&poses, 0).unwrap();
        assert_eq!(n2, plain.encode_with_headings(&w, &h).unwrap());
        assert_eq!(plain.decode_headings(&n2).unwrap(), None);
        assert_eq!(plain.headings_of(two).unwrap(), None);
    }
}
