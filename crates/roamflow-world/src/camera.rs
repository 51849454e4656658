//! A first-person 2.5-D RGB-D camera: a column raycaster over the scene's
//! [`Solid`](crate::scene::Solid)s.
//!
//! The model is a pinhole camera at height [`CameraConfig::height_m`] above the floor,
//! looking horizontally along the pose's heading (no pitch, no roll), like Habitat's
//! default RGB and depth sensors:
//!
//! * Column `i` casts the ray `forward + right * c_i * tan(hfov / 2)` with
//!   `c_i = 2 (i + 0.5) / W - 1`: columns are evenly spaced on the image plane, not in
//!   angle. The ray is not normalised, so the ray parameter `t` is the planar depth `z`
//!   (distance to the image plane), which is Habitat's depth convention.
//! * The focal length is `f = (W / 2) / tan(hfov / 2)` pixels with square pixels, the
//!   principal point is the image centre, and row `j` (row 0 at the top) sees height
//!   `h_cam - (j + 0.5 - H / 2) * z / f` at depth `z`.
//! * Walls and obstacles are vertical prisms. Full-height solids (walls, the scene's
//!   boundary, obstacles as tall as the walls) hide everything behind them; a lower
//!   obstacle hides only its own extent, its top face is drawn when the camera is above
//!   it, and whatever stands behind it shows above it.
//! * Floor and ceiling are horizontal planes at heights 0 and
//!   [`Scene::wall_height`]; the floor takes the material of the room under each point
//!   (from a raster of [`FLOOR_CELL`]-metre cells).
//! * Depth is clipped to `[0, max_depth]`; a pixel that sees nothing reads 0.
//!
//! Per column, one traversal of a BVH over the solids' bounding boxes records every
//! solid the ray crosses; the traversal prunes behind the nearest full-height solid.
//! The hits are drawn near to far, each into the rows no nearer surface has taken, and
//! the rows left over are floor or ceiling. Every material's [`Pattern`] (a function of
//! surface coordinates in metres: along the face and height for walls, world x and y
//! for floors, ceilings and tops) is baked once into a small tileable, supersampled
//! texture, and each poster into its own; a pixel costs one texture lookup. Shading is
//! a fixed directional light on the face normal plus a mild darkening with distance.
//! Rendering allocates nothing and calls no trigonometric function per pixel.

use std::cell::RefCell;
use std::path::Path;

use parry2d::bounding_volume::Aabb;
use parry2d::partitioning::{Bvh, BvhBuildStrategy, BvhNode};
use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError};
use crate::math::{Pose2, Vec2};
use crate::scene::{Material, Pattern, Scene, SolidShape, SolidSource};

/// Cell size in metres of the raster that maps floor points to floor materials.
pub const FLOOR_CELL: f32 = 0.1;

/// Most cells the floor raster may have; larger scenes get coarser cells.
const MAX_FLOOR_CELLS: usize = 4_000_000;

/// Most solids recorded along one column; beyond this only the nearest are kept.
const MAX_HITS: usize = 48;

/// Nearest depth a surface is drawn at (the camera standing inside a solid).
const NEAR: f32 = 1e-3;

/// Distance darkening: shade `1 / (1 + FOG * z)`.
const FOG: f32 = 0.05;

/// Mortar or seam line width in metres for bricks and planks.
const LINE: f32 = 0.012;

/// Plank length in metres (the end joints of floor boards).
const PLANK_LENGTH: f32 = 1.4;

/// Sensor noise. Absent from a [`CameraConfig`] means a noise-free camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CameraNoise {
    /// Standard deviation of additive Gaussian noise on each colour channel, in `u8`
    /// units (0–255). Default 0.
    pub rgb_std: f32,
    /// Standard deviation of multiplicative Gaussian depth noise: a depth `d` becomes
    /// `d * (1 + depth_std * n)` with `n ~ N(0, 1)`, so `0.01` is 1 cm at 1 m and 5 cm at
    /// 5 m (proportional, like stereo and time-of-flight sensors). Pixels reading 0 stay
    /// 0 and results are clipped to `[0, max_depth]`. Default 0.
    pub depth_std: f32,
}

impl Default for CameraNoise {
    fn default() -> Self {
        Self {
            rgb_std: 0.0,
            depth_std: 0.0,
        }
    }
}

/// Camera intrinsics and mounting.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct CameraConfig {
    /// Image width in pixels. Default 96.
    pub width: usize,
    /// Image height in pixels. Default 96.
    pub height: usize,
    /// Horizontal field of view in degrees, in (0, 180). Default 90 (Habitat's default);
    /// the vertical field of view follows from the square pixels (90 for a square image).
    pub hfov_deg: f32,
    /// Height of the optical centre above the floor in metres; must be below the scene's
    /// wall height. Default 1.25 (Habitat's default sensor height).
    pub height_m: f32,
    /// Depth is clipped to `[0, max_depth]` metres. Default 10 (Habitat's default).
    pub max_depth: f32,
    /// Sensor noise used by [`Camera::render_noisy`]. Default `None`.
    pub noise: Option<CameraNoise>,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            width: 96,
            height: 96,
            hfov_deg: 90.0,
            height_m: 1.25,
            max_depth: 10.0,
            noise: None,
        }
    }
}

impl CameraConfig {
    /// Checks the ranges that do not depend on a scene.
    pub fn validate(&self) -> Result<()> {
        let bad = |field: &'static str, reason: String| WorldError::InvalidConfig { field, reason };
        if self.width == 0 || self.height == 0 || self.width > 16_384 || self.height > 16_384 {
            return Err(bad(
                "camera.width/height",
                format!(
                    "image size must be 1..=16384 pixels each way, got {} x {}",
                    self.width, self.height
                ),
            ));
        }
        if !(self.hfov_deg.is_finite() && self.hfov_deg > 0.0 && self.hfov_deg < 180.0) {
            return Err(bad(
                "camera.hfov_deg",
                format!("must lie in (0, 180) degrees, got {}", self.hfov_deg),
            ));
        }
        if !(self.height_m.is_finite() && self.height_m > 0.0) {
            return Err(bad(
                "camera.height_m",
                format!("must be positive and finite, got {}", self.height_m),
            ));
        }
        if !(self.max_depth.is_finite() && self.max_depth > 0.0) {
            return Err(bad(
                "camera.max_depth",
                format!("must be positive and finite, got {}", self.max_depth),
            ));
        }
        if let Some(n) = self.noise {
            for (field, v) in [
                ("camera.noise.rgb_std", n.rgb_std),
                ("camera.noise.depth_std", n.depth_std),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(bad(field, format!("must be finite and >= 0, got {v}")));
                }
            }
        }
        Ok(())
    }

    /// Focal length in pixels, `(width / 2) / tan(hfov / 2)`.
    pub fn focal_length(&self) -> f32 {
        (self.width as f32 * 0.5) / (self.hfov_deg.to_radians() * 0.5).tan()
    }

    /// Vertical field of view in degrees implied by the square pixels.
    pub fn vfov_deg(&self) -> f32 {
        2.0 * ((self.height as f32 * 0.5) / self.focal_length())
            .atan()
            .to_degrees()
    }
}

/// One RGB-D image.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbdFrame {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The depth range the frame was clipped to (metres); scales [`Self::save_depth_png`].
    pub max_depth: f32,
    /// Colour, sRGB, `height x width x 3` (HWC), row-major, row 0 at the top.
    pub rgb: Vec<u8>,
    /// Planar depth in metres, `height x width`, row-major, row 0 at the top; 0 where
    /// nothing was seen.
    pub depth: Vec<f32>,
}

impl RgbdFrame {
    /// A black frame with zero depth.
    pub fn new(width: usize, height: usize, max_depth: f32) -> Self {
        Self {
            width,
            height,
            max_depth,
            rgb: vec![0; width * height * 3],
            depth: vec![0.0; width * height],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The colour buffer (HWC, row 0 at the top).
    pub fn rgb(&self) -> &[u8] {
        &self.rgb
    }

    /// The depth buffer in metres (row 0 at the top).
    pub fn depth(&self) -> &[f32] {
        &self.depth
    }

    /// The colour of pixel (`x`, `y`), `y = 0` at the top. Panics when out of range.
    pub fn pixel(&self, x: usize, y: usize) -> [u8; 3] {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) out of range"
        );
        let k = (y * self.width + x) * 3;
        [self.rgb[k], self.rgb[k + 1], self.rgb[k + 2]]
    }

    /// The depth of pixel (`x`, `y`) in metres, `y = 0` at the top. Panics when out of
    /// range.
    pub fn depth_at(&self, x: usize, y: usize) -> f32 {
        assert!(
            x < self.width && y < self.height,
            "pixel ({x}, {y}) out of range"
        );
        self.depth[y * self.width + x]
    }

    /// Depth divided by `max_depth`, in [0, 1] (Habitat's normalised depth), written
    /// into `out` (resized to `width * height`).
    pub fn normalized_depth_into(&self, out: &mut Vec<f32>) {
        let inv = if self.max_depth > 0.0 {
            1.0 / self.max_depth
        } else {
            0.0
        };
        out.clear();
        out.extend(self.depth.iter().map(|d| (d * inv).clamp(0.0, 1.0)));
    }

    /// The colour image as an [`image::RgbImage`].
    pub fn to_rgb_image(&self) -> image::RgbImage {
        image::RgbImage::from_raw(self.width as u32, self.height as u32, self.rgb.clone())
            .expect("the buffer matches the frame size")
    }

    /// An 8-bit grey picture of the depth for people: near is bright, the farthest surface
    /// in the frame is dark grey (`255 - 225 * d / d_far`), and pixels that saw nothing are
    /// black. (Datasets store metric depth instead; this is only for looking at.)
    pub fn depth_visualisation(&self) -> image::GrayImage {
        // Scale to the farthest surface in this frame, not to the sensor range: indoor
        // frames rarely see past a few metres, and a fixed 10 m scale washes them out.
        let far = self
            .depth
            .iter()
            .copied()
            .filter(|d| d.is_finite())
            .fold(0.0f32, f32::max);
        let inv = if far > 0.0 { 1.0 / far } else { 0.0 };
        let grey = self
            .depth
            .iter()
            .map(|&d| {
                if d > 0.0 {
                    (255.0 - 225.0 * (d * inv).clamp(0.0, 1.0)).round() as u8
                } else {
                    0
                }
            })
            .collect();
        image::GrayImage::from_raw(self.width as u32, self.height as u32, grey)
            .expect("the buffer matches the frame size")
    }

    /// Writes the colour image as a PNG file.
    pub fn save_rgb_png(&self, path: impl AsRef<Path>) -> Result<()> {
        save_png(path.as_ref(), &self.to_rgb_image())
    }

    /// Writes [`Self::depth_visualisation`] as a PNG file.
    pub fn save_depth_png(&self, path: impl AsRef<Path>) -> Result<()> {
        save_png(path.as_ref(), &self.depth_visualisation())
    }
}

/// Saves an image as PNG, mapping failures to [`WorldError`] with the path.
pub(crate) fn save_png<P, C>(path: &Path, image: &image::ImageBuffer<P, C>) -> Result<()>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    image
        .save_with_format(path, image::ImageFormat::Png)
        .map_err(|source| match source {
            image::ImageError::IoError(source) => WorldError::Io {
                path: path.to_path_buf(),
                source,
            },
            source => WorldError::Image {
                path: path.to_path_buf(),
                source,
            },
        })
}

// ----------------------------------------------------------------------------------------
// Precomputed scene data
// ----------------------------------------------------------------------------------------

/// The picture of a [`Pattern::Painting`]: a 3 x 3 grid of coloured blocks whose
/// dividing lines the seed places.
#[derive(Clone, Copy, Debug)]
struct Picture {
    split_x: [f32; 2],
    split_y: [f32; 2],
    blocks: [[f32; 3]; 9],
}

/// A pattern baked into a power-of-two grid of texels (RGB plus padding) covering one
/// period of it, sampled with wrap-around (surfaces) or clamping (posters). Texels are
/// stored column by column (`x * h + y`), so that walking up a wall, which is what a
/// column of the image does, reads consecutive texels.
#[derive(Clone, Debug)]
struct Texture {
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
    fn x_wrap(&self, u: f32) -> u32 {
        (wrap_floor(u * self.su) & self.w_mask) << self.h_shift
    }

    /// The texel at column start `x` (from [`Self::x_wrap`]) and height `v`, wrapped.
    #[inline(always)]
    fn at_wrap(&self, x: u32, v: f32) -> [u8; 4] {
        let y = wrap_floor(v * self.sv) & self.h_mask;
        self.texels[(x | y) as usize]
    }

    /// The texel at (`u`, `v`), wrapped.
    #[inline(always)]
    fn wrap(&self, u: f32, v: f32) -> [u8; 4] {
        self.at_wrap(self.x_wrap(u), v)
    }

    /// The texel at (`u`, `v`), clamped to the texture's extent.
    #[inline(always)]
    fn clamped(&self, u: f32, v: f32) -> [u8; 4] {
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
struct Weights {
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
    fn of(pattern: &Pattern) -> Option<Self> {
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
    fn colourize(&self, color: [u8; 3], accent: [u8; 3]) -> Texture {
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
fn bake_material(m: &Material) -> Texture {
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
fn bake_poster(m: &Material, width: f32, height: f32) -> Texture {
    if let Pattern::Painting { seed } = m.pattern {
        return bake_painting(m, seed, width, height, 32);
    }
    let tex = bake_material(m);
    Texture::bake(32, 32, (width, height), 2, |u, v| {
        let t = tex.wrap(u, v);
        [t[0] as f32, t[1] as f32, t[2] as f32]
    })
}

/// A prism's footprint in the form the ray test wants.
#[derive(Clone, Copy, Debug)]
enum Shape {
    Rect {
        center: Vec2,
        /// Local x axis (cos yaw, sin yaw); local y is its perpendicular.
        axis: Vec2,
        half: Vec2,
    },
    Disc {
        center: Vec2,
        radius: f32,
    },
}

/// A solid as the camera sees it.
#[derive(Clone, Copy, Debug)]
struct Prism {
    shape: Shape,
    height: f32,
    /// Hides everything behind it.
    full: bool,
    material: usize,
    /// Material of the end faces (local ±x) of a rectangle.
    cap_material: usize,
    /// Posters on it: `posters[start..end]`.
    posters: (u32, u32),
}

/// A poster in its wall's frame.
#[derive(Clone, Copy, Debug)]
struct PosterInfo {
    /// Centre along the wall's local x axis.
    along: f32,
    half_width: f32,
    /// Which long face: +1 for local +y, -1 for local -y.
    side: f32,
    bottom: f32,
    top: f32,
    /// Index into `Camera::poster_textures`.
    texture: usize,
}

/// Where a ray crosses a prism.
#[derive(Clone, Copy, Debug, Default)]
struct Hit {
    /// Entry and exit ray parameters (planar depths).
    t0: f32,
    t1: f32,
    prism: u32,
    /// Entry face: 0 = +x, 1 = -x, 2 = +y, 3 = -y (local axes of a rectangle), 4 = disc.
    face: u8,
}

struct HitBuf {
    n: usize,
    hits: [Hit; MAX_HITS],
}

impl HitBuf {
    fn push(&mut self, hit: Hit) {
        if self.n < MAX_HITS {
            self.hits[self.n] = hit;
            self.n += 1;
        } else {
            // Keep the nearest: replace the farthest if this one is nearer.
            let (k, far) =
                self.hits
                    .iter()
                    .enumerate()
                    .fold((0, f32::NEG_INFINITY), |(k, t), (i, h)| {
                        if h.t0 > t { (i, h.t0) } else { (k, t) }
                    });
            if hit.t0 < far {
                self.hits[k] = hit;
            }
        }
    }

    fn sort(&mut self) {
        let hits = &mut self.hits[..self.n];
        for i in 1..hits.len() {
            let h = hits[i];
            let mut j = i;
            while j > 0 && hits[j - 1].t0 > h.t0 {
                hits[j] = hits[j - 1];
                j -= 1;
            }
            hits[j] = h;
        }
    }
}

impl Prism {
    /// Entry and exit parameters of the ray `o + t d` through the footprint, and the entry
    /// face; `None` when it misses or the footprint is behind the origin.
    #[inline]
    fn intersect(&self, o: Vec2, d: Vec2) -> Option<(f32, f32, u8)> {
        match self.shape {
            Shape::Rect { center, axis, half } => {
                let rel = o - center;
                let ay = axis.perp();
                let lo = Vec2::new(rel.dot(axis), rel.dot(ay));
                let ld = Vec2::new(d.dot(axis), d.dot(ay));
                let (x0, x1) = slab(lo.x, ld.x, half.x)?;
                let (y0, y1) = slab(lo.y, ld.y, half.y)?;
                let t0 = x0.max(y0);
                let t1 = x1.min(y1);
                if t0 > t1 || t1 <= 0.0 {
                    return None;
                }
                let face = if x0 > y0 {
                    if ld.x > 0.0 { 1 } else { 0 }
                } else if ld.y > 0.0 {
                    3
                } else {
                    2
                };
                Some((t0, t1, face))
            }
            Shape::Disc { center, radius } => {
                let rel = o - center;
                let a = d.length_squared();
                let b = d.dot(rel);
                let c = rel.length_squared() - radius * radius;
                let disc = b * b - a * c;
                if disc < 0.0 || a <= 0.0 {
                    return None;
                }
                let sq = disc.sqrt();
                let t1 = (-b + sq) / a;
                if t1 <= 0.0 {
                    return None;
                }
                Some(((-b - sq) / a, t1, 4))
            }
        }
    }
}

/// The parameter interval in which `o + t d` lies within `[-h, h]` on one axis.
#[inline]
fn slab(o: f32, d: f32, h: f32) -> Option<(f32, f32)> {
    if d.abs() < 1e-12 {
        if o.abs() > h {
            None
        } else {
            Some((f32::NEG_INFINITY, f32::INFINITY))
        }
    } else {
        let inv = 1.0 / d;
        let a = (-h - o) * inv;
        let b = (h - o) * inv;
        Some((a.min(b), a.max(b)))
    }
}

/// Floor materials on a grid of cells over the scene bounds.
#[derive(Clone, Debug)]
struct FloorRaster {
    min: Vec2,
    inv_cell: f32,
    nx: usize,
    ny: usize,
    cells: Vec<u16>,
    default: u16,
}

impl FloorRaster {
    fn new(scene: &Scene) -> Self {
        let min = scene.bounds.min;
        let size = scene.bounds.size();
        let mut cell = FLOOR_CELL;
        while ((size.x / cell).ceil() * (size.y / cell).ceil()) as usize > MAX_FLOOR_CELLS {
            cell *= 2.0;
        }
        let nx = ((size.x / cell).ceil() as usize).max(1);
        let ny = ((size.y / cell).ceil() as usize).max(1);
        let default = scene.default_floor_material as u16;
        let mut cells = vec![default; nx * ny];
        for (r, room) in scene.rooms.iter().enumerate() {
            // Only the cells under the room's bounding box; the first room wins, as in
            // `Scene::room_at`.
            let (lo, hi) = room.polygon.iter().fold(
                (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)),
                |(lo, hi), p| (lo.min(*p), hi.max(*p)),
            );
            let i0 = (((lo.x - min.x) / cell).floor().max(0.0) as usize).min(nx);
            let i1 = (((hi.x - min.x) / cell).ceil().max(0.0) as usize).min(nx);
            let j0 = (((lo.y - min.y) / cell).floor().max(0.0) as usize).min(ny);
            let j1 = (((hi.y - min.y) / cell).ceil().max(0.0) as usize).min(ny);
            for j in j0..j1 {
                for i in i0..i1 {
                    let p = min + Vec2::new((i as f32 + 0.5) * cell, (j as f32 + 0.5) * cell);
                    if scene.room_at(p) == Some(r) {
                        cells[j * nx + i] = room.floor_material as u16;
                    }
                }
            }
        }
        Self {
            min,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            cells,
            default,
        }
    }

    #[inline(always)]
    fn material(&self, p: Vec2) -> usize {
        let q = (p - self.min) * self.inv_cell;
        // Negative values would truncate towards zero, so test the float first.
        if q.x < 0.0 || q.y < 0.0 {
            return self.default as usize;
        }
        let (i, j) = (q.x as usize, q.y as usize);
        if i < self.nx && j < self.ny {
            self.cells[j * self.nx + i] as usize
        } else {
            self.default as usize
        }
    }
}

// ----------------------------------------------------------------------------------------
// Procedural patterns (evaluated when baking textures, never per pixel)
// ----------------------------------------------------------------------------------------

#[inline(always)]
fn ifloor(x: f32) -> i32 {
    let i = x as i32;
    i - (x < i as f32) as i32
}

fn hash2(x: i32, y: i32, seed: u32) -> u32 {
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
fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

fn mix(a: [f32; 3], b: [f32; 3], w: f32) -> [f32; 3] {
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

fn picture(seed: u32, color: [f32; 3], accent: [f32; 3]) -> Picture {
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
fn painting(pic: &Picture, accent: [f32; 3], u: f32, v: f32, w: f32, h: f32) -> [f32; 3] {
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

#[inline(always)]
fn fog(z: f32) -> f32 {
    1.0 / (1.0 + FOG * z)
}

/// Directional light on a vertical face with outward normal `n`.
#[inline(always)]
fn face_shade(n: Vec2) -> f32 {
    const L: Vec2 = Vec2::new(0.6, 0.8);
    0.8 + 0.2 * n.dot(L)
}

const TOP_SHADE: f32 = 1.0;
const FLOOR_SHADE: f32 = 0.9;
const CEILING_SHADE: f32 = 0.8;

/// A shade in [0, 1] as a fixed-point factor in [0, 256].
#[inline(always)]
fn fixed(shade: f32) -> u32 {
    (shade * 256.0).clamp(0.0, 256.0) as u32
}

#[inline(always)]
fn put(rgb: &mut [u8], k: usize, t: [u8; 4], s: u32) {
    let px = &mut rgb[k..k + 3];
    px[0] = ((t[0] as u32 * s) >> 8) as u8;
    px[1] = ((t[1] as u32 * s) >> 8) as u8;
    px[2] = ((t[2] as u32 * s) >> 8) as u8;
}

// ----------------------------------------------------------------------------------------
// The camera
// ----------------------------------------------------------------------------------------

/// A first-person RGB-D camera for one scene. Build once with [`Camera::new`], then
/// [`Camera::render`] (or [`Camera::render_into`], which reuses a frame) at any pose.
#[derive(Clone)]
pub struct Camera {
    config: CameraConfig,
    prisms: Vec<Prism>,
    posters: Vec<PosterInfo>,
    bvh: Bvh,
    /// One texture per material.
    textures: Vec<Texture>,
    poster_textures: Vec<Texture>,
    floor: FloorRaster,
    ceiling_material: usize,
    wall_height: f32,
    /// Largest ray parameter worth looking at.
    max_t: f32,
    focal: f32,
    inv_focal: f32,
    /// Per column: the image-plane offset `c_i * tan(hfov / 2)`.
    col_offset: Vec<f32>,
    /// Per row: `j + 0.5 - H / 2` (positive below the horizon).
    row_dy: Vec<f32>,
    /// Per row: `1 / row_dy`, 0 on the horizon.
    row_inv_dy: Vec<f32>,
    /// Per row: depth of the floor (below the horizon) or the ceiling (above), 0 on the
    /// horizon.
    row_plane_z: Vec<f32>,
    /// Per row: fixed-point shade of the floor or ceiling.
    row_plane_shade: Vec<u32>,
}

impl std::fmt::Debug for Camera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Camera")
            .field("config", &self.config)
            .field("solids", &self.prisms.len())
            .field("posters", &self.posters.len())
            .field("materials", &self.textures.len())
            .finish()
    }
}

impl Camera {
    /// Prepares a camera for `scene`: its solids, a BVH over them, the materials baked
    /// into textures, the posters per wall and the floor-material raster.
    ///
    /// Errors: an invalid scene, or a configuration out of range (zero image size, a
    /// field of view outside (0, 180) degrees, a camera not below the ceiling, ...).
    pub fn new(scene: &Scene, config: CameraConfig) -> Result<Camera> {
        scene.validate()?;
        config.validate()?;
        if config.height_m >= scene.wall_height {
            return Err(WorldError::InvalidConfig {
                field: "camera.height_m",
                reason: format!(
                    "the camera at {} m must be below the ceiling at {} m",
                    config.height_m, scene.wall_height
                ),
            });
        }
        if scene.materials.len() > u16::MAX as usize {
            return Err(WorldError::InvalidScene {
                location: "materials".into(),
                reason: format!(
                    "at most {} materials are supported, got {}",
                    u16::MAX,
                    scene.materials.len()
                ),
            });
        }
        let solids = scene.solids();
        // Bake only the materials some surface shows (scenes often carry a palette of
        // unused ones); the others get a one-texel texture of their colour.
        let mut used = vec![false; scene.materials.len()];
        for s in &solids {
            used[s.material] = true;
            if let Some(cap) = s.cap_material {
                used[cap] = true;
            }
        }
        for r in &scene.rooms {
            used[r.floor_material] = true;
        }
        used[scene.ceiling_material] = true;
        used[scene.default_floor_material] = true;
        let mut patterns: Vec<(Pattern, Weights)> = Vec::new();
        let mut textures = Vec::with_capacity(scene.materials.len());
        for (m, &used) in scene.materials.iter().zip(&used) {
            let pattern = if used { m.pattern } else { Pattern::Plain };
            let known = patterns.iter().position(|(p, _)| *p == pattern);
            let weights = match known {
                Some(k) => Some(&patterns[k].1),
                None => match Weights::of(&pattern) {
                    Some(weights) => {
                        patterns.push((pattern, weights));
                        patterns.last().map(|(_, w)| w)
                    }
                    None => None,
                },
            };
            textures.push(match weights {
                Some(weights) => weights.colourize(m.color, m.accent),
                None => bake_material(m),
            });
        }

        let mut prisms = Vec::with_capacity(solids.len());
        let mut posters = Vec::new();
        let mut poster_textures = Vec::new();
        let mut aabbs = Vec::with_capacity(solids.len());
        for solid in &solids {
            let shape = match solid.shape {
                SolidShape::Rect { center, half, yaw } => Shape::Rect {
                    center,
                    axis: Vec2::from_angle(yaw),
                    half,
                },
                SolidShape::Disc { center, radius } => Shape::Disc { center, radius },
            };
            let start = posters.len() as u32;
            if let (SolidSource::Wall(w), Shape::Rect { center, axis, half }) =
                (solid.source, shape)
            {
                for p in scene.posters.iter().filter(|p| p.wall == w) {
                    let along = (p.center - center).dot(axis);
                    let side = if p.normal.dot(axis.perp()) >= 0.0 {
                        1.0
                    } else {
                        -1.0
                    };
                    let half_width = (p.width * 0.5).min(half.x);
                    poster_textures.push(bake_poster(
                        &scene.materials[p.material],
                        2.0 * half_width,
                        p.top - p.bottom,
                    ));
                    posters.push(PosterInfo {
                        along,
                        half_width,
                        side,
                        bottom: p.bottom,
                        top: p.top,
                        texture: poster_textures.len() - 1,
                    });
                }
            }
            let (lo, hi) = solid.shape.aabb();
            aabbs.push(Aabb::new(lo, hi));
            prisms.push(Prism {
                shape,
                height: solid.height,
                full: solid.height >= scene.wall_height - 1e-4,
                material: solid.material,
                cap_material: solid.cap_material.unwrap_or(solid.material),
                posters: (start, posters.len() as u32),
            });
        }
        let bvh = Bvh::from_leaves(BvhBuildStrategy::Binned, &aabbs);

        let (w, h) = (config.width, config.height);
        let focal = config.focal_length();
        let tan_half = (config.hfov_deg.to_radians() * 0.5).tan();
        let col_offset = (0..w)
            .map(|i| (2.0 * (i as f32 + 0.5) / w as f32 - 1.0) * tan_half)
            .collect();
        let row_dy: Vec<f32> = (0..h).map(|j| j as f32 + 0.5 - h as f32 * 0.5).collect();
        let row_inv_dy = row_dy
            .iter()
            .map(|&dy| if dy != 0.0 { 1.0 / dy } else { 0.0 })
            .collect();
        let row_plane_z: Vec<f32> = row_dy
            .iter()
            .map(|&dy| {
                if dy > 0.0 {
                    focal * config.height_m / dy
                } else if dy < 0.0 {
                    focal * (scene.wall_height - config.height_m) / -dy
                } else {
                    0.0
                }
            })
            .collect();
        let row_plane_shade = row_dy
            .iter()
            .zip(&row_plane_z)
            .map(|(&dy, &z)| fixed(if dy > 0.0 { FLOOR_SHADE } else { CEILING_SHADE } * fog(z)))
            .collect();
        let diagonal = (scene.bounds.size() + Vec2::splat(1.0)).length();

        Ok(Camera {
            config,
            prisms,
            posters,
            bvh,
            textures,
            poster_textures,
            floor: FloorRaster::new(scene),
            ceiling_material: scene.ceiling_material,
            wall_height: scene.wall_height,
            max_t: 4.0 * diagonal + 100.0,
            focal,
            inv_focal: 1.0 / focal,
            col_offset,
            row_dy,
            row_inv_dy,
            row_plane_z,
            row_plane_shade,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &CameraConfig {
        &self.config
    }

    /// Focal length in pixels.
    pub fn focal_length(&self) -> f32 {
        self.focal
    }

    /// Height of the ceiling (the scene's wall height) in metres.
    pub fn ceiling_height(&self) -> f32 {
        self.wall_height
    }

    /// A new frame of the configured size.
    pub fn new_frame(&self) -> RgbdFrame {
        RgbdFrame::new(self.config.width, self.config.height, self.config.max_depth)
    }

    /// Renders the view from `pose` (camera at the pose's position, looking along its
    /// heading). A non-finite pose is an error.
    pub fn render(&self, pose: Pose2) -> Result<RgbdFrame> {
        let mut frame = self.new_frame();
        self.render_into(pose, &mut frame)?;
        Ok(frame)
    }

    /// Renders into an existing frame, reusing its buffers (a frame of another size is
    /// resized first, which allocates once). Without noise.
    pub fn render_into(&self, pose: Pose2, frame: &mut RgbdFrame) -> Result<()> {
        pose.check_finite()?;
        let (w, h) = (self.config.width, self.config.height);
        if frame.width != w || frame.height != h {
            *frame = self.new_frame();
        }
        frame.max_depth = self.config.max_depth;
        // Negative depth marks a pixel not drawn yet.
        frame.depth.fill(-1.0);

        let origin = pose.position();
        let forward = pose.heading();
        let right = Vec2::new(forward.y, -forward.x);
        let buf = RefCell::new(HitBuf {
            n: 0,
            hits: [Hit::default(); MAX_HITS],
        });
        for i in 0..w {
            let dir = forward + right * self.col_offset[i];
            buf.borrow_mut().n = 0;
            // Best-first search of the BVH (nearer boxes first, pruned beyond the nearest
            // full-height solid found so far), with a branch-free slab test per box.
            let inv = dir.recip();
            let aabb_cost = |node: &BvhNode, best: f32| {
                let a = (node.mins() - origin) * inv;
                let b = (node.maxs() - origin) * inv;
                let enter = a.min(b).max_element().max(0.0);
                let exit = a.max(b).min_element().min(best);
                if enter <= exit { enter } else { f32::MAX }
            };
            self.bvh.find_best(self.max_t, aabb_cost, |leaf, _best| {
                let prism = &self.prisms[leaf as usize];
                let (t0, t1, face) = prism.intersect(origin, dir)?;
                let t0 = t0.max(NEAR);
                buf.borrow_mut().push(Hit {
                    t0,
                    t1: t1.max(t0),
                    prism: leaf,
                    face,
                });
                // Only full-height solids stop the search: lower ones are recorded and
                // the traversal goes on behind them.
                prism.full.then_some(t0)
            });
            let mut hits = buf.borrow_mut();
            hits.sort();
            for hit in &hits.hits[..hits.n] {
                self.draw_hit(origin, dir, i, hit, frame);
                if self.prisms[hit.prism as usize].full {
                    break;
                }
            }
            self.draw_planes(origin, dir, i, frame);
        }
        Ok(())
    }

    /// Renders with the configured sensor noise drawn from `rng` (the same seed gives
    /// the same frame). Without configured noise this equals [`Camera::render`].
    pub fn render_noisy(&self, pose: Pose2, rng: &mut impl Rng) -> Result<RgbdFrame> {
        let mut frame = self.render(pose)?;
        if let Some(noise) = self.config.noise {
            add_noise(&mut frame, noise, rng);
        }
        Ok(frame)
    }

    /// Draws the side face (and the top, for a low solid) of one hit into column `i`,
    /// in the rows nothing nearer has taken.
    fn draw_hit(&self, origin: Vec2, dir: Vec2, i: usize, hit: &Hit, frame: &mut RgbdFrame) {
        let prism = &self.prisms[hit.prism as usize];
        let w = self.config.width;
        let h = self.config.height;
        let h_cam = self.config.height_m;
        let cy = h as f32 * 0.5;
        let z = hit.t0;
        let k = z * self.inv_focal; // metres of height per row at depth z

        // Surface coordinate along the face, outward normal, material, poster.
        let p = origin + dir * z;
        let (u, normal, material, poster) = match prism.shape {
            Shape::Rect { center, axis, half } => {
                let ay = axis.perp();
                let rel = p - center;
                let (lx, ly) = (rel.dot(axis), rel.dot(ay));
                // u grows to the right of a viewer facing the face.
                match hit.face {
                    0 => (ly + half.y, axis, prism.cap_material, None),
                    1 => (half.y - ly, -axis, prism.cap_material, None),
                    f => {
                        let side = if f == 2 { 1.0 } else { -1.0 };
                        let u = if f == 2 { half.x - lx } else { lx + half.x };
                        let poster = self.posters
                            [prism.posters.0 as usize..prism.posters.1 as usize]
                            .iter()
                            .find(|q| q.side == side && (lx - q.along).abs() <= q.half_width)
                            .map(|q| {
                                // Poster coordinates, also growing to the viewer's right.
                                let pu = if f == 2 {
                                    q.along + q.half_width - lx
                                } else {
                                    lx - (q.along - q.half_width)
                                };
                                (q, pu)
                            });
                        (u, ay * side, prism.material, poster)
                    }
                }
            }
            Shape::Disc { center, radius } => {
                let n = (p - center) / radius;
                (n.y.atan2(n.x) * radius, n, prism.material, None)
            }
        };
        let shade = fixed(face_shade(normal) * fog(z));
        let tex = &self.textures[material];
        let tx = tex.x_wrap(u);
        let depth = z.min(self.config.max_depth);

        // Rows of the side face: height v = h_cam - dy * k in [0, height].
        let top_dy = (h_cam - prism.height) / k;
        let bottom_dy = h_cam / k;
        let j0 = row_ceil(top_dy + cy - 0.5, h);
        let j1 = row_ceil(bottom_dy + cy - 0.5 + 1e-6, h); // exclusive
        let rgb = &mut frame.rgb;
        let dbuf = &mut frame.depth;
        for j in j0..j1 {
            let px = j * w + i;
            if dbuf[px] >= 0.0 {
                continue;
            }
            let v = h_cam - self.row_dy[j] * k;
            let t = match poster {
                Some((q, pu)) if v >= q.bottom && v <= q.top => {
                    self.poster_textures[q.texture].clamped(pu, v - q.bottom)
                }
                _ => tex.at_wrap(tx, v),
            };
            put(rgb, px * 3, t, shade);
            dbuf[px] = depth;
        }

        // The top face of a low solid, seen from above: rows between the far and the
        // near edge of the top at height `prism.height`.
        let drop = h_cam - prism.height;
        if !prism.full && drop > 0.0 {
            let far_dy = drop / (hit.t1 * self.inv_focal);
            let jt = row_ceil(far_dy + cy - 0.5, h).min(j0);
            let dz = drop * self.focal;
            for j in jt..j0 {
                let px = j * w + i;
                if dbuf[px] >= 0.0 {
                    continue;
                }
                let zt = dz * self.row_inv_dy[j];
                let q = origin + dir * zt;
                put(rgb, px * 3, tex.wrap(q.x, q.y), fixed(TOP_SHADE * fog(zt)));
                dbuf[px] = zt.min(self.config.max_depth);
            }
        }
    }

    /// Fills the rows of column `i` that no solid took with floor or ceiling.
    fn draw_planes(&self, origin: Vec2, dir: Vec2, i: usize, frame: &mut RgbdFrame) {
        let w = self.config.width;
        let max_depth = self.config.max_depth;
        let ceiling = &self.textures[self.ceiling_material];
        let rgb = &mut frame.rgb;
        let dbuf = &mut frame.depth;
        for j in 0..self.config.height {
            let px = j * w + i;
            if dbuf[px] >= 0.0 {
                continue;
            }
            let z = self.row_plane_z[j];
            if z <= 0.0 {
                // The horizon row of an odd-height image: nothing at finite depth.
                put(rgb, px * 3, [0; 4], 0);
                dbuf[px] = 0.0;
                continue;
            }
            let q = origin + dir * z;
            let tex = if self.row_dy[j] > 0.0 {
                &self.textures[self.floor.material(q)]
            } else {
                ceiling
            };
            put(rgb, px * 3, tex.wrap(q.x, q.y), self.row_plane_shade[j]);
            dbuf[px] = z.min(max_depth);
        }
    }
}

/// The first row index `>= x`, clamped to `[0, h]`.
#[inline(always)]
fn row_ceil(x: f32, h: usize) -> usize {
    if x <= 0.0 {
        0
    } else if x >= h as f32 {
        h
    } else {
        let i = x as usize;
        if (i as f32) < x { i + 1 } else { i }
    }
}

/// A standard normal pair by the Box–Muller transform.
fn normal_pair(rng: &mut impl Rng) -> (f32, f32) {
    let u1: f32 = rng.random::<f32>().max(f32::MIN_POSITIVE);
    let u2: f32 = rng.random::<f32>();
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f32::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

fn add_noise(frame: &mut RgbdFrame, noise: CameraNoise, rng: &mut impl Rng) {
    if noise.rgb_std > 0.0 {
        for pair in frame.rgb.chunks_mut(2) {
            let (a, b) = normal_pair(rng);
            for (x, n) in pair.iter_mut().zip([a, b]) {
                *x = (*x as f32 + n * noise.rgb_std).round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    if noise.depth_std > 0.0 {
        let max = frame.max_depth;
        for pair in frame.depth.chunks_mut(2) {
            let (a, b) = normal_pair(rng);
            for (d, n) in pair.iter_mut().zip([a, b]) {
                if *d > 0.0 {
                    *d = (*d * (1.0 + noise.depth_std * n)).clamp(0.0, max);
                }
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::scene::{
        Bounds, Footprint, Material, Obstacle, Poster, Room, SCENE_FORMAT_VERSION, Wall,
    };
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn material(name: &str, color: [u8; 3], accent: [u8; 3], pattern: Pattern) -> Material {
        Material {
            name: name.into(),
            color,
            accent,
            pattern,
        }
    }

    fn wall(a: (f32, f32), b: (f32, f32), material: usize) -> Wall {
        Wall {
            a: Vec2::new(a.0, a.1),
            b: Vec2::new(b.0, b.1),
            thickness: 0.1,
            material,
            cap_material: None,
        }
    }

    /// An empty 20 x 20 m hall; materials 0 plaster, 1 red bricks, 2 oak, 3 ceiling,
    /// 4 blue box, 5 painting.
    fn hall() -> Scene {
        Scene {
            format_version: SCENE_FORMAT_VERSION,
            name: "hall".into(),
            family: None,
            seed: None,
            bounds: Bounds {
                min: Vec2::new(-10.0, -10.0),
                max: Vec2::new(10.0, 10.0),
            },
            wall_height: 2.5,
            materials: vec![
                material(
                    "plaster",
                    [200, 200, 190],
                    [185, 185, 175],
                    Pattern::Speckle { size: 0.05 },
                ),
                material(
                    "brick",
                    [160, 60, 40],
                    [200, 190, 180],
                    Pattern::Bricks {
                        width: 0.25,
                        height: 0.08,
                    },
                ),
                material(
                    "oak",
                    [150, 110, 70],
                    [100, 70, 40],
                    Pattern::Planks { width: 0.15 },
                ),
                material("ceiling", [235, 235, 235], [220, 220, 220], Pattern::Plain),
                material(
                    "blue",
                    [40, 70, 170],
                    [30, 50, 120],
                    Pattern::Stripes {
                        period: 0.2,
                        vertical: true,
                    },
                ),
                material(
                    "painting",
                    [220, 200, 60],
                    [60, 40, 20],
                    Pattern::Painting { seed: 7 },
                ),
                material(
                    "tiles",
                    [210, 210, 200],
                    [90, 90, 100],
                    Pattern::Checker { size: 0.4 },
                ),
            ],
            ceiling_material: 3,
            default_floor_material: 2,
            walls: vec![],
            obstacles: vec![],
            rooms: vec![],
            doors: vec![],
            posters: vec![],
        }
    }

    /// A wall whose centre line is at x = `x`, perpendicular to +x, 16 m long.
    fn wall_ahead(x: f32, material: usize) -> Wall {
        wall((x, -8.0), (x, 8.0), material)
    }

    fn camera(scene: &Scene) -> Camera {
        Camera::new(scene, CameraConfig::default()).unwrap()
    }

    #[test]
    fn wall_straight_ahead_has_its_planar_depth_in_every_column() {
        let mut scene = hall();
        scene.walls.push(wall_ahead(3.0, 1));
        let cam = camera(&scene);
        let frame = cam.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        // The near face is at 3.0 - thickness / 2.
        let expected = 3.0 - 0.05;
        let cy = frame.height / 2;
        for x in 0..frame.width {
            let d = frame.depth_at(x, cy);
            assert!((d - expected).abs() < 0.01, "column {x}: depth {d}");
        }
        // The wall's row span: from cy - f (H - h) / z to cy + f h / z.
        let f = cam.focal_length();
        let top = 48.0 - f * (2.5 - 1.25) / expected;
        let bottom = 48.0 + f * 1.25 / expected;
        for y in 0..frame.height {
            let yc = y as f32 + 0.5;
            let d = frame.depth_at(10, y);
            if yc > top + 0.5 && yc < bottom - 0.5 {
                assert!((d - expected).abs() < 0.01, "row {y}: depth {d}");
            } else if yc < top - 0.5 || yc > bottom + 0.5 {
                assert!(
                    d < expected - 0.01,
                    "row {y}: {d} should be floor or ceiling"
                );
            }
        }
        // Rotated pose, looking along +y at a wall along x: same depth.
        let mut scene = hall();
        scene.walls.push(wall((-8.0, 2.0), (8.0, 2.0), 1));
        let frame = camera(&scene)
            .render(Pose2::new(0.3, -0.5, std::f32::consts::FRAC_PI_2))
            .unwrap();
        for x in 0..frame.width {
            let d = frame.depth_at(x, 48);
            assert!((d - 2.45).abs() < 0.01, "column {x}: depth {d}");
        }
    }

    #[test]
    fn low_obstacle_shows_wall_above_it_and_its_top_face() {
        let mut scene = hall();
        scene.walls.push(wall_ahead(4.0, 0));
        scene.obstacles.push(Obstacle {
            kind: "table".into(),
            footprint: Footprint::Box {
                center: Vec2::new(2.0, 0.0),
                half_extents: Vec2::new(0.3, 0.4),
                yaw: 0.0,
            },
            height: 0.75,
            material: 4,
        });
        let cam = camera(&scene);
        let frame = cam.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        let f = cam.focal_length();
        let x = frame.width / 2;
        let near = 1.7; // front face of the box
        let far = 2.3; // back edge of its top
        let wall = 3.95;
        // Rows: the box front face spans heights 0..0.75 at z = 1.7.
        let row_at = |z: f32, v: f32| 48.0 + (1.25 - v) * f / z;
        let front_top = row_at(near, 0.75);
        let front_bottom = row_at(near, 0.0);
        let top_far = row_at(far, 0.75);
        let wall_top = row_at(wall, 2.5);
        let mut saw = [false; 3];
        for y in 0..frame.height {
            let yc = y as f32 + 0.5;
            let d = frame.depth_at(x, y);
            if yc > front_top + 0.5 && yc < front_bottom - 0.5 {
                assert!((d - near).abs() < 0.01, "row {y}: box front, depth {d}");
                saw[0] = true;
            } else if yc > top_far + 0.5 && yc < front_top - 0.5 {
                assert!(
                    d > near - 0.01 && d < far + 0.01,
                    "row {y}: box top, depth {d}"
                );
                saw[1] = true;
            } else if yc > wall_top + 0.5 && yc < top_far - 0.5 {
                assert!(
                    (d - wall).abs() < 0.01,
                    "row {y}: wall above the box, depth {d}"
                );
                saw[2] = true;
            }
        }
        assert_eq!(saw, [true; 3]);
        // Columns beside the box see the wall down to the floor line.
        let side = frame.depth_at(5, 60);
        assert!((side - wall).abs() < 0.02, "{side}");
        // The box's front face is blue, the wall above it is plaster.
        let front = frame.pixel(x, 70);
        let above = frame.pixel(x, 40);
        assert!(front[2] > front[0] + 40, "{front:?}");
        assert!(
            above[0] > 80 && above[0].abs_diff(above[2]) < 15,
            "{above:?}"
        );
    }

    #[test]
    fn cylinder_obstacle_depth() {
        let mut scene = hall();
        scene.walls.push(wall_ahead(5.0, 0));
        scene.obstacles.push(Obstacle {
            kind: "plant".into(),
            footprint: Footprint::Cylinder {
                center: Vec2::new(2.0, 0.0),
                radius: 0.25,
            },
            height: 2.5,
            material: 4,
        });
        let frame = camera(&scene).render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        // The centre column (planar depth at the central columns, off-axis by half a
        // pixel) meets the disc at about 1.75.
        let d = frame.depth_at(48, 48);
        assert!((d - 1.75).abs() < 0.01, "{d}");
        assert!((frame.depth_at(2, 48) - 4.95).abs() < 0.01);
    }

    fn mean_color(frame: &RgbdFrame, x0: usize, x1: usize, y0: usize, y1: usize) -> [f32; 3] {
        let mut sum = [0.0f32; 3];
        let mut n = 0.0;
        for y in y0..y1 {
            for x in x0..x1 {
                let p = frame.pixel(x, y);
                for c in 0..3 {
                    sum[c] += p[c] as f32;
                }
                n += 1.0;
            }
        }
        sum.map(|s| s / n)
    }

    #[test]
    fn different_materials_give_different_colours() {
        let mut a = hall();
        a.walls.push(wall_ahead(3.0, 0));
        let mut b = hall();
        b.walls.push(wall_ahead(3.0, 1));
        let pose = Pose2::new(0.0, 0.0, 0.0);
        let fa = camera(&a).render(pose).unwrap();
        let fb = camera(&b).render(pose).unwrap();
        let ma = mean_color(&fa, 0, 96, 40, 56);
        let mb = mean_color(&fb, 0, 96, 40, 56);
        let diff: f32 = ma.iter().zip(&mb).map(|(x, y)| (x - y).abs()).sum();
        assert!(diff > 60.0, "{ma:?} vs {mb:?}");
        // Bricks are red-dominant.
        assert!(mb[0] > mb[2] + 40.0, "{mb:?}");
        // Textures vary: the brick wall has more than one colour.
        let distinct: std::collections::HashSet<[u8; 3]> =
            (0..96).map(|x| fb.pixel(x, 45)).collect();
        assert!(distinct.len() > 2);
        // Every pattern renders without panicking and shows on the wall.
        for m in 0..a.materials.len() {
            let mut s = hall();
            s.walls.push(wall_ahead(3.0, m));
            s.default_floor_material = m;
            s.ceiling_material = m;
            let f = camera(&s).render(pose).unwrap();
            assert!(f.depth.iter().all(|d| d.is_finite() && *d > 0.0));
        }
    }

    #[test]
    fn posters_rooms_and_caps_are_drawn() {
        let mut scene = hall();
        let mut w = wall_ahead(3.0, 0);
        w.cap_material = Some(4);
        scene.walls.push(w);
        scene.posters.push(Poster {
            wall: 0,
            center: Vec2::new(3.0, 0.0),
            normal: Vec2::new(-1.0, 0.0),
            width: 1.0,
            bottom: 1.0,
            top: 1.8,
            material: 5,
        });
        // A tiled room on the left half of the floor.
        scene.rooms.push(Room {
            name: "left".into(),
            polygon: vec![
                Vec2::new(-10.0, 0.0),
                Vec2::new(10.0, 0.0),
                Vec2::new(10.0, 10.0),
                Vec2::new(-10.0, 10.0),
            ],
            floor_material: 6,
        });
        let cam = camera(&scene);
        let frame = cam.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        let plain = hall_with_wall();
        let base = plain.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        // The poster (1 m wide at 2.95 m: columns 48 +- 16) changes the wall centre.
        let diff = |x: usize, y: usize| {
            let (p, q) = (frame.pixel(x, y), base.pixel(x, y));
            (0..3)
                .map(|c| (p[c] as i32 - q[c] as i32).abs())
                .sum::<i32>()
        };
        // Height 1.4 m at z = 2.95 is row 48 - 0.15 * 48 / 2.95 = 45.6.
        assert!((40..56).any(|x| diff(x, 45) > 30));
        // Outside the poster the wall is unchanged.
        assert_eq!(diff(5, 45), 0);
        // Floor: left half (y > 0, image left) tiled, right half oak.
        let left = mean_color(&frame, 0, 30, 85, 96);
        let right = mean_color(&frame, 66, 96, 85, 96);
        assert!((left[2] - right[2]).abs() > 30.0, "{left:?} {right:?}");
        // The wall's end faces use the cap material: look at the end at y = 8.
        let frame = cam
            .render(Pose2::new(3.0, 9.5, -std::f32::consts::FRAC_PI_2))
            .unwrap();
        let c = frame.pixel(48, 48);
        assert!((frame.depth_at(48, 48) - 1.45).abs() < 0.01);
        assert!(c[2] > c[0] + 40, "{c:?}");
    }

    fn hall_with_wall() -> Camera {
        let mut scene = hall();
        scene.walls.push(wall_ahead(3.0, 0));
        camera(&scene)
    }

    #[test]
    fn noise_is_reproducible_and_clean_rendering_deterministic() {
        let mut scene = hall();
        scene.walls.push(wall_ahead(3.0, 1));
        let pose = Pose2::new(0.1, 0.2, 0.3);
        let clean = camera(&scene);
        let a = clean.render(pose).unwrap();
        let b = clean.render(pose).unwrap();
        assert_eq!(a, b);
        let mut reused = RgbdFrame::new(3, 3, 1.0);
        clean.render_into(pose, &mut reused).unwrap();
        assert_eq!(a, reused);
        // Without configured noise, render_noisy is the clean render.
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert_eq!(clean.render_noisy(pose, &mut rng).unwrap(), a);

        let config = CameraConfig {
            noise: Some(CameraNoise {
                rgb_std: 8.0,
                depth_std: 0.02,
            }),
            ..CameraConfig::default()
        };
        let noisy = Camera::new(&scene, config).unwrap();
        let n1 = noisy
            .render_noisy(pose, &mut ChaCha8Rng::seed_from_u64(42))
            .unwrap();
        let n2 = noisy
            .render_noisy(pose, &mut ChaCha8Rng::seed_from_u64(42))
            .unwrap();
        let n3 = noisy
            .render_noisy(pose, &mut ChaCha8Rng::seed_from_u64(43))
            .unwrap();
        assert_eq!(n1, n2);
        assert_ne!(n1, n3);
        assert_ne!(n1, a);
        // Roughly the configured spread.
        let rgb_err: f32 = n1
            .rgb
            .iter()
            .zip(&a.rgb)
            .map(|(x, y)| (*x as f32 - *y as f32).powi(2))
            .sum::<f32>()
            / a.rgb.len() as f32;
        assert!(
            rgb_err.sqrt() > 5.0 && rgb_err.sqrt() < 10.0,
            "{}",
            rgb_err.sqrt()
        );
        assert!(n1.depth.iter().all(|d| (0.0..=10.0).contains(d)));
    }

    #[test]
    fn bad_poses_and_configs_are_errors() {
        let mut scene = hall();
        scene.walls.push(wall_ahead(3.0, 1));
        let cam = camera(&scene);
        assert!(matches!(
            cam.render(Pose2::new(f32::NAN, 0.0, 0.0)),
            Err(WorldError::NonFinite { .. })
        ));
        assert!(cam.render(Pose2::new(0.0, 0.0, f32::INFINITY)).is_err());
        let mut frame = cam.new_frame();
        assert!(
            cam.render_into(Pose2::new(0.0, f32::NAN, 0.0), &mut frame)
                .is_err()
        );
        for config in [
            CameraConfig {
                width: 0,
                ..Default::default()
            },
            CameraConfig {
                height: 0,
                ..Default::default()
            },
            CameraConfig {
                hfov_deg: 0.0,
                ..Default::default()
            },
            CameraConfig {
                hfov_deg: 180.0,
                ..Default::default()
            },
            CameraConfig {
                hfov_deg: f32::NAN,
                ..Default::default()
            },
            CameraConfig {
                height_m: 3.0,
                ..Default::default()
            },
            CameraConfig {
                max_depth: -1.0,
                ..Default::default()
            },
            CameraConfig {
                noise: Some(CameraNoise {
                    rgb_std: -1.0,
                    depth_std: 0.0,
                }),
                ..Default::default()
            },
        ] {
            assert!(
                matches!(
                    Camera::new(&scene, config),
                    Err(WorldError::InvalidConfig { .. })
                ),
                "{config:?}"
            );
        }
        // Non-square images and other fields of view work.
        let wide = Camera::new(
            &scene,
            CameraConfig {
                width: 160,
                height: 90,
                hfov_deg: 120.0,
                ..Default::default()
            },
        )
        .unwrap();
        let f = wide.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        assert_eq!(f.rgb.len(), 160 * 90 * 3);
        assert!((f.depth_at(80, 45) - 2.95).abs() < 0.01);
        // Odd sizes (a horizon row), poses inside a wall or outside the scene: no panic,
        // finite depth within range.
        let odd = Camera::new(
            &scene,
            CameraConfig {
                width: 33,
                height: 17,
                hfov_deg: 1.0,
                ..Default::default()
            },
        )
        .unwrap();
        for pose in [
            Pose2::new(0.0, 0.0, 0.0),
            Pose2::new(3.0, 0.0, 0.4),
            Pose2::new(50.0, -30.0, 2.0),
        ] {
            for cam in [&odd, &cam] {
                let f = cam.render(pose).unwrap();
                assert!(f.depth.iter().all(|d| (0.0..=10.0).contains(d)), "{pose:?}");
            }
        }
    }

    #[test]
    fn config_serde_defaults() {
        let c: CameraConfig = serde_json::from_str("{\"width\": 64}").unwrap();
        assert_eq!(c.width, 64);
        assert_eq!(c.height, 96);
        assert_eq!(c.hfov_deg, 90.0);
        assert_eq!(c.height_m, 1.25);
        assert_eq!(c.max_depth, 10.0);
        assert!(c.noise.is_none());
        let back: CameraConfig = serde_json::from_str(&serde_json::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
        assert!((CameraConfig::default().focal_length() - 48.0).abs() < 1e-4);
        assert!((CameraConfig::default().vfov_deg() - 90.0).abs() < 1e-3);
    }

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

    #[test]
    fn camera_is_send_and_sync() {
        fn check<T: Send + Sync>() {}
        check::<Camera>();
        check::<RgbdFrame>();
    }

    /// A furnished apartment of about 10 x 8 m: four rooms, doorways, furniture, posters.
    pub(crate) fn apartment() -> Scene {
        let mut s = hall();
        s.bounds = Bounds {
            min: Vec2::new(0.0, 0.0),
            max: Vec2::new(10.0, 8.0),
        };
        s.materials.push(material(
            "green",
            [70, 140, 80],
            [50, 100, 60],
            Pattern::Speckle { size: 0.1 },
        ));
        s.materials.push(material(
            "wood",
            [120, 80, 50],
            [90, 60, 35],
            Pattern::Planks { width: 0.1 },
        ));
        s.materials.push(material(
            "stripes",
            [180, 170, 140],
            [150, 140, 110],
            Pattern::Stripes {
                period: 0.3,
                vertical: true,
            },
        ));
        s.materials.push(material(
            "poster2",
            [60, 150, 200],
            [20, 20, 20],
            Pattern::Painting { seed: 99 },
        ));
        let w = |a: (f32, f32), b: (f32, f32), m: usize| wall(a, b, m);
        s.walls = vec![
            // Outer walls.
            w((0.0, 0.0), (10.0, 0.0), 0),
            w((10.0, 0.0), (10.0, 8.0), 0),
            w((10.0, 8.0), (0.0, 8.0), 1),
            w((0.0, 8.0), (0.0, 0.0), 9),
            // Interior wall at x = 5 with a door at y in (3, 4).
            w((5.0, 0.0), (5.0, 3.0), 9),
            w((5.0, 4.0), (5.0, 8.0), 9),
            // Interior wall at y = 4 on the left with a door at x in (2, 3).
            w((0.0, 4.0), (2.0, 4.0), 0),
            w((3.0, 4.0), (5.0, 4.0), 0),
            // Interior wall at y = 5 on the right with a door at x in (7, 8).
            w((5.0, 5.0), (7.0, 5.0), 1),
            w((8.0, 5.0), (10.0, 5.0), 1),
        ];
        for wall in &mut s.walls[4..] {
            wall.cap_material = Some(8);
        }
        let boxed = |c: (f32, f32), h: (f32, f32), yaw: f32, height: f32, m: usize| Obstacle {
            kind: "box".into(),
            footprint: Footprint::Box {
                center: Vec2::new(c.0, c.1),
                half_extents: Vec2::new(h.0, h.1),
                yaw,
            },
            height,
            material: m,
        };
        let disc = |c: (f32, f32), r: f32, height: f32, m: usize| Obstacle {
            kind: "plant".into(),
            footprint: Footprint::Cylinder {
                center: Vec2::new(c.0, c.1),
                radius: r,
            },
            height,
            material: m,
        };
        s.obstacles = vec![
            boxed((1.5, 1.5), (0.6, 0.4), 0.2, 0.75, 8),
            boxed((4.3, 0.5), (0.5, 0.25), 0.0, 1.9, 4),
            boxed((0.4, 3.0), (0.3, 0.8), 0.0, 0.9, 8),
            disc((3.5, 2.5), 0.25, 1.1, 7),
            boxed((7.5, 2.0), (1.0, 0.45), 0.0, 0.45, 4),
            boxed((9.5, 3.5), (0.3, 0.6), 0.0, 2.5, 8),
            disc((6.0, 1.0), 0.3, 0.5, 7),
            boxed((2.0, 6.5), (0.8, 0.5), -0.3, 0.75, 8),
            disc((4.5, 7.5), 0.2, 1.4, 7),
            boxed((0.5, 7.0), (0.35, 0.35), 0.0, 0.5, 4),
            boxed((7.0, 7.0), (1.0, 0.5), 0.0, 0.6, 9),
            disc((9.5, 7.5), 0.25, 1.6, 7),
            boxed((6.0, 6.0), (0.3, 0.3), 0.6, 1.0, 4),
            boxed((8.5, 6.2), (0.4, 0.4), 0.0, 0.75, 8),
        ];
        let rect = |x0: f32, y0: f32, x1: f32, y1: f32| {
            vec![
                Vec2::new(x0, y0),
                Vec2::new(x1, y0),
                Vec2::new(x1, y1),
                Vec2::new(x0, y1),
            ]
        };
        s.rooms = vec![
            Room {
                name: "living".into(),
                polygon: rect(0.0, 0.0, 5.0, 4.0),
                floor_material: 2,
            },
            Room {
                name: "kitchen".into(),
                polygon: rect(5.0, 0.0, 10.0, 5.0),
                floor_material: 6,
            },
            Room {
                name: "bedroom".into(),
                polygon: rect(0.0, 4.0, 5.0, 8.0),
                floor_material: 8,
            },
            Room {
                name: "study".into(),
                polygon: rect(5.0, 5.0, 10.0, 8.0),
                floor_material: 2,
            },
        ];
        s.posters = vec![
            Poster {
                wall: 0,
                center: Vec2::new(2.5, 0.0),
                normal: Vec2::new(0.0, 1.0),
                width: 1.2,
                bottom: 1.0,
                top: 1.8,
                material: 5,
            },
            Poster {
                wall: 1,
                center: Vec2::new(10.0, 2.5),
                normal: Vec2::new(-1.0, 0.0),
                width: 0.8,
                bottom: 1.1,
                top: 1.9,
                material: 10,
            },
            Poster {
                wall: 5,
                center: Vec2::new(5.0, 6.0),
                normal: Vec2::new(-1.0, 0.0),
                width: 1.0,
                bottom: 0.9,
                top: 1.7,
                material: 10,
            },
        ];
        s
    }

    /// Development timing: `cargo test -p roamflow-world --release camera_speed --
    /// --ignored --nocapture`. Prints frames per second; asserts nothing about time.
    #[test]
    #[ignore = "timing; run by hand with --nocapture"]
    fn camera_speed() {
        let scene = apartment();
        let start = std::time::Instant::now();
        let cam = camera(&scene);
        println!(
            "Camera::new (apartment, {} materials, {} posters): {:.2} ms",
            scene.materials.len(),
            scene.posters.len(),
            start.elapsed().as_secs_f64() * 1e3
        );
        // Free points on a grid over the whole apartment, with varied headings.
        let collision = crate::collision::CollisionWorld::new(scene.solids());
        let poses: Vec<Pose2> = (0..40)
            .flat_map(|i| (0..32).map(move |j| (i, j)))
            .map(|(i, j)| Vec2::new(0.125 + 0.25 * i as f32, 0.125 + 0.25 * j as f32))
            .filter(|p| collision.is_free(*p, 0.2))
            .enumerate()
            .map(|(k, p)| Pose2::new(p.x, p.y, k as f32 * 2.39996))
            .collect();
        assert!(poses.len() > 200);
        let mut frame = cam.new_frame();
        for p in &poses {
            cam.render_into(*p, &mut frame).unwrap();
        }
        // CPU time of this thread (Linux), which other processes on a busy machine do
        // not inflate; wall time as a fallback.
        let cpu_ns = || {
            std::fs::read_to_string("/proc/thread-self/schedstat")
                .ok()
                .and_then(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        };
        let mut wall = Vec::new();
        let mut cpu = Vec::new();
        for _ in 0..7 {
            let n = 4000;
            let start = std::time::Instant::now();
            let c0 = cpu_ns();
            for k in 0..n {
                cam.render_into(poses[k % poses.len()], &mut frame).unwrap();
            }
            wall.push(n as f64 / start.elapsed().as_secs_f64());
            if let (Some(a), Some(b)) = (c0, cpu_ns()) {
                cpu.push(n as f64 / ((b - a) as f64 * 1e-9));
            }
        }
        for (what, rates) in [("wall", &mut wall), ("cpu", &mut cpu)] {
            if rates.is_empty() {
                continue;
            }
            rates.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let median = rates[rates.len() / 2];
            println!(
                "camera 96x96 ({what} time): median {median:.0} frames/s ({:.1} us/frame), \
                 runs {:?}",
                1e6 / median,
                rates.iter().map(|r| r.round()).collect::<Vec<_>>()
            );
        }
    }

    /// Writes a look-at picture: `cargo test ... camera_snapshot -- --ignored`.
    #[test]
    #[ignore = "writes camera_check*.png to the temp folder for a person to look at"]
    fn camera_snapshot() {
        let scene = apartment();
        let cam = Camera::new(
            &scene,
            CameraConfig {
                width: 256,
                height: 256,
                ..Default::default()
            },
        )
        .unwrap();
        let poses = [
            Pose2::new(0.6, 0.6, 0.75),
            Pose2::new(4.2, 3.0, 0.0),
            Pose2::new(6.5, 3.0, -0.6),
            Pose2::new(2.5, 5.5, 1.2),
        ];
        let frames: Vec<RgbdFrame> = poses.iter().map(|p| cam.render(*p).unwrap()).collect();
        // One mosaic: RGB on top, depth below.
        let (w, h) = (256u32, 256u32);
        let mut mosaic = image::RgbImage::new(w * poses.len() as u32, 2 * h);
        for (k, f) in frames.iter().enumerate() {
            let rgb = f.to_rgb_image();
            let depth = f.depth_visualisation();
            for y in 0..h {
                for x in 0..w {
                    mosaic.put_pixel(k as u32 * w + x, y, *rgb.get_pixel(x, y));
                    let g = depth.get_pixel(x, y).0[0];
                    mosaic.put_pixel(k as u32 * w + x, h + y, image::Rgb([g, g, g]));
                }
            }
        }
        mosaic
            .save(std::env::temp_dir().join("camera_check_mosaic.png"))
            .unwrap();
        frames[0]
            .save_rgb_png(std::env::temp_dir().join("camera_check.png"))
            .unwrap();
        camera(&scene)
            .render(poses[0])
            .unwrap()
            .save_rgb_png(std::env::temp_dir().join("camera_check_96.png"))
            .unwrap();
        frames[0]
            .save_depth_png(std::env::temp_dir().join("camera_check_depth.png"))
            .unwrap();
    }

    #[test]
    fn pngs_are_written() {
        let cam = hall_with_wall();
        let frame = cam.render(Pose2::new(0.0, 0.0, 0.0)).unwrap();
        let dir = std::env::temp_dir();
        let rgb = dir.join(format!("roamflow_camera_rgb_{}.png", std::process::id()));
        let depth = dir.join(format!("roamflow_camera_depth_{}.png", std::process::id()));
        frame.save_rgb_png(&rgb).unwrap();
        frame.save_depth_png(&depth).unwrap();
        let back = image::open(&rgb).unwrap().to_rgb8();
        assert_eq!(back.as_raw(), &frame.rgb);
        let grey = image::open(&depth).unwrap().to_luma8();
        // Near (floor at the bottom row) is brighter than the wall.
        assert!(grey.get_pixel(48, 95).0[0] > grey.get_pixel(48, 48).0[0]);
        let _ = std::fs::remove_file(rgb);
        let _ = std::fs::remove_file(depth);
        let bad = frame.save_rgb_png("/nonexistent-dir/x.png");
        assert!(matches!(
            bad,
            Err(WorldError::Io { .. } | WorldError::Image { .. })
        ));
    }
}
