//! Paintings: one to three posters per room on its wall pieces longer than 1.4 m,
//! without overlaps (corridors get them only half the time).

use rand::Rng;

use super::builder::{Builder, pick};
use super::rooms::side_normal;
use crate::scene::*;

impl Builder {
    pub(super) fn hang_paintings(&mut self, rng: &mut impl Rng) {
        for room_index in 0..self.rooms.len() {
            if self.rooms[room_index].corridor && rng.random::<f32>() < 0.5 {
                continue;
            }
            let count = rng.random_range(1..=3);
            let candidates: Vec<usize> = (0..self.walls.len())
                .filter(|&w| {
                    self.wall_owner[w].0 == room_index
                        && self.walls[w].a.distance(self.walls[w].b) > 1.4
                })
                .collect();
            for _ in 0..count {
                if candidates.is_empty() {
                    break;
                }
                let w = candidates[rng.random_range(0..candidates.len())];
                let wall = self.walls[w].clone();
                let length = wall.a.distance(wall.b);
                let width = rng.random_range(0.5..1.2f32).min(length - 0.4);
                let t = rng.random_range(width * 0.5 + 0.2..=length - width * 0.5 - 0.2);
                let center = wall.a + (wall.b - wall.a) / length * t;
                if self.posters.iter().any(|p| {
                    p.wall == w && p.center.distance(center) < (p.width + width) * 0.5 + 0.1
                }) {
                    continue;
                }
                let normal = side_normal(self.wall_owner[w].1);
                let bottom = rng.random_range(0.9..1.3);
                let top = bottom
                    + rng
                        .random_range(0.4..0.8f32)
                        .min(self.wall_height - 0.2 - bottom);
                let color = [
                    rng.random_range(40..220),
                    rng.random_range(40..220),
                    rng.random_range(40..220),
                ];
                let accent = pick(
                    rng,
                    &[[60, 40, 20], [200, 170, 60], [30, 30, 30], [240, 240, 235]],
                );
                let material = self.material(
                    "painting",
                    color,
                    accent,
                    Pattern::Painting { seed: rng.random() },
                );
                self.posters.push(Poster {
                    wall: w,
                    center,
                    normal,
                    width,
                    bottom,
                    top,
                    material,
                });
            }
        }
    }
}
