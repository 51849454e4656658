//! The reachability grid furniture placement checks against: 0.1 m cells blocked
//! within [`KEEP_CLEAR`] of walls, furniture and the outline, and a flood fill that
//! tells whether the doorway anchors are still connected.

use super::rooms::Rect;
use crate::math::Vec2;
use crate::scene::SolidShape;

/// Robot radius the generator keeps doorways reachable for, plus a margin.
pub(super) const KEEP_CLEAR: f32 = 0.18 + 0.08;

#[derive(Clone)]
pub(super) struct ReachGrid {
    origin: Vec2,
    cell: f32,
    width: usize,
    height: usize,
    blocked: Vec<bool>,
}

impl ReachGrid {
    pub(super) fn new(bounds: Rect, cell: f32, walls: &[SolidShape]) -> Self {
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

    pub(super) fn block(&mut self, shape: &SolidShape) {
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
    pub(super) fn connected(&self, anchors: &[Vec2]) -> bool {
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
