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

mod apartment;
mod builder;
mod furnish;
mod furniture;
mod generate;
mod office;
mod paintings;
mod reach;
mod rooms;
mod split;
mod styles;

pub use generate::generate;
pub use split::{SceneFamily, Split};
