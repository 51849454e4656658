//! A top-down picture of a scene with overlays (navmesh, paths, poses, the robot,
//! predicted trajectories, markers), for people: debugging, figures, videos.
//!
//! [`TopDown::new`] draws the map: floors in a light tone of each room's floor material,
//! door thresholds, obstacles filled with their material colour and outlined, walls dark,
//! posters as short coloured marks on the face they hang on. World y points up in the
//! image. The overlay methods take world coordinates in metres and line widths in
//! pixels; edges are anti-aliased.

mod map;
mod overlay;
mod palette;
mod rasterize;
#[cfg(test)]
mod tests;

pub use map::TopDown;
