//! Texture baking: every material's [`Pattern`] baked once into a small tileable,
//! supersampled texture ([`Texture`]), pattern weights shared between materials
//! ([`Weights`]), and poster textures over a poster's own extent.

use super::pattern::{hash2, ifloor, mix, painting, picture, unit};
use crate::scene::{Material, Pattern};

/// Mortar or seam line width in metres for bricks and planks.
const LINE: f32 = 0.012;

/// Plank length in metres (the end joints of floor boards).
const PLANK_LENGTH: f32 = 1.4;

/// period of it, sampled with wrap-around (surfaces) or clamping (posters). Texels are
/// stored column by column (`x * h + y`), so that walking up a wall, which is what a
/// column of the image does, reads consecutive texels.
#[derive(Clone, Debug)]
pub(super) struct Texture {
    texels: Vec<[u8; 4]>,
    /// Texels per metre along u and v.
    su: f32,
    sv: f32,
    w_mask: u32,
    h_mask: u32,
    h_shift: u32,
}

impl Texture {
    /// Bakes `f(u, v)` over `[0, pu) x [0, pv)` metres into `w x h` texels (powers of
    /// two), averaging `samples x samples` points per texel.
    fn bake(
        w: u32,
        h: u32,
        (pu, pv): (f32, f32),
        samples: u32,
        f: impl Fn(f32, f32) -> [f32; 3],
    ) -> Self {
        debug_assert!(w.is_power_of_two() && h.is_power_of_two());
        let (tu, tv) = (pu / w as f32, pv / h as f32);
        let n = samples.max(1);
        let mut texels = Vec::with_capacity((w * h) as usize);
        for x in 0..w {
            for y in 0..h {
                let mut sum = [0.0f32; 3];
                for sy in 0..n {
                    for sx in 0..n {
                        let u = (x as f32 + (sx as f32 + 0.5) / n as f32) * tu;
                        let v = (y as f32 + (sy as f32 + 0.5) / n as f32) * tv;
                        let c = f(u, v);
                        for k in 0..3 {
                            sum[k] += c[k];
                        }
                    }
                }
                let inv = 1.0 / (n * n) as f32;
                let c = sum.map(|s| (s * inv).round().clamp(0.0, 255.0) as u8);
                texels.push([c[0], c[1], c[2], 0]);
            }
        }
        Self::from_texels(w, h, (pu, pv), texels)
    }

    /// A texture of `w x h` texels (powers of two, column-major) over `pu x pv` metres.
    fn from_texels(w: u32, h: u32, (pu, pv): (f32, f32), texels: Vec<[u8; 4]>) -> Self {
        debug_assert_eq!(texels.len(), (w * h) as usize);
        Self {
            texels,
            su: w as f32 / pu,
            sv: h as f32 / pv,
            w_mask: w - 1,
            h_mask: h - 1,
            h_shift: h.trailing_zeros(),
        }
    }

    /// The start of the texel column of surface coordinate `u`, wrapped.
    #[inline(always)]
    pub(super) fn x_wrap(&self, u: f32) -> u32 {
        (wrap_floor(u * self.su) & self.w_mask) << self.h_shift
    }

    /// The texel at column start `x` (from [`Self::x_wrap`]) and height `v`, wrapped.
    #[inline(always)]
    pub(super) fn at_wrap(&self, x: u32, v: f32) -> [u8; 4] {
        let y = wrap_floor(v * self.sv) & self.h_mask;
        self.texels[(x | y) as usize]
    }

    /// The texel at (`u`, `v`), wrapped.
    #[inline(always)]
    pub(super) fn wrap(&self, u: f32, v: f32) -> [u8; 4] {
        self.at_wrap(self.x_wrap(u), v)
    }

    /// The texel at (`u`, `v`), clamped to the texture's extent.
    #[inline(always)]
    pub(super) fn clamped(&self, u: f32, v: f32) -> [u8; 4] {
        // `as u32` saturates negative values to 0.
        let x = ((u * self.su) as u32).min(self.w_mask);
        let y = ((v * self.sv) as u32).min(self.h_mask);
        self.texels[((x << self.h_shift) | y) as usize]
    }
}

/// `floor(t)` modulo 2^32, for `|t| < 2^22` (texel coordinates): the float-to-integer
/// rounding trick, a few instructions instead of a saturating conversion. Larger
/// values give some wrong texel, never a panic (callers mask the result).
#[inline(always)]
fn wrap_floor(t: f32) -> u32 {
    // Adding 1.5 * 2^23 leaves round(t - 0.5) in the low mantissa bits.
    ((t - 0.5) + 12_582_912.0)
        .to_bits()
        .wrapping_sub(0x4B40_0000)
}

/// A power of two near `x`, within `[lo, hi]`.
fn pow2(x: f32, lo: u32, hi: u32) -> u32 {
    let n = if x.is_finite() {
        x.ceil().clamp(1.0, hi as f32) as u32
    } else {
        hi
    };
    n.next_power_of_two().clamp(lo, hi)
}

/// Metres per texel aimed at for fine patterns (mortar lines, seams).
const TEXEL: f32 = 0.012;

/// A pattern's accent weight (0 = `color`, 1 = `accent`) baked over one period of the
/// pattern, column-major like [`Texture`]. Materials that share a pattern (a scene's
/// many wooden chairs) share one bake and differ only in their two colours.
#[derive(Clone, Debug)]
pub(super) struct Weights {
    w: u32,
    h: u32,
    period: (f32, f32),
    data: Vec<f32>,
}

impl Weights {
    /// Bakes `f(u, v)` over one period into `w x h` cells (powers of two), averaging
    /// `samples x samples` points per cell.
    fn bake(w: u32, h: u32, period: (f32, f32), samples: u32, f: impl Fn(f32, f32) -> f32) -> Self {
        debug_assert!(w.is_power_of_two() && h.is_power_of_two());
        let (tu, tv) = (period.0 / w as f32, period.1 / h as f32);
        let n = samples.max(1);
        let inv = 1.0 / (n * n) as f32;
        let mut data = Vec::with_capacity((w * h) as usize);
        for x in 0..w {
            for y in 0..h {
                let mut sum = 0.0;
                for sy in 0..n {
                    for sx in 0..n {
                        let u = (x as f32 + (sx as f32 + 0.5) / n as f32) * tu;
                        let v = (y as f32 + (sy as f32 + 0.5) / n as f32) * tv;
                        sum += f(u, v);
                    }
                }
                data.push(sum * inv);
            }
        }
        Self { w, h, period, data }
    }

    /// The weights of every pattern but [`Pattern::Painting`] (whose blocks are colours
    /// of their own). Every pattern is periodic over the baked extent (brick, plank and
    /// speckle indices wrap), so the texture tiles seamlessly.
    pub(super) fn of(pattern: &Pattern) -> Option<Self> {
        Some(match *pattern {
            Pattern::Plain => Self::bake(1, 1, (1.0, 1.0), 1, |_, _| 0.0),
            Pattern::Stripes { period, vertical } => {
                let stripe = move |s: f32| {
                    if s - (ifloor(s) as f32) < 0.5 {
                        1.0
                    } else {
                        0.0
                    }
                };
                if vertical {
                    Self::bake(32, 1, (period, 1.0), 2, |u, _| stripe(u / period))
                } else {
                    Self::bake(1, 32, (1.0, period), 2, |_, v| stripe(v / period))
                }
            }
            Pattern::Checker { size } => Self::bake(2, 2, (2.0 * size, 2.0 * size), 1, |u, v| {
                ((ifloor(u / size) + ifloor(v / size)) & 1) as f32
            }),
            Pattern::Bricks { width, height } => {
                let period = (4.0 * width, 8.0 * height);
                let w = pow2(period.0 / TEXEL, 16, 64);
                let h = pow2(period.1 / TEXEL, 16, 64);
                Self::bake(w, h, period, 2, |u, v| {
                    let sy = v / height;
                    let row = ifloor(sy);
                    let fy = (sy - row as f32) * height;
                    let sx = u / width + 0.5 * (row & 1) as f32;
                    let col = ifloor(sx);
                    let fx = (sx - col as f32) * width;
                    if fx < LINE || fy < LINE {
                        1.0
                    } else {
                        // A slightly different tone per brick.
                        0.15 * unit(hash2(col & 3, row & 7, 0xb41c))
                    }
                })
            }
            Pattern::Planks { width } => {
                let period = (8.0 * width, 2.0 * PLANK_LENGTH);
                let w = pow2(period.0 / TEXEL, 16, 64);
                Self::bake(w, 128, period, 2, |u, v| {
                    let sx = u / width;
                    let plank = ifloor(sx);
                    let fx = sx - plank as f32;
                    let plank = plank & 7;
                    let offset = unit(hash2(plank, 7, 0x91a3)) * PLANK_LENGTH;
                    let sy = (v + offset) / PLANK_LENGTH;
                    let board = ifloor(sy);
                    let fy = (sy - board as f32) * PLANK_LENGTH;
                    let board = board & 1;
                    if fx * width < 0.5 * LINE || fy < 0.5 * LINE {
                        1.0
                    } else {
                        // A tone per board and a grain along it.
                        let h = hash2(plank, board, 0x5eed);
                        let g = fx * 2.7 + v / PLANK_LENGTH + unit(h.rotate_left(11));
                        let grain = (2.0 * (g - ifloor(g) as f32) - 1.0).abs();
                        0.05 + 0.3 * unit(h) + 0.12 * grain
                    }
                })
            }
            Pattern::Speckle { size } => {
                Self::bake(32, 32, (32.0 * size, 32.0 * size), 1, |u, v| {
                    unit(hash2(ifloor(u / size) & 31, ifloor(v / size) & 31, 0x5bd1))
                })
            }
            Pattern::Painting { .. } => return None,
        })
    }

    /// The texture of these weights between two colours.
    pub(super) fn colourize(&self, color: [u8; 3], accent: [u8; 3]) -> Texture {
        let (c, a) = (color.map(f32::from), accent.map(f32::from));
        let texels = self
            .data
            .iter()
            .map(|&w| {
                let m = mix(c, a, w).map(|x| x.round().clamp(0.0, 255.0) as u8);
                [m[0], m[1], m[2], 0]
            })
            .collect();
        Texture::from_texels(self.w, self.h, self.period, texels)
    }
}

/// Bakes a material into a tileable texture (paintings tile 1 m squares).
pub(super) fn bake_material(m: &Material) -> Texture {
    match (m.pattern, Weights::of(&m.pattern)) {
        (_, Some(weights)) => weights.colourize(m.color, m.accent),
        (Pattern::Painting { seed }, None) => bake_painting(m, seed, 1.0, 1.0, 64),
        (_, None) => Weights::bake(1, 1, (1.0, 1.0), 1, |_, _| 0.0).colourize(m.color, m.accent),
    }
}

/// A painting over `width` x `height` metres in `n x n` texels.
fn bake_painting(m: &Material, seed: u32, width: f32, height: f32, n: u32) -> Texture {
    let color = m.color.map(f32::from);
    let accent = m.accent.map(f32::from);
    let pic = picture(seed, color, accent);
    Texture::bake(n, n, (width, height), 2, |u, v| {
        painting(&pic, accent, u, v, width, height)
    })
}

/// Bakes the material of a poster over the poster's own extent (`width` x `height`):
/// a painting fills it once instead of tiling.
pub(super) fn bake_poster(m: &Material, width: f32, height: f32) -> Texture {
    if let Pattern::Painting { seed } = m.pattern {
        return bake_painting(m, seed, width, height, 32);
    }
    let tex = bake_material(m);
    Texture::bake(32, 32, (width, height), 2, |u, v| {
        let t = tex.wrap(u, v);
        [t[0] as f32, t[1] as f32, t[2] as f32]
    })
}

#[cfg(test)]
mod tests {
    use super::super::fixtures::apartment;
    use super::*;

    #[test]
    fn textures_tile_and_sample_within_range() {
        // The rounding floor agrees with floor() away from exact integers.
        for k in -20_000..20_000 {
            let t = k as f32 * 0.0137 + 0.003;
            let exact = t.floor() as i32 as u32;
            let fast = wrap_floor(t);
            assert!(
                fast == exact || (t - t.round()).abs() < 1e-3,
                "{t}: {fast} vs {exact}"
            );
        }
        // Every pattern's texture tiles: the texel one period further is the same.
        let scene = apartment();
        for m in &scene.materials {
            let tex = bake_material(m);
            let (pu, pv) = (tex.w_mask as f32 + 1.0, tex.h_mask as f32 + 1.0);
            for k in 0..50 {
                let (u, v) = (0.013 + k as f32 * 0.071, -0.37 + k as f32 * 0.053);
                let near_edge = |t: f32| (t - t.round()).abs() < 0.01;
                if near_edge(u * tex.su) || near_edge(v * tex.sv) {
                    continue;
                }
                let a = tex.wrap(u, v);
                let b = tex.wrap(u + pu / tex.su, v - 2.0 * pv / tex.sv);
                assert_eq!(a, b, "{:?} at ({u}, {v})", m.pattern);
            }
        }
        // Posters clamp rather than wrap.
        let poster = bake_poster(&scene.materials[5], 1.0, 0.8);
        assert_eq!(poster.clamped(-1.0, -1.0), poster.clamped(0.0, 0.0));
        assert_eq!(poster.clamped(5.0, 5.0), poster.clamped(0.999, 0.799));
    }
}
