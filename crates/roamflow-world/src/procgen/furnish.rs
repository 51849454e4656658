//! Furniture placement: rejection sampling of catalogue items per room, kept only when
//! they leave every doorway zone clear, keep gaps either closed or comfortably open,
//! and leave all doorways mutually reachable on the [`ReachGrid`].

use rand::Rng;

use super::builder::{Builder, jitter, pick, shade};
use super::furniture::{Item, Texture};
use super::reach::{KEEP_CLEAR, ReachGrid};
use super::rooms::{Rect, RoomPlan, side_normal, side_segment};
use super::styles::Style;
use crate::collision::footprint_distance;
use crate::math::Vec2;
use crate::scene::*;

impl Builder {
    /// Footprints that furniture must keep out of: in front of and behind every doorway.
    fn door_zones(&self) -> Vec<SolidShape> {
        let mut zones = Vec::new();
        for room in &self.rooms {
            for side in 0..4 {
                for o in &room.openings[side] {
                    let n = side_normal(side);
                    let along = if n.x.abs() > 0.5 {
                        Vec2::new(0.25, o.width * 0.5 + 0.15)
                    } else {
                        Vec2::new(o.width * 0.5 + 0.15, 0.25)
                    };
                    let across = if n.x.abs() > 0.5 {
                        Vec2::new(1.0, 0.0)
                    } else {
                        Vec2::new(0.0, 1.0)
                    };
                    let half = along + across * 0.75;
                    zones.push(SolidShape::Rect {
                        center: o.center,
                        half,
                        yaw: 0.0,
                    });
                }
            }
        }
        zones
    }

    /// Points just inside every doorway, which must stay mutually reachable.
    fn anchors(&self) -> Vec<Vec2> {
        let mut points = Vec::new();
        for room in &self.rooms {
            for side in 0..4 {
                for o in &room.openings[side] {
                    points.push(o.center + side_normal(side) * (0.5 + self.wall_thickness));
                }
            }
        }
        points
    }

    /// Places furniture; the walls must already be built.
    pub(super) fn furnish(&mut self, style: &Style, rng: &mut impl Rng) {
        let wall_shapes: Vec<SolidShape> = self
            .walls_as_solids()
            .into_iter()
            .map(|s| s.shape)
            .collect();
        let mut grid = ReachGrid::new(self.bounds, 0.1, &wall_shapes);
        let anchors = self.anchors();
        let zones = self.door_zones();
        let mut placed: Vec<SolidShape> = Vec::new();
        for room_index in 0..self.rooms.len() {
            let room = self.rooms[room_index].clone();
            let catalogue = style.catalogue(&room.name);
            let (least, most) = if room.corridor {
                style.corridor_budget
            } else {
                style.room_budget
            };
            let budget = rng.random_range(least..=most);
            let mut count = 0;
            for _attempt in 0..budget * 12 {
                if count >= budget {
                    break;
                }
                let item = catalogue[rng.random_range(0..catalogue.len())];
                let Some(shape) = self.place(&room, item, rng) else {
                    continue;
                };
                if zones.iter().any(|z| footprint_distance(z, &shape) <= 0.0)
                    || placed
                        .iter()
                        .any(|p| !acceptable_gap(footprint_distance(p, &shape), 0.12))
                    || wall_shapes
                        .iter()
                        .any(|w| !acceptable_gap(footprint_distance(w, &shape), 0.0))
                {
                    continue;
                }
                let saved = grid.clone();
                grid.block(&shape);
                if !grid.connected(&anchors) {
                    grid = saved;
                    continue;
                }
                let material = self.furniture_material(item, rng);
                let footprint = match shape {
                    SolidShape::Rect { center, half, yaw } => Footprint::Box {
                        center,
                        half_extents: half,
                        yaw,
                    },
                    SolidShape::Disc { center, radius } => Footprint::Cylinder { center, radius },
                };
                let height = rng.random_range(item.height.0..=item.height.1);
                self.obstacles.push(Obstacle {
                    kind: item.kind.to_string(),
                    footprint,
                    height,
                    material,
                });
                placed.push(shape);
                count += 1;
            }
        }
    }

    /// A candidate footprint for `item` in `room`.
    fn place(&self, room: &RoomPlan, item: Item, rng: &mut impl Rng) -> Option<SolidShape> {
        let inner = Rect::new(
            room.rect.min + Vec2::splat(self.wall_thickness * 0.5 + 0.02),
            room.rect.max - Vec2::splat(self.wall_thickness * 0.5 + 0.02),
        );
        let size = inner.size();
        let sx = rng.random_range(item.size.0..=item.size.1);
        let sy = rng.random_range(item.depth.0..=item.depth.1);
        if item.round {
            let r = sx * 0.5;
            if size.x < 2.0 * r || size.y < 2.0 * r {
                return None;
            }
            let c = Vec2::new(
                rng.random_range(inner.min.x + r..=inner.max.x - r),
                rng.random_range(inner.min.y + r..=inner.max.y - r),
            );
            return Some(SolidShape::Disc {
                center: c,
                radius: r,
            });
        }
        if item.against_wall {
            let side = rng.random_range(0..4);
            let (a, b) = side_segment(&inner, side);
            let n = side_normal(side);
            let length = a.distance(b);
            if length < sx + 0.1 {
                return None;
            }
            let dir = (b - a) / length;
            let t = rng.random_range(sx * 0.5..=length - sx * 0.5);
            let center = a + dir * t + n * (sy * 0.5);
            let yaw = dir.y.atan2(dir.x);
            let shape = SolidShape::Rect {
                center,
                half: Vec2::new(sx * 0.5, sy * 0.5),
                yaw,
            };
            return inside(&inner, &shape).then_some(shape);
        }
        let yaw = if rng.random::<f32>() < 0.7 {
            pick(rng, &[0.0, std::f32::consts::FRAC_PI_2])
        } else {
            rng.random_range(0.0..std::f32::consts::PI)
        };
        let reach = 0.5 * (sx * sx + sy * sy).sqrt();
        if size.x < 2.0 * reach || size.y < 2.0 * reach {
            return None;
        }
        let c = Vec2::new(
            rng.random_range(inner.min.x + reach..=inner.max.x - reach),
            rng.random_range(inner.min.y + reach..=inner.max.y - reach),
        );
        Some(SolidShape::Rect {
            center: c,
            half: Vec2::new(sx * 0.5, sy * 0.5),
            yaw,
        })
    }

    fn furniture_material(&mut self, item: Item, rng: &mut impl Rng) -> usize {
        let base = jitter(rng, item.color, 25);
        let accent = shade(base, 0.7);
        let pattern = match item.texture {
            Texture::Plain => Pattern::Plain,
            Texture::Wood => Pattern::Planks { width: 0.12 },
            Texture::Shelves => Pattern::Stripes {
                period: 0.4,
                vertical: false,
            },
            Texture::Fabric => Pattern::Speckle { size: 0.05 },
            Texture::Leaves => Pattern::Speckle { size: 0.08 },
        };
        self.material(item.kind, base, accent, pattern)
    }
}

/// Gaps between furniture (or furniture and walls) are either too narrow for the robot
/// to enter at all, or comfortably wide: no squeezes that the navmesh counts as open but
/// that no plan with a safety margin can pass.
fn acceptable_gap(gap: f32, min_gap: f32) -> bool {
    const CLOSED_BELOW: f32 = 0.3;
    const OPEN_FROM: f32 = 2.0 * KEEP_CLEAR;
    gap >= min_gap && !(CLOSED_BELOW..OPEN_FROM).contains(&gap)
}

fn inside(r: &Rect, shape: &SolidShape) -> bool {
    let (min, max) = shape.aabb();
    min.x >= r.min.x - 1e-3
        && min.y >= r.min.y - 1e-3
        && max.x <= r.max.x + 1e-3
        && max.y <= r.max.y + 1e-3
}
