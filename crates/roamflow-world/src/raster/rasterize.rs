//! The anti-aliased rasterizers the map and the overlays draw with (pixel coordinates).

use super::map::TopDown;
use crate::math::Vec2;

impl TopDown {
    // ------------------------------------------------------------------------------------
    // Rasterizers (pixel coordinates)
    // ------------------------------------------------------------------------------------

    #[inline]
    fn blend(&mut self, x: i64, y: i64, color: [u8; 3], alpha: f32) {
        if x < 0 || y < 0 || x >= self.image.width() as i64 || y >= self.image.height() as i64 {
            return;
        }
        let alpha = alpha.clamp(0.0, 1.0);
        if alpha <= 0.0 {
            return;
        }
        let px = self.image.get_pixel_mut(x as u32, y as u32);
        for (d, s) in px.0.iter_mut().zip(color) {
            *d = (*d as f32 + (s as f32 - *d as f32) * alpha).round() as u8;
        }
    }

    /// The pixel range `[lo, hi)` covering `[a, b]`, clipped to the image along one axis.
    fn span(&self, a: f32, b: f32, len: u32) -> (i64, i64) {
        let lo = a.floor().max(0.0) as i64;
        let hi = (b.ceil() as i64).min(len as i64);
        (lo, hi)
    }

    /// Even-odd fill of a polygon in world coordinates (pixel centres inside are set).
    pub(super) fn fill_world_polygon(&mut self, poly: &[Vec2], color: [u8; 3], alpha: f32) {
        let q: Vec<Vec2> = poly.iter().map(|p| self.world_to_pixel(*p)).collect();
        self.fill_polygon(&q, color, alpha);
    }

    fn fill_polygon(&mut self, q: &[Vec2], color: [u8; 3], alpha: f32) {
        if q.len() < 3 || q.iter().any(|p| !p.is_finite()) {
            return;
        }
        let (lo, hi) = q.iter().fold(
            (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)),
            |(lo, hi), p| (lo.min(*p), hi.max(*p)),
        );
        let (y0, y1) = self.span(lo.y, hi.y, self.image.height());
        let mut xs: Vec<f32> = Vec::new();
        for y in y0..y1 {
            let yc = y as f32 + 0.5;
            xs.clear();
            for k in 0..q.len() {
                let (a, b) = (q[k], q[(k + 1) % q.len()]);
                if (a.y > yc) != (b.y > yc) {
                    xs.push(a.x + (yc - a.y) / (b.y - a.y) * (b.x - a.x));
                }
            }
            xs.sort_by(f32::total_cmp);
            for pair in xs.chunks_exact(2) {
                // Pixel centres in [pair[0], pair[1]).
                let x0 = (pair[0] - 0.5).ceil().max(0.0) as i64;
                let x1 = ((pair[1] - 0.5).ceil() as i64).min(self.image.width() as i64);
                for x in x0..x1 {
                    self.blend(x, y, color, alpha);
                }
            }
        }
    }

    /// Fills a triangle, with a top-left rule so that triangles sharing an edge blend
    /// every pixel once.
    pub(super) fn fill_triangle(&mut self, t: [Vec2; 3], color: [u8; 3], alpha: f32) {
        if t.iter().any(|p| !p.is_finite()) {
            return;
        }
        let [a, mut b, mut c] = t;
        let area = (b - a).perp_dot(c - a);
        if area.abs() < 1e-9 {
            return;
        }
        if area < 0.0 {
            std::mem::swap(&mut b, &mut c);
        }
        let lo = a.min(b).min(c);
        let hi = a.max(b).max(c);
        let (x0, x1) = self.span(lo.x - 0.5, hi.x + 0.5, self.image.width());
        let (y0, y1) = self.span(lo.y - 0.5, hi.y + 0.5, self.image.height());
        let edges = [(a, b), (b, c), (c, a)];
        // Pixel y grows downwards, so "counter-clockwise" here is the mirror of the
        // world's; the rule only has to be consistent between neighbours.
        let top_left = edges.map(|(p, q)| {
            let d = q - p;
            (d.y == 0.0 && d.x > 0.0) || d.y < 0.0
        });
        for y in y0..y1 {
            for x in x0..x1 {
                let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                let inside = edges.iter().zip(top_left).all(|(&(e0, e1), tl)| {
                    let w = (e1 - e0).perp_dot(p - e0);
                    w > 0.0 || (w == 0.0 && tl)
                });
                if inside {
                    self.blend(x, y, color, alpha);
                }
            }
        }
    }

    /// A disc of radius `r` pixels with an anti-aliased rim.
    pub(super) fn fill_disc(&mut self, c: Vec2, r: f32, color: [u8; 3], alpha: f32) {
        if !c.is_finite() || r.is_nan() || r <= 0.0 {
            return;
        }
        let (x0, x1) = self.span(c.x - r - 1.0, c.x + r + 1.0, self.image.width());
        let (y0, y1) = self.span(c.y - r - 1.0, c.y + r + 1.0, self.image.height());
        for y in y0..y1 {
            for x in x0..x1 {
                let d = Vec2::new(x as f32 + 0.5, y as f32 + 0.5).distance(c);
                let cover = (r + 0.5 - d).clamp(0.0, 1.0);
                if cover > 0.0 {
                    self.blend(x, y, color, alpha * cover);
                }
            }
        }
    }

    /// A circle of radius `r` and line width `width` pixels.
    pub(super) fn stroke_ring(&mut self, c: Vec2, r: f32, width: f32, color: [u8; 3]) {
        if !c.is_finite() || r.is_nan() || r <= 0.0 {
            return;
        }
        let reach = r + width + 1.0;
        let (x0, x1) = self.span(c.x - reach, c.x + reach, self.image.width());
        let (y0, y1) = self.span(c.y - reach, c.y + reach, self.image.height());
        for y in y0..y1 {
            for x in x0..x1 {
                let d = Vec2::new(x as f32 + 0.5, y as f32 + 0.5).distance(c);
                let cover = (width * 0.5 + 0.5 - (d - r).abs()).clamp(0.0, 1.0);
                if cover > 0.0 {
                    self.blend(x, y, color, cover);
                }
            }
        }
    }

    pub(super) fn stroke_world_segment(
        &mut self,
        a: Vec2,
        b: Vec2,
        width: f32,
        color: [u8; 3],
        alpha: f32,
        round: bool,
    ) {
        let (a, b) = (self.world_to_pixel(a), self.world_to_pixel(b));
        self.stroke_segment(a, b, width, color, alpha, round);
    }

    pub(super) fn stroke_world_loop(&mut self, poly: &[Vec2], width: f32, color: [u8; 3]) {
        for k in 0..poly.len() {
            self.stroke_world_segment(
                poly[k],
                poly[(k + 1) % poly.len()],
                width,
                color,
                1.0,
                false,
            );
        }
    }

    /// A segment `width` pixels wide with anti-aliased sides; `round` adds round caps,
    /// otherwise the ends are cut square at the end points.
    pub(super) fn stroke_segment(
        &mut self,
        a: Vec2,
        b: Vec2,
        width: f32,
        color: [u8; 3],
        alpha: f32,
        round: bool,
    ) {
        if !a.is_finite() || !b.is_finite() || width.is_nan() || width <= 0.0 {
            return;
        }
        let half = width * 0.5;
        let reach = half + 1.0;
        let lo = a.min(b) - Vec2::splat(reach);
        let hi = a.max(b) + Vec2::splat(reach);
        let (x0, x1) = self.span(lo.x, hi.x, self.image.width());
        let (y0, y1) = self.span(lo.y, hi.y, self.image.height());
        let d = b - a;
        let len2 = d.length_squared();
        let len = len2.sqrt();
        for y in y0..y1 {
            for x in x0..x1 {
                let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                let cover = if len2 <= 0.0 {
                    (half + 0.5 - p.distance(a)).clamp(0.0, 1.0)
                } else {
                    let s = (p - a).dot(d) / len2;
                    if round {
                        let dist = p.distance(a + d * s.clamp(0.0, 1.0));
                        (half + 0.5 - dist).clamp(0.0, 1.0)
                    } else {
                        // Square ends at the end points, anti-aliased on all sides.
                        let across = (p - a).perp_dot(d).abs() / len;
                        let inside = s.min(1.0 - s) * len;
                        (half + 0.5 - across).clamp(0.0, 1.0) * (0.5 + inside).clamp(0.0, 1.0)
                    }
                };
                if cover > 0.0 {
                    self.blend(x, y, color, alpha * cover);
                }
            }
        }
    }
}
