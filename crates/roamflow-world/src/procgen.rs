//! Seeded procedural scenes in two families that stand in for the paper's datasets.
//!
//! - [`SceneFamily::Apartment`] (in-domain, stands in for Gibson): a 6 x 8 to 12 x 15 m
//!   flat cut by binary space partitioning into 3–6 rooms joined by doors, with
//!   furniture, warm palettes, wood, tile and carpet floors, paintings on the walls.
//! - [`SceneFamily::Office`] (cross-domain, stands in for MP3D): a 20 x 30 m or larger
//!   floor with a main corridor, often a cross corridor, 8–15 offices and meeting rooms
//!   (some with a second, inner room), more clutter, a cool palette and other textures.
//!
//! Every random choice comes from a ChaCha8 stream seeded by the family and the seed, so
//! a seed always gives the same scene. Seeds are split per family ([`Split::seeds`]):
//!
//! | split | seeds |
//! | --- | --- |
//! | train | 0 – 999,999 |
//! | val | 1,000,000 – 1,000,999 |
//! | test | 2,000,000 – 2,000,999 |
//!
//! Walls are built per room: each room owns the inner half of every wall around it, in
//! its own material, so adjacent rooms look different from inside. A doorway is a gap in
//! both halves whose end faces carry a door-frame material. Furniture is placed by
//! rejection sampling and kept only if every doorway stays reachable for the robot,
//! checked by a flood fill on a 0.1 m grid inflated by the robot radius plus a margin.

use std::ops::Range;

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::collision::footprint_distance;
use crate::error::{Result, WorldError};
use crate::math::Vec2;
use crate::scene::*;

/// The scene families.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneFamily {
    /// Small flats, in-domain (Gibson's stand-in).
    Apartment,
    /// Large office floors, cross-domain (MP3D's stand-in).
    Office,
}

impl SceneFamily {
    /// `"apartment"` or `"office"`.
    pub fn name(&self) -> &'static str {
        match self {
            SceneFamily::Apartment => "apartment",
            SceneFamily::Office => "office",
        }
    }

    /// Parses `"apartment"` or `"office"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "apartment" => Ok(SceneFamily::Apartment),
            "office" => Ok(SceneFamily::Office),
            other => Err(WorldError::InvalidConfig {
                field: "family",
                reason: format!("unknown scene family `{other}`: expected `apartment` or `office`"),
            }),
        }
    }

    /// The names [`SceneFamily::parse`] (and `FromStr`) take.
    pub const NAMES: &'static [&'static str] = &["apartment", "office"];

    fn stream(&self) -> u64 {
        match self {
            SceneFamily::Apartment => 0x0A9A_47E0,
            SceneFamily::Office => 0x0FF1_CE00,
        }
    }
}

/// Train, validation and test seed ranges.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Seeds 0 – 999,999.
    Train,
    /// Seeds 1,000,000 – 1,000,999.
    Val,
    /// Seeds 2,000,000 – 2,000,999.
    Test,
}

impl Split {
    /// The seeds of this split (the same for both families).
    pub fn seeds(&self) -> Range<u64> {
        match self {
            Split::Train => 0..1_000_000,
            Split::Val => 1_000_000..1_001_000,
            Split::Test => 2_000_000..2_001_000,
        }
    }

    /// The `index`-th seed of the split.
    pub fn seed(&self, index: u64) -> Result<u64> {
        let range = self.seeds();
        let seed = range.start + index;
        if range.contains(&seed) {
            Ok(seed)
        } else {
            Err(WorldError::InvalidConfig {
                field: "split index",
                reason: format!(
                    "{self:?} has {} seeds, index {index} is past its end",
                    range.end - range.start
                ),
            })
        }
    }

    /// Which split a seed belongs to, if any.
    pub fn of_seed(seed: u64) -> Option<Split> {
        [Split::Train, Split::Val, Split::Test]
            .into_iter()
            .find(|s| s.seeds().contains(&seed))
    }

    /// Parses `"train"`, `"val"` or `"test"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "train" => Ok(Split::Train),
            "val" | "validation" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            other => Err(WorldError::InvalidConfig {
                field: "split",
                reason: format!("unknown split `{other}`: expected `train`, `val` or `test`"),
            }),
        }
    }

    /// The names [`Split::parse`] (and `FromStr`) take.
    pub const NAMES: &'static [&'static str] = &["train", "val", "test"];

    /// `"train"`, `"val"` or `"test"`.
    pub fn name(&self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl std::str::FromStr for SceneFamily {
    type Err = WorldError;

    fn from_str(s: &str) -> Result<Self> {
        Self::parse(s)
    }
}

impl std::str::FromStr for Split {
    type Err = WorldError;

    fn from_str(s: &str) -> Result<Self> {
        Self::parse(s)
    }
}

/// Robot radius the generator keeps doorways reachable for, plus a margin.
const KEEP_CLEAR: f32 = 0.18 + 0.08;

/// Generates the scene of `family` for `seed`.
pub fn generate(family: SceneFamily, seed: u64) -> Result<Scene> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ family.stream().rotate_left(32));
    let split = Split::of_seed(seed).map(|s| s.name()).unwrap_or("extra");
    let name = format!("{}-{split}-{seed}", family.name());
    let mut builder = match family {
        SceneFamily::Apartment => apartment_layout(&mut rng),
        SceneFamily::Office => office_layout(&mut rng),
    };
    builder.build_walls();
    builder.furnish(family, &mut rng);
    builder.hang_paintings(&mut rng);
    let scene = builder.finish(name, family, seed);
    scene.validate()?;
    Ok(scene)
}

// ---------------------------------------------------------------------------------------
// Layout: rectangles with openings on their sides.

#[derive(Clone, Copy, Debug, PartialEq)]
struct Rect {
    min: Vec2,
    max: Vec2,
}

impl Rect {
    fn new(min: Vec2, max: Vec2) -> Self {
        Self { min, max }
    }
    fn size(&self) -> Vec2 {
        self.max - self.min
    }
    fn area(&self) -> f32 {
        self.size().x * self.size().y
    }
}

/// Side index: 0 bottom (y = min.y), 1 right (x = max.x), 2 top, 3 left.
fn side_segment(r: &Rect, side: usize) -> (Vec2, Vec2) {
    match side {
        0 => (r.min, Vec2::new(r.max.x, r.min.y)),
        1 => (Vec2::new(r.max.x, r.min.y), r.max),
        2 => (r.max, Vec2::new(r.min.x, r.max.y)),
        _ => (Vec2::new(r.min.x, r.max.y), r.min),
    }
}

/// Inward normal of a side.
fn side_normal(side: usize) -> Vec2 {
    match side {
        0 => Vec2::Y,
        1 => -Vec2::X,
        2 => -Vec2::Y,
        _ => Vec2::X,
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum OpeningKind {
    /// A doorway with a frame.
    Door,
    /// No wall at all (where two corridors meet).
    Open,
}

#[derive(Clone, Copy, Debug)]
struct Opening {
    center: Vec2,
    width: f32,
    kind: OpeningKind,
}

#[derive(Clone, Debug)]
struct RoomPlan {
    name: String,
    rect: Rect,
    floor: usize,
    wall: usize,
    /// Openings per side.
    openings: [Vec<Opening>; 4],
    corridor: bool,
}

struct Palette {
    frame: usize,
    ceiling: usize,
    default_floor: usize,
}

struct Builder {
    bounds: Rect,
    wall_thickness: f32,
    wall_height: f32,
    materials: Vec<Material>,
    palette: Palette,
    rooms: Vec<RoomPlan>,
    doors: Vec<Door>,
    obstacles: Vec<Obstacle>,
    posters: Vec<Poster>,
    walls: Vec<Wall>,
    /// Which room each wall belongs to and the side it is on.
    wall_owner: Vec<(usize, usize)>,
}

fn pick<T: Copy>(rng: &mut impl Rng, items: &[T]) -> T {
    items[rng.random_range(0..items.len())]
}

fn jitter(rng: &mut impl Rng, c: [u8; 3], amount: i32) -> [u8; 3] {
    c.map(|v| (v as i32 + rng.random_range(-amount..=amount)).clamp(0, 255) as u8)
}

fn shade(c: [u8; 3], factor: f32) -> [u8; 3] {
    c.map(|v| (v as f32 * factor).clamp(0.0, 255.0) as u8)
}

impl Builder {
    fn new(bounds: Rect, wall_thickness: f32, wall_height: f32) -> Self {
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

    fn material(&mut self, name: &str, color: [u8; 3], accent: [u8; 3], pattern: Pattern) -> usize {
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
    fn connect(&mut self, a: usize, b: usize, center: Vec2, width: f32, kind: OpeningKind) {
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
    fn shared_edge(&self, a: usize, b: usize) -> Option<(Vec2, Vec2)> {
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
    fn door_margin(&self) -> f32 {
        0.2 + self.wall_thickness
    }

    /// Puts a door somewhere on the shared edge of two rooms, if it is long enough.
    fn door_between(&mut self, a: usize, b: usize, width: f32, rng: &mut impl Rng) -> bool {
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
    fn build_walls(&mut self) {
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

    /// Footprints that furniture must keep out of: in front of and behind every doorway.
    fn door_zones(&self) -> Vec<SolidShape> {
        let mut zones = Vec::new();
        for room in &self.rooms {
            for side in 0..4 {
                for o in &room.openings[side] {
                    let n = side_normal(side);
                    let along = if n.x.abs() > 0.5 {
                        Vec2::new(0.25, o.width * 0.5 + 0.15)
                    } else {
                        Vec2::new(o.width * 0.5 + 0.15, 0.25)
                    };
                    let across = if n.x.abs() > 0.5 {
                        Vec2::new(1.0, 0.0)
                    } else {
                        Vec2::new(0.0, 1.0)
                    };
                    let half = along + across * 0.75;
                    zones.push(SolidShape::Rect {
                        center: o.center,
                        half,
                        yaw: 0.0,
                    });
                }
            }
        }
        zones
    }

    /// Points just inside every doorway, which must stay mutually reachable.
    fn anchors(&self) -> Vec<Vec2> {
        let mut points = Vec::new();
        for room in &self.rooms {
            for side in 0..4 {
                for o in &room.openings[side] {
                    points.push(o.center + side_normal(side) * (0.5 + self.wall_thickness));
                }
            }
        }
        points
    }

    /// Places furniture; the walls must already be built.
    fn furnish(&mut self, family: SceneFamily, rng: &mut impl Rng) {
        let wall_shapes: Vec<SolidShape> = self
            .walls_as_solids()
            .into_iter()
            .map(|s| s.shape)
            .collect();
        let mut grid = ReachGrid::new(self.bounds, 0.1, &wall_shapes);
        let anchors = self.anchors();
        let zones = self.door_zones();
        let mut placed: Vec<SolidShape> = Vec::new();
        for room_index in 0..self.rooms.len() {
            let room = self.rooms[room_index].clone();
            let catalogue = furniture_catalogue(family, &room.name);
            let budget = match (family, room.corridor) {
                (SceneFamily::Apartment, _) => rng.random_range(2..=5),
                (SceneFamily::Office, false) => rng.random_range(4..=9),
                (SceneFamily::Office, true) => rng.random_range(2..=6),
            };
            let mut count = 0;
            for _attempt in 0..budget * 12 {
                if count >= budget {
                    break;
                }
                let item = catalogue[rng.random_range(0..catalogue.len())];
                let Some(shape) = self.place(&room, item, rng) else {
                    continue;
                };
                if zones.iter().any(|z| footprint_distance(z, &shape) <= 0.0)
                    || placed
                        .iter()
                        .any(|p| !acceptable_gap(footprint_distance(p, &shape), 0.12))
                    || wall_shapes
                        .iter()
                        .any(|w| !acceptable_gap(footprint_distance(w, &shape), 0.0))
                {
                    continue;
                }
                let saved = grid.clone();
                grid.block(&shape);
                if !grid.connected(&anchors) {
                    grid = saved;
                    continue;
                }
                let material = self.furniture_material(item, rng);
                let footprint = match shape {
                    SolidShape::Rect { center, half, yaw } => Footprint::Box {
                        center,
                        half_extents: half,
                        yaw,
                    },
                    SolidShape::Disc { center, radius } => Footprint::Cylinder { center, radius },
                };
                let height = rng.random_range(item.height.0..=item.height.1);
                self.obstacles.push(Obstacle {
                    kind: item.kind.to_string(),
                    footprint,
                    height,
                    material,
                });
                placed.push(shape);
                count += 1;
            }
        }
    }

    /// A candidate footprint for `item` in `room`.
    fn place(&self, room: &RoomPlan, item: Item, rng: &mut impl Rng) -> Option<SolidShape> {
        let inner = Rect::new(
            room.rect.min + Vec2::splat(self.wall_thickness * 0.5 + 0.02),
            room.rect.max - Vec2::splat(self.wall_thickness * 0.5 + 0.02),
        );
        let size = inner.size();
        let sx = rng.random_range(item.size.0..=item.size.1);
        let sy = rng.random_range(item.depth.0..=item.depth.1);
        if item.round {
            let r = sx * 0.5;
            if size.x < 2.0 * r || size.y < 2.0 * r {
                return None;
            }
            let c = Vec2::new(
                rng.random_range(inner.min.x + r..=inner.max.x - r),
                rng.random_range(inner.min.y + r..=inner.max.y - r),
            );
            return Some(SolidShape::Disc {
                center: c,
                radius: r,
            });
        }
        if item.against_wall {
            let side = rng.random_range(0..4);
            let (a, b) = side_segment(&inner, side);
            let n = side_normal(side);
            let length = a.distance(b);
            if length < sx + 0.1 {
                return None;
            }
            let dir = (b - a) / length;
            let t = rng.random_range(sx * 0.5..=length - sx * 0.5);
            let center = a + dir * t + n * (sy * 0.5);
            let yaw = dir.y.atan2(dir.x);
            let shape = SolidShape::Rect {
                center,
                half: Vec2::new(sx * 0.5, sy * 0.5),
                yaw,
            };
            return inside(&inner, &shape).then_some(shape);
        }
        let yaw = if rng.random::<f32>() < 0.7 {
            pick(rng, &[0.0, std::f32::consts::FRAC_PI_2])
        } else {
            rng.random_range(0.0..std::f32::consts::PI)
        };
        let reach = 0.5 * (sx * sx + sy * sy).sqrt();
        if size.x < 2.0 * reach || size.y < 2.0 * reach {
            return None;
        }
        let c = Vec2::new(
            rng.random_range(inner.min.x + reach..=inner.max.x - reach),
            rng.random_range(inner.min.y + reach..=inner.max.y - reach),
        );
        Some(SolidShape::Rect {
            center: c,
            half: Vec2::new(sx * 0.5, sy * 0.5),
            yaw,
        })
    }

    fn furniture_material(&mut self, item: Item, rng: &mut impl Rng) -> usize {
        let base = jitter(rng, item.color, 25);
        let accent = shade(base, 0.7);
        let pattern = match item.texture {
            Texture::Plain => Pattern::Plain,
            Texture::Wood => Pattern::Planks { width: 0.12 },
            Texture::Shelves => Pattern::Stripes {
                period: 0.4,
                vertical: false,
            },
            Texture::Fabric => Pattern::Speckle { size: 0.05 },
            Texture::Leaves => Pattern::Speckle { size: 0.08 },
        };
        self.material(item.kind, base, accent, pattern)
    }

    fn walls_as_solids(&self) -> Vec<Solid> {
        let scene = self.scene_skeleton(String::new(), None, None);
        scene.solids()
    }

    fn hang_paintings(&mut self, rng: &mut impl Rng) {
        for room_index in 0..self.rooms.len() {
            if self.rooms[room_index].corridor && rng.random::<f32>() < 0.5 {
                continue;
            }
            let count = rng.random_range(1..=3);
            let candidates: Vec<usize> = (0..self.walls.len())
                .filter(|&w| {
                    self.wall_owner[w].0 == room_index
                        && self.walls[w].a.distance(self.walls[w].b) > 1.4
                })
                .collect();
            for _ in 0..count {
                if candidates.is_empty() {
                    break;
                }
                let w = candidates[rng.random_range(0..candidates.len())];
                let wall = self.walls[w].clone();
                let length = wall.a.distance(wall.b);
                let width = rng.random_range(0.5..1.2f32).min(length - 0.4);
                let t = rng.random_range(width * 0.5 + 0.2..=length - width * 0.5 - 0.2);
                let center = wall.a + (wall.b - wall.a) / length * t;
                if self.posters.iter().any(|p| {
                    p.wall == w && p.center.distance(center) < (p.width + width) * 0.5 + 0.1
                }) {
                    continue;
                }
                let normal = side_normal(self.wall_owner[w].1);
                let bottom = rng.random_range(0.9..1.3);
                let top = bottom
                    + rng
                        .random_range(0.4..0.8f32)
                        .min(self.wall_height - 0.2 - bottom);
                let color = [
                    rng.random_range(40..220),
                    rng.random_range(40..220),
                    rng.random_range(40..220),
                ];
                let accent = pick(
                    rng,
                    &[[60, 40, 20], [200, 170, 60], [30, 30, 30], [240, 240, 235]],
                );
                let material = self.material(
                    "painting",
                    color,
                    accent,
                    Pattern::Painting { seed: rng.random() },
                );
                self.posters.push(Poster {
                    wall: w,
                    center,
                    normal,
                    width,
                    bottom,
                    top,
                    material,
                });
            }
        }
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

    fn finish(self, name: String, family: SceneFamily, seed: u64) -> Scene {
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

/// Gaps between furniture (or furniture and walls) are either too narrow for the robot
/// to enter at all, or comfortably wide: no squeezes that the navmesh counts as open but
/// that no plan with a safety margin can pass.
fn acceptable_gap(gap: f32, min_gap: f32) -> bool {
    const CLOSED_BELOW: f32 = 0.3;
    const OPEN_FROM: f32 = 2.0 * KEEP_CLEAR;
    gap >= min_gap && !(CLOSED_BELOW..OPEN_FROM).contains(&gap)
}

fn inside(r: &Rect, shape: &SolidShape) -> bool {
    let (min, max) = shape.aabb();
    min.x >= r.min.x - 1e-3
        && min.y >= r.min.y - 1e-3
        && max.x <= r.max.x + 1e-3
        && max.y <= r.max.y + 1e-3
}

// ---------------------------------------------------------------------------------------
// Reachability grid for furniture placement.

#[derive(Clone)]
struct ReachGrid {
    origin: Vec2,
    cell: f32,
    width: usize,
    height: usize,
    blocked: Vec<bool>,
}

impl ReachGrid {
    fn new(bounds: Rect, cell: f32, walls: &[SolidShape]) -> Self {
        let size = bounds.size();
        let width = (size.x / cell).ceil() as usize;
        let height = (size.y / cell).ceil() as usize;
        let mut grid = Self {
            origin: bounds.min,
            cell,
            width,
            height,
            blocked: vec![false; width * height],
        };
        // The building's outline is a wall too.
        for j in 0..height {
            for i in 0..width {
                let p = grid.center(i, j);
                let edge = (p.x - bounds.min.x)
                    .min(bounds.max.x - p.x)
                    .min(p.y - bounds.min.y)
                    .min(bounds.max.y - p.y);
                if edge < KEEP_CLEAR {
                    grid.blocked[j * width + i] = true;
                }
            }
        }
        for w in walls {
            grid.block(w);
        }
        grid
    }

    fn center(&self, i: usize, j: usize) -> Vec2 {
        self.origin + (Vec2::new(i as f32, j as f32) + 0.5) * self.cell
    }

    fn block(&mut self, shape: &SolidShape) {
        let (min, max) = shape.aabb();
        let lo = ((min - self.origin - KEEP_CLEAR) / self.cell)
            .floor()
            .max(Vec2::ZERO);
        let hi = ((max - self.origin + KEEP_CLEAR) / self.cell).ceil();
        let (i0, j0) = (lo.x as usize, lo.y as usize);
        let (i1, j1) = (
            (hi.x as usize).min(self.width),
            (hi.y as usize).min(self.height),
        );
        for j in j0..j1 {
            for i in i0..i1 {
                if shape.distance_to_point(self.center(i, j)) < KEEP_CLEAR {
                    self.blocked[j * self.width + i] = true;
                }
            }
        }
    }

    fn cell_of(&self, p: Vec2) -> Option<usize> {
        let g = (p - self.origin) / self.cell;
        if g.x < 0.0 || g.y < 0.0 {
            return None;
        }
        let (i, j) = (g.x as usize, g.y as usize);
        (i < self.width && j < self.height).then_some(j * self.width + i)
    }

    /// Whether all anchors are free and in one connected component (4-connected).
    fn connected(&self, anchors: &[Vec2]) -> bool {
        let cells: Option<Vec<usize>> = anchors.iter().map(|&p| self.cell_of(p)).collect();
        let Some(cells) = cells else { return false };
        if cells.iter().any(|&c| self.blocked[c]) {
            return false;
        }
        let Some(&first) = cells.first() else {
            return true;
        };
        let mut seen = vec![false; self.blocked.len()];
        let mut stack = vec![first];
        seen[first] = true;
        while let Some(c) = stack.pop() {
            let (i, j) = (c % self.width, c / self.width);
            let mut visit = |n: usize| {
                if !seen[n] && !self.blocked[n] {
                    seen[n] = true;
                    stack.push(n);
                }
            };
            if i > 0 {
                visit(c - 1);
            }
            if i + 1 < self.width {
                visit(c + 1);
            }
            if j > 0 {
                visit(c - self.width);
            }
            if j + 1 < self.height {
                visit(c + self.width);
            }
        }
        cells.iter().all(|&c| seen[c])
    }
}

// ---------------------------------------------------------------------------------------
// Furniture catalogue.

#[derive(Clone, Copy, Debug)]
enum Texture {
    Plain,
    Wood,
    Shelves,
    Fabric,
    Leaves,
}

#[derive(Clone, Copy, Debug)]
struct Item {
    kind: &'static str,
    /// Width range (diameter for round items).
    size: (f32, f32),
    /// Depth range.
    depth: (f32, f32),
    height: (f32, f32),
    against_wall: bool,
    round: bool,
    color: [u8; 3],
    texture: Texture,
}

// Positional on purpose: the catalogue below reads as a table.
#[allow(clippy::too_many_arguments)]
const fn item(
    kind: &'static str,
    size: (f32, f32),
    depth: (f32, f32),
    height: (f32, f32),
    against_wall: bool,
    round: bool,
    color: [u8; 3],
    texture: Texture,
) -> Item {
    Item {
        kind,
        size,
        depth,
        height,
        against_wall,
        round,
        color,
        texture,
    }
}

const SOFA: Item = item(
    "sofa",
    (1.6, 2.2),
    (0.8, 0.95),
    (0.75, 0.9),
    true,
    false,
    [120, 70, 60],
    Texture::Fabric,
);
const BED: Item = item(
    "bed",
    (1.4, 1.8),
    (1.9, 2.1),
    (0.5, 0.6),
    true,
    false,
    [210, 200, 180],
    Texture::Fabric,
);
const WARDROBE: Item = item(
    "wardrobe",
    (0.9, 1.6),
    (0.55, 0.65),
    (1.9, 2.1),
    true,
    false,
    [150, 110, 70],
    Texture::Wood,
);
const BOOKSHELF: Item = item(
    "shelf",
    (0.8, 1.4),
    (0.3, 0.4),
    (1.7, 2.0),
    true,
    false,
    [120, 85, 50],
    Texture::Shelves,
);
const TABLE: Item = item(
    "table",
    (1.0, 1.6),
    (0.7, 0.9),
    (0.72, 0.78),
    false,
    false,
    [170, 120, 70],
    Texture::Wood,
);
const COFFEE_TABLE: Item = item(
    "coffee table",
    (0.8, 1.1),
    (0.5, 0.6),
    (0.4, 0.45),
    false,
    false,
    [100, 70, 45],
    Texture::Wood,
);
const COUNTER: Item = item(
    "counter",
    (1.2, 2.4),
    (0.6, 0.65),
    (0.88, 0.92),
    true,
    false,
    [225, 225, 220],
    Texture::Plain,
);
const FRIDGE: Item = item(
    "fridge",
    (0.6, 0.7),
    (0.6, 0.7),
    (1.7, 1.9),
    true,
    false,
    [235, 235, 240],
    Texture::Plain,
);
const BATHTUB: Item = item(
    "bathtub",
    (1.5, 1.7),
    (0.7, 0.8),
    (0.55, 0.6),
    true,
    false,
    [245, 245, 245],
    Texture::Plain,
);
const CHAIR: Item = item(
    "chair",
    (0.45, 0.55),
    (0.45, 0.55),
    (0.85, 0.95),
    false,
    true,
    [90, 60, 40],
    Texture::Wood,
);
const PLANT: Item = item(
    "plant",
    (0.35, 0.55),
    (0.35, 0.55),
    (0.9, 1.6),
    false,
    true,
    [50, 120, 50],
    Texture::Leaves,
);
const DESK: Item = item(
    "desk",
    (1.2, 1.6),
    (0.7, 0.8),
    (0.72, 0.76),
    true,
    false,
    [190, 190, 185],
    Texture::Plain,
);
const OFFICE_CHAIR: Item = item(
    "office chair",
    (0.55, 0.65),
    (0.55, 0.65),
    (0.95, 1.1),
    false,
    true,
    [40, 45, 60],
    Texture::Fabric,
);
const CABINET: Item = item(
    "cabinet",
    (0.8, 1.2),
    (0.45, 0.5),
    (1.1, 1.3),
    true,
    false,
    [120, 125, 135],
    Texture::Plain,
);
const FILE_SHELF: Item = item(
    "shelf",
    (0.9, 1.8),
    (0.35, 0.45),
    (1.9, 2.1),
    true,
    false,
    [140, 140, 150],
    Texture::Shelves,
);
const MEETING_TABLE: Item = item(
    "meeting table",
    (1.8, 2.8),
    (0.9, 1.2),
    (0.72, 0.76),
    false,
    false,
    [110, 90, 75],
    Texture::Wood,
);
const BIN: Item = item(
    "bin",
    (0.3, 0.4),
    (0.3, 0.4),
    (0.5, 0.7),
    false,
    true,
    [70, 70, 75],
    Texture::Plain,
);
const BENCH: Item = item(
    "bench",
    (1.2, 1.8),
    (0.4, 0.5),
    (0.45, 0.5),
    true,
    false,
    [80, 80, 90],
    Texture::Plain,
);
const COPIER: Item = item(
    "copier",
    (0.6, 0.8),
    (0.6, 0.7),
    (1.0, 1.2),
    true,
    false,
    [210, 210, 215],
    Texture::Plain,
);

fn furniture_catalogue(family: SceneFamily, room: &str) -> &'static [Item] {
    match family {
        SceneFamily::Apartment => {
            if room.starts_with("living") {
                &[SOFA, COFFEE_TABLE, BOOKSHELF, PLANT, TABLE, CHAIR]
            } else if room.starts_with("bedroom") {
                &[BED, WARDROBE, PLANT, CHAIR, BOOKSHELF]
            } else if room.starts_with("kitchen") {
                &[COUNTER, FRIDGE, TABLE, CHAIR, CHAIR]
            } else if room.starts_with("bathroom") {
                &[BATHTUB, PLANT]
            } else {
                &[TABLE, CHAIR, BOOKSHELF, PLANT]
            }
        }
        SceneFamily::Office => {
            if room.starts_with("corridor") {
                &[PLANT, BIN, BENCH, COPIER]
            } else if room.starts_with("meeting") {
                &[MEETING_TABLE, OFFICE_CHAIR, OFFICE_CHAIR, PLANT, CABINET]
            } else {
                &[DESK, DESK, OFFICE_CHAIR, CABINET, FILE_SHELF, PLANT, BIN]
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// Apartment: BSP flats.

fn apartment_palette(b: &mut Builder, rng: &mut impl Rng) {
    let frame_color = pick(rng, &[[120, 80, 45], [235, 230, 220], [90, 60, 40]]);
    b.palette.frame = b.material(
        "door frame",
        frame_color,
        shade(frame_color, 0.8),
        Pattern::Planks { width: 0.05 },
    );
    b.palette.ceiling = b.material(
        "ceiling",
        [235, 232, 225],
        [225, 222, 215],
        Pattern::Speckle { size: 0.1 },
    );
    b.palette.default_floor = b.material(
        "hall floor",
        [160, 120, 80],
        [130, 95, 60],
        Pattern::Planks { width: 0.15 },
    );
}

fn apartment_room_materials(b: &mut Builder, name: &str, rng: &mut impl Rng) -> (usize, usize) {
    let warm_walls: [[u8; 3]; 8] = [
        [236, 226, 204],
        [214, 196, 170],
        [190, 205, 180],
        [225, 200, 190],
        [200, 210, 225],
        [240, 235, 225],
        [210, 180, 150],
        [180, 190, 200],
    ];
    let base = pick(rng, &warm_walls);
    let wall_color = jitter(rng, base, 12);
    let wall_pattern = pick(
        rng,
        &[
            Pattern::Plain,
            Pattern::Speckle { size: 0.06 },
            Pattern::Stripes {
                period: 0.3,
                vertical: true,
            },
            Pattern::Stripes {
                period: 0.12,
                vertical: true,
            },
        ],
    );
    let wall = b.material(
        &format!("{name} wall"),
        wall_color,
        shade(wall_color, 0.85),
        wall_pattern,
    );
    let (floor_color, floor_pattern) =
        if name.starts_with("kitchen") || name.starts_with("bathroom") {
            (
                pick(rng, &[[220, 220, 215], [180, 190, 200], [200, 180, 160]]),
                Pattern::Checker {
                    size: pick(rng, &[0.3, 0.4, 0.6]),
                },
            )
        } else if name.starts_with("bedroom") {
            (
                pick(rng, &[[150, 130, 160], [120, 140, 120], [170, 150, 130]]),
                Pattern::Speckle { size: 0.04 },
            )
        } else {
            (
                pick(rng, &[[165, 120, 80], [190, 150, 105], [120, 85, 55]]),
                Pattern::Planks {
                    width: pick(rng, &[0.12, 0.18, 0.22]),
                },
            )
        };
    let floor_color = jitter(rng, floor_color, 10);
    let floor = b.material(
        &format!("{name} floor"),
        floor_color,
        shade(floor_color, 0.8),
        floor_pattern,
    );
    (floor, wall)
}

fn apartment_layout(rng: &mut impl Rng) -> Builder {
    let width = rng.random_range(6.0..=12.0f32);
    let height = rng.random_range(8.0..=15.0f32);
    let n_rooms = rng.random_range(3..=6usize);
    let bounds = Rect::new(Vec2::ZERO, Vec2::new(width, height));
    let mut b = Builder::new(bounds, 0.12, rng.random_range(2.5..=2.8));
    apartment_palette(&mut b, rng);

    // Binary space partition: split the largest splittable leaf across its longer side
    // (every room keeps at least 1.9 m on each side).
    let mut leaves = vec![bounds];
    while leaves.len() < n_rooms {
        let Some(k) = (0..leaves.len())
            .filter(|&k| leaves[k].size().max_element() >= 5.0)
            .max_by(|&x, &y| leaves[x].area().total_cmp(&leaves[y].area()))
        else {
            break;
        };
        let r = leaves[k];
        let t = rng.random_range(0.38..0.62f32);
        let (a, c) = if r.size().x >= r.size().y {
            let x = r.min.x + r.size().x * t;
            (
                Rect::new(r.min, Vec2::new(x, r.max.y)),
                Rect::new(Vec2::new(x, r.min.y), r.max),
            )
        } else {
            let y = r.min.y + r.size().y * t;
            (
                Rect::new(r.min, Vec2::new(r.max.x, y)),
                Rect::new(Vec2::new(r.min.x, y), r.max),
            )
        };
        leaves[k] = a;
        leaves.push(c);
    }

    // Room names: biggest is the living room, smallest the bathroom.
    let mut order: Vec<usize> = (0..leaves.len()).collect();
    order.sort_by(|&x, &y| leaves[y].area().total_cmp(&leaves[x].area()));
    let mut names = vec![String::new(); leaves.len()];
    let mut bedrooms = 0;
    for (rank, &k) in order.iter().enumerate() {
        names[k] = if rank == 0 {
            "living room".to_string()
        } else if rank == order.len() - 1 && order.len() >= 3 {
            "bathroom".to_string()
        } else if rank == 1 {
            "kitchen".to_string()
        } else if rank == 4 {
            "study".to_string()
        } else {
            bedrooms += 1;
            format!("bedroom {bedrooms}")
        };
    }
    for (k, rect) in leaves.iter().enumerate() {
        let (floor, wall) = apartment_room_materials(&mut b, &names[k], rng);
        b.rooms.push(RoomPlan {
            name: names[k].clone(),
            rect: *rect,
            floor,
            wall,
            openings: Default::default(),
            corridor: false,
        });
    }

    // Doors: a spanning tree over adjacency (every room reachable), then a few extra
    // doors for loops.
    let n = b.rooms.len();
    let mut connected = vec![false; n];
    connected[order[0]] = true;
    let mut joined: Vec<(usize, usize)> = Vec::new();
    for _ in 1..n {
        let mut candidates = Vec::new();
        for a in 0..n {
            for c in 0..n {
                if connected[a]
                    && !connected[c]
                    && b.shared_edge(a, c)
                        .is_some_and(|(p, q)| p.distance(q) >= 1.0 + 2.0 * b.door_margin())
                {
                    candidates.push((a, c));
                }
            }
        }
        if candidates.is_empty() {
            break;
        }
        let (a, c) = candidates[rng.random_range(0..candidates.len())];
        let width = rng.random_range(0.8..=1.0);
        if b.door_between(a, c, width, rng) {
            connected[c] = true;
            joined.push((a, c));
        }
    }
    for a in 0..n {
        for c in a + 1..n {
            if !joined.contains(&(a, c)) && !joined.contains(&(c, a)) && rng.random::<f32>() < 0.2 {
                let width = rng.random_range(0.8..=1.0);
                b.door_between(a, c, width, rng);
            }
        }
    }
    // Rooms that could not be joined (no long shared edge) get no door: they stay
    // unreachable islands, which the episode sampler avoids.
    b
}

// ---------------------------------------------------------------------------------------
// Office: corridors and offices.

fn office_palette(b: &mut Builder, rng: &mut impl Rng) {
    let frame_color = pick(rng, &[[70, 75, 85], [160, 165, 170], [40, 40, 45]]);
    b.palette.frame = b.material(
        "door frame",
        frame_color,
        shade(frame_color, 0.7),
        Pattern::Plain,
    );
    b.palette.ceiling = b.material(
        "ceiling tiles",
        [225, 228, 230],
        [190, 195, 200],
        Pattern::Checker { size: 0.6 },
    );
    b.palette.default_floor = b.material(
        "lobby floor",
        [150, 150, 155],
        [120, 120, 125],
        Pattern::Checker { size: 0.5 },
    );
}

fn office_room_materials(b: &mut Builder, name: &str, rng: &mut impl Rng) -> (usize, usize) {
    let cool_walls: [[u8; 3]; 7] = [
        [200, 205, 210],
        [170, 185, 200],
        [215, 215, 205],
        [150, 160, 170],
        [190, 200, 190],
        [220, 220, 225],
        [160, 175, 190],
    ];
    let base = pick(rng, &cool_walls);
    let wall_color = jitter(rng, base, 10);
    let wall_pattern = if name.starts_with("meeting") {
        Pattern::Bricks {
            width: 0.25,
            height: 0.08,
        }
    } else {
        pick(
            rng,
            &[
                Pattern::Plain,
                Pattern::Stripes {
                    period: 1.2,
                    vertical: true,
                },
                Pattern::Stripes {
                    period: 0.6,
                    vertical: true,
                },
                Pattern::Bricks {
                    width: 0.4,
                    height: 0.2,
                },
            ],
        )
    };
    let wall = b.material(
        &format!("{name} wall"),
        wall_color,
        shade(wall_color, 0.75),
        wall_pattern,
    );
    let (floor_color, floor_pattern) = if name.starts_with("corridor") {
        (
            pick(rng, &[[140, 140, 135], [110, 115, 120], [160, 155, 140]]),
            Pattern::Checker { size: 0.5 },
        )
    } else {
        (
            pick(
                rng,
                &[[70, 80, 110], [90, 90, 95], [100, 70, 70], [60, 90, 80]],
            ),
            Pattern::Checker {
                size: pick(rng, &[0.5, 0.6]),
            },
        )
    };
    let floor_color = jitter(rng, floor_color, 8);
    let floor = b.material(
        &format!("{name} floor"),
        floor_color,
        shade(floor_color, 0.85),
        floor_pattern,
    );
    (floor, wall)
}

fn office_layout(rng: &mut impl Rng) -> Builder {
    loop {
        let b = try_office_layout(rng);
        let offices = b.rooms.iter().filter(|r| !r.corridor).count();
        if (8..=15).contains(&offices) {
            return b;
        }
    }
}

fn try_office_layout(rng: &mut impl Rng) -> Builder {
    let width = rng.random_range(20.0..=28.0f32);
    let height = rng.random_range(30.0..=40.0f32);
    let bounds = Rect::new(Vec2::ZERO, Vec2::new(width, height));
    let mut b = Builder::new(bounds, 0.15, rng.random_range(2.7..=3.2));
    office_palette(&mut b, rng);

    let corridor_width = rng.random_range(1.8..=2.4f32);
    let cx0 = width * rng.random_range(0.4..0.6f32) - corridor_width * 0.5;
    let cx1 = cx0 + corridor_width;
    let cross = rng.random::<f32>() < 0.7;
    let cy0 = height * rng.random_range(0.35..0.65f32);
    let cy1 = cy0 + corridor_width;

    // Corridors first.
    let (floor, wall) = office_room_materials(&mut b, "corridor", rng);
    b.rooms.push(RoomPlan {
        name: "corridor".into(),
        rect: Rect::new(Vec2::new(cx0, 0.0), Vec2::new(cx1, height)),
        floor,
        wall,
        openings: Default::default(),
        corridor: true,
    });
    let main = 0;
    let mut bands: Vec<(f32, f32)> = vec![(0.0, height)];
    if cross {
        bands = vec![(0.0, cy0), (cy1, height)];
        for (x0, x1) in [(0.0, cx0), (cx1, width)] {
            let index = b.rooms.len();
            b.rooms.push(RoomPlan {
                name: "corridor".into(),
                rect: Rect::new(Vec2::new(x0, cy0), Vec2::new(x1, cy1)),
                floor,
                wall,
                openings: Default::default(),
                corridor: true,
            });
            let x = if x0 == 0.0 { cx0 } else { cx1 };
            b.connect(
                main,
                index,
                Vec2::new(x, (cy0 + cy1) * 0.5),
                corridor_width,
                OpeningKind::Open,
            );
        }
    }

    // Offices: each block beside the main corridor is cut into strips along y; a wide
    // strip is cut again across, the outer part reached through the inner one.
    let mut office_count = 0;
    for &(y0, y1) in &bands {
        for (x0, x1, corridor_side) in [(0.0, cx0, 1usize), (cx1, width, 3usize)] {
            let mut y = y0;
            while y1 - y > 2.5 {
                let mut h = rng.random_range(3.0..=6.0f32);
                if y1 - (y + h) < 3.0 {
                    h = y1 - y;
                }
                let strip = Rect::new(Vec2::new(x0, y), Vec2::new(x1, y + h));
                y += h;
                let deep = strip.size().x > 8.0 && rng.random::<f32>() < 0.6;
                let split_x = if corridor_side == 1 {
                    x1 - strip.size().x * rng.random_range(0.45..0.6f32)
                } else {
                    x0 + strip.size().x * rng.random_range(0.45..0.6f32)
                };
                let parts: Vec<Rect> = if deep {
                    if corridor_side == 1 {
                        vec![
                            Rect::new(Vec2::new(split_x, strip.min.y), strip.max),
                            Rect::new(strip.min, Vec2::new(split_x, strip.max.y)),
                        ]
                    } else {
                        vec![
                            Rect::new(strip.min, Vec2::new(split_x, strip.max.y)),
                            Rect::new(Vec2::new(split_x, strip.min.y), strip.max),
                        ]
                    }
                } else {
                    vec![strip]
                };
                let mut previous = main;
                for (k, part) in parts.into_iter().enumerate() {
                    office_count += 1;
                    let name = if part.area() > 30.0 && rng.random::<f32>() < 0.4 {
                        format!("meeting room {office_count}")
                    } else {
                        format!("office {office_count}")
                    };
                    let (floor, wall) = office_room_materials(&mut b, &name, rng);
                    let index = b.rooms.len();
                    b.rooms.push(RoomPlan {
                        name,
                        rect: part,
                        floor,
                        wall,
                        openings: Default::default(),
                        corridor: false,
                    });
                    let width = rng.random_range(0.85..=1.0);
                    if k == 0 {
                        b.door_between(main, index, width, rng);
                    } else {
                        b.door_between(previous, index, width, rng);
                    }
                    previous = index;
                }
            }
        }
    }
    // Some neighbouring offices share a door.
    let n = b.rooms.len();
    for a in 0..n {
        for c in a + 1..n {
            if !b.rooms[a].corridor && !b.rooms[c].corridor && rng.random::<f32>() < 0.15 {
                let width = rng.random_range(0.8..=0.9);
                b.door_between(a, c, width, rng);
            }
        }
    }
    b
}
