//! Shading: a fixed directional light on face normals, distance darkening and the
//! fixed-point pixel write.

use crate::math::Vec2;

/// Distance darkening: shade `1 / (1 + FOG * z)`.
const FOG: f32 = 0.05;

#[inline(always)]
pub(super) fn fog(z: f32) -> f32 {
    1.0 / (1.0 + FOG * z)
}

/// Directional light on a vertical face with outward normal `n`.
#[inline(always)]
pub(super) fn face_shade(n: Vec2) -> f32 {
    const L: Vec2 = Vec2::new(0.6, 0.8);
    0.8 + 0.2 * n.dot(L)
}

pub(super) const TOP_SHADE: f32 = 1.0;
pub(super) const FLOOR_SHADE: f32 = 0.9;
pub(super) const CEILING_SHADE: f32 = 0.8;

/// A shade in [0, 1] as a fixed-point factor in [0, 256].
#[inline(always)]
pub(super) fn fixed(shade: f32) -> u32 {
    (shade * 256.0).clamp(0.0, 256.0) as u32
}

#[inline(always)]
pub(super) fn put(rgb: &mut [u8], k: usize, t: [u8; 4], s: u32) {
    let px = &mut rgb[k..k + 3];
    px[0] = ((t[0] as u32 * s) >> 8) as u8;
    px[1] = ((t[1] as u32 * s) >> 8) as u8;
    px[2] = ((t[2] as u32 * s) >> 8) as u8;
}
