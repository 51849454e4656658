//! The layout's vocabulary: rectangles, their sides, openings on the sides and the plan
//! of each room.

use crate::math::Vec2;

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Rect {
    pub(super) min: Vec2,
    pub(super) max: Vec2,
}

impl Rect {
    pub(super) fn new(min: Vec2, max: Vec2) -> Self {
        Self { min, max }
    }
    pub(super) fn size(&self) -> Vec2 {
        self.max - self.min
    }
    pub(super) fn area(&self) -> f32 {
        self.size().x * self.size().y
    }
}

/// Side index: 0 bottom (y = min.y), 1 right (x = max.x), 2 top, 3 left.
pub(super) fn side_segment(r: &Rect, side: usize) -> (Vec2, Vec2) {
    match side {
        0 => (r.min, Vec2::new(r.max.x, r.min.y)),
        1 => (Vec2::new(r.max.x, r.min.y), r.max),
        2 => (r.max, Vec2::new(r.min.x, r.max.y)),
        _ => (Vec2::new(r.min.x, r.max.y), r.min),
    }
}

/// Inward normal of a side.
pub(super) fn side_normal(side: usize) -> Vec2 {
    match side {
        0 => Vec2::Y,
        1 => -Vec2::X,
        2 => -Vec2::Y,
        _ => Vec2::X,
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum OpeningKind {
    /// A doorway with a frame.
    Door,
    /// No wall at all (where two corridors meet).
    Open,
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Opening {
    pub(super) center: Vec2,
    pub(super) width: f32,
    pub(super) kind: OpeningKind,
}

#[derive(Clone, Debug)]
pub(super) struct RoomPlan {
    pub(super) name: String,
    pub(super) rect: Rect,
    pub(super) floor: usize,
    pub(super) wall: usize,
    /// Openings per side.
    pub(super) openings: [Vec<Opening>; 4],
    pub(super) corridor: bool,
}
