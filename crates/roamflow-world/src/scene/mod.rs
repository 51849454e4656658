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

mod data;
mod json;
mod polygon;
mod solids;
#[cfg(test)]
mod tests;
mod validate;

pub use data::{
    Bounds, Door, Footprint, Material, Obstacle, Pattern, Poster, Room, SCENE_FORMAT_VERSION,
    Scene, Wall,
};
pub use polygon::{point_in_polygon, polygon_area};
pub use solids::{Solid, SolidShape, SolidSource};
