//! The scene's plain data: bounds, materials and their patterns, walls, obstacles, rooms,
//! doors and posters, and the [`Scene`] that holds them.

use serde::{Deserialize, Serialize};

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
