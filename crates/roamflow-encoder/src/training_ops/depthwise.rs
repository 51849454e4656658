//! Depthwise convolution (one filter per channel, square kernel, "same"-style symmetric
//! padding, no dilation) on NCHW `f32` planes: forward, input gradient and weight gradient.
//!
//! The planes of late EfficientNet stages are 2 to 16 pixels wide, too narrow for SIMD
//! along a row, while their channels number in the hundreds: so each image is turned
//! channels-last (`[h, w, c]`) and the kernels run with channels in the SIMD lanes, as
//! oneDNN does. Rayon shares the images between threads; each image's results are written
//! by one thread in a fixed order and per-image weight gradients are summed in batch order,
//! so results do not depend on the thread count.

use rayon::prelude::*;

use crate::kernels::{self, Window, madd};

/// The geometry of one depthwise convolution over `[b, c, h, w]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Depthwise {
    pub batch: usize,
    pub channels: usize,
    pub h: usize,
    pub w: usize,
    pub kernel: usize,
    pub stride: usize,
    pub pad: usize,
}

impl Depthwise {
    /// The square window of one axis.
    fn window(&self) -> Window {
        Window {
            kernel: self.kernel,
            stride: self.stride,
            pad: self.pad,
        }
    }

    /// Output height and width.
    pub(crate) fn out_hw(&self) -> (usize, usize) {
        let window = self.window();
        (window.out(self.h), window.out(self.w))
    }

    fn plane_in(&self) -> usize {
        self.h * self.w
    }

    fn plane_out(&self) -> usize {
        let (ho, wo) = self.out_hw();
        ho * wo
    }

    /// Images a rayon task takes at least: about 64k multiply-adds, so that the late layers'
    /// small images do not pay a task each.
    fn min_images(&self) -> usize {
        (65_536 / (self.channels * self.plane_out() * self.kernel * self.kernel).max(1)).max(1)
    }
}

/// `src` (`[rows, cols]`) transposed into `dst` (`[cols, rows]`), in tiles of 8 x 8 so that
/// both sides are read and written a cache line at a time.
fn transpose(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    const T: usize = 8;
    let (src, dst) = (&src[..rows * cols], &mut dst[..rows * cols]);
    let (rows8, cols8) = (rows - rows % T, cols - cols % T);
    for r0 in (0..rows8).step_by(T) {
        for c0 in (0..cols8).step_by(T) {
            // A whole tile: fixed trip counts, which the compiler unrolls into shuffles.
            let mut tile = [[0.0f32; T]; T];
            for (i, row) in tile.iter_mut().enumerate() {
                row.copy_from_slice(&src[(r0 + i) * cols + c0..][..T]);
            }
            for j in 0..T {
                let out = &mut dst[(c0 + j) * rows + r0..][..T];
                for i in 0..T {
                    out[i] = tile[i][j];
                }
            }
        }
    }
    // The ragged edges, walking `dst` in order: the columns right of the whole tiles, then
    // the rows below them (for the late layers' 2x2 and 4x4 planes, all of it).
    for c in cols8..cols {
        for (r, d) in dst[c * rows..(c + 1) * rows].iter_mut().enumerate() {
            *d = src[r * cols + c];
        }
    }
    for c in 0..cols8 {
        for (r, d) in dst[c * rows + rows8..(c + 1) * rows].iter_mut().enumerate() {
            *d = src[(rows8 + r) * cols + c];
        }
    }
}

/// Calls `f(output_pixel, input_pixel, tap)` for every tap of every output pixel that reads
/// inside the image (pixels are row-major indices, taps `ky * k + kx`).
#[inline(always)]
fn each_tap(g: Depthwise, mut f: impl FnMut(usize, usize, usize)) {
    let window = g.window();
    let (ho, wo) = g.out_hw();
    for oy in 0..ho {
        let (ky0, ky1, y0) = window.taps(oy, g.h);
        for ox in 0..wo {
            let (kx0, kx1, x0) = window.taps(ox, g.w);
            for ky in ky0..ky1 {
                let iy = (y0 + ky as isize) as usize;
                for kx in kx0..kx1 {
                    let ix = (x0 + kx as isize) as usize;
                    f(oy * wo + ox, iy * g.w + ix, ky * g.kernel + kx);
                }
            }
        }
    }
}

simd_kernel! {
    /// One image's input gradient, channels-last: each output pixel's gradient (`dy`,
    /// `[ho, wo, c]`) scattered onto the inputs its taps read (`dx`, `[h, w, c]`, zeroed by
    /// the caller), with `weight` as `[k * k, c]`.
    fn input_grad_image<FMA>(dy: &[f32], weight: &[f32], g: Depthwise, dx: &mut [f32]) {
        let c = g.channels;
        each_tap(g, |out, inp, tap| {
            let src = &dy[out * c..][..c];
            let t = &weight[tap * c..][..c];
            for ((d, &v), &tv) in dx[inp * c..][..c].iter_mut().zip(src).zip(t) {
                *d = madd::<FMA>(v, tv, *d);
            }
        });
    }
}

simd_kernel! {
    /// One image's weight gradient, channels-last, added to `dw` (`[k * k, c]`):
    /// `dw[tap, :] += sum_pixels dy[oy, ox, :] * x[iy, ix, :]`.
    fn weight_grad_image<FMA>(x: &[f32], dy: &[f32], g: Depthwise, dw: &mut [f32]) {
        let c = g.channels;
        each_tap(g, |out, inp, tap| {
            let d = &dy[out * c..][..c];
            let src = &x[inp * c..][..c];
            for ((a, &dv), &xv) in dw[tap * c..][..c].iter_mut().zip(d).zip(src) {
                *a = madd::<FMA>(dv, xv, *a);
            }
        });
    }
}

/// `weight` (`[c, 1, k, k]`) as `[k * k, c]`.
fn taps_by_channel(weight: &[f32], g: Depthwise) -> Vec<f32> {
    let kk = g.kernel * g.kernel;
    let mut t = vec![0.0; kk * g.channels];
    transpose(&weight[..g.channels * kk], g.channels, kk, &mut t);
    t
}

thread_local! {
    /// Per-thread channels-last buffers, reused across images and calls: every use
    /// overwrites what it reads (or clears it), so there is no fresh allocation and page
    /// clearing per image.
    static SCRATCH: std::cell::RefCell<[Vec<f32>; 3]> = const { std::cell::RefCell::new([Vec::new(), Vec::new(), Vec::new()]) };
}

/// Runs `f` on three scratch buffers of the given lengths (contents unspecified).
fn with_scratch<R>(lens: [usize; 3], f: impl FnOnce(&mut [f32], &mut [f32], &mut [f32]) -> R) -> R {
    SCRATCH.with(|s| {
        let mut s = s.borrow_mut();
        for (buf, &len) in s.iter_mut().zip(&lens) {
            if buf.len() < len {
                buf.resize(len, 0.0);
            }
        }
        let [a, b, c] = &mut *s;
        f(&mut a[..lens[0]], &mut b[..lens[1]], &mut c[..lens[2]])
    })
}

/// Forward pass: `x` is `[b, c, h, w]`, `weight` `[c, 1, k, k]`; returns `[b, c, ho, wo]`.
/// Each image is turned channels-last, convolved by the inference kernel (channels in the
/// SIMD lanes) and turned back.
pub(crate) fn forward(x: &[f32], weight: &[f32], g: Depthwise) -> Vec<f32> {
    let (pin, pout, c) = (g.plane_in(), g.plane_out(), g.channels);
    let taps = taps_by_channel(weight, g);
    let zeros = vec![0.0; c];
    let window = g.window();
    let mut out = vec![0.0f32; g.batch * c * pout];
    out.par_chunks_mut(c * pout)
        .with_min_len(g.min_images())
        .enumerate()
        .for_each(|(b, image_out)| {
            with_scratch([pin * c, pout * c, c], |xt, yt, sums| {
                transpose(&x[b * c * pin..(b + 1) * c * pin], c, pin, xt);
                sums.fill(0.0);
                kernels::depthwise(xt, g.h, g.w, window, &taps, &zeros, 0, false, yt, sums);
                transpose(yt, pout, c, image_out);
            })
        });
    out
}

/// The gradients of [`forward`] given `dy` (`[b, c, ho, wo]`): with respect to the input
/// (`[b, c, h, w]`) when `input`, and to the weight (`[c, 1, k, k]`) when `weight_grad`.
/// Each image is turned channels-last once for both. Per-image weight gradients are summed
/// in batch order, so the result does not depend on the thread count.
pub(crate) fn backward(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    g: Depthwise,
    input: bool,
    weight_grad: bool,
) -> (Option<Vec<f32>>, Option<Vec<f32>>) {
    let (pin, pout, c) = (g.plane_in(), g.plane_out(), g.channels);
    let kk = g.kernel * g.kernel;
    let taps = taps_by_channel(weight, g);
    let mut dx = vec![0.0f32; if input { g.batch * c * pin } else { 0 }];
    let mut parts = vec![0.0f32; if weight_grad { g.batch * kk * c } else { 0 }];
    let image = |b: usize, image_dx: Option<&mut [f32]>, part: Option<&mut [f32]>| {
        with_scratch([pout * c, pin * c, pin * c], |dyt, dxt, xt| {
            transpose(&dy[b * c * pout..(b + 1) * c * pout], c, pout, dyt);
            if let Some(image_dx) = image_dx {
                dxt.fill(0.0);
                input_grad_image(dyt, &taps, g, dxt);
                transpose(dxt, pin, c, image_dx);
            }
            if let Some(part) = part {
                transpose(&x[b * c * pin..(b + 1) * c * pin], c, pin, xt);
                weight_grad_image(xt, dyt, g, part);
            }
        })
    };
    match (input, weight_grad) {
        (true, true) => dx
            .par_chunks_mut(c * pin)
            .zip(parts.par_chunks_mut(kk * c))
            .with_min_len(g.min_images())
            .enumerate()
            .for_each(|(b, (d, p))| image(b, Some(d), Some(p))),
        (true, false) => dx
            .par_chunks_mut(c * pin)
            .with_min_len(g.min_images())
            .enumerate()
            .for_each(|(b, d)| image(b, Some(d), None)),
        (false, true) => parts
            .par_chunks_mut(kk * c)
            .with_min_len(g.min_images())
            .enumerate()
            .for_each(|(b, p)| image(b, None, Some(p))),
        (false, false) => {}
    }
    let dw = weight_grad.then(|| {
        let mut total = vec![0.0f32; kk * c];
        for part in parts.chunks_exact(kk * c) {
            for (t, v) in total.iter_mut().zip(part) {
                *t += v;
            }
        }
        let mut dw = vec![0.0f32; c * kk];
        transpose(&total, kk, c, &mut dw);
        dw
    });
    (input.then_some(dx), dw)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition, one output at a time.
    fn direct(x: &[f32], weight: &[f32], g: Depthwise) -> Vec<f32> {
        let (ho, wo) = g.out_hw();
        let k = g.kernel;
        let mut out = vec![0.0; g.batch * g.channels * ho * wo];
        for b in 0..g.batch {
            for c in 0..g.channels {
                for oy in 0..ho {
                    for ox in 0..wo {
                        let mut s = 0.0;
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * g.stride + ky) as isize - g.pad as isize;
                                let ix = (ox * g.stride + kx) as isize - g.pad as isize;
                                if iy >= 0 && ix >= 0 && (iy as usize) < g.h && (ix as usize) < g.w
                                {
                                    let xi = ((b * g.channels + c) * g.h + iy as usize) * g.w
                                        + ix as usize;
                                    s += x[xi] * weight[c * k * k + ky * k + kx];
                                }
                            }
                        }
                        out[((b * g.channels + c) * ho + oy) * wo + ox] = s;
                    }
                }
            }
        }
        out
    }

    #[test]
    fn transpose_by_hand() {
        for &(rows, cols) in &[(1, 1), (3, 5), (8, 8), (9, 17), (16, 4), (24, 40)] {
            let src: Vec<f32> = (0..rows * cols).map(|i| i as f32).collect();
            let mut dst = vec![-1.0; rows * cols];
            transpose(&src, rows, cols, &mut dst);
            for r in 0..rows {
                for c in 0..cols {
                    assert_eq!(
                        dst[c * rows + r],
                        src[r * cols + c],
                        "{rows}x{cols} at {r},{c}"
                    );
                }
            }
        }
    }

    #[test]
    fn forward_matches_the_definition() {
        for &(h, w, k, s) in &[
            (7, 5, 3, 1),
            (7, 5, 3, 2),
            (9, 6, 5, 1),
            (9, 6, 5, 2),
            (1, 1, 5, 2),
            (2, 3, 5, 1),
        ] {
            let g = Depthwise {
                batch: 2,
                channels: 3,
                h,
                w,
                kernel: k,
                stride: s,
                pad: (k - 1) / 2,
            };
            let x: Vec<f32> = (0..2 * 3 * h * w)
                .map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.1)
                .collect();
            let wt: Vec<f32> = (0..3 * k * k)
                .map(|i| ((i * 13 % 7) as f32 - 3.0) * 0.2)
                .collect();
            let want = direct(&x, &wt, g);
            let got = forward(&x, &wt, g);
            for (a, b) in want.iter().zip(&got) {
                assert!((a - b).abs() < 1e-5, "{h}x{w} k{k} s{s}: {a} vs {b}");
            }
        }
    }
}
