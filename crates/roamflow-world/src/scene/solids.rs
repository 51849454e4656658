//! The convex [`Solid`]s everything solid in a scene is turned into (oriented rectangles
//! and discs with a height), their geometry, and [`Scene::solids`].

use super::data::{Footprint, Scene};
use crate::math::Vec2;

/// The shape of a [`Solid`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SolidShape {
    /// An oriented rectangle.
    Rect {
        /// Centre.
        center: Vec2,
        /// Half extents along the rectangle's own axes.
        half: Vec2,
        /// Rotation in radians.
        yaw: f32,
    },
    /// A disc.
    Disc {
        /// Centre.
        center: Vec2,
        /// Radius.
        radius: f32,
    },
}

/// Where a solid came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SolidSource {
    /// `walls[i]`.
    Wall(usize),
    /// `obstacles[i]`.
    Obstacle(usize),
    /// One side of the scene's bounding box, which is always closed.
    Boundary(usize),
}

/// A convex solid of the scene with a height: what collision, distances and rendering see.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Solid {
    /// The footprint.
    pub shape: SolidShape,
    /// Height above the floor in metres.
    pub height: f32,
    /// Material of the side faces.
    pub material: usize,
    /// Material of the end faces of a wall (the short sides), if different.
    pub cap_material: Option<usize>,
    /// Its origin in the scene.
    pub source: SolidSource,
}

impl SolidShape {
    /// The corners of a rectangle, counter-clockwise (`None` for a disc).
    pub fn corners(&self) -> Option<[Vec2; 4]> {
        match *self {
            SolidShape::Rect { center, half, yaw } => {
                let (s, c) = yaw.sin_cos();
                let ax = Vec2::new(c, s) * half.x;
                let ay = Vec2::new(-s, c) * half.y;
                Some([
                    center - ax - ay,
                    center + ax - ay,
                    center + ax + ay,
                    center - ax + ay,
                ])
            }
            SolidShape::Disc { .. } => None,
        }
    }

    /// A polygon approximating the outline, counter-clockwise; discs use `segments` sides
    /// circumscribing the circle (so the polygon contains the disc).
    pub fn outline(&self, segments: usize) -> Vec<Vec2> {
        match *self {
            SolidShape::Rect { .. } => self.corners().map(|c| c.to_vec()).unwrap_or_default(),
            SolidShape::Disc { center, radius } => {
                let n = segments.max(3);
                let r = radius / (std::f32::consts::PI / n as f32).cos();
                (0..n)
                    .map(|i| {
                        let a = i as f32 * std::f32::consts::TAU / n as f32;
                        center + Vec2::new(a.cos(), a.sin()) * r
                    })
                    .collect()
            }
        }
    }

    /// Signed distance from `p` to the outline (negative inside).
    pub fn distance_to_point(&self, p: Vec2) -> f32 {
        match *self {
            SolidShape::Rect { center, half, yaw } => {
                let (s, c) = yaw.sin_cos();
                let d = p - center;
                let local = Vec2::new(c * d.x + s * d.y, -s * d.x + c * d.y).abs() - half;
                let outside = local.max(Vec2::ZERO).length();
                let inside = local.x.max(local.y).min(0.0);
                outside + inside
            }
            SolidShape::Disc { center, radius } => p.distance(center) - radius,
        }
    }

    /// Axis-aligned bounding box as (min, max).
    pub fn aabb(&self) -> (Vec2, Vec2) {
        match *self {
            SolidShape::Rect { .. } => {
                let c = self.corners().unwrap_or([Vec2::ZERO; 4]);
                let min = c.iter().fold(Vec2::splat(f32::INFINITY), |m, p| m.min(*p));
                let max = c
                    .iter()
                    .fold(Vec2::splat(f32::NEG_INFINITY), |m, p| m.max(*p));
                (min, max)
            }
            SolidShape::Disc { center, radius } => {
                (center - Vec2::splat(radius), center + Vec2::splat(radius))
            }
        }
    }
}

/// Thickness of the invisible-from-inside walls that close the bounding box.
const BOUNDARY_THICKNESS: f32 = 0.2;

impl Scene {
    /// Every solid of the scene: walls, obstacles, and four walls just outside the
    /// bounds, so the world is always closed.
    pub fn solids(&self) -> Vec<Solid> {
        let mut solids = Vec::with_capacity(self.walls.len() + self.obstacles.len() + 4);
        for (i, w) in self.walls.iter().enumerate() {
            let d = w.b - w.a;
            solids.push(Solid {
                shape: SolidShape::Rect {
                    center: (w.a + w.b) * 0.5,
                    half: Vec2::new(d.length() * 0.5 + w.thickness * 0.5, w.thickness * 0.5),
                    yaw: d.y.atan2(d.x),
                },
                height: self.wall_height,
                material: w.material,
                cap_material: w.cap_material,
                source: SolidSource::Wall(i),
            });
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let shape = match o.footprint {
                Footprint::Box {
                    center,
                    half_extents,
                    yaw,
                } => SolidShape::Rect {
                    center,
                    half: half_extents,
                    yaw,
                },
                Footprint::Cylinder { center, radius } => SolidShape::Disc { center, radius },
            };
            solids.push(Solid {
                shape,
                height: o.height.min(self.wall_height),
                material: o.material,
                cap_material: None,
                source: SolidSource::Obstacle(i),
            });
        }
        let (min, max) = (self.bounds.min, self.bounds.max);
        let t = BOUNDARY_THICKNESS;
        let size = max - min;
        let boundary = [
            (
                Vec2::new((min.x + max.x) * 0.5, min.y - t * 0.5),
                Vec2::new(size.x * 0.5 + t, t * 0.5),
            ),
            (
                Vec2::new((min.x + max.x) * 0.5, max.y + t * 0.5),
                Vec2::new(size.x * 0.5 + t, t * 0.5),
            ),
            (
                Vec2::new(min.x - t * 0.5, (min.y + max.y) * 0.5),
                Vec2::new(t * 0.5, size.y * 0.5 + t),
            ),
            (
                Vec2::new(max.x + t * 0.5, (min.y + max.y) * 0.5),
                Vec2::new(t * 0.5, size.y * 0.5 + t),
            ),
        ];
        for (k, (center, half)) in boundary.into_iter().enumerate() {
            solids.push(Solid {
                shape: SolidShape::Rect {
                    center,
                    half,
                    yaw: 0.0,
                },
                height: self.wall_height,
                material: self.walls.first().map(|w| w.material).unwrap_or(0),
                cap_material: None,
                source: SolidSource::Boundary(k),
            });
        }
        solids
    }
}
