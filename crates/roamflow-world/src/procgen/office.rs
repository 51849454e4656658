//! The office layout: a main corridor, often a cross corridor, and blocks beside the
//! main corridor cut into offices and meeting rooms (a deep one split again, its outer
//! room reached through the inner one), redrawn until it has 8–15 of them.

use rand::Rng;

use super::builder::Builder;
use super::rooms::{OpeningKind, Rect, RoomPlan};
use super::styles::Style;
use crate::math::Vec2;

pub(super) fn office_layout(style: &Style, rng: &mut impl Rng) -> Builder {
    loop {
        let b = try_office_layout(style, rng);
        let offices = b.rooms.iter().filter(|r| !r.corridor).count();
        if (8..=15).contains(&offices) {
            return b;
        }
    }
}

fn try_office_layout(style: &Style, rng: &mut impl Rng) -> Builder {
    let width = rng.random_range(style.width.0..=style.width.1);
    let height = rng.random_range(style.height.0..=style.height.1);
    let bounds = Rect::new(Vec2::ZERO, Vec2::new(width, height));
    let mut b = Builder::new(
        bounds,
        style.wall_thickness,
        rng.random_range(style.wall_height.0..=style.wall_height.1),
    );
    style.apply_palette(&mut b, rng);

    let corridor_width = rng.random_range(1.8..=2.4f32);
    let cx0 = width * rng.random_range(0.4..0.6f32) - corridor_width * 0.5;
    let cx1 = cx0 + corridor_width;
    let cross = rng.random::<f32>() < 0.7;
    let cy0 = height * rng.random_range(0.35..0.65f32);
    let cy1 = cy0 + corridor_width;

    // Corridors first.
    let (floor, wall) = style.room_materials(&mut b, "corridor", rng);
    b.rooms.push(RoomPlan {
        name: "corridor".into(),
        rect: Rect::new(Vec2::new(cx0, 0.0), Vec2::new(cx1, height)),
        floor,
        wall,
        openings: Default::default(),
        corridor: true,
    });
    let main = 0;
    let mut bands: Vec<(f32, f32)> = vec![(0.0, height)];
    if cross {
        bands = vec![(0.0, cy0), (cy1, height)];
        for (x0, x1) in [(0.0, cx0), (cx1, width)] {
            let index = b.rooms.len();
            b.rooms.push(RoomPlan {
                name: "corridor".into(),
                rect: Rect::new(Vec2::new(x0, cy0), Vec2::new(x1, cy1)),
                floor,
                wall,
                openings: Default::default(),
                corridor: true,
            });
            let x = if x0 == 0.0 { cx0 } else { cx1 };
            b.connect(
                main,
                index,
                Vec2::new(x, (cy0 + cy1) * 0.5),
                corridor_width,
                OpeningKind::Open,
            );
        }
    }

    // Offices: each block beside the main corridor is cut into strips along y; a wide
    // strip is cut again across, the outer part reached through the inner one.
    let mut office_count = 0;
    for &(y0, y1) in &bands {
        for (x0, x1, corridor_side) in [(0.0, cx0, 1usize), (cx1, width, 3usize)] {
            let mut y = y0;
            while y1 - y > 2.5 {
                let mut h = rng.random_range(3.0..=6.0f32);
                if y1 - (y + h) < 3.0 {
                    h = y1 - y;
                }
                let strip = Rect::new(Vec2::new(x0, y), Vec2::new(x1, y + h));
                y += h;
                let deep = strip.size().x > 8.0 && rng.random::<f32>() < 0.6;
                let split_x = if corridor_side == 1 {
                    x1 - strip.size().x * rng.random_range(0.45..0.6f32)
                } else {
                    x0 + strip.size().x * rng.random_range(0.45..0.6f32)
                };
                let parts: Vec<Rect> = if deep {
                    if corridor_side == 1 {
                        vec![
                            Rect::new(Vec2::new(split_x, strip.min.y), strip.max),
                            Rect::new(strip.min, Vec2::new(split_x, strip.max.y)),
                        ]
                    } else {
                        vec![
                            Rect::new(strip.min, Vec2::new(split_x, strip.max.y)),
                            Rect::new(Vec2::new(split_x, strip.min.y), strip.max),
                        ]
                    }
                } else {
                    vec![strip]
                };
                let mut previous = main;
                for (k, part) in parts.into_iter().enumerate() {
                    office_count += 1;
                    let name = if part.area() > 30.0 && rng.random::<f32>() < 0.4 {
                        format!("meeting room {office_count}")
                    } else {
                        format!("office {office_count}")
                    };
                    let (floor, wall) = style.room_materials(&mut b, &name, rng);
                    let index = b.rooms.len();
                    b.rooms.push(RoomPlan {
                        name,
                        rect: part,
                        floor,
                        wall,
                        openings: Default::default(),
                        corridor: false,
                    });
                    let width = rng.random_range(0.85..=1.0);
                    if k == 0 {
                        b.door_between(main, index, width, rng);
                    } else {
                        b.door_between(previous, index, width, rng);
                    }
                    previous = index;
                }
            }
        }
    }
    // Some neighbouring offices share a door.
    let n = b.rooms.len();
    for a in 0..n {
        for c in a + 1..n {
            if !b.rooms[a].corridor && !b.rooms[c].corridor && rng.random::<f32>() < 0.15 {
                let width = rng.random_range(0.8..=0.9);
                b.door_between(a, c, width, rng);
            }
        }
    }
    b
}
