//! A top-down picture of a scene with overlays (navmesh, paths, poses, the robot,
//! predicted trajectories, markers), for people: debugging, figures, videos.
//!
//! [`TopDown::new`] draws the map: floors in a light tone of each room's floor material,
//! door thresholds, obstacles filled with their material colour and outlined, walls dark,
//! posters as short coloured marks on the face they hang on. World y points up in the
//! image. The overlay methods take world coordinates in metres and line widths in
//! pixels; edges are anti-aliased.

use std::path::Path;

use image::{Rgb, RgbImage};

use crate::error::Result;
use crate::math::{Pose2, Vec2};
use crate::navmesh::NavMesh;
use crate::scene::{Scene, SolidSource};

/// Border drawn around the scene bounds, in metres (the boundary walls lie in it).
const MARGIN: f32 = 0.3;

/// Largest image side in pixels; larger requests get fewer pixels per metre.
const MAX_SIDE: f32 = 8192.0;

const BACKGROUND: [u8; 3] = [28, 28, 32];
const WALL: [u8; 3] = [40, 40, 46];
const DOOR: [u8; 3] = [222, 190, 128];
const FALLBACK: [u8; 3] = [128, 128, 128];

/// A top-down raster of a scene.
#[derive(Clone, Debug)]
pub struct TopDown {
    image: RgbImage,
    /// World point at the image's top-left corner.
    origin: Vec2,
    ppm: f32,
}

fn lighten(c: [u8; 3], amount: f32) -> [u8; 3] {
    c.map(|v| (v as f32 + (255.0 - v as f32) * amount).round() as u8)
}

fn darken(c: [u8; 3], factor: f32) -> [u8; 3] {
    c.map(|v| (v as f32 * factor).round() as u8)
}

/// Black or white, whichever stands out on `c`.
fn contrast(c: [u8; 3]) -> [u8; 3] {
    let luma = 0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32;
    if luma > 140.0 {
        [0, 0, 0]
    } else {
        [255, 255, 255]
    }
}

impl TopDown {
    /// Draws the map of `scene` at `pixels_per_metre` (clamped to [1, 1000], and lowered
    /// so that no image side exceeds 8192 pixels).
    pub fn new(scene: &Scene, pixels_per_metre: f32) -> TopDown {
        let size = scene.bounds.size() + Vec2::splat(2.0 * MARGIN);
        let mut ppm = if pixels_per_metre.is_finite() {
            pixels_per_metre.clamp(1.0, 1000.0)
        } else {
            1.0
        };
        let longest = size.x.max(size.y).max(1e-3);
        if longest * ppm > MAX_SIDE {
            ppm = MAX_SIDE / longest;
        }
        let w = ((size.x * ppm).ceil() as u32).max(1);
        let h = ((size.y * ppm).ceil() as u32).max(1);
        let mut top = TopDown {
            image: RgbImage::from_pixel(w, h, Rgb(BACKGROUND)),
            origin: Vec2::new(scene.bounds.min.x - MARGIN, scene.bounds.max.y + MARGIN),
            ppm,
        };
        let color = |m: usize| scene.materials.get(m).map(|m| m.color).unwrap_or(FALLBACK);

        // Floors: the default floor over the bounds, then every room.
        let b = scene.bounds;
        top.fill_world_polygon(
            &[
                b.min,
                Vec2::new(b.max.x, b.min.y),
                b.max,
                Vec2::new(b.min.x, b.max.y),
            ],
            lighten(color(scene.default_floor_material), 0.45),
            1.0,
        );
        for room in &scene.rooms {
            top.fill_world_polygon(
                &room.polygon,
                lighten(color(room.floor_material), 0.55),
                1.0,
            );
        }

        let solids = scene.solids();
        // Doors: a threshold strip along the nearest wall, as wide as the opening.
        for door in &scene.doors {
            let nearest = scene
                .walls
                .iter()
                .map(|w| (segment_distance(door.center, w.a, w.b), w))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let (dir, thickness) = match nearest {
                Some((_, w)) => ((w.b - w.a).normalize_or(Vec2::X), w.thickness),
                None => (Vec2::X, 0.1),
            };
            let half = dir * door.width * 0.5;
            top.stroke_world_segment(
                door.center - half,
                door.center + half,
                (thickness * top.ppm).max(2.0),
                DOOR,
                1.0,
                false,
            );
        }
        // Obstacles, then walls and the boundary.
        for solid in &solids {
            if let SolidSource::Obstacle(_) = solid.source {
                let c = color(solid.material);
                let outline = solid.shape.outline(32);
                top.fill_world_polygon(&outline, c, 1.0);
                top.stroke_world_loop(&outline, 1.0, darken(c, 0.45));
            }
        }
        for solid in &solids {
            if !matches!(solid.source, SolidSource::Obstacle(_)) {
                top.fill_world_polygon(&solid.shape.outline(4), WALL, 1.0);
            }
        }
        // Posters: a mark on the face they hang on.
        for poster in &scene.posters {
            let Some(wall) = scene.walls.get(poster.wall) else {
                continue;
            };
            let dir = (wall.b - wall.a).normalize_or(Vec2::X);
            let normal = poster.normal.normalize_or(dir.perp());
            let mark = (3.0 / top.ppm).max(0.04);
            let c = poster.center + normal * (wall.thickness * 0.5 + mark * 0.5);
            let half = dir * poster.width * 0.5;
            top.stroke_world_segment(
                c - half,
                c + half,
                mark * top.ppm,
                color(poster.material),
                1.0,
                false,
            );
        }
        top
    }

    /// The picture.
    pub fn image(&self) -> &RgbImage {
        &self.image
    }

    /// The picture, by value.
    pub fn into_image(self) -> RgbImage {
        self.image
    }

    /// Pixels per metre actually used.
    pub fn pixels_per_metre(&self) -> f32 {
        self.ppm
    }

    /// Continuous pixel coordinates (x right, y down; pixel `(i, j)` covers
    /// `[i, i + 1) x [j, j + 1)`) of a world point.
    pub fn world_to_pixel(&self, p: Vec2) -> Vec2 {
        Vec2::new(
            (p.x - self.origin.x) * self.ppm,
            (self.origin.y - p.y) * self.ppm,
        )
    }

    /// The world point at continuous pixel coordinates `q`.
    pub fn pixel_to_world(&self, q: Vec2) -> Vec2 {
        Vec2::new(
            self.origin.x + q.x / self.ppm,
            self.origin.y - q.y / self.ppm,
        )
    }

    /// The colour of the pixel under a world point, if inside the image.
    pub fn color_at(&self, p: Vec2) -> Option<[u8; 3]> {
        let q = self.world_to_pixel(p);
        if q.x < 0.0 || q.y < 0.0 {
            return None;
        }
        let (x, y) = (q.x as u32, q.y as u32);
        (x < self.image.width() && y < self.image.height()).then(|| self.image.get_pixel(x, y).0)
    }

    /// The navmesh's triangles, filled translucent with their edges drawn.
    pub fn draw_navmesh(&mut self, navmesh: &NavMesh, color: [u8; 3]) {
        for t in navmesh.triangles() {
            let q = t.map(|p| self.world_to_pixel(p));
            self.fill_triangle(q, color, 0.3);
        }
        for t in navmesh.triangles() {
            for k in 0..3 {
                self.stroke_world_segment(t[k], t[(k + 1) % 3], 1.0, color, 0.6, false);
            }
        }
    }

    /// A polyline through world points, `width_px` pixels wide.
    pub fn draw_path(&mut self, points: &[Vec2], color: [u8; 3], width_px: f32) {
        if let [p] = points {
            self.fill_disc(self.world_to_pixel(*p), width_px * 0.5, color, 1.0);
        }
        for pair in points.windows(2) {
            self.stroke_world_segment(pair[0], pair[1], width_px, color, 1.0, true);
        }
    }

    /// The positions of a sequence of poses as a polyline (a driven trajectory).
    pub fn draw_poses(&mut self, poses: &[Pose2], color: [u8; 3]) {
        for pair in poses.windows(2) {
            self.stroke_world_segment(
                pair[0].position(),
                pair[1].position(),
                2.0,
                color,
                1.0,
                true,
            );
        }
        if let Some(last) = poses.last() {
            self.fill_disc(self.world_to_pixel(last.position()), 2.0, color, 1.0);
        }
    }

    /// The robot: a disc of `radius` metres with an outline and a tick along its heading.
    pub fn draw_robot(&mut self, pose: Pose2, radius: f32, color: [u8; 3]) {
        let c = self.world_to_pixel(pose.position());
        let r = (radius * self.ppm).max(3.0);
        self.fill_disc(c, r, color, 0.85);
        self.stroke_ring(c, r, 1.2, darken(color, 0.4));
        let tip = self.world_to_pixel(pose.position() + pose.heading() * (r / self.ppm));
        self.stroke_segment(
            c,
            tip,
            (r * 0.25).clamp(1.5, 4.0),
            contrast(color),
            1.0,
            true,
        );
    }

    /// A predicted trajectory: waypoints in the robot frame of `pose` (x forward, y left,
    /// metres), drawn in the world as a polyline from the robot with a dot at each
    /// waypoint.
    pub fn draw_trajectory(&mut self, pose: Pose2, local_waypoints: &[Vec2], color: [u8; 3]) {
        let mut prev = pose.position();
        for wp in local_waypoints {
            let p = pose.to_world(*wp);
            self.stroke_world_segment(prev, p, 1.5, color, 0.9, true);
            prev = p;
        }
        for wp in local_waypoints {
            self.fill_disc(self.world_to_pixel(pose.to_world(*wp)), 2.0, color, 1.0);
        }
    }

    /// A marker (a goal, a start): a dot with a dark rim.
    pub fn draw_marker(&mut self, p: Vec2, color: [u8; 3]) {
        let c = self.world_to_pixel(p);
        self.fill_disc(c, 6.0, darken(color, 0.3), 1.0);
        self.fill_disc(c, 4.5, color, 1.0);
    }

    /// Writes the picture as a PNG file.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<()> {
        crate::camera::save_png(path.as_ref(), &self.image)
    }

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
    fn fill_world_polygon(&mut self, poly: &[Vec2], color: [u8; 3], alpha: f32) {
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
    fn fill_triangle(&mut self, t: [Vec2; 3], color: [u8; 3], alpha: f32) {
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
    fn fill_disc(&mut self, c: Vec2, r: f32, color: [u8; 3], alpha: f32) {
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
    fn stroke_ring(&mut self, c: Vec2, r: f32, width: f32, color: [u8; 3]) {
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

    fn stroke_world_segment(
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

    fn stroke_world_loop(&mut self, poly: &[Vec2], width: f32, color: [u8; 3]) {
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
    fn stroke_segment(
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

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f32 {
    let d = b - a;
    let len2 = d.length_squared();
    let s = if len2 > 0.0 {
        ((p - a).dot(d) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    p.distance(a + d * s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{
        Bounds, Door, Footprint, Material, Obstacle, Pattern, Poster, Room, SCENE_FORMAT_VERSION,
        Wall,
    };

    fn scene() -> Scene {
        let m = |name: &str, color: [u8; 3]| Material {
            name: name.into(),
            color,
            accent: color,
            pattern: Pattern::Plain,
        };
        let wall = |a: (f32, f32), b: (f32, f32)| Wall {
            a: Vec2::new(a.0, a.1),
            b: Vec2::new(b.0, b.1),
            thickness: 0.1,
            material: 0,
            cap_material: None,
        };
        let rect = |x0: f32, y0: f32, x1: f32, y1: f32| {
            vec![
                Vec2::new(x0, y0),
                Vec2::new(x1, y0),
                Vec2::new(x1, y1),
                Vec2::new(x0, y1),
            ]
        };
        Scene {
            format_version: SCENE_FORMAT_VERSION,
            name: "two rooms".into(),
            family: None,
            seed: None,
            bounds: Bounds {
                min: Vec2::ZERO,
                max: Vec2::new(6.0, 4.0),
            },
            wall_height: 2.5,
            materials: vec![
                m("plaster", [200, 200, 190]),
                m("oak", [150, 100, 60]),
                m("tiles", [60, 120, 200]),
                m("sofa", [180, 40, 40]),
                m("painting", [20, 160, 40]),
            ],
            ceiling_material: 0,
            default_floor_material: 0,
            walls: vec![
                wall((0.0, 0.0), (6.0, 0.0)),
                wall((6.0, 0.0), (6.0, 4.0)),
                wall((6.0, 4.0), (0.0, 4.0)),
                wall((0.0, 4.0), (0.0, 0.0)),
                wall((3.0, 0.0), (3.0, 1.5)),
                wall((3.0, 2.5), (3.0, 4.0)),
            ],
            obstacles: vec![Obstacle {
                kind: "sofa".into(),
                footprint: Footprint::Box {
                    center: Vec2::new(1.5, 3.2),
                    half_extents: Vec2::new(0.8, 0.35),
                    yaw: 0.0,
                },
                height: 0.8,
                material: 3,
            }],
            rooms: vec![
                Room {
                    name: "west".into(),
                    polygon: rect(0.0, 0.0, 3.0, 4.0),
                    floor_material: 1,
                },
                Room {
                    name: "east".into(),
                    polygon: rect(3.0, 0.0, 6.0, 4.0),
                    floor_material: 2,
                },
            ],
            doors: vec![Door {
                center: Vec2::new(3.0, 2.0),
                width: 1.0,
                rooms: [0, 1],
            }],
            posters: vec![Poster {
                wall: 1,
                center: Vec2::new(6.0, 2.0),
                normal: Vec2::new(-1.0, 0.0),
                width: 1.0,
                bottom: 1.0,
                top: 1.6,
                material: 4,
            }],
        }
    }

    #[test]
    fn map_shows_walls_floors_obstacles_doors_and_posters() {
        let s = scene();
        let top = TopDown::new(&s, 40.0);
        assert_eq!(top.image().width(), (6.6f32 * 40.0).ceil() as u32);
        assert_eq!(top.image().height(), (4.6f32 * 40.0).ceil() as u32);
        // On a wall: dark.
        assert_eq!(top.color_at(Vec2::new(3.0, 0.7)), Some(WALL));
        assert_eq!(top.color_at(Vec2::new(1.0, 0.0)), Some(WALL));
        // In the rooms: the light floor colour of each room.
        assert_eq!(
            top.color_at(Vec2::new(1.0, 1.0)),
            Some(lighten([150, 100, 60], 0.55))
        );
        assert_eq!(
            top.color_at(Vec2::new(4.5, 1.0)),
            Some(lighten([60, 120, 200], 0.55))
        );
        // The obstacle in its colour, the door threshold, the poster mark.
        assert_eq!(top.color_at(Vec2::new(1.5, 3.2)), Some([180, 40, 40]));
        assert_eq!(top.color_at(Vec2::new(3.0, 2.0)), Some(DOOR));
        assert_eq!(top.color_at(Vec2::new(5.9, 2.0)), Some([20, 160, 40]));
        // Outside the bounds: background. y is up: the top row is the north side.
        assert_eq!(top.image().get_pixel(1, 1).0, BACKGROUND);
        let q = top.world_to_pixel(Vec2::new(1.0, 3.5));
        let r = top.world_to_pixel(Vec2::new(1.0, 0.5));
        assert!(q.y < r.y);
        assert!((top.pixel_to_world(q) - Vec2::new(1.0, 3.5)).length() < 1e-4);
    }

    #[test]
    fn overlays_change_pixels_along_them() {
        let s = scene();
        let mut top = TopDown::new(&s, 40.0);
        let before = top.image().clone();
        let path = [
            Vec2::new(0.5, 0.5),
            Vec2::new(2.5, 1.0),
            Vec2::new(4.5, 1.5),
        ];
        top.draw_path(&path, [255, 0, 255], 3.0);
        for k in 0..=10 {
            let p = path[0].lerp(path[1], k as f32 / 10.0);
            assert_eq!(top.color_at(p), Some([255, 0, 255]), "at {p}");
        }
        assert_eq!(
            top.color_at(Vec2::new(2.0, 2.0)),
            before_at(&before, &top, Vec2::new(2.0, 2.0))
        );

        let pose = Pose2::new(1.0, 2.0, 0.0);
        top.draw_robot(pose, 0.2, [0, 200, 255]);
        top.draw_trajectory(
            pose,
            &[Vec2::new(0.5, 0.0), Vec2::new(1.0, 0.3)],
            [255, 255, 0],
        );
        top.draw_marker(Vec2::new(5.0, 3.0), [0, 255, 0]);
        top.draw_poses(&[pose, Pose2::new(1.0, 1.5, 0.0)], [255, 128, 0]);
        assert_eq!(top.color_at(Vec2::new(5.0, 3.0)), Some([0, 255, 0]));
        // The heading tick runs forward of the robot centre.
        assert_ne!(top.color_at(Vec2::new(1.12, 2.0)), Some([0, 200, 255]));
        assert_eq!(top.color_at(Vec2::new(2.0, 2.3)), Some([255, 255, 0]));
        assert_eq!(top.color_at(Vec2::new(1.0, 1.6)), Some([255, 128, 0]));
    }

    fn before_at(img: &RgbImage, top: &TopDown, p: Vec2) -> Option<[u8; 3]> {
        let q = top.world_to_pixel(p);
        Some(img.get_pixel(q.x as u32, q.y as u32).0)
    }

    #[test]
    fn navmesh_overlay_tints_free_space_only() {
        let s = scene();
        let navmesh = NavMesh::build(s.bounds, &s.solids(), 0.18).unwrap();
        let mut top = TopDown::new(&s, 30.0);
        let before = top.clone();
        top.draw_navmesh(&navmesh, [0, 255, 0]);
        let free = Vec2::new(4.5, 2.0);
        assert_ne!(top.color_at(free), before.color_at(free));
        let c = top.color_at(free).unwrap();
        assert!(c[1] > c[0] && c[1] > c[2], "{c:?}");
        let wall = Vec2::new(3.0, 0.7);
        assert_eq!(top.color_at(wall), before.color_at(wall));
    }

    #[test]
    fn png_round_trips() {
        let s = scene();
        let mut top = TopDown::new(&s, 25.0);
        top.draw_marker(Vec2::new(1.0, 1.0), [255, 0, 0]);
        let path =
            std::env::temp_dir().join(format!("roamflow_topdown_{}.png", std::process::id()));
        top.save_png(&path).unwrap();
        let back = image::open(&path).unwrap().to_rgb8();
        assert_eq!(&back, top.image());
        let _ = std::fs::remove_file(&path);
        assert!(top.save_png("/nonexistent-dir/map.png").is_err());
    }

    /// Writes `topdown_check.png` in the temp folder for a person to look at.
    #[test]
    #[ignore = "writes topdown_check.png to the temp folder"]
    fn topdown_snapshot() {
        let s = crate::camera::fixtures::apartment();
        let navmesh = NavMesh::build(s.bounds, &s.solids(), 0.18).unwrap();
        let mut top = TopDown::new(&s, 60.0);
        top.draw_navmesh(&navmesh, [80, 200, 255]);
        let (a, b) = (Vec2::new(0.8, 0.8), Vec2::new(8.8, 7.2));
        let path = navmesh.path(a, b).unwrap();
        top.draw_path(&path, [230, 40, 160], 3.0);
        let poses: Vec<Pose2> = (0..40)
            .map(|k| Pose2::new(0.8 + 0.05 * k as f32, 0.8 + 0.03 * k as f32, 0.6))
            .collect();
        top.draw_poses(&poses, [255, 140, 0]);
        let robot = Pose2::new(2.8, 2.0, 0.6);
        top.draw_robot(robot, 0.18, [40, 120, 255]);
        let plan: Vec<Vec2> = (1..=8)
            .map(|k| Vec2::new(0.25 * k as f32, 0.02 * (k * k) as f32))
            .collect();
        top.draw_trajectory(robot, &plan, [255, 220, 0]);
        top.draw_marker(a, [0, 200, 0]);
        top.draw_marker(b, [220, 0, 0]);
        top.save_png(std::env::temp_dir().join("topdown_check.png"))
            .unwrap();
    }

    #[test]
    fn degenerate_scale_is_clamped() {
        let s = scene();
        assert_eq!(TopDown::new(&s, f32::NAN).pixels_per_metre(), 1.0);
        assert_eq!(TopDown::new(&s, -3.0).pixels_per_metre(), 1.0);
        // A huge scene at a high scale gets fewer pixels per metre.
        let mut huge = s.clone();
        huge.bounds.max = Vec2::new(5000.0, 4.0);
        let top = TopDown::new(&huge, 100.0);
        assert!(top.image().width() <= 8192);
        assert!(top.pixels_per_metre() < 2.0);
    }
}
