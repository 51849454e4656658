//! A first-person 2.5-D RGB-D camera: a column raycaster over the scene's
//! [`Solid`](crate::scene::Solid)s.
//!
//! The model is a pinhole camera at height [`CameraConfig::height_m`] above the floor,
//! looking horizontally along the pose's heading (no pitch, no roll), like Habitat's
//! default RGB and depth sensors:
//!
//! * Column `i` casts the ray `forward + right * c_i * tan(hfov / 2)` with
//!   `c_i = 2 (i + 0.5) / W - 1`: columns are evenly spaced on the image plane, not in
//!   angle. The ray is not normalised, so the ray parameter `t` is the planar depth `z`
//!   (distance to the image plane), which is Habitat's depth convention.
//! * The focal length is `f = (W / 2) / tan(hfov / 2)` pixels with square pixels, the
//!   principal point is the image centre, and row `j` (row 0 at the top) sees height
//!   `h_cam - (j + 0.5 - H / 2) * z / f` at depth `z`.
//! * Walls and obstacles are vertical prisms. Full-height solids (walls, the scene's
//!   boundary, obstacles as tall as the walls) hide everything behind them; a lower
//!   obstacle hides only its own extent, its top face is drawn when the camera is above
//!   it, and whatever stands behind it shows above it.
//! * Floor and ceiling are horizontal planes at heights 0 and
//!   [`Scene::wall_height`]; the floor takes the material of the room under each point
//!   (from a raster of [`FLOOR_CELL`]-metre cells).
//! * Depth is clipped to `[0, max_depth]`; a pixel that sees nothing reads 0.
//!
//! Per column, one traversal of a BVH over the solids' bounding boxes records every
//! solid the ray crosses; the traversal prunes behind the nearest full-height solid.
//! The hits are drawn near to far, each into the rows no nearer surface has taken, and
//! the rows left over are floor or ceiling. Every material's [`Pattern`] (a function of
//! surface coordinates in metres: along the face and height for walls, world x and y
//! for floors, ceilings and tops) is baked once into a small tileable, supersampled
//! texture, and each poster into its own; a pixel costs one texture lookup. Shading is
//! a fixed directional light on the face normal plus a mild darkening with distance.
//! Rendering allocates nothing and calls no trigonometric function per pixel.
//!
//! [`Scene::wall_height`]: crate::scene::Scene::wall_height
//! [`Pattern`]: crate::scene::Pattern

mod config;
mod draw;
#[cfg(test)]
pub(crate) mod fixtures;
mod floor;
mod frame;
mod noise;
mod pattern;
mod prepare;
mod prism;
mod render;
mod shading;
mod texture;

pub use config::{CameraConfig, CameraNoise};
pub use floor::FLOOR_CELL;
pub use frame::RgbdFrame;
pub(crate) use frame::save_png;
pub use prepare::Camera;
