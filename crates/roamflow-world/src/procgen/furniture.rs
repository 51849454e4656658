//! The furniture catalogue: every item's size, height, placement rule, colour and
//! texture. Which rooms get which items is in the family styles.

#[derive(Clone, Copy, Debug)]
pub(super) enum Texture {
    Plain,
    Wood,
    Shelves,
    Fabric,
    Leaves,
}

#[derive(Clone, Copy, Debug)]
pub(super) struct Item {
    pub(super) kind: &'static str,
    /// Width range (diameter for round items).
    pub(super) size: (f32, f32),
    /// Depth range.
    pub(super) depth: (f32, f32),
    pub(super) height: (f32, f32),
    pub(super) against_wall: bool,
    pub(super) round: bool,
    pub(super) color: [u8; 3],
    pub(super) texture: Texture,
}

// Positional on purpose: the catalogue below reads as a table.
#[allow(clippy::too_many_arguments)]
const fn item(
    kind: &'static str,
    size: (f32, f32),
    depth: (f32, f32),
    height: (f32, f32),
    against_wall: bool,
    round: bool,
    color: [u8; 3],
    texture: Texture,
) -> Item {
    Item {
        kind,
        size,
        depth,
        height,
        against_wall,
        round,
        color,
        texture,
    }
}

pub(super) const SOFA: Item = item(
    "sofa",
    (1.6, 2.2),
    (0.8, 0.95),
    (0.75, 0.9),
    true,
    false,
    [120, 70, 60],
    Texture::Fabric,
);
pub(super) const BED: Item = item(
    "bed",
    (1.4, 1.8),
    (1.9, 2.1),
    (0.5, 0.6),
    true,
    false,
    [210, 200, 180],
    Texture::Fabric,
);
pub(super) const WARDROBE: Item = item(
    "wardrobe",
    (0.9, 1.6),
    (0.55, 0.65),
    (1.9, 2.1),
    true,
    false,
    [150, 110, 70],
    Texture::Wood,
);
pub(super) const BOOKSHELF: Item = item(
    "shelf",
    (0.8, 1.4),
    (0.3, 0.4),
    (1.7, 2.0),
    true,
    false,
    [120, 85, 50],
    Texture::Shelves,
);
pub(super) const TABLE: Item = item(
    "table",
    (1.0, 1.6),
    (0.7, 0.9),
    (0.72, 0.78),
    false,
    false,
    [170, 120, 70],
    Texture::Wood,
);
pub(super) const COFFEE_TABLE: Item = item(
    "coffee table",
    (0.8, 1.1),
    (0.5, 0.6),
    (0.4, 0.45),
    false,
    false,
    [100, 70, 45],
    Texture::Wood,
);
pub(super) const COUNTER: Item = item(
    "counter",
    (1.2, 2.4),
    (0.6, 0.65),
    (0.88, 0.92),
    true,
    false,
    [225, 225, 220],
    Texture::Plain,
);
pub(super) const FRIDGE: Item = item(
    "fridge",
    (0.6, 0.7),
    (0.6, 0.7),
    (1.7, 1.9),
    true,
    false,
    [235, 235, 240],
    Texture::Plain,
);
pub(super) const BATHTUB: Item = item(
    "bathtub",
    (1.5, 1.7),
    (0.7, 0.8),
    (0.55, 0.6),
    true,
    false,
    [245, 245, 245],
    Texture::Plain,
);
pub(super) const CHAIR: Item = item(
    "chair",
    (0.45, 0.55),
    (0.45, 0.55),
    (0.85, 0.95),
    false,
    true,
    [90, 60, 40],
    Texture::Wood,
);
pub(super) const PLANT: Item = item(
    "plant",
    (0.35, 0.55),
    (0.35, 0.55),
    (0.9, 1.6),
    false,
    true,
    [50, 120, 50],
    Texture::Leaves,
);
pub(super) const DESK: Item = item(
    "desk",
    (1.2, 1.6),
    (0.7, 0.8),
    (0.72, 0.76),
    true,
    false,
    [190, 190, 185],
    Texture::Plain,
);
pub(super) const OFFICE_CHAIR: Item = item(
    "office chair",
    (0.55, 0.65),
    (0.55, 0.65),
    (0.95, 1.1),
    false,
    true,
    [40, 45, 60],
    Texture::Fabric,
);
pub(super) const CABINET: Item = item(
    "cabinet",
    (0.8, 1.2),
    (0.45, 0.5),
    (1.1, 1.3),
    true,
    false,
    [120, 125, 135],
    Texture::Plain,
);
pub(super) const FILE_SHELF: Item = item(
    "shelf",
    (0.9, 1.8),
    (0.35, 0.45),
    (1.9, 2.1),
    true,
    false,
    [140, 140, 150],
    Texture::Shelves,
);
pub(super) const MEETING_TABLE: Item = item(
    "meeting table",
    (1.8, 2.8),
    (0.9, 1.2),
    (0.72, 0.76),
    false,
    false,
    [110, 90, 75],
    Texture::Wood,
);
pub(super) const BIN: Item = item(
    "bin",
    (0.3, 0.4),
    (0.3, 0.4),
    (0.5, 0.7),
    false,
    true,
    [70, 70, 75],
    Texture::Plain,
);
pub(super) const BENCH: Item = item(
    "bench",
    (1.2, 1.8),
    (0.4, 0.5),
    (0.45, 0.5),
    true,
    false,
    [80, 80, 90],
    Texture::Plain,
);
pub(super) const COPIER: Item = item(
    "copier",
    (0.6, 0.8),
    (0.6, 0.7),
    (1.0, 1.2),
    true,
    false,
    [210, 210, 215],
    Texture::Plain,
);
