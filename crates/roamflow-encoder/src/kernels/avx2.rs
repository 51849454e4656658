//! Hand-written AVX2 + FMA kernels where the vectoriser does badly (it spills the
//! depthwise accumulators to the stack) or where an approximate reciprocal beats `vdivps`.

use super::Window;
use std::arch::x86_64::*;

pub(super) fn available() -> bool {
    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
}

/// Eight lanes of [`super::exp_fast`](super::simd::exp_fast).
#[inline(always)]
unsafe fn exp8(x: __m256) -> __m256 {
    unsafe {
        let x = _mm256_min_ps(
            _mm256_max_ps(x, _mm256_set1_ps(-87.0)),
            _mm256_set1_ps(88.0),
        );
        let n = _mm256_round_ps::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
            _mm256_mul_ps(x, _mm256_set1_ps(std::f32::consts::LOG2_E)),
        );
        let r = _mm256_fmadd_ps(n, _mm256_set1_ps(-0.693_359_4), x);
        let r = _mm256_fmadd_ps(n, _mm256_set1_ps(2.121_944_4e-4), r);
        let mut p = _mm256_set1_ps(1.987_569_1e-4);
        for c in [
            1.398_199_9e-3,
            8.333_452e-3,
            4.166_579_6e-2,
            1.666_666_5e-1,
            0.5,
        ] {
            p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(c));
        }
        let y = _mm256_add_ps(
            _mm256_fmadd_ps(p, _mm256_mul_ps(r, r), r),
            _mm256_set1_ps(1.0),
        );
        let pow2 = _mm256_slli_epi32::<23>(_mm256_add_epi32(
            _mm256_cvtps_epi32(n),
            _mm256_set1_epi32(127),
        ));
        _mm256_mul_ps(y, _mm256_castsi256_ps(pow2))
    }
}

/// `1 / d` from the 12-bit estimate and one Newton step (relative error about 1e-7).
#[inline(always)]
unsafe fn recip8(d: __m256) -> __m256 {
    unsafe {
        let r = _mm256_rcp_ps(d);
        _mm256_mul_ps(r, _mm256_fnmadd_ps(d, r, _mm256_set1_ps(2.0)))
    }
}

/// Eight lanes of SiLU.
#[inline(always)]
pub(super) unsafe fn silu8(x: __m256) -> __m256 {
    unsafe {
        let e = exp8(_mm256_sub_ps(_mm256_setzero_ps(), x));
        _mm256_mul_ps(x, recip8(_mm256_add_ps(e, _mm256_set1_ps(1.0))))
    }
}

/// [`super::bias_silu`] for rows whose length is a multiple of 8.
///
/// # Safety
///
/// The CPU has AVX2 and FMA; `bias.len()` is a positive multiple of 8.
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn bias_silu(x: &mut [f32], bias: &[f32]) {
    let n = bias.len();
    for row in x.chunks_exact_mut(n) {
        for j in (0..n).step_by(8) {
            // SAFETY: `j + 8 <= n` as `n` is a multiple of 8.
            unsafe {
                let p = row.as_mut_ptr().add(j);
                let v = _mm256_add_ps(_mm256_loadu_ps(p), _mm256_loadu_ps(bias.as_ptr().add(j)));
                _mm256_storeu_ps(p, silu8(v));
            }
        }
    }
}

/// [`super::depthwise`] for `c` a multiple of 8.
///
/// # Safety
///
/// The CPU has AVX2 and FMA; `c = bias.len()` is a positive multiple of 8; `input`
/// holds `h * w * c` values, `weight` `k * k * c`, `sums` `c`, and `out` whole output
/// rows `oy0..` that exist (`oy0 + out.len() / (wo * c) <= ho`), as
/// [`super::depthwise`] asserts.
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn depthwise(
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
    let rows = out.len() / (wo * c);
    let (inp, wt, b) = (input.as_ptr(), weight.as_ptr(), bias.as_ptr());
    let (dst, sum) = (out.as_mut_ptr(), sums.as_mut_ptr());
    // SAFETY (whole body): every offset below is inside the extents the caller checked:
    // taps are clipped to the image, channel offsets stay below `c`.
    unsafe {
        for row in 0..rows {
            let (ky0, ky1, y0) = window.taps(oy0 + row, h);
            for ox in 0..wo {
                let (kx0, kx1, x0) = window.taps(ox, w);
                let px = dst.add((row * wo + ox) * c);
                let mut c0 = 0;
                // Four vectors of accumulators at a time: independent FMA chains.
                while c0 + 32 <= c {
                    let mut a = [
                        _mm256_loadu_ps(b.add(c0)),
                        _mm256_loadu_ps(b.add(c0 + 8)),
                        _mm256_loadu_ps(b.add(c0 + 16)),
                        _mm256_loadu_ps(b.add(c0 + 24)),
                    ];
                    for ky in ky0..ky1 {
                        let iy = (y0 + ky as isize) as usize;
                        for kx in kx0..kx1 {
                            let ix = (x0 + kx as isize) as usize;
                            let s = inp.add((iy * w + ix) * c + c0);
                            let t = wt.add((ky * k + kx) * c + c0);
                            for (l, acc) in a.iter_mut().enumerate() {
                                *acc = _mm256_fmadd_ps(
                                    _mm256_loadu_ps(s.add(8 * l)),
                                    _mm256_loadu_ps(t.add(8 * l)),
                                    *acc,
                                );
                            }
                        }
                    }
                    for (l, acc) in a.iter().enumerate() {
                        let v = if act { silu8(*acc) } else { *acc };
                        _mm256_storeu_ps(px.add(c0 + 8 * l), v);
                        let sp = sum.add(c0 + 8 * l);
                        _mm256_storeu_ps(sp, _mm256_add_ps(_mm256_loadu_ps(sp), v));
                    }
                    c0 += 32;
                }
                while c0 < c {
                    let mut acc = _mm256_loadu_ps(b.add(c0));
                    for ky in ky0..ky1 {
                        let iy = (y0 + ky as isize) as usize;
                        for kx in kx0..kx1 {
                            let ix = (x0 + kx as isize) as usize;
                            acc = _mm256_fmadd_ps(
                                _mm256_loadu_ps(inp.add((iy * w + ix) * c + c0)),
                                _mm256_loadu_ps(wt.add((ky * k + kx) * c + c0)),
                                acc,
                            );
                        }
                    }
                    let v = if act { silu8(acc) } else { acc };
                    _mm256_storeu_ps(px.add(c0), v);
                    let sp = sum.add(c0);
                    _mm256_storeu_ps(sp, _mm256_add_ps(_mm256_loadu_ps(sp), v));
                    c0 += 8;
                }
            }
        }
    }
}
