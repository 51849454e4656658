//! The map's fixed colours and the tone helpers that derive the others.

pub(super) const BACKGROUND: [u8; 3] = [28, 28, 32];
pub(super) const WALL: [u8; 3] = [40, 40, 46];
pub(super) const DOOR: [u8; 3] = [222, 190, 128];
pub(super) const FALLBACK: [u8; 3] = [128, 128, 128];

pub(super) fn lighten(c: [u8; 3], amount: f32) -> [u8; 3] {
    c.map(|v| (v as f32 + (255.0 - v as f32) * amount).round() as u8)
}

pub(super) fn darken(c: [u8; 3], factor: f32) -> [u8; 3] {
    c.map(|v| (v as f32 * factor).round() as u8)
}

/// Black or white, whichever stands out on `c`.
pub(super) fn contrast(c: [u8; 3]) -> [u8; 3] {
    let luma = 0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32;
    if luma > 140.0 {
        [0, 0, 0]
    } else {
        [255, 255, 255]
    }
}
