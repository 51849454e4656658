//! The apartment layout: a flat cut by binary space partitioning into 3–6 named rooms,
//! joined by a spanning tree of doors plus a few extra ones for loops.

use rand::Rng;

use super::builder::Builder;
use super::rooms::{Rect, RoomPlan};
use super::styles::Style;
use crate::math::Vec2;

pub(super) fn apartment_layout(style: &Style, rng: &mut impl Rng) -> Builder {
    let width = rng.random_range(style.width.0..=style.width.1);
    let height = rng.random_range(style.height.0..=style.height.1);
    let n_rooms = rng.random_range(3..=6usize);
    let bounds = Rect::new(Vec2::ZERO, Vec2::new(width, height));
    let mut b = Builder::new(
        bounds,
        style.wall_thickness,
        rng.random_range(style.wall_height.0..=style.wall_height.1),
    );
    style.apply_palette(&mut b, rng);

    // Binary space partition: split the largest splittable leaf across its longer side
    // (every room keeps at least 1.9 m on each side).
    let mut leaves = vec![bounds];
    while leaves.len() < n_rooms {
        let Some(k) = (0..leaves.len())
            .filter(|&k| leaves[k].size().max_element() >= 5.0)
            .max_by(|&x, &y| leaves[x].area().total_cmp(&leaves[y].area()))
        else {
            break;
        };
        let r = leaves[k];
        let t = rng.random_range(0.38..0.62f32);
        let (a, c) = if r.size().x >= r.size().y {
            let x = r.min.x + r.size().x * t;
            (
                Rect::new(r.min, Vec2::new(x, r.max.y)),
                Rect::new(Vec2::new(x, r.min.y), r.max),
            )
        } else {
            let y = r.min.y + r.size().y * t;
            (
                Rect::new(r.min, Vec2::new(r.max.x, y)),
                Rect::new(Vec2::new(r.min.x, y), r.max),
            )
        };
        leaves[k] = a;
        leaves.push(c);
    }

    // Room names: biggest is the living room, smallest the bathroom.
    let mut order: Vec<usize> = (0..leaves.len()).collect();
    order.sort_by(|&x, &y| leaves[y].area().total_cmp(&leaves[x].area()));
    let mut names = vec![String::new(); leaves.len()];
    let mut bedrooms = 0;
    for (rank, &k) in order.iter().enumerate() {
        names[k] = if rank == 0 {
            "living room".to_string()
        } else if rank == order.len() - 1 && order.len() >= 3 {
            "bathroom".to_string()
        } else if rank == 1 {
            "kitchen".to_string()
        } else if rank == 4 {
            "study".to_string()
        } else {
            bedrooms += 1;
            format!("bedroom {bedrooms}")
        };
    }
    for (k, rect) in leaves.iter().enumerate() {
        let (floor, wall) = style.room_materials(&mut b, &names[k], rng);
        b.rooms.push(RoomPlan {
            name: names[k].clone(),
            rect: *rect,
            floor,
            wall,
            openings: Default::default(),
            corridor: false,
        });
    }

    // Doors: a spanning tree over adjacency (every room reachable), then a few extra
    // doors for loops.
    let n = b.rooms.len();
    let mut connected = vec![false; n];
    connected[order[0]] = true;
    let mut joined: Vec<(usize, usize)> = Vec::new();
    for _ in 1..n {
        let mut candidates = Vec::new();
        for a in 0..n {
            for c in 0..n {
                if connected[a]
                    && !connected[c]
                    && b.shared_edge(a, c)
                        .is_some_and(|(p, q)| p.distance(q) >= 1.0 + 2.0 * b.door_margin())
                {
                    candidates.push((a, c));
                }
            }
        }
        if candidates.is_empty() {
            break;
        }
        let (a, c) = candidates[rng.random_range(0..candidates.len())];
        let width = rng.random_range(0.8..=1.0);
        if b.door_between(a, c, width, rng) {
            connected[c] = true;
            joined.push((a, c));
        }
    }
    for a in 0..n {
        for c in a + 1..n {
            if !joined.contains(&(a, c)) && !joined.contains(&(c, a)) && rng.random::<f32>() < 0.2 {
                let width = rng.random_range(0.8..=1.0);
                b.door_between(a, c, width, rng);
            }
        }
    }
    // Rooms that could not be joined (no long shared edge) get no door: they stay
    // unreachable islands, which the episode sampler avoids.
    b
}
