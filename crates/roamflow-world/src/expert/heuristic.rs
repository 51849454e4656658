//! The search heuristic ([`Heuristic`]): 16-connected grid distances to the goal from a
//! goal-to-start A* with a cutoff, read bilinearly.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::checker::Checker;
use crate::math::Vec2;
use crate::scene::Bounds;

/// The holonomic-with-obstacles heuristic: 16-connected grid distances to the goal.
///
/// They come from an A* that starts at the goal and heads for the start (with the
/// Euclidean distance to the start as its own, consistent, heuristic), so every cell it
/// settles has its exact grid distance. It stops once its keys exceed
/// `cutoff = 1.2 · D(start) + 1 m`; a cell it did not settle has grid distance at least
/// `cutoff - |cell - start|`, which is what it reports there. Cells that are not open
/// (and, when the A* ran out of cells, cells it never reached) are infinitely far.
pub(super) struct Heuristic {
    /// Bottom-left corner of the unpadded grid.
    origin: Vec2,
    cell: f32,
    /// Padded grid width (a border of `PAD` blocked cells all round).
    stride: usize,
    rows: usize,
    /// Grid distance of settled cells.
    distance: Vec<f32>,
    /// Per cell: 0 untested, 1 open, 2 blocked; `SETTLED` is or-ed in once settled.
    state: Vec<u8>,
    start: Vec2,
    goal: Vec2,
    /// Settled cells are those up to this key; infinite when the A* ran out of cells.
    cutoff: f32,
}

const PAD: usize = 2;
const UNTESTED: u8 = 0;
const OPEN: u8 = 1;
const BLOCKED: u8 = 2;
const SETTLED: u8 = 4;

impl Heuristic {
    pub(super) fn build(
        checker: &Checker,
        bounds: Bounds,
        cell: f32,
        leniency: f32,
        start: Vec2,
        goal: Vec2,
    ) -> Self {
        let origin = bounds.min;
        let size = bounds.size();
        let width = ((size.x / cell).ceil() as usize).max(1);
        let height = ((size.y / cell).ceil() as usize).max(1);
        let stride = width + 2 * PAD;
        let rows = height + 2 * PAD;
        let mut grid = Self {
            origin,
            cell,
            stride,
            rows,
            distance: vec![f32::INFINITY; stride * rows],
            state: vec![UNTESTED; stride * rows],
            start,
            goal,
            cutoff: f32::INFINITY,
        };
        for j in 0..rows {
            for i in 0..stride {
                if i < PAD || j < PAD || i >= stride - PAD || j >= rows - PAD {
                    grid.state[j * stride + i] = BLOCKED;
                }
            }
        }
        let goal_k = grid.index_of(goal);
        let start_k = grid.index_of(start);
        grid.state[goal_k] = OPEN;
        grid.state[start_k] = OPEN;

        let s = stride as isize;
        // 16-connected: the 8 neighbours and the 8 knight moves, which need the two
        // cells they pass through open.
        let moves: [(isize, isize); 16] = [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
            (2, 1),
            (2, -1),
            (-2, 1),
            (-2, -1),
            (1, 2),
            (-1, 2),
            (1, -2),
            (-1, -2),
        ];
        let mut steps = [(0isize, 0f32, [0isize; 2]); 16];
        for (m, &(di, dj)) in moves.iter().enumerate() {
            let through = if di.abs() == 2 {
                [di.signum(), di.signum() + dj * s]
            } else if dj.abs() == 2 {
                [dj.signum() * s, di + dj.signum() * s]
            } else {
                [0, 0]
            };
            let cost = ((di * di + dj * dj) as f32).sqrt() * cell;
            steps[m] = (di + dj * s, cost, through);
        }

        let open = |grid: &mut Self, k: usize| -> bool {
            match grid.state[k] & 3 {
                OPEN => true,
                BLOCKED => false,
                _ => {
                    let c = grid.centre(k);
                    let ok = checker.field.distance(c) + leniency >= checker.required(c);
                    grid.state[k] = if ok { OPEN } else { BLOCKED };
                    ok
                }
            }
        };
        let mut heap: BinaryHeap<Reverse<u64>> = BinaryHeap::new();
        let push = |heap: &mut BinaryHeap<Reverse<u64>>, key: f32, k: usize| {
            heap.push(Reverse(((key.to_bits() as u64) << 32) | k as u64));
        };
        let (gi, gj) = (goal_k % stride, goal_k / stride);
        for j in gj - 1..=gj + 1 {
            for i in gi - 1..=gi + 1 {
                let k = j * stride + i;
                if open(&mut grid, k) {
                    let c = grid.centre(k);
                    grid.distance[k] = c.distance(goal);
                    push(&mut heap, grid.distance[k] + c.distance(start), k);
                }
            }
        }
        let mut cutoff = f32::INFINITY;
        let mut exhausted = true;
        while let Some(Reverse(entry)) = heap.pop() {
            let key = f32::from_bits((entry >> 32) as u32);
            let k = (entry & 0xFFFF_FFFF) as usize;
            if grid.state[k] & SETTLED != 0 {
                continue;
            }
            if key > cutoff {
                exhausted = false;
                break;
            }
            grid.state[k] |= SETTLED;
            let d = grid.distance[k];
            if k == start_k {
                cutoff = 1.2 * d + 1.0;
            }
            for &(delta, cost, through) in &steps {
                let n = (k as isize + delta) as usize;
                if grid.state[n] & SETTLED != 0 || !open(&mut grid, n) {
                    continue;
                }
                if through[0] != 0
                    && !(open(&mut grid, (k as isize + through[0]) as usize)
                        && open(&mut grid, (k as isize + through[1]) as usize))
                {
                    continue;
                }
                let nd = d + cost;
                if nd < grid.distance[n] {
                    grid.distance[n] = nd;
                    push(&mut heap, nd + grid.centre(n).distance(start), n);
                }
            }
        }
        grid.cutoff = if exhausted { f32::INFINITY } else { cutoff };
        grid
    }

    /// Padded index of the cell holding `p`, clamped to the unpadded grid.
    fn index_of(&self, p: Vec2) -> usize {
        let g = (p - self.origin) / self.cell;
        let (width, height) = (self.stride - 2 * PAD, self.rows - 2 * PAD);
        let i = (g.x.floor().max(0.0) as usize).min(width - 1) + PAD;
        let j = (g.y.floor().max(0.0) as usize).min(height - 1) + PAD;
        j * self.stride + i
    }

    fn centre(&self, k: usize) -> Vec2 {
        let (i, j) = (k % self.stride, k / self.stride);
        self.origin
            + Vec2::new(
                (i as f32 - PAD as f32 + 0.5) * self.cell,
                (j as f32 - PAD as f32 + 0.5) * self.cell,
            )
    }

    /// Lower bound (or exact value) of cell `k`'s grid distance.
    fn value(&self, k: usize) -> f32 {
        let state = self.state[k];
        if state & SETTLED != 0 {
            self.distance[k]
        } else if state & 3 == BLOCKED || self.cutoff.is_infinite() {
            f32::INFINITY
        } else {
            let c = self.centre(k);
            (self.cutoff - c.distance(self.start)).max(c.distance(self.goal))
        }
    }

    /// Grid distance to the goal at `p`: bilinear between cell centres, or the smallest
    /// of the four when some are infinite.
    pub(super) fn at(&self, p: Vec2) -> f32 {
        let g = (p - self.origin) / self.cell - Vec2::splat(0.5) + Vec2::splat(PAD as f32);
        let gx = g.x.clamp(0.0, (self.stride - 2) as f32);
        let gy = g.y.clamp(0.0, (self.rows - 2) as f32);
        let (i, j) = (gx.floor() as usize, gy.floor() as usize);
        let (fx, fy) = (gx - i as f32, gy - j as f32);
        let k = j * self.stride + i;
        let v00 = self.value(k);
        let v10 = self.value(k + 1);
        let v01 = self.value(k + self.stride);
        let v11 = self.value(k + self.stride + 1);
        if v00.is_finite() && v10.is_finite() && v01.is_finite() && v11.is_finite() {
            let bottom = v00 + (v10 - v00) * fx;
            let top = v01 + (v11 - v01) * fx;
            bottom + (top - bottom) * fy
        } else {
            v00.min(v10).min(v01).min(v11)
        }
    }
}
