//! Procedural patterns: integer hashing, colour mixing and the block pictures of
//! paintings. Evaluated only when baking textures, never per pixel.

/// dividing lines the seed places.
#[derive(Clone, Copy, Debug)]
pub(super) struct Picture {
    split_x: [f32; 2],
    split_y: [f32; 2],
    blocks: [[f32; 3]; 9],
}

pub(super) fn ifloor(x: f32) -> i32 {
    let i = x as i32;
    i - (x < i as f32) as i32
}

pub(super) fn hash2(x: i32, y: i32, seed: u32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ seed.wrapping_mul(0xcb1a_b31f).wrapping_add(0x9e37_79b9);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297a_2d39);
    h ^= h >> 15;
    h
}

/// A hash as a number in [0, 1).
pub(super) fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

pub(super) fn mix(a: [f32; 3], b: [f32; 3], w: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * w,
        a[1] + (b[1] - a[1]) * w,
        a[2] + (b[2] - a[2]) * w,
    ]
}

fn hsv(h: f32, s: f32, v: f32) -> [f32; 3] {
    let h6 = (h.fract() * 6.0).min(5.999);
    let k = h6 as i32;
    let f = h6 - k as f32;
    let (p, q, t) = (v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f)));
    let (r, g, b) = match k {
        0 => (v, t, p),
        1 => (q, v, p),
        2 => (p, v, t),
        3 => (p, q, v),
        4 => (t, p, v),
        _ => (v, p, q),
    };
    [r * 255.0, g * 255.0, b * 255.0]
}

pub(super) fn picture(seed: u32, color: [f32; 3], accent: [f32; 3]) -> Picture {
    let r = |k: i32| unit(hash2(k, 0x51, seed));
    let split_x = [0.2 + 0.25 * r(1), 0.55 + 0.25 * r(2)];
    let split_y = [0.2 + 0.25 * r(3), 0.55 + 0.25 * r(4)];
    let base_hue = r(5);
    let mut blocks = [[0.0; 3]; 9];
    for (k, b) in blocks.iter_mut().enumerate() {
        let k = k as i32;
        let hue = base_hue + 0.35 * r(10 + k) + if r(30 + k) < 0.3 { 0.5 } else { 0.0 };
        let c = hsv(hue, 0.35 + 0.55 * r(50 + k), 0.3 + 0.65 * r(70 + k));
        *b = match hash2(k, 0x77, seed) % 5 {
            0 => mix(c, color, 0.7),
            1 => mix(c, accent, 0.5),
            _ => c,
        };
    }
    Picture {
        split_x,
        split_y,
        blocks,
    }
}

/// A painting of extent `w` x `h` metres at (`u`, `v`): a frame in the accent colour
/// around the picture's blocks.
pub(super) fn painting(
    pic: &Picture,
    accent: [f32; 3],
    u: f32,
    v: f32,
    w: f32,
    h: f32,
) -> [f32; 3] {
    let b = (0.06 * w.min(h)).clamp(0.02, 0.08).min(0.25 * w.min(h));
    if u < b || v < b || u > w - b || v > h - b {
        return accent;
    }
    let x = (u - b) / (w - 2.0 * b);
    let y = (v - b) / (h - 2.0 * b);
    let bx = (x >= pic.split_x[0]) as usize + (x >= pic.split_x[1]) as usize;
    let by = (y >= pic.split_y[0]) as usize + (y >= pic.split_y[1]) as usize;
    pic.blocks[by * 3 + bx]
}

// ----------------------------------------------------------------------------------------
// Shading
// ----------------------------------------------------------------------------------------
