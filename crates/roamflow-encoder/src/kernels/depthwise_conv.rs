//! The depthwise convolution (+ SiLU) on channels-last activations, with the per-channel
//! output sums for squeeze-excitation: the portable build and the dispatch to the AVX2
//! kernel.

use super::Window;
#[cfg(target_arch = "x86_64")]
use super::avx2;
use super::simd::{madd, silu};

simd_kernel! {
    /// The portable build of [`depthwise`].
    fn depthwise_portable<FMA>(
        input: &[f32],
        h: usize,
        w: usize,
        window: Window,
        weight: &[f32],
        bias: &[f32],
        oy0: usize,
        act: bool,
        out: &mut [f32],
        sums: &mut [f32],
    ) {
        let c = bias.len();
        let k = window.kernel;
        let wo = window.out(w);
        for (i, out_row) in out.chunks_exact_mut(wo * c).enumerate() {
            let (ky0, ky1, y0) = window.taps(oy0 + i, h);
            for (ox, acc) in out_row.chunks_exact_mut(c).enumerate() {
                let (kx0, kx1, x0) = window.taps(ox, w);
                acc.copy_from_slice(bias);
                for ky in ky0..ky1 {
                    let iy = (y0 + ky as isize) as usize;
                    for kx in kx0..kx1 {
                        let ix = (x0 + kx as isize) as usize;
                        let src = &input[(iy * w + ix) * c..][..c];
                        let tap = &weight[(ky * k + kx) * c..][..c];
                        for ((a, &x), &t) in acc.iter_mut().zip(src).zip(tap) {
                            *a = madd::<FMA>(x, t, *a);
                        }
                    }
                }
                for (a, s) in acc.iter_mut().zip(sums.iter_mut()) {
                    let v = if act { silu::<FMA>(*a) } else { *a };
                    *a = v;
                    *s += v;
                }
            }
        }
    }
}

/// Depthwise convolution of `input` (`[h, w, c]`) with `weight` (`[k * k, c]`, taps
/// row-major) and `bias` (`[c]`), followed by SiLU when `act`: output rows `oy0..` into
/// `out` (`[rows, wo, c]`, as many whole rows as it holds, at most `ho - oy0`); the
/// outputs' per-channel sums are added to `sums` (for squeeze-excitation).
#[allow(clippy::too_many_arguments)]
pub(crate) fn depthwise(
    input: &[f32],
    h: usize,
    w: usize,
    window: Window,
    weight: &[f32],
    bias: &[f32],
    oy0: usize,
    act: bool,
    out: &mut [f32],
    sums: &mut [f32],
) {
    let c = bias.len();
    let (ho, wo) = (window.out(h), window.out(w));
    let rows = out.len() / (wo * c).max(1);
    assert!(
        input.len() >= h * w * c
            && weight.len() >= window.kernel * window.kernel * c
            && oy0 + rows <= ho
            && sums.len() >= c,
        "depthwise buffers too short"
    );
    let out = &mut out[..rows * wo * c];
    #[cfg(target_arch = "x86_64")]
    if c > 0 && c.is_multiple_of(8) && avx2::available() {
        // SAFETY: the CPU has AVX2 and FMA; the buffers hold the extents checked above.
        unsafe { avx2::depthwise(input, h, w, window, weight, bias, oy0, act, out, sums) };
        return;
    }
    depthwise_portable(input, h, w, window, weight, bias, oy0, act, out, sums);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testing::{close, wave};

    #[test]
    fn depthwise_paths_agree_with_direct_sum() {
        // 40 channels: one 32-wide block and one 8-wide one on AVX2; 12: the portable path.
        for (c, k, stride, h, w) in [(40, 3, 1, 5, 6), (40, 5, 2, 7, 4), (12, 3, 2, 4, 5)] {
            let window = Window::same(k, stride);
            let (ho, wo) = (window.out(h), window.out(w));
            let input = wave(h * w * c, 0.1);
            let weight = wave(k * k * c, 0.7);
            let bias = wave(c, 1.3);
            let mut out = vec![0.0; ho * wo * c];
            let mut sums = vec![0.5; c];
            // In two calls: the first output row, then the rest.
            let (first, rest) = out.split_at_mut(wo * c);
            depthwise(
                &input, h, w, window, &weight, &bias, 0, true, first, &mut sums,
            );
            depthwise(
                &input, h, w, window, &weight, &bias, 1, true, rest, &mut sums,
            );
            // The definition, term by term.
            let mut want = vec![0.0; ho * wo * c];
            let mut want_sums = vec![0.5; c];
            for oy in 0..ho {
                for ox in 0..wo {
                    for ch in 0..c {
                        let mut acc = bias[ch] as f64;
                        for ky in 0..k {
                            for kx in 0..k {
                                let iy = (oy * stride + ky) as isize - window.pad as isize;
                                let ix = (ox * stride + kx) as isize - window.pad as isize;
                                if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                                    continue;
                                }
                                let x = input[((iy as usize) * w + ix as usize) * c + ch];
                                acc += x as f64 * weight[(ky * k + kx) * c + ch] as f64;
                            }
                        }
                        let v = (acc / (1.0 + (-acc).exp())) as f32;
                        want[(oy * wo + ox) * c + ch] = v;
                        want_sums[ch] += v;
                    }
                }
            }
            close(&out, &want);
            close(&sums, &want_sums);
        }
    }
}
