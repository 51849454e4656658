//! The floor raster: which floor material lies under each point, on a grid of
//! [`FLOOR_CELL`]-metre cells over the scene bounds.

use crate::math::Vec2;
use crate::scene::Scene;

/// Cell size in metres of the raster that maps floor points to floor materials.
pub const FLOOR_CELL: f32 = 0.1;

/// Most cells the floor raster may have; larger scenes get coarser cells.
const MAX_FLOOR_CELLS: usize = 4_000_000;

/// Floor materials on a grid of cells over the scene bounds.
#[derive(Clone, Debug)]
pub(super) struct FloorRaster {
    min: Vec2,
    inv_cell: f32,
    nx: usize,
    ny: usize,
    cells: Vec<u16>,
    default: u16,
}

impl FloorRaster {
    pub(super) fn new(scene: &Scene) -> Self {
        let min = scene.bounds.min;
        let size = scene.bounds.size();
        let mut cell = FLOOR_CELL;
        while ((size.x / cell).ceil() * (size.y / cell).ceil()) as usize > MAX_FLOOR_CELLS {
            cell *= 2.0;
        }
        let nx = ((size.x / cell).ceil() as usize).max(1);
        let ny = ((size.y / cell).ceil() as usize).max(1);
        let default = scene.default_floor_material as u16;
        let mut cells = vec![default; nx * ny];
        for (r, room) in scene.rooms.iter().enumerate() {
            // Only the cells under the room's bounding box; the first room wins, as in
            // `Scene::room_at`.
            let (lo, hi) = room.polygon.iter().fold(
                (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)),
                |(lo, hi), p| (lo.min(*p), hi.max(*p)),
            );
            let i0 = (((lo.x - min.x) / cell).floor().max(0.0) as usize).min(nx);
            let i1 = (((hi.x - min.x) / cell).ceil().max(0.0) as usize).min(nx);
            let j0 = (((lo.y - min.y) / cell).floor().max(0.0) as usize).min(ny);
            let j1 = (((hi.y - min.y) / cell).ceil().max(0.0) as usize).min(ny);
            for j in j0..j1 {
                for i in i0..i1 {
                    let p = min + Vec2::new((i as f32 + 0.5) * cell, (j as f32 + 0.5) * cell);
                    if scene.room_at(p) == Some(r) {
                        cells[j * nx + i] = room.floor_material as u16;
                    }
                }
            }
        }
        Self {
            min,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            cells,
            default,
        }
    }

    #[inline(always)]
    pub(super) fn material(&self, p: Vec2) -> usize {
        let q = (p - self.min) * self.inv_cell;
        // Negative values would truncate towards zero, so test the float first.
        if q.x < 0.0 || q.y < 0.0 {
            return self.default as usize;
        }
        let (i, j) = (q.x as usize, q.y as usize);
        if i < self.nx && j < self.ny {
            self.cells[j * self.nx + i] as usize
        } else {
            self.default as usize
        }
    }
}
