//! The scene description: walls, obstacles, materials, rooms, doors and posters.
//!
//! A [`Scene`] is plain data (serde, JSON on disk). Everything solid in it is turned into
//! convex [`Solid`]s (oriented rectangles and discs with a height), which the collision
//! module, the distance field, the navmesh and the camera all read, so the four can never
//! disagree about where the walls are.
//!
//! Conventions: metres, radians, x right and y up in the top-down view. A wall is the
//! segment `a`–`b` swept by a square of side `thickness`, i.e. a rectangle that extends
//! `thickness / 2` beyond each end point, so walls meeting at a corner close it.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError};
use crate::math::Vec2;

/// The scene format version this build writes and reads.
pub const SCENE_FORMAT_VERSION: u32 = 1;

/// An axis-aligned rectangle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    /// Lower-left corner.
    pub min: Vec2,
    /// Upper-right corner.
    pub max: Vec2,
}

impl Bounds {
    /// Width and height.
    pub fn size(&self) -> Vec2 {
        self.max - self.min
    }

    /// Whether `p` lies inside (boundary included).
    pub fn contains(&self, p: Vec2) -> bool {
        p.x >= self.min.x && p.y >= self.min.y && p.x <= self.max.x && p.y <= self.max.y
    }
}

/// A texture pattern, evaluated in surface coordinates (metres along the surface, metres
/// of height or of the second floor axis). It mixes a material's `color` and `accent`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Pattern {
    /// One colour.
    Plain,
    /// Stripes of width `period / 2`; vertical stripes vary along the surface.
    Stripes {
        /// Stripe period in metres.
        period: f32,
        /// Vertical (true) or horizontal (false) stripes.
        vertical: bool,
    },
    /// A checkerboard of `size`-metre squares (floor tiles, carpet tiles).
    Checker {
        /// Square side in metres.
        size: f32,
    },
    /// Running-bond bricks `width` x `height` with mortar lines in the accent colour.
    Bricks {
        /// Brick length in metres.
        width: f32,
        /// Brick height in metres.
        height: f32,
    },
    /// Planks of `width` metres with seams and a grain in the accent colour (wood).
    Planks {
        /// Plank width in metres.
        width: f32,
    },
    /// Hash noise in `size`-metre cells (plaster, speckled carpet).
    Speckle {
        /// Cell size in metres.
        size: f32,
    },
    /// A picture: a border of the accent colour around blocks of colour (paintings).
    Painting {
        /// A seed that picks the picture's blocks.
        seed: u32,
    },
}

/// A surface's look.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Material {
    /// A human name (`"oak floor"`).
    pub name: String,
    /// Base colour, sRGB.
    pub color: [u8; 3],
    /// Second colour the pattern mixes in.
    pub accent: [u8; 3],
    /// The texture.
    pub pattern: Pattern,
}

/// A straight wall piece.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Wall {
    /// One end of the centre line.
    pub a: Vec2,
    /// The other end.
    pub b: Vec2,
    /// Thickness in metres.
    pub thickness: f32,
    /// Index into [`Scene::materials`] of the long faces.
    pub material: usize,
    /// Material of the two end faces (a door frame), if different.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cap_material: Option<usize>,
}

/// The footprint of an obstacle.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Footprint {
    /// An oriented box.
    Box {
        /// Centre.
        center: Vec2,
        /// Half width and half depth in the box's own frame.
        half_extents: Vec2,
        /// Rotation in radians.
        yaw: f32,
    },
    /// A vertical cylinder.
    Cylinder {
        /// Centre.
        center: Vec2,
        /// Radius in metres.
        radius: f32,
    },
}

/// A piece of furniture or clutter standing on the floor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    /// What it is (`"table"`, `"shelf"`, `"plant"`): for people and figures.
    pub kind: String,
    /// Its footprint.
    pub footprint: Footprint,
    /// Height in metres; the camera sees the wall behind a low obstacle.
    pub height: f32,
    /// Index into [`Scene::materials`].
    pub material: usize,
}

/// A room: a simple polygon with a floor material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Room {
    /// Name (`"kitchen"`, `"office 3"`, `"corridor"`).
    pub name: String,
    /// Outline, counter-clockwise, on the wall centre lines.
    pub polygon: Vec<Vec2>,
    /// Index into [`Scene::materials`] of the floor.
    pub floor_material: usize,
}

/// A doorway: an opening in a wall.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Door {
    /// Centre of the opening.
    pub center: Vec2,
    /// Clear width in metres.
    pub width: f32,
    /// The two rooms it joins (indices into [`Scene::rooms`]).
    pub rooms: [usize; 2],
}

/// A flat picture on one face of a wall: a landmark that makes places recognisable.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Poster {
    /// Index into [`Scene::walls`].
    pub wall: usize,
    /// Centre of the picture on the wall's centre line.
    pub center: Vec2,
    /// Outward normal of the face it hangs on.
    pub normal: Vec2,
    /// Width in metres.
    pub width: f32,
    /// Height of its lower edge above the floor.
    pub bottom: f32,
    /// Height of its upper edge.
    pub top: f32,
    /// Index into [`Scene::materials`].
    pub material: usize,
}

/// A whole indoor scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Format version (see [`SCENE_FORMAT_VERSION`]).
    pub format_version: u32,
    /// Name, for example `apartment-train-7`.
    pub name: String,
    /// The generator family, if procedurally generated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub family: Option<String>,
    /// The generator seed, if procedurally generated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// The building's outline; nothing navigable lies outside it.
    pub bounds: Bounds,
    /// Height of walls and ceiling in metres.
    pub wall_height: f32,
    /// Every material; other items refer to them by index.
    pub materials: Vec<Material>,
    /// Material of the ceiling.
    pub ceiling_material: usize,
    /// Floor material outside every room.
    pub default_floor_material: usize,
    /// Walls.
    pub walls: Vec<Wall>,
    /// Obstacles.
    #[serde(default)]
    pub obstacles: Vec<Obstacle>,
    /// Rooms.
    #[serde(default)]
    pub rooms: Vec<Room>,
    /// Doors.
    #[serde(default)]
    pub doors: Vec<Door>,
    /// Posters.
    #[serde(default)]
    pub posters: Vec<Poster>,
}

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

fn invalid(location: impl Into<String>, reason: impl Into<String>) -> WorldError {
    WorldError::InvalidScene {
        location: location.into(),
        reason: reason.into(),
    }
}

fn check_point(location: &str, p: Vec2) -> Result<()> {
    if p.is_finite() {
        Ok(())
    } else {
        Err(invalid(
            location,
            format!("coordinate is not finite: ({}, {})", p.x, p.y),
        ))
    }
}

fn check_positive(location: &str, v: f32) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(invalid(
            location,
            format!("must be a positive finite number, got {v}"),
        ))
    }
}

/// Thickness of the invisible-from-inside walls that close the bounding box.
const BOUNDARY_THICKNESS: f32 = 0.2;

impl Scene {
    /// Reads a scene from a JSON file and validates it.
    pub fn load(path: impl AsRef<Path>) -> Result<Scene> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json_named(&text, path)
    }

    /// Parses and validates a scene from a JSON string.
    pub fn from_json(text: &str) -> Result<Scene> {
        Self::from_json_named(text, Path::new("<string>"))
    }

    fn from_json_named(text: &str, path: &Path) -> Result<Scene> {
        // Check the version before the body so that a newer file says so instead of
        // failing on a field this build does not know.
        #[derive(Deserialize)]
        struct Version {
            format_version: Option<u32>,
        }
        let version: Version = serde_json::from_str(text).map_err(|source| WorldError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        match version.format_version {
            Some(SCENE_FORMAT_VERSION) => {}
            Some(found) => {
                return Err(WorldError::UnsupportedVersion {
                    found,
                    supported: SCENE_FORMAT_VERSION,
                });
            }
            None => return Err(invalid("format_version", "missing")),
        }
        let scene: Scene = serde_json::from_str(text).map_err(|source| WorldError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        scene.validate()?;
        Ok(scene)
    }

    /// The scene as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a scene always serializes")
    }

    /// Writes the scene as JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        std::fs::write(path, self.to_json()).map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Checks that every number is finite, every size positive, every index in range and
    /// every polygon non-degenerate. Free space is checked when a [`World`](crate::World)
    /// is built, since it depends on the robot radius.
    pub fn validate(&self) -> Result<()> {
        check_point("bounds.min", self.bounds.min)?;
        check_point("bounds.max", self.bounds.max)?;
        let size = self.bounds.size();
        if size.x <= 0.0 || size.y <= 0.0 {
            return Err(invalid(
                "bounds",
                format!("max must exceed min, size is {} x {}", size.x, size.y),
            ));
        }
        check_positive("wall_height", self.wall_height)?;
        if self.materials.is_empty() {
            return Err(invalid("materials", "at least one material is needed"));
        }
        let check_material = |location: String, index: usize| -> Result<()> {
            if index < self.materials.len() {
                Ok(())
            } else {
                Err(invalid(
                    location,
                    format!(
                        "material {index} does not exist ({} materials)",
                        self.materials.len()
                    ),
                ))
            }
        };
        for (i, m) in self.materials.iter().enumerate() {
            let ok = match m.pattern {
                Pattern::Plain | Pattern::Painting { .. } => true,
                Pattern::Stripes { period: s, .. }
                | Pattern::Checker { size: s }
                | Pattern::Planks { width: s }
                | Pattern::Speckle { size: s } => s.is_finite() && s > 0.0,
                Pattern::Bricks { width, height } => {
                    width.is_finite() && height.is_finite() && width > 0.0 && height > 0.0
                }
            };
            if !ok {
                return Err(invalid(
                    format!("materials[{i}].pattern"),
                    "pattern sizes must be positive and finite",
                ));
            }
        }
        check_material("ceiling_material".into(), self.ceiling_material)?;
        check_material("default_floor_material".into(), self.default_floor_material)?;
        for (i, w) in self.walls.iter().enumerate() {
            check_point(&format!("walls[{i}].a"), w.a)?;
            check_point(&format!("walls[{i}].b"), w.b)?;
            check_positive(&format!("walls[{i}].thickness"), w.thickness)?;
            if w.a.distance(w.b) < 1e-4 {
                return Err(invalid(
                    format!("walls[{i}]"),
                    "degenerate wall: its two ends coincide",
                ));
            }
            check_material(format!("walls[{i}].material"), w.material)?;
            if let Some(cap) = w.cap_material {
                check_material(format!("walls[{i}].cap_material"), cap)?;
            }
        }
        for (i, o) in self.obstacles.iter().enumerate() {
            let loc = format!("obstacles[{i}]");
            match o.footprint {
                Footprint::Box {
                    center,
                    half_extents,
                    yaw,
                } => {
                    check_point(&format!("{loc}.footprint.center"), center)?;
                    check_positive(&format!("{loc}.footprint.half_extents.x"), half_extents.x)?;
                    check_positive(&format!("{loc}.footprint.half_extents.y"), half_extents.y)?;
                    if !yaw.is_finite() {
                        return Err(invalid(format!("{loc}.footprint.yaw"), "not finite"));
                    }
                }
                Footprint::Cylinder { center, radius } => {
                    check_point(&format!("{loc}.footprint.center"), center)?;
                    check_positive(&format!("{loc}.footprint.radius"), radius)?;
                }
            }
            check_positive(&format!("{loc}.height"), o.height)?;
            check_material(format!("{loc}.material"), o.material)?;
        }
        for (i, r) in self.rooms.iter().enumerate() {
            let loc = format!("rooms[{i}]");
            if r.polygon.len() < 3 {
                return Err(invalid(
                    format!("{loc}.polygon"),
                    format!("degenerate polygon: {} vertices, need 3", r.polygon.len()),
                ));
            }
            for (j, p) in r.polygon.iter().enumerate() {
                check_point(&format!("{loc}.polygon[{j}]"), *p)?;
            }
            if polygon_area(&r.polygon).abs() < 1e-4 {
                return Err(invalid(
                    format!("{loc}.polygon"),
                    "degenerate polygon: zero area",
                ));
            }
            check_material(format!("{loc}.floor_material"), r.floor_material)?;
        }
        for (i, d) in self.doors.iter().enumerate() {
            check_point(&format!("doors[{i}].center"), d.center)?;
            check_positive(&format!("doors[{i}].width"), d.width)?;
            for (k, &room) in d.rooms.iter().enumerate() {
                if room >= self.rooms.len() {
                    return Err(invalid(
                        format!("doors[{i}].rooms[{k}]"),
                        format!("room {room} does not exist"),
                    ));
                }
            }
        }
        for (i, p) in self.posters.iter().enumerate() {
            let loc = format!("posters[{i}]");
            if p.wall >= self.walls.len() {
                return Err(invalid(
                    format!("{loc}.wall"),
                    format!("wall {} does not exist", p.wall),
                ));
            }
            check_point(&format!("{loc}.center"), p.center)?;
            check_point(&format!("{loc}.normal"), p.normal)?;
            check_positive(&format!("{loc}.width"), p.width)?;
            if !(p.bottom.is_finite() && p.top.is_finite() && p.top > p.bottom) {
                return Err(invalid(loc, "top must be above bottom"));
            }
            check_material(format!("posters[{i}].material"), p.material)?;
        }
        Ok(())
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn box_room() -> Scene {
        Scene {
            format_version: SCENE_FORMAT_VERSION,
            name: "box".into(),
            family: None,
            seed: None,
            bounds: Bounds {
                min: Vec2::ZERO,
                max: Vec2::new(4.0, 3.0),
            },
            wall_height: 2.5,
            materials: vec![Material {
                name: "plaster".into(),
                color: [200, 200, 190],
                accent: [180, 180, 170],
                pattern: Pattern::Plain,
            }],
            ceiling_material: 0,
            default_floor_material: 0,
            walls: vec![Wall {
                a: Vec2::new(2.0, 0.0),
                b: Vec2::new(2.0, 1.5),
                thickness: 0.1,
                material: 0,
                cap_material: None,
            }],
            obstacles: vec![Obstacle {
                kind: "table".into(),
                footprint: Footprint::Box {
                    center: Vec2::new(1.0, 2.0),
                    half_extents: Vec2::new(0.4, 0.3),
                    yaw: 0.3,
                },
                height: 0.75,
                material: 0,
            }],
            rooms: vec![Room {
                name: "room".into(),
                polygon: vec![
                    Vec2::ZERO,
                    Vec2::new(4.0, 0.0),
                    Vec2::new(4.0, 3.0),
                    Vec2::new(0.0, 3.0),
                ],
                floor_material: 0,
            }],
            doors: vec![],
            posters: vec![],
        }
    }

    #[test]
    fn json_round_trip_is_lossless() {
        let scene = box_room();
        let back = Scene::from_json(&scene.to_json()).unwrap();
        assert_eq!(scene, back);
    }

    #[test]
    fn invalid_scenes_say_where() {
        let mut s = box_room();
        s.walls[0].b = s.walls[0].a;
        let err = s.validate().unwrap_err().to_string();
        assert!(
            err.contains("walls[0]") && err.contains("degenerate"),
            "{err}"
        );

        let mut s = box_room();
        s.obstacles[0].footprint = Footprint::Cylinder {
            center: Vec2::new(f32::NAN, 1.0),
            radius: 0.2,
        };
        let err = s.validate().unwrap_err().to_string();
        assert!(err.contains("obstacles[0].footprint.center"), "{err}");

        let mut s = box_room();
        s.rooms[0].polygon.truncate(2);
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("rooms[0].polygon")
        );

        let mut s = box_room();
        s.walls[0].material = 9;
        assert!(
            s.validate()
                .unwrap_err()
                .to_string()
                .contains("walls[0].material")
        );
    }

    #[test]
    fn malformed_json_is_a_parse_error() {
        assert!(matches!(
            Scene::from_json("{ not json"),
            Err(WorldError::Parse { .. })
        ));
        let text = box_room().to_json().replace("\"walls\"", "\"wallz\"");
        assert!(matches!(
            Scene::from_json(&text),
            Err(WorldError::Parse { .. })
        ));
        let text = box_room()
            .to_json()
            .replace("\"format_version\": 1", "\"format_version\": 99");
        assert!(matches!(
            Scene::from_json(&text),
            Err(WorldError::UnsupportedVersion { found: 99, .. })
        ));
    }

    #[test]
    fn solids_include_walls_obstacles_and_the_closed_boundary() {
        let s = box_room();
        let solids = s.solids();
        assert_eq!(solids.len(), 1 + 1 + 4);
        match solids[0].shape {
            SolidShape::Rect { center, half, .. } => {
                assert!((center - Vec2::new(2.0, 0.75)).length() < 1e-6);
                assert!((half.x - 0.8).abs() < 1e-6 && (half.y - 0.05).abs() < 1e-6);
            }
            _ => panic!("a wall is a rectangle"),
        }
        assert!((polygon_area(&s.rooms[0].polygon) - 12.0).abs() < 1e-5);
        // Rectangle distance: 0.5 m in front of the wall's long face, 0.02 m inside it.
        let wall = solids[0].shape;
        assert!((wall.distance_to_point(Vec2::new(2.55, 0.75)) - 0.5).abs() < 1e-5);
        assert!((wall.distance_to_point(Vec2::new(2.03, 0.75)) + 0.02).abs() < 1e-5);
        let disc = SolidShape::Disc {
            center: Vec2::ZERO,
            radius: 0.5,
        };
        assert!((disc.distance_to_point(Vec2::new(0.0, 2.0)) - 1.5).abs() < 1e-6);
        assert!(point_in_polygon(Vec2::new(1.0, 1.0), &s.rooms[0].polygon));
        assert!(!point_in_polygon(Vec2::new(5.0, 1.0), &s.rooms[0].polygon));
    }
}
