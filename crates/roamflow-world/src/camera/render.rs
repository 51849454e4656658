//! Rendering a frame: per column, a best-first BVH traversal that records every solid
//! the ray crosses, then the hits drawn near to far and the planes behind them; with
//! sensor noise on request.

use std::cell::RefCell;

use parry2d::partitioning::BvhNode;
use rand::Rng;

use super::frame::RgbdFrame;
use super::noise::add_noise;
use super::prepare::Camera;
use super::prism::{Hit, HitBuf, MAX_HITS};
use crate::error::Result;
use crate::math::{Pose2, Vec2};

/// Nearest depth a surface is drawn at (the camera standing inside a solid).
const NEAR: f32 = 1e-3;

impl Camera {
    /// Renders the view from `pose` (camera at the pose's position, looking along its
    /// heading). A non-finite pose is an error.
    pub fn render(&self, pose: Pose2) -> Result<RgbdFrame> {
        let mut frame = self.new_frame();
        self.render_into(pose, &mut frame)?;
        Ok(frame)
    }

    /// Renders into an existing frame, reusing its buffers (a frame of another size is
    /// resized first, which allocates once). Without noise.
    pub fn render_into(&self, pose: Pose2, frame: &mut RgbdFrame) -> Result<()> {
        pose.check_finite()?;
        let (w, h) = (self.config.width, self.config.height);
        if frame.width != w || frame.height != h {
            *frame = self.new_frame();
        }
        frame.max_depth = self.config.max_depth;
        // Negative depth marks a pixel not drawn yet.
        frame.depth.fill(-1.0);

        let origin = pose.position();
        let forward = pose.heading();
        let right = Vec2::new(forward.y, -forward.x);
        let buf = RefCell::new(HitBuf {
            n: 0,
            hits: [Hit::default(); MAX_HITS],
        });
        for i in 0..w {
            let dir = forward + right * self.col_offset[i];
            buf.borrow_mut().n = 0;
            // Best-first search of the BVH (nearer boxes first, pruned beyond the nearest
            // full-height solid found so far), with a branch-free slab test per box.
            let inv = dir.recip();
            let aabb_cost = |node: &BvhNode, best: f32| {
                let a = (node.mins() - origin) * inv;
                let b = (node.maxs() - origin) * inv;
                let enter = a.min(b).max_element().max(0.0);
                let exit = a.max(b).min_element().min(best);
                if enter <= exit { enter } else { f32::MAX }
            };
            self.bvh.find_best(self.max_t, aabb_cost, |leaf, _best| {
                let prism = &self.prisms[leaf as usize];
                let (t0, t1, face) = prism.intersect(origin, dir)?;
                let t0 = t0.max(NEAR);
                buf.borrow_mut().push(Hit {
                    t0,
                    t1: t1.max(t0),
                    prism: leaf,
                    face,
                });
                // Only full-height solids stop the search: lower ones are recorded and
                // the traversal goes on behind them.
                prism.full.then_some(t0)
            });
            let mut hits = buf.borrow_mut();
            hits.sort();
            for hit in &hits.hits[..hits.n] {
                self.draw_hit(origin, dir, i, hit, frame);
                if self.prisms[hit.prism as usize].full {
                    break;
                }
            }
            self.draw_planes(origin, dir, i, frame);
        }
        Ok(())
    }

    /// Renders with the configured sensor noise drawn from `rng` (the same seed gives
    /// the same frame). Without configured noise this equals [`Camera::render`].
    pub fn render_noisy(&self, pose: Pose2, rng: &mut impl Rng) -> Result<RgbdFrame> {
        let mut frame = self.render(pose)?;
        if let Some(noise) = self.config.noise {
            add_noise(&mut frame, noise, rng);
        }
        Ok(frame)
    }
}

#[cfg(test)]
mod tests {
    use super::super::config::CameraConfig;
    use super::super::fixtures::{apartment, camera, hall, mean_color, wall_ahead};
    use super::*;

    #[test]
    fn different_materials_give_different_colours() {
        let mut a = hall();
        a.walls.push(wall_ahead(3.0, 0));
        let mut b = hall();
        b.walls.push(wall_ahead(3.0, 1));
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let fa = camera(&a).render(pose).unwrap();
        let fb = camera(&b).render(pose).unwrap();
        let ma = mean_color(&fa, 0, 96, 40, 56);
        let mb = mean_color(&fb, 0, 96, 40, 56);
        let diff: f32 = ma.iter().zip(&mb).map(|(x, y)| (x - y).abs()).sum();
        assert!(diff > 60.0, "{ma:?} vs {mb:?}");
        // Bricks are red-dominant.
        assert!(mb[0] > mb[2] + 40.0, "{mb:?}");
        // Textures vary: the brick wall has more than one colour.
        let distinct: std::collections::HashSet<[u8; 3]> =
            (0..96).map(|x| fb.pixel(x, 45)).collect();
        assert!(distinct.len() > 2);
        // Every pattern renders without panicking and shows on the wall.
        for m in 0..a.materials.len() {
            let mut s = hall();
            s.walls.push(wall_ahead(3.0, m));
            s.default_floor_material = m;
            s.ceiling_material = m;
            let f = camera(&s).render(pose).unwrap();
            assert!(f.depth.iter().all(|d| d.is_finite() && *d > 0.0));
        }
    }

    /// Development timing: `cargo test -p roamflow-world --release camera_speed --
    /// --ignored --nocapture`. Prints frames per second; asserts nothing about time.
    #[test]
    #[ignore = "timing; run by hand with --nocapture"]
    fn camera_speed() {
        let scene = apartment();
        let start = std::time::Instant::now();
        let cam = camera(&scene);
        println!(
            "Camera::new (apartment, {} materials, {} posters): {:.2} ms",
            scene.materials.len(),
            scene.posters.len(),
            start.elapsed().as_secs_f64() * 1e3
        );
        // Free points on a grid over the whole apartment, with varied headings.
        let collision = crate::collision::CollisionWorld::new(scene.solids());
        let poses: Vec<Pose2> = (0..40)
            .flat_map(|i| (0..32).map(move |j| (i, j)))
            .map(|(i, j)| Vec2::new(0.125 + 0.25 * i as f32, 0.125 + 0.25 * j as f32))
            .filter(|p| collision.is_free(*p, 0.2))
            .enumerate()
            .map(|(k, p)| Pose2::new(p.x, p.y, k as f32 * 2.39996))
            .collect();
        assert!(poses.len() > 200);
        let mut frame = cam.new_frame();
        for p in &poses {
            cam.render_into(*p, &mut frame).unwrap();
        }
        // CPU time of this thread (Linux), which other processes on a busy machine do
        // not inflate; wall time as a fallback.
        let cpu_ns = || {
            std::fs::read_to_string("/proc/thread-self/schedstat")
                .ok()
                .and_then(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        };
        let mut wall = Vec::new();
        let mut cpu = Vec::new();
        for _ in 0..7 {
            let n = 4000;
            let start = std::time::Instant::now();
            let c0 = cpu_ns();
            for k in 0..n {
                cam.render_into(poses[k % poses.len()], &mut frame).unwrap();
            }
            wall.push(n as f64 / start.elapsed().as_secs_f64());
            if let (Some(a), Some(b)) = (c0, cpu_ns()) {
                cpu.push(n as f64 / ((b - a) as f64 * 1e-9));
            }
        }
        for (what, rates) in [("wall", &mut wall), ("cpu", &mut cpu)] {
            if rates.is_empty() {
                continue;
            }
            rates.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let median = rates[rates.len() / 2];
            println!(
                "camera 96x96 ({what} time): median {median:.0} frames/s ({:.1} us/frame), \
                 runs {:?}",
                1e6 / median,
                rates.iter().map(|r| r.round()).collect::<Vec<_>>()
            );
        }
    }

    /// Writes a look-at picture: `cargo test ... camera_snapshot -- --ignored`.
    #[test]
    #[ignore = "writes camera_check*.png to the temp folder for a person to look at"]
    fn camera_snapshot() {
        let scene = apartment();
        let cam = Camera::new(
            &scene,
            CameraConfig {
                width: 256,
                height: 256,
                ..Default::default()
            },
        )
        .unwrap();
        let poses = [
            Pose2::new(0.6, 0.6, 0.75),
            Pose2::new(4.2, 3.0, 0.0),
            Pose2::new(6.5, 3.0, -0.6),
            Pose2::new(2.5, 5.5, 1.2),
        ];
        let frames: Vec<RgbdFrame> = poses.iter().map(|p| cam.render(*p).unwrap()).collect();
        // One mosaic: RGB on top, depth below.
        let (w, h) = (256u32, 256u32);
        let mut mosaic = image::RgbImage::new(w * poses.len() as u32, 2 * h);
        for (k, f) in frames.iter().enumerate() {
            let rgb = f.to_rgb_image();
            let depth = f.depth_visualisation();
            for y in 0..h {
                for x in 0..w {
                    mosaic.put_pixel(k as u32 * w + x, y, *rgb.get_pixel(x, y));
                    let g = depth.get_pixel(x, y).0[0];
                    mosaic.put_pixel(k as u32 * w + x, h + y, image::Rgb([g, g, g]));
                }
            }
        }
        mosaic
            .save(std::env::temp_dir().join("camera_check_mosaic.png"))
            .unwrap();
        frames[0]
            .save_rgb_png(std::env::temp_dir().join("camera_check.png"))
            .unwrap();
        camera(&scene)
            .render(poses[0])
            .unwrap()
            .save_rgb_png(std::env::temp_dir().join("camera_check_96.png"))
            .unwrap();
        frames[0]
            .save_depth_png(std::env::temp_dir().join("camera_check_depth.png"))
            .unwrap();
    }
}
