//! A grid Euclidean signed distance field (ESDF) with bilinear lookup and gradient.
//!
//! The grid stores the exact signed clearance ([`CollisionWorld::clearance`]) at cell
//! centres; between centres it is interpolated bilinearly. Lookups are a few
//! multiply-adds, which is what the Hybrid A* expert, the evaluator's targets and the
//! cost-guided baseline need in their inner loops. Outside the grid the nearest border
//! value is used.

use crate::collision::CollisionWorld;
use crate::error::{Result, WorldError};
use crate::math::Vec2;
use crate::scene::Bounds;

/// Default cell size in metres.
pub const DEFAULT_CELL: f32 = 0.05;

/// A signed distance grid over a rectangle.
#[derive(Clone, Debug, PartialEq)]
pub struct DistanceField {
    origin: Vec2,
    cell: f32,
    width: usize,
    height: usize,
    values: Vec<f32>,
}

impl DistanceField {
    /// Samples the collision world's clearance over `bounds` (plus a one-cell margin) at
    /// `cell`-metre spacing.
    pub fn from_collision(world: &CollisionWorld, bounds: Bounds, cell: f32) -> Result<Self> {
        if !(cell.is_finite() && cell > 0.0) {
            return Err(WorldError::InvalidConfig {
                field: "distance_field.cell",
                reason: format!("cell size must be positive, got {cell}"),
            });
        }
        let origin = bounds.min - Vec2::splat(cell);
        let size = bounds.size() + Vec2::splat(2.0 * cell);
        let width = (size.x / cell).ceil() as usize + 1;
        let height = (size.y / cell).ceil() as usize + 1;
        let mut values = Vec::with_capacity(width * height);
        for j in 0..height {
            for i in 0..width {
                let p = origin + Vec2::new(i as f32, j as f32) * cell;
                values.push(world.clearance(p));
            }
        }
        Ok(Self {
            origin,
            cell,
            width,
            height,
            values,
        })
    }

    /// Cell size in metres.
    pub fn cell(&self) -> f32 {
        self.cell
    }

    /// Grid size in samples (columns, rows).
    pub fn dims(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// World position of sample (i, j).
    pub fn sample_position(&self, i: usize, j: usize) -> Vec2 {
        self.origin + Vec2::new(i as f32, j as f32) * self.cell
    }

    /// The stored value at sample (i, j).
    pub fn sample(&self, i: usize, j: usize) -> f32 {
        self.values[j.min(self.height - 1) * self.width + i.min(self.width - 1)]
    }

    fn locate(&self, p: Vec2) -> (usize, usize, f32, f32) {
        let g = (p - self.origin) / self.cell;
        let gx = g.x.clamp(0.0, (self.width - 1) as f32);
        let gy = g.y.clamp(0.0, (self.height - 1) as f32);
        let i = (gx.floor() as usize).min(self.width.saturating_sub(2));
        let j = (gy.floor() as usize).min(self.height.saturating_sub(2));
        (i, j, gx - i as f32, gy - j as f32)
    }

    /// Bilinearly interpolated signed distance at `p` (NaN for a non-finite point).
    pub fn distance(&self, p: Vec2) -> f32 {
        if !p.is_finite() {
            return f32::NAN;
        }
        let (i, j, fx, fy) = self.locate(p);
        let row = j * self.width + i;
        let (v00, v10) = (self.values[row], self.values[row + 1]);
        let (v01, v11) = (
            self.values[row + self.width],
            self.values[row + self.width + 1],
        );
        let bottom = v00 + (v10 - v00) * fx;
        let top = v01 + (v11 - v01) * fx;
        bottom + (top - bottom) * fy
    }

    /// Gradient of the interpolated distance at `p` (points away from obstacles).
    pub fn gradient(&self, p: Vec2) -> Vec2 {
        if !p.is_finite() {
            return Vec2::splat(f32::NAN);
        }
        let (i, j, fx, fy) = self.locate(p);
        let row = j * self.width + i;
        let (v00, v10) = (self.values[row], self.values[row + 1]);
        let (v01, v11) = (
            self.values[row + self.width],
            self.values[row + self.width + 1],
        );
        let dx = ((v10 - v00) * (1.0 - fy) + (v11 - v01) * fy) / self.cell;
        let dy = ((v01 - v00) * (1.0 - fx) + (v11 - v10) * fx) / self.cell;
        Vec2::new(dx, dy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Solid, SolidShape, SolidSource};

    #[test]
    fn matches_exact_clearance_and_gradient() {
        let disc = Solid {
            shape: SolidShape::Disc {
                center: Vec2::new(1.0, 1.0),
                radius: 0.3,
            },
            height: 1.0,
            material: 0,
            cap_material: None,
            source: SolidSource::Obstacle(0),
        };
        let world = CollisionWorld::new(vec![disc]);
        let bounds = Bounds {
            min: Vec2::ZERO,
            max: Vec2::new(2.0, 2.0),
        };
        let field = DistanceField::from_collision(&world, bounds, 0.05).unwrap();
        for p in [
            Vec2::new(0.2, 0.3),
            Vec2::new(1.6, 1.1),
            Vec2::new(1.0, 0.5),
        ] {
            let exact = world.clearance(p);
            assert!(
                (field.distance(p) - exact).abs() < 0.01,
                "{p}: {} vs {exact}",
                field.distance(p)
            );
            let g = field.gradient(p);
            let expected = (p - Vec2::new(1.0, 1.0)).normalize();
            assert!(
                (g - expected).length() < 0.05,
                "{p}: gradient {g} vs {expected}"
            );
        }
        assert!(field.distance(Vec2::new(1.0, 1.0)) < -0.25);
        assert!(DistanceField::from_collision(&world, bounds, 0.0).is_err());
    }
}
