//! Polygons: signed area, the even-odd point-in-polygon test, and the room at a point.

use super::data::Scene;
use crate::math::Vec2;

impl Scene {
    /// The room containing `p`, if any.
    pub fn room_at(&self, p: Vec2) -> Option<usize> {
        self.rooms
            .iter()
            .position(|r| point_in_polygon(p, &r.polygon))
    }
}

/// Signed area of a polygon (positive when counter-clockwise).
pub fn polygon_area(poly: &[Vec2]) -> f32 {
    let n = poly.len();
    (0..n)
        .map(|i| poly[i].perp_dot(poly[(i + 1) % n]))
        .sum::<f32>()
        * 0.5
}

/// Even-odd point-in-polygon test.
pub fn point_in_polygon(p: Vec2, poly: &[Vec2]) -> bool {
    let mut inside = false;
    let n = poly.len();
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) && p.x < (b.x - a.x) * (p.y - a.y) / (b.y - a.y) + a.x {
            inside = !inside;
        }
        j = i;
    }
    inside
}
