//! The prism ray test: solids as the camera sees them ([`Prism`]), where a ray enters
//! and leaves one, and the per-column buffer of hits ([`HitBuf`]).

use crate::math::Vec2;

/// Most solids recorded along one column; beyond this only the nearest are kept.
pub(super) const MAX_HITS: usize = 48;

/// A prism's footprint in the form the ray test wants.
#[derive(Clone, Copy, Debug)]
pub(super) enum Shape {
    Rect {
        center: Vec2,
        /// Local x axis (cos yaw, sin yaw); local y is its perpendicular.
        axis: Vec2,
        half: Vec2,
    },
    Disc {
        center: Vec2,
        radius: f32,
    },
}

/// A solid as the camera sees it.
#[derive(Clone, Copy, Debug)]
pub(super) struct Prism {
    pub(super) shape: Shape,
    pub(super) height: f32,
    /// Hides everything behind it.
    pub(super) full: bool,
    pub(super) material: usize,
    /// Material of the end faces (local ±x) of a rectangle.
    pub(super) cap_material: usize,
    /// Posters on it: `posters[start..end]`.
    pub(super) posters: (u32, u32),
}

/// A poster in its wall's frame.
#[derive(Clone, Copy, Debug)]
pub(super) struct PosterInfo {
    /// Centre along the wall's local x axis.
    pub(super) along: f32,
    pub(super) half_width: f32,
    /// Which long face: +1 for local +y, -1 for local -y.
    pub(super) side: f32,
    pub(super) bottom: f32,
    pub(super) top: f32,
    /// Index into `Camera::poster_textures`.
    pub(super) texture: usize,
}

/// Where a ray crosses a prism.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct Hit {
    /// Entry and exit ray parameters (planar depths).
    pub(super) t0: f32,
    pub(super) t1: f32,
    pub(super) prism: u32,
    /// Entry face: 0 = +x, 1 = -x, 2 = +y, 3 = -y (local axes of a rectangle), 4 = disc.
    pub(super) face: u8,
}

pub(super) struct HitBuf {
    pub(super) n: usize,
    pub(super) hits: [Hit; MAX_HITS],
}

impl HitBuf {
    pub(super) fn push(&mut self, hit: Hit) {
        if self.n < MAX_HITS {
            self.hits[self.n] = hit;
            self.n += 1;
        } else {
            // Keep the nearest: replace the farthest if this one is nearer.
            let (k, far) =
                self.hits
                    .iter()
                    .enumerate()
                    .fold((0, f32::NEG_INFINITY), |(k, t), (i, h)| {
                        if h.t0 > t { (i, h.t0) } else { (k, t) }
                    });
            if hit.t0 < far {
                self.hits[k] = hit;
            }
        }
    }

    pub(super) fn sort(&mut self) {
        let hits = &mut self.hits[..self.n];
        for i in 1..hits.len() {
            let h = hits[i];
            let mut j = i;
            while j > 0 && hits[j - 1].t0 > h.t0 {
                hits[j] = hits[j - 1];
                j -= 1;
            }
            hits[j] = h;
        }
    }
}

impl Prism {
    /// Entry and exit parameters of the ray `o + t d` through the footprint, and the entry
    /// face; `None` when it misses or the footprint is behind the origin.
    #[inline]
    pub(super) fn intersect(&self, o: Vec2, d: Vec2) -> Option<(f32, f32, u8)> {
        match self.shape {
            Shape::Rect { center, axis, half } => {
                let rel = o - center;
                let ay = axis.perp();
                let lo = Vec2::new(rel.dot(axis), rel.dot(ay));
                let ld = Vec2::new(d.dot(axis), d.dot(ay));
                let (x0, x1) = slab(lo.x, ld.x, half.x)?;
                let (y0, y1) = slab(lo.y, ld.y, half.y)?;
                let t0 = x0.max(y0);
                let t1 = x1.min(y1);
                if t0 > t1 || t1 <= 0.0 {
                    return None;
                }
                let face = if x0 > y0 {
                    if ld.x > 0.0 { 1 } else { 0 }
                } else if ld.y > 0.0 {
                    3
                } else {
                    2
                };
                Some((t0, t1, face))
            }
            Shape::Disc { center, radius } => {
                let rel = o - center;
                let a = d.length_squared();
                let b = d.dot(rel);
                let c = rel.length_squared() - radius * radius;
                let disc = b * b - a * c;
                if disc < 0.0 || a <= 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                let t1 = (-b + sq) / a;
                if t1 <= 0.0 {
                    return None;
                }
                Some(((-b - sq) / a, t1, 4))
            }
        }
    }
}

/// The parameter interval in which `o + t d` lies within `[-h, h]` on one axis.
#[inline]
fn slab(o: f32, d: f32, h: f32) -> Option<(f32, f32)> {
    if d.abs() < 1e-12 {
        if o.abs() > h {
            None
        } else {
            Some((f32::NEG_INFINITY, f32::INFINITY))
        }
    } else {
        let inv = 1.0 / d;
        let a = (-h - o) * inv;
        let b = (h - o) * inv;
        Some((a.min(b), a.max(b)))
    }
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::{camera, hall, wall, wall_ahead};
    use crate::math::{Pose2, Vec2};
    use crate::scene::{Footprint, Obstacle};

    #[test]
    fn wall_straight_ahead_has_its_planar_depth_in_every_column() {
        let mut scene = hall();
        scene.walls.push(wall_ahead(3.0, 1));
        let cam = camera(&scene);
        let frame = cam.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        // The near face is at 3.0 - thickness / 2.
        let expected = 3.0 - 0.05;
        let cy = frame.height / 2;
        for x in 0..frame.width {
            let d = frame.depth_at(x, cy);
            assert!((d - expected).abs() < 0.01, "column {x}: depth {d}");
        }
        // The wall's row span: from cy - f (H - h) / z to cy + f h / z.
        let f = cam.focal_length();
        let top = 48.0 - f * (2.5 - 1.25) / expected;
        let bottom = 48.0 + f * 1.25 / expected;
        for y in 0..frame.height {
            let yc = y as f32 + 0.5;
            let d = frame.depth_at(10, y);
            if yc > top + 0.5 && yc < bottom - 0.5 {
                assert!((d - expected).abs() < 0.01, "row {y}: depth {d}");
            } else if yc < top - 0.5 || yc > bottom + 0.5 {
                assert!(
                    d < expected - 0.01,
                    "row {y}: {d} should be floor or ceiling"
                );
            }
        }
        // Rotated pose, looking along +y at a wall along x: same depth.
        let mut scene = hall();
        scene.walls.push(wall((-8.0, 2.0), (8.0, 2.0), 1));
        let frame = camera(&scene)
            .render(Pose2::new(0.3, -0.5, std::f32::consts::FRAC_PI_2))
            .unwrap();
        for x in 0..frame.width {
            let d = frame.depth_at(x, 48);
            assert!((d - 2.45).abs() < 0.01, "column {x}: depth {d}");
        }
    }

    #[test]
    fn cylinder_obstacle_depth() {
        let mut scene = hall();
        scene.walls.push(wall_ahead(5.0, 0));
        scene.obstacles.push(Obstacle {
            kind: "plant".into(),
            footprint: Footprint::Cylinder {
                center: Vec2::new(2.0, 0.0),
                radius: 0.25,
            },
            height: 2.5,
            material: 4,
        });
        let frame = camera(&scene).render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        // The centre column (planar depth at the central columns, off-axis by half a
        // pixel) meets the disc at about 1.75.
        let d = frame.depth_at(48, 48);
        assert!((d - 1.75).abs() < 0.01, "{d}");
        assert!((frame.depth_at(2, 48) - 4.95).abs() < 0.01);
    }
}
