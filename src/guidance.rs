//! NaviDiffusor's obstacle cost, from the current depth image only (no map, nothing
//! privileged), for [`roamflow_baselines::guidance`].
//!
//! The local obstacle map is the nearest obstacle point of every image column
//! ([`DepthScanConfig::obstacle_points`](crate::scan::DepthScanConfig::obstacle_points), robot frame). A candidate's cost is
//! `Σ_k Σ_i max(0, m - |w_k - o_i|)²` over its decoded waypoints `w_k` (metres) and the
//! points `o_i`, with `m` the [`ObstacleCostConfig::margin_m`]; its gradient is taken in
//! metres and carried back through the decoding of [`ActionSpace`] (a waypoint is the sum
//! of the scaled deltas before it, so `∂F/∂n_j = span / 2 · Σ_{k ≥ j} ∂F/∂w_k`, inside the
//! clip). NaviDiffusor's own cost terms are not public; this is the obstacle term it
//! describes, and it has no goal term (our goal is an image).
//!
//! ```
//! use roamflow::actions::ActionSpace;
//! use roamflow::guidance::{DepthObstacleCost, ObstacleCostConfig};
//! use roamflow_baselines::SampleCost;
//!
//! // One obstacle point 1 m straight ahead; a straight candidate passes through it.
//! let space = ActionSpace::default();
//! let straight: Vec<[f32; 2]> = (1..=8).map(|k| [0.2 * k as f32, 0.0]).collect();
//! let cost = DepthObstacleCost::new(vec![vec![[1.0, 0.0]]], 1, &space, &ObstacleCostConfig::default())?;
//! let x = burn::tensor::Tensor::<1>::from_floats(space.encode(&straight)?.as_slice(), &Default::default())
//!     .reshape([1, 8, 2]);
//! let (costs, gradient) = cost.cost_and_gradient(x)?;
//! assert!(costs[0] > 0.0);
//! assert_eq!(gradient.dims(), [1, 8, 2]);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use burn::tensor::{Tensor, TensorData};
use roamflow_baselines::{BaselineError, SampleCost};
use serde::{Deserialize, Serialize};

use crate::actions::ActionSpace;
use crate::error::{Error, Result};

/// The obstacle cost's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ObstacleCostConfig {
    /// A waypoint closer than this to an obstacle point costs `(margin - d)²`. Default
    /// 0.3 m: the robot's radius (0.18 m) and 12 cm of clearance.
    pub margin_m: f32,
}

impl Default for ObstacleCostConfig {
    fn default() -> Self {
        Self { margin_m: 0.3 }
    }
}

/// The obstacle cost of candidates: `candidates` rows per condition, each condition with
/// its own obstacle points (see the [module docs](self)).
#[derive(Clone, Debug)]
pub struct DepthObstacleCost {
    obstacles: Vec<Vec<[f32; 2]>>,
    candidates: usize,
    space: ActionSpace,
    margin: f32,
}

impl DepthObstacleCost {
    /// The cost of `candidates` samples for each of the conditions whose obstacle points
    /// (robot frame, metres) are `obstacles`, decoded by `space`.
    pub fn new(
        obstacles: Vec<Vec<[f32; 2]>>,
        candidates: usize,
        space: &ActionSpace,
        config: &ObstacleCostConfig,
    ) -> Result<Self> {
        space.validate()?;
        if !(config.margin_m.is_finite() && config.margin_m > 0.0) {
            return Err(Error::config(
                "guidance.margin_m",
                format!("must be positive, got {}", config.margin_m),
            ));
        }
        if candidates == 0 || obstacles.is_empty() {
            return Err(Error::config(
                "guidance",
                "needs at least one condition and one candidate",
            ));
        }
        Ok(Self {
            obstacles,
            candidates,
            space: space.clone(),
            margin: config.margin_m,
        })
    }

    /// The cost of one normalized trajectory (`T * 2` values) against `points`, and its
    /// gradient with respect to the normalized values.
    fn one(&self, normalized: &[f32], points: &[[f32; 2]]) -> Result<(f32, Vec<f32>)> {
        let t = self.space.horizon;
        let span = [
            (self.space.delta_max[0] - self.space.delta_min[0]) * self.space.spacing_m,
            (self.space.delta_max[1] - self.space.delta_min[1]) * self.space.spacing_m,
        ];
        let w = self.space.decode(normalized)?;
        let mut cost = 0.0f32;
        let mut grad_w = vec![[0.0f32; 2]; t];
        for (k, wk) in w.iter().enumerate() {
            for o in points {
                let (dx, dy) = (wk[0] - o[0], wk[1] - o[1]);
                let dist = dx.hypot(dy);
                let gap = self.margin - dist;
                if gap <= 0.0 {
                    continue;
                }
                cost += gap * gap;
                if dist > 1e-6 {
                    // d/dw (m - |w - o|)² = -2 (m - |w - o|) (w - o) / |w - o|
                    let s = -2.0 * gap / dist;
                    grad_w[k][0] += s * dx;
                    grad_w[k][1] += s * dy;
                }
            }
        }
        // Back through the cumulative sum: delta j moves every waypoint k >= j.
        let mut grad = vec![0.0f32; 2 * t];
        let mut tail = [0.0f32; 2];
        for j in (0..t).rev() {
            for d in 0..2 {
                tail[d] += grad_w[j][d];
                let g = tail[d] * span[d] * 0.5;
                // At or beyond the clip a descent step outward changes nothing (the clamp's
                // one-sided derivative is 0 there): drop it, so it neither moves the value
                // nor takes a share of the step's bounded length.
                let n = normalized[2 * j + d];
                let outward = (n >= 1.0 && g < 0.0) || (n <= -1.0 && g > 0.0);
                grad[2 * j + d] = if outward { 0.0 } else { g };
            }
        }
        Ok((cost, grad))
    }
}

impl SampleCost for DepthObstacleCost {
    fn cost_and_gradient(&self, x: Tensor<3>) -> roamflow_baselines::Result<(Vec<f32>, Tensor<3>)> {
        let [n, t, d] = x.dims();
        let fail = |reason: String| BaselineError::Cost { reason };
        if t != self.space.horizon || d != 2 || n != self.obstacles.len() * self.candidates {
            return Err(fail(format!(
                "samples of {:?} for {} conditions of {} candidates, horizon {}",
                [n, t, d],
                self.obstacles.len(),
                self.candidates,
                self.space.horizon
            )));
        }
        let device = x.device();
        let values = x
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| fail(format!("{e:?}")))?;
        let mut costs = Vec::with_capacity(n);
        let mut grad = Vec::with_capacity(values.len());
        for (row, sample) in values.chunks_exact(t * d).enumerate() {
            let (c, g) = self
                .one(sample, &self.obstacles[row / self.candidates])
                .map_err(|e| fail(e.to_string()))?;
            costs.push(c);
            grad.extend(g);
        }
        Ok((
            costs,
            Tensor::from_data(TensorData::new(grad, [n, t, d]), &device),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scan::DepthScanConfig;

    fn cost(points: Vec<[f32; 2]>, candidates: usize) -> DepthObstacleCost {
        DepthObstacleCost::new(
            vec![points],
            candidates,
            &ActionSpace::default(),
            &ObstacleCostConfig::default(),
        )
        .unwrap()
    }

    #[test]
    fn the_gradient_matches_finite_differences() {
        let c = cost(vec![[0.9, 0.05], [1.0, -0.1], [0.5, 0.3]], 1);
        // Interior values (away from the clip), a trajectory that grazes the points.
        let x: Vec<f32> = (0..16)
            .map(|i| {
                if i % 2 == 0 {
                    0.1 + 0.03 * i as f32
                } else {
                    -0.05 * (i as f32 - 8.0) / 8.0
                }
            })
            .collect();
        let (c0, g) = c.one(&x, &c.obstacles[0]).unwrap();
        assert!(c0 > 0.0, "the test trajectory must touch an obstacle");
        let h = 1e-3f32;
        for i in 0..16 {
            let mut up = x.clone();
            up[i] += h;
            let mut down = x.clone();
            down[i] -= h;
            let fd = (c.one(&up, &c.obstacles[0]).unwrap().0
                - c.one(&down, &c.obstacles[0]).unwrap().0)
                / (2.0 * h);
            assert!(
                (fd - g[i]).abs() < 2e-3 + 1e-2 * fd.abs(),
                "{i}: {fd} against {}",
                g[i]
            );
        }
        // At the clip the outward part of a descent step is dropped: values at +1 get no
        // negative gradient, values at -1 no positive one.
        let saturated: Vec<f32> = (0..16)
            .map(|i| if i % 4 == 0 { -1.0 } else { 1.0 })
            .collect();
        let c = cost(vec![[0.3, 0.3], [0.6, 0.5], [0.2, 0.1], [1.0, 1.2]], 1);
        let (c1, g) = c.one(&saturated, &c.obstacles[0]).unwrap();
        assert!(c1 > 0.0);
        for (i, (&n, &gi)) in saturated.iter().zip(&g).enumerate() {
            assert!(n * gi >= 0.0, "{i}: value {n}, gradient {gi}");
        }
    }

    #[test]
    fn a_wall_ahead_in_the_depth_image_becomes_points_ahead() {
        // 64x64, 90° hfov: a surface 1 m ahead in columns 24..40 (0.25 m either side),
        // nothing elsewhere.
        let (h, w) = (64usize, 64usize);
        let mut depth = vec![0.0f32; h * w];
        for j in 0..h {
            for i in 24..40 {
                depth[j * w + i] = 1.0;
            }
        }
        let scan = DepthScanConfig::default();
        let points = scan.obstacle_points(&depth, h, w).unwrap();
        assert_eq!(points.len(), 16);
        assert!(
            points.iter().all(|p| p[0] == 1.0 && p[1].abs() <= 0.25),
            "{points:?}"
        );
        // Column 24 is left of the centre: positive y.
        assert!(points[0][1] > 0.0);
        // A NaN is refused; an empty view has no points.
        depth[5] = f32::NAN;
        assert!(scan.obstacle_points(&depth, h, w).is_err());
        assert!(
            scan.obstacle_points(&vec![0.0; h * w], h, w)
                .unwrap()
                .is_empty()
        );
        assert!(scan.obstacle_points(&[0.0; 3], h, w).is_err());
    }

    #[test]
    fn guidance_lowers_the_cost_of_ddpm_samples_facing_an_obstacle() {
        use burn::tensor::Device;
        use rand::SeedableRng;
        use roamflow_baselines::{Ddpm, DdpmConfig, Guidance, GuidanceConfig};

        // A box 0.8 m ahead, 0.5 m wide: the hand-made depth image of the test above.
        let (h, w) = (64usize, 64usize);
        let mut depth = vec![0.0f32; h * w];
        for j in 0..h {
            for i in 22..42 {
                depth[j * w + i] = 0.8;
            }
        }
        let points = DepthScanConfig::default()
            .obstacle_points(&depth, h, w)
            .unwrap();
        let n = 32;
        let c = cost(points, n);
        let device = Device::flex();
        // An untrained network: its samples spread, and some run into the box.
        let model = roamflow_meanflow::UnetConfig::tiny().init(&device).unwrap();
        let cond = Tensor::<2>::ones([1, 16], &device);
        let ddpm = Ddpm::new(DdpmConfig::default()).unwrap();
        let mean_cost = |samples: Tensor<4>| {
            let (costs, _) = c.cost_and_gradient(samples.reshape([n, 8, 2])).unwrap();
            (
                costs.iter().sum::<f32>() / n as f32,
                costs.iter().filter(|&&v| v > 0.0).count(),
            )
        };
        let seed = || rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let plain = ddpm.generate(&model, cond.clone(), n, &mut seed()).unwrap();
        let guided = |scale: f32| {
            let config = GuidanceConfig {
                scale,
                ..GuidanceConfig::default()
            };
            let samples = ddpm
                .generate_guided(
                    &model,
                    cond.clone(),
                    n,
                    &Guidance {
                        cost: &c,
                        config: &config,
                    },
                    &mut seed(),
                )
                .unwrap();
            mean_cost(samples)
        };
        let (before, hit_before) = mean_cost(plain);
        let (after, hit_after) = guided(0.1);
        let (stronger, _) = guided(0.3);
        assert!(hit_before > 0, "no unguided sample reaches the box");
        // Lower with the default strength, lower still with a stronger one.
        assert!(
            after < 0.8 * before,
            "guided {after} against unguided {before}"
        );
        assert!(
            stronger < after,
            "scale 0.3: {stronger} against 0.1: {after}"
        );
        assert!(hit_after <= hit_before, "{hit_after} against {hit_before}");
    }

    #[test]
    fn navidiffusor_chooses_its_lowest_cost_candidate_and_refuses_a_nan_depth() {
        use crate::policy::{GeneratorMethod, Observation, PolicyConfig};
        use burn::tensor::Device;
        use rand::SeedableRng;

        let mut config = PolicyConfig::tiny();
        config.method = "navidiffusor".parse().unwrap();
        let mut policy = config.init(&Device::flex()).unwrap();
        let [h, w] = policy.config.image_size();
        // A surface 0.6 m ahead across the middle half of the view.
        let mut depth = vec![0.0f32; h * w];
        for j in 0..h {
            for i in w / 4..3 * w / 4 {
                depth[j * w + i] = 0.6;
            }
        }
        let rgb = vec![90u8; h * w * 3];
        let observation = Observation {
            rgb: &rgb,
            depth: &depth,
        };
        let seed = || rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let guided = policy.act(&observation, &rgb, 16, &mut seed()).unwrap();
        let costs = guided
            .costs
            .clone()
            .expect("NaviDiffusor reports its costs");
        assert_eq!(costs.len(), 16);
        let lowest = costs.iter().copied().fold(f32::INFINITY, f32::min);
        assert_eq!(costs[guided.chosen], lowest);
        assert!(
            costs.iter().take(guided.chosen).all(|&c| c > lowest),
            "the first of equals"
        );
        // The same network as NoMaD (unguided, random selection downstream): no costs, and
        // its candidates cost more on average under the same obstacle.
        let GeneratorMethod::NaviDiffusor(nd) = policy.config.method.clone() else {
            unreachable!()
        };
        policy.config.method = GeneratorMethod::Ddpm(nd.ddpm.clone());
        let plain = policy.act(&observation, &rgb, 16, &mut seed()).unwrap();
        assert!(plain.costs.is_none());
        let points = policy
            .config
            .depth_scan
            .obstacle_points(&depth, h, w)
            .unwrap();
        let c = DepthObstacleCost::new(vec![points], 1, &policy.config.actions, &nd.obstacle_cost)
            .unwrap();
        let mean = |a: &crate::policy::Action| {
            a.candidates
                .iter()
                .map(|wp| {
                    let n = policy.config.actions.encode(wp).unwrap();
                    c.one(&n, &c.obstacles[0]).unwrap().0
                })
                .sum::<f32>()
                / a.candidates.len() as f32
        };
        assert!(
            mean(&guided) < mean(&plain),
            "{} against {}",
            mean(&guided),
            mean(&plain)
        );
        // Bad input is an error, not a panic.
        policy.config.method = GeneratorMethod::NaviDiffusor(nd);
        depth[3] = f32::NAN;
        let bad = Observation {
            rgb: &rgb,
            depth: &depth,
        };
        assert!(policy.act(&bad, &rgb, 4, &mut seed()).is_err());
    }
}
