//! [`TopDown`] and [`TopDown::new`]: the map of a scene (floors, door thresholds,
//! obstacles, walls, posters).

use image::{Rgb, RgbImage};

use super::palette::{BACKGROUND, DOOR, FALLBACK, WALL, darken, lighten};
use crate::math::Vec2;
use crate::scene::{Scene, SolidSource};

/// Border drawn around the scene bounds, in metres (the boundary walls lie in it).
const MARGIN: f32 = 0.3;

/// Largest image side in pixels; larger requests get fewer pixels per metre.
const MAX_SIDE: f32 = 8192.0;

/// A top-down raster of a scene.
#[derive(Clone, Debug)]
pub struct TopDown {
    pub(super) image: RgbImage,
    /// World point at the image's top-left corner.
    pub(super) origin: Vec2,
    pub(super) ppm: f32,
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
