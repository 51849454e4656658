//! The scene [`Builder`]: materials, rooms, doorways between rooms, each room's half
//! walls cut by its openings, and the finished [`Scene`]; plus the small random colour
//! helpers the generators share.

use rand::Rng;

use super::rooms::{Opening, OpeningKind, Rect, RoomPlan, side_normal, side_segment};
use super::split::SceneFamily;
use crate::math::Vec2;
use crate::scene::*;

pub(super) struct Palette {
    pub(super) frame: usize,
    pub(super) ceiling: usize,
    pub(super) default_floor: usize,
}

pub(super) struct Builder {
    pub(super) bounds: Rect,
    pub(super) wall_thickness: f32,
    pub(super) wall_height: f32,
    pub(super) materials: Vec<Material>,
    pub(super) palette: Palette,
    pub(super) rooms: Vec<RoomPlan>,
    pub(super) doors: Vec<Door>,
    pub(super) obstacles: Vec<Obstacle>,
    pub(super) posters: Vec<Poster>,
    pub(super) walls: Vec<Wall>,
    /// Which room each wall belongs to and the side it is on.
    pub(super) wall_owner: Vec<(usize, usize)>,
}

pub(super) fn pick<T: Copy>(rng: &mut impl Rng, items: &[T]) -> T {
    items[rng.random_range(0..items.len())]
}

pub(super) fn jitter(rng: &mut impl Rng, c: [u8; 3], amount: i32) -> [u8; 3] {
    c.map(|v| (v as i32 + rng.random_range(-amount..=amount)).clamp(0, 255) as u8)
}

pub(super) fn shade(c: [u8; 3], factor: f32) -> [u8; 3] {
    c.map(|v| (v as f32 * factor).clamp(0.0, 255.0) as u8)
}

impl Builder {
    pub(super) fn new(bounds: Rect, wall_thickness: f32, wall_height: f32) -> Self {
        Self {
            bounds,
            wall_thickness,
            wall_height,
            materials: Vec::new(),
            palette: Palette {
                frame: 0,
                ceiling: 0,
                default_floor: 0,
            },
            rooms: Vec::new(),
            doors: Vec::new(),
            obstacles: Vec::new(),
            posters: Vec::new(),
            walls: Vec::new(),
            wall_owner: Vec::new(),
        }
    }

    pub(super) fn material(
        &mut self,
        name: &str,
        color: [u8; 3],
        accent: [u8; 3],
        pattern: Pattern,
    ) -> usize {
        self.materials.push(Material {
            name: name.to_string(),
            color,
            accent,
            pattern,
        });
        self.materials.len() - 1
    }

    /// Adds a doorway of clear width `width` centred at `center` between rooms `a` and `b`
    /// (their shared side must contain it).
    pub(super) fn connect(
        &mut self,
        a: usize,
        b: usize,
        center: Vec2,
        width: f32,
        kind: OpeningKind,
    ) {
        for room in [a, b] {
            if let Some(side) = self.side_containing(room, center) {
                self.rooms[room].openings[side].push(Opening {
                    center,
                    width,
                    kind,
                });
            }
        }
        if kind == OpeningKind::Door {
            self.doors.push(Door {
                center,
                width,
                rooms: [a, b],
            });
        }
    }

    fn side_containing(&self, room: usize, p: Vec2) -> Option<usize> {
        let r = &self.rooms[room].rect;
        (0..4).find(|&side| {
            let (a, b) = side_segment(r, side);
            let d = b - a;
            let t = (p - a).dot(d) / d.length_squared();
            (0.0..=1.0).contains(&t) && (a + d * t).distance(p) < 1e-3
        })
    }

    /// A shared stretch of the boundary between two rooms: (start, end) on the line.
    pub(super) fn shared_edge(&self, a: usize, b: usize) -> Option<(Vec2, Vec2)> {
        let (ra, rb) = (self.rooms[a].rect, self.rooms[b].rect);
        let eps = 1e-3;
        // Vertical contact.
        for (x_a, x_b) in [(ra.max.x, rb.min.x), (ra.min.x, rb.max.x)] {
            if (x_a - x_b).abs() < eps {
                let (lo, hi) = (ra.min.y.max(rb.min.y), ra.max.y.min(rb.max.y));
                if hi > lo {
                    return Some((Vec2::new(x_a, lo), Vec2::new(x_a, hi)));
                }
            }
        }
        for (y_a, y_b) in [(ra.max.y, rb.min.y), (ra.min.y, rb.max.y)] {
            if (y_a - y_b).abs() < eps {
                let (lo, hi) = (ra.min.x.max(rb.min.x), ra.max.x.min(rb.max.x));
                if hi > lo {
                    return Some((Vec2::new(lo, y_a), Vec2::new(hi, y_a)));
                }
            }
        }
        None
    }

    /// Wall left on each side of a doorway, so frames do not meet corners.
    pub(super) fn door_margin(&self) -> f32 {
        0.2 + self.wall_thickness
    }

    /// Puts a door somewhere on the shared edge of two rooms, if it is long enough.
    pub(super) fn door_between(
        &mut self,
        a: usize,
        b: usize,
        width: f32,
        rng: &mut impl Rng,
    ) -> bool {
        let Some((p, q)) = self.shared_edge(a, b) else {
            return false;
        };
        let length = p.distance(q);
        let margin = self.door_margin();
        let free = length - width - 2.0 * margin;
        if free < 0.0 {
            return false;
        }
        let t = margin + width * 0.5 + rng.random::<f32>() * free;
        let center = p + (q - p) / length * t;
        self.connect(a, b, center, width, OpeningKind::Door);
        true
    }

    /// Builds each room's half walls, cut by its openings.
    pub(super) fn build_walls(&mut self) {
        let half = self.wall_thickness * 0.5;
        let extension = half * 0.5;
        for (room_index, room) in self.rooms.iter().enumerate() {
            for side in 0..4 {
                let (a, b) = side_segment(&room.rect, side);
                let n = side_normal(side);
                let dir = (b - a).normalize();
                let length = a.distance(b);
                // Openings as parameter intervals along the side.
                let mut gaps: Vec<(f32, f32, OpeningKind)> = room.openings[side]
                    .iter()
                    .map(|o| {
                        let t = (o.center - a).dot(dir);
                        (t - o.width * 0.5, t + o.width * 0.5, o.kind)
                    })
                    .collect();
                gaps.sort_by(|x, y| x.0.total_cmp(&y.0));
                // Solid stretches between the gaps; each piece's solid must end exactly at
                // the gap, so its centre line stops `extension` short.
                let mut start = 0.0f32;
                let mut start_is_door = false;
                let mut pieces = Vec::new();
                for &(g0, g1, kind) in &gaps {
                    pieces.push((start, g0, start_is_door, kind == OpeningKind::Door));
                    start = g1;
                    start_is_door = kind == OpeningKind::Door;
                }
                pieces.push((start, length, start_is_door, false));
                for (t0, t1, frame_before, frame_after) in pieces {
                    let s0 = if t0 <= 0.0 { extension } else { t0 + extension };
                    let s1 = if t1 >= length {
                        length - extension
                    } else {
                        t1 - extension
                    };
                    if s1 - s0 < 0.02 {
                        continue;
                    }
                    let offset = n * extension;
                    self.walls.push(Wall {
                        a: a + dir * s0 + offset,
                        b: a + dir * s1 + offset,
                        thickness: half,
                        material: room.wall,
                        cap_material: (frame_before || frame_after).then_some(self.palette.frame),
                    });
                    self.wall_owner.push((room_index, side));
                }
            }
        }
    }

    pub(super) fn walls_as_solids(&self) -> Vec<Solid> {
        let scene = self.scene_skeleton(String::new(), None, None);
        scene.solids()
    }
    fn scene_skeleton(&self, name: String, family: Option<String>, seed: Option<u64>) -> Scene {
        Scene {
            format_version: SCENE_FORMAT_VERSION,
            name,
            family,
            seed,
            bounds: Bounds {
                min: self.bounds.min,
                max: self.bounds.max,
            },
            wall_height: self.wall_height,
            materials: self.materials.clone(),
            ceiling_material: self.palette.ceiling,
            default_floor_material: self.palette.default_floor,
            walls: self.walls.clone(),
            obstacles: Vec::new(),
            rooms: Vec::new(),
            doors: Vec::new(),
            posters: Vec::new(),
        }
    }

    pub(super) fn finish(self, name: String, family: SceneFamily, seed: u64) -> Scene {
        let mut scene = self.scene_skeleton(name, Some(family.name().to_string()), Some(seed));
        scene.obstacles = self.obstacles;
        scene.doors = self.doors;
        scene.posters = self.posters;
        scene.rooms = self
            .rooms
            .iter()
            .map(|r| Room {
                name: r.name.clone(),
                polygon: vec![
                    r.rect.min,
                    Vec2::new(r.rect.max.x, r.rect.min.y),
                    r.rect.max,
                    Vec2::new(r.rect.min.x, r.rect.max.y),
                ],
                floor_material: r.floor,
            })
            .collect();
        scene
    }
}
