//! The family styles: one data table per family ([`APARTMENT`], [`OFFICE`]) holding
//! everything the two families differ in but their layout algorithms (outline sizes,
//! walls, palette, the wall and floor materials per kind of room, the furniture
//! catalogue per kind of room and the furniture budgets), and the one code path that
//! applies a style.
//!
//! Every choice draws from the random stream exactly as the per-family functions this
//! replaces did: a pick from a list is one draw, a fixed choice none.

use rand::Rng;

use super::builder::{Builder, jitter, pick, shade};
use super::furniture::*;
use super::split::SceneFamily;
use crate::scene::Pattern;

/// A material with no random part.
pub(super) struct FixedMaterial {
    name: &'static str,
    color: [u8; 3],
    accent: [u8; 3],
    pattern: Pattern,
}

impl FixedMaterial {
    fn add_to(&self, b: &mut Builder) -> usize {
        b.material(self.name, self.color, self.accent, self.pattern)
    }
}

/// A pattern that is fixed or drawn from a list (one draw).
pub(super) enum PatternChoice {
    Fixed(Pattern),
    Pick(&'static [Pattern]),
}

impl PatternChoice {
    fn draw(&self, rng: &mut impl Rng) -> Pattern {
        match self {
            PatternChoice::Fixed(pattern) => *pattern,
            PatternChoice::Pick(patterns) => pick(rng, patterns),
        }
    }
}

/// Whether a room name starts with one of `prefixes`; no prefixes match every room.
fn matches(prefixes: &[&str], name: &str) -> bool {
    prefixes.is_empty() || prefixes.iter().any(|p| name.starts_with(p))
}

/// The wall pattern of the rooms whose name starts with one of `rooms`.
pub(super) struct WallRule {
    rooms: &'static [&'static str],
    pattern: PatternChoice,
}

/// The floor colours and pattern of the rooms whose name starts with one of `rooms`.
pub(super) struct FloorRule {
    rooms: &'static [&'static str],
    colors: &'static [[u8; 3]],
    pattern: PatternChoice,
}

/// The furniture of the rooms whose name starts with one of `rooms`.
pub(super) struct FurnitureRule {
    rooms: &'static [&'static str],
    items: &'static [Item],
}

/// Everything a family's generator takes from its table. Rules are tried in order and
/// the last one of each list matches every room.
pub(super) struct Style {
    /// Outline width and height ranges in metres.
    pub(super) width: (f32, f32),
    pub(super) height: (f32, f32),
    pub(super) wall_thickness: f32,
    /// Wall (and ceiling) height range in metres.
    pub(super) wall_height: (f32, f32),
    /// Door frames: colours to pick from, accent shade, pattern.
    frame_colors: &'static [[u8; 3]],
    frame_shade: f32,
    frame_pattern: Pattern,
    ceiling: FixedMaterial,
    default_floor: FixedMaterial,
    /// Room walls: base colours to pick from, jitter, accent shade, patterns per room.
    wall_colors: &'static [[u8; 3]],
    wall_jitter: i32,
    wall_shade: f32,
    walls: &'static [WallRule],
    /// Room floors: rules per room, jitter, accent shade.
    floors: &'static [FloorRule],
    floor_jitter: i32,
    floor_shade: f32,
    furniture: &'static [FurnitureRule],
    /// Furniture pieces per room, inclusive ranges, for rooms and corridors.
    pub(super) room_budget: (i32, i32),
    pub(super) corridor_budget: (i32, i32),
}

/// Small flats: warm palettes, wood, tile and carpet floors.
static APARTMENT: Style = Style {
    width: (6.0, 12.0),
    height: (8.0, 15.0),
    wall_thickness: 0.12,
    wall_height: (2.5, 2.8),
    frame_colors: &[[120, 80, 45], [235, 230, 220], [90, 60, 40]],
    frame_shade: 0.8,
    frame_pattern: Pattern::Planks { width: 0.05 },
    ceiling: FixedMaterial {
        name: "ceiling",
        color: [235, 232, 225],
        accent: [225, 222, 215],
        pattern: Pattern::Speckle { size: 0.1 },
    },
    default_floor: FixedMaterial {
        name: "hall floor",
        color: [160, 120, 80],
        accent: [130, 95, 60],
        pattern: Pattern::Planks { width: 0.15 },
    },
    wall_colors: &[
        [236, 226, 204],
        [214, 196, 170],
        [190, 205, 180],
        [225, 200, 190],
        [200, 210, 225],
        [240, 235, 225],
        [210, 180, 150],
        [180, 190, 200],
    ],
    wall_jitter: 12,
    wall_shade: 0.85,
    walls: &[WallRule {
        rooms: &[],
        pattern: PatternChoice::Pick(&[
            Pattern::Plain,
            Pattern::Speckle { size: 0.06 },
            Pattern::Stripes {
                period: 0.3,
                vertical: true,
            },
            Pattern::Stripes {
                period: 0.12,
                vertical: true,
            },
        ]),
    }],
    floors: &[
        FloorRule {
            rooms: &["kitchen", "bathroom"],
            colors: &[[220, 220, 215], [180, 190, 200], [200, 180, 160]],
            pattern: PatternChoice::Pick(&[
                Pattern::Checker { size: 0.3 },
                Pattern::Checker { size: 0.4 },
                Pattern::Checker { size: 0.6 },
            ]),
        },
        FloorRule {
            rooms: &["bedroom"],
            colors: &[[150, 130, 160], [120, 140, 120], [170, 150, 130]],
            pattern: PatternChoice::Fixed(Pattern::Speckle { size: 0.04 }),
        },
        FloorRule {
            rooms: &[],
            colors: &[[165, 120, 80], [190, 150, 105], [120, 85, 55]],
            pattern: PatternChoice::Pick(&[
                Pattern::Planks { width: 0.12 },
                Pattern::Planks { width: 0.18 },
                Pattern::Planks { width: 0.22 },
            ]),
        },
    ],
    floor_jitter: 10,
    floor_shade: 0.8,
    furniture: &[
        FurnitureRule {
            rooms: &["living"],
            items: &[SOFA, COFFEE_TABLE, BOOKSHELF, PLANT, TABLE, CHAIR],
        },
        FurnitureRule {
            rooms: &["bedroom"],
            items: &[BED, WARDROBE, PLANT, CHAIR, BOOKSHELF],
        },
        FurnitureRule {
            rooms: &["kitchen"],
            items: &[COUNTER, FRIDGE, TABLE, CHAIR, CHAIR],
        },
        FurnitureRule {
            rooms: &["bathroom"],
            items: &[BATHTUB, PLANT],
        },
        FurnitureRule {
            rooms: &[],
            items: &[TABLE, CHAIR, BOOKSHELF, PLANT],
        },
    ],
    room_budget: (2, 5),
    corridor_budget: (2, 5),
};

/// Office floors: a cool palette, checker floors, more clutter.
static OFFICE: Style = Style {
    width: (20.0, 28.0),
    height: (30.0, 40.0),
    wall_thickness: 0.15,
    wall_height: (2.7, 3.2),
    frame_colors: &[[70, 75, 85], [160, 165, 170], [40, 40, 45]],
    frame_shade: 0.7,
    frame_pattern: Pattern::Plain,
    ceiling: FixedMaterial {
        name: "ceiling tiles",
        color: [225, 228, 230],
        accent: [190, 195, 200],
        pattern: Pattern::Checker { size: 0.6 },
    },
    default_floor: FixedMaterial {
        name: "lobby floor",
        color: [150, 150, 155],
        accent: [120, 120, 125],
        pattern: Pattern::Checker { size: 0.5 },
    },
    wall_colors: &[
        [200, 205, 210],
        [170, 185, 200],
        [215, 215, 205],
        [150, 160, 170],
        [190, 200, 190],
        [220, 220, 225],
        [160, 175, 190],
    ],
    wall_jitter: 10,
    wall_shade: 0.75,
    walls: &[
        WallRule {
            rooms: &["meeting"],
            pattern: PatternChoice::Fixed(Pattern::Bricks {
                width: 0.25,
                height: 0.08,
            }),
        },
        WallRule {
            rooms: &[],
            pattern: PatternChoice::Pick(&[
                Pattern::Plain,
                Pattern::Stripes {
                    period: 1.2,
                    vertical: true,
                },
                Pattern::Stripes {
                    period: 0.6,
                    vertical: true,
                },
                Pattern::Bricks {
                    width: 0.4,
                    height: 0.2,
                },
            ]),
        },
    ],
    floors: &[
        FloorRule {
            rooms: &["corridor"],
            colors: &[[140, 140, 135], [110, 115, 120], [160, 155, 140]],
            pattern: PatternChoice::Fixed(Pattern::Checker { size: 0.5 }),
        },
        FloorRule {
            rooms: &[],
            colors: &[[70, 80, 110], [90, 90, 95], [100, 70, 70], [60, 90, 80]],
            pattern: PatternChoice::Pick(&[
                Pattern::Checker { size: 0.5 },
                Pattern::Checker { size: 0.6 },
            ]),
        },
    ],
    floor_jitter: 8,
    floor_shade: 0.85,
    furniture: &[
        FurnitureRule {
            rooms: &["corridor"],
            items: &[PLANT, BIN, BENCH, COPIER],
        },
        FurnitureRule {
            rooms: &["meeting"],
            items: &[MEETING_TABLE, OFFICE_CHAIR, OFFICE_CHAIR, PLANT, CABINET],
        },
        FurnitureRule {
            rooms: &[],
            items: &[DESK, DESK, OFFICE_CHAIR, CABINET, FILE_SHELF, PLANT, BIN],
        },
    ],
    room_budget: (4, 9),
    corridor_budget: (2, 6),
};

impl Style {
    /// The style of `family`.
    pub(super) fn of(family: SceneFamily) -> &'static Style {
        match family {
            SceneFamily::Apartment => &APARTMENT,
            SceneFamily::Office => &OFFICE,
        }
    }

    /// Adds the door frame, ceiling and default floor materials to `b`'s palette.
    pub(super) fn apply_palette(&self, b: &mut Builder, rng: &mut impl Rng) {
        let frame_color = pick(rng, self.frame_colors);
        b.palette.frame = b.material(
            "door frame",
            frame_color,
            shade(frame_color, self.frame_shade),
            self.frame_pattern,
        );
        b.palette.ceiling = self.ceiling.add_to(b);
        b.palette.default_floor = self.default_floor.add_to(b);
    }

    /// Adds the floor and wall materials of the room `name` to `b`: `(floor, wall)`.
    pub(super) fn room_materials(
        &self,
        b: &mut Builder,
        name: &str,
        rng: &mut impl Rng,
    ) -> (usize, usize) {
        let base = pick(rng, self.wall_colors);
        let wall_color = jitter(rng, base, self.wall_jitter);
        let wall_pattern = rule(self.walls, |r| r.rooms, name).pattern.draw(rng);
        let wall = b.material(
            &format!("{name} wall"),
            wall_color,
            shade(wall_color, self.wall_shade),
            wall_pattern,
        );
        let floor_rule = rule(self.floors, |r| r.rooms, name);
        let floor_color = pick(rng, floor_rule.colors);
        let floor_pattern = floor_rule.pattern.draw(rng);
        let floor_color = jitter(rng, floor_color, self.floor_jitter);
        let floor = b.material(
            &format!("{name} floor"),
            floor_color,
            shade(floor_color, self.floor_shade),
            floor_pattern,
        );
        (floor, wall)
    }

    /// The furniture the room `name` may get.
    pub(super) fn catalogue(&self, name: &str) -> &'static [Item] {
        rule(self.furniture, |r| r.rooms, name).items
    }
}

/// The first rule of `rules` that matches the room `name` (the last matches any room).
fn rule<'a, R>(rules: &'a [R], rooms: impl Fn(&R) -> &[&str], name: &str) -> &'a R {
    rules
        .iter()
        .find(|r| matches(rooms(r), name))
        .expect("a style's last rule matches every room")
}
