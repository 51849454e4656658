//! CPU kernels of the folded inference path ([`crate::folded`]), on channels-last (`[H, W, C]`)
//! activations.
//!
//! Each kernel is written once as plain loops that LLVM vectorises, and compiled twice by
//! [`simd_kernel!`]: for the baseline target and, on x86-64, with AVX2 + FMA enabled,
//! picked at run time. The baseline build keeps `a * b + c` (an `f32::mul_add` there would
//! be a library call per value); the AVX2 build fuses it. The 1x1 convolutions are GEMMs
//! from the `gemm` crate, which does its own run-time dispatch.

/// Defines `pub(crate) fn $name(args)` that runs `$body` compiled for AVX2 + FMA when the CPU
/// has them, and for the baseline target otherwise. Inside `$body`, the const generic
/// `$fma: bool` says which build is running (pass it on to [`madd`] and [`silu`]).
macro_rules! simd_kernel {
    ($(#[$meta:meta])* fn $name:ident<$fma:ident>($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$meta])*
        #[allow(clippy::too_many_arguments)]
        pub(crate) fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn imp<const $fma: bool>($($arg: $ty),*) $(-> $ret)? $body

            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    imp::<true>($($arg),*)
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    // SAFETY: the CPU has the features `avx2` is compiled for.
                    return unsafe { avx2($($arg),*) };
                }
            }
            imp::<false>($($arg),*)
        }
    };
}

/// `a * b + c`, fused in the FMA build.
#[inline(always)]
pub(crate) fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// `exp(x)` for `x` in about `[-87, 88]` (clamped outside), branchless so that loops over it
/// vectorise: Cephes' `expf` polynomial, relative error below 5e-7 (tested).
#[inline(always)]
pub(crate) fn exp_fast<const FMA: bool>(x: f32) -> f32 {
    let x = x.clamp(-87.0, 88.0);
    // Round to nearest with the 1.5 * 2^23 trick: `f32::round`/`floor` are library calls
    // without SSE4.1 and would stop the loop from vectorising.
    const MAGIC: f32 = 12_582_912.0;
    let n = madd::<FMA>(x, std::f32::consts::LOG2_E, MAGIC) - MAGIC;
    let r = madd::<FMA>(n, 2.121_944_4e-4, madd::<FMA>(n, -0.693_359_4, x));
    let mut p = 1.987_569_1e-4;
    for c in [
        1.398_199_9e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        1.666_666_5e-1,
        0.5,
    ] {
        p = madd::<FMA>(p, r, c);
    }
    let y = madd::<FMA>(p, r * r, r) + 1.0;
    // 2^n from the low mantissa bits of `n + 127 + MAGIC` (no float-to-int cast).
    y * f32::from_bits((n + (127.0 + MAGIC)).to_bits() << 23)
}

/// `x * sigmoid(x)`.
#[inline(always)]
pub(crate) fn silu<const FMA: bool>(x: f32) -> f32 {
    x / (1.0 + exp_fast::<FMA>(-x))
}

/// `1 / (1 + exp(-x))`.
#[inline(always)]
pub(crate) fn sigmoid<const FMA: bool>(x: f32) -> f32 {
    1.0 / (1.0 + exp_fast::<FMA>(-x))
}

/// Rows of `x` (`[rows, bias.len()]`): `x = silu(x + bias)`.
pub(crate) fn bias_silu(x: &mut [f32], bias: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if !bias.is_empty() && bias.len().is_multiple_of(8) && avx2::available() {
        // SAFETY: the CPU has AVX2 and FMA.
        unsafe { avx2::bias_silu(x, bias) };
        return;
    }
    bias_silu_portable(x, bias);
}

simd_kernel! {
    /// The portable build of [`bias_silu`].
    fn bias_silu_portable<FMA>(x: &mut [f32], bias: &[f32]) {
        for row in x.chunks_exact_mut(bias.len()) {
            for (v, &b) in row.iter_mut().zip(bias) {
                *v = silu::<FMA>(*v + b);
            }
        }
    }
}

simd_kernel! {
    /// Rows of `x` (`[rows, bias.len()]`): `x = x + bias`, plus `residual` (same shape as
    /// `x`) when given.
    fn bias_add<FMA>(x: &mut [f32], bias: &[f32], residual: Option<&[f32]>) {
        let n = bias.len();
        match residual {
            Some(res) => {
                for (row, rrow) in x.chunks_exact_mut(n).zip(res.chunks_exact(n)) {
                    for ((v, &b), &r) in row.iter_mut().zip(bias).zip(rrow) {
                        *v += b + r;
                    }
                }
            }
            None => {
                for row in x.chunks_exact_mut(n) {
                    for (v, &b) in row.iter_mut().zip(bias) {
                        *v += b;
                    }
                }
            }
        }
    }
}

simd_kernel! {
    /// Column sums of `x` (`[rows, sums.len()]`) added to `sums`.
    fn add_column_sums<FMA>(x: &[f32], sums: &mut [f32]) {
        for row in x.chunks_exact(sums.len()) {
            for (s, &v) in sums.iter_mut().zip(row) {
                *s += v;
            }
        }
    }
}

simd_kernel! {
    /// Column sums of `(x - mean)^2` (`x` is `[rows, mean.len()]`) added to `sums`.
    fn add_centered_squares<FMA>(x: &[f32], mean: &[f32], sums: &mut [f32]) {
        for row in x.chunks_exact(mean.len()) {
            for ((s, &v), &m) in sums.iter_mut().zip(row).zip(mean) {
                let d = v - m;
                *s = madd::<FMA>(d, d, *s);
            }
        }
    }
}

simd_kernel! {
    /// Rows of `x` (`[rows, scale.len()]`): `x = x * scale`.
    fn scale_columns<FMA>(x: &mut [f32], scale: &[f32]) {
        for row in x.chunks_exact_mut(scale.len()) {
            for (v, &s) in row.iter_mut().zip(scale) {
                *v *= s;
            }
        }
    }
}

simd_kernel! {
    /// A squeeze-excitation gate from pooled means `mean` (`[c]`): `h = silu(w1 mean + b1)`
    /// (`w1` row-major `[c_se, c]`), `gate = sigmoid(w2t^T h + b2)` (`w2t` row-major
    /// `[c_se, c]`, the excite weight transposed). `hidden` is scratch of length `c_se`.
    fn se_gate<FMA>(
        mean: &[f32],
        w1: &[f32],
        b1: &[f32],
        w2t: &[f32],
        b2: &[f32],
        hidden: &mut [f32],
        gate: &mut [f32],
    ) {
        let c = mean.len();
        for ((h, row), &b) in hidden.iter_mut().zip(w1.chunks_exact(c)).zip(b1) {
            // Eight partial sums: a reduction the vectoriser may reorder.
            let mut acc = [0.0f32; 8];
            let (body, tail) = row.split_at(c - c % 8);
            let (mbody, mtail) = mean.split_at(c - c % 8);
            for (w8, m8) in body.chunks_exact(8).zip(mbody.chunks_exact(8)) {
                for l in 0..8 {
                    acc[l] = madd::<FMA>(w8[l], m8[l], acc[l]);
                }
            }
            let mut s: f32 = acc.iter().sum();
            for (w, m) in tail.iter().zip(mtail) {
                s = madd::<FMA>(*w, *m, s);
            }
            *h = silu::<FMA>(s + b);
        }
        gate.copy_from_slice(b2);
        for (&h, row) in hidden.iter().zip(w2t.chunks_exact(c)) {
            for (g, &w) in gate.iter_mut().zip(row) {
                *g = madd::<FMA>(h, w, *g);
            }
        }
        for g in gate.iter_mut() {
            *g = sigmoid::<FMA>(*g);
        }
    }
}

/// The geometry of a square convolution over one `[h, w]` plane.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Window {
    pub kernel: usize,
    pub stride: usize,
    pub pad: usize,
}

impl Window {
    /// torchvision's "same" padding for odd kernels: `(k - 1) / 2`.
    pub(crate) fn same(kernel: usize, stride: usize) -> Self {
        Self {
            kernel,
            stride,
            pad: (kernel - 1) / 2,
        }
    }

    /// Output size along an axis of `n` inputs.
    pub(crate) fn out(&self, n: usize) -> usize {
        (n + 2 * self.pad).saturating_sub(self.kernel) / self.stride + 1
    }

    /// The kernel taps `[lo, hi)` that fall inside `[0, n)` for output index `o`, and the
    /// input index of tap 0 (possibly negative).
    #[inline(always)]
    pub(crate) fn taps(&self, o: usize, n: usize) -> (usize, usize, isize) {
        let start = (o * self.stride) as isize - self.pad as isize;
        let lo = (-start).max(0) as usize;
        let hi = (n as isize - start).clamp(0, self.kernel as isize) as usize;
        (lo, hi, start)
    }
}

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

/// Hand-written AVX2 + FMA kernels where the vectoriser does badly (it spills the
/// depthwise accumulators to the stack) or where an approximate reciprocal beats `vdivps`.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::Window;
    use std::arch::x86_64::*;

    pub(super) fn available() -> bool {
        std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
    }

    /// Eight lanes of [`super::exp_fast`].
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
                    let v =
                        _mm256_add_ps(_mm256_loadu_ps(p), _mm256_loadu_ps(bias.as_ptr().add(j)));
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
}

/// Unfolds one NCHW image (`[c, h, w]`) into rows of convolution patches: `cols` is
/// `[ho * wo, k * k * c]` with each row ordered `(ky, kx, channel)`, zero where the window
/// hangs over the border.
pub(crate) fn im2col_nchw(
    input: &[f32],
    c: usize,
    h: usize,
    w: usize,
    window: Window,
    cols: &mut [f32],
) {
    let k = window.kernel;
    let wo = window.out(w);
    let row_len = k * k * c;
    for (p, row) in cols.chunks_exact_mut(row_len).enumerate() {
        let (oy, ox) = (p / wo, p % wo);
        row.fill(0.0);
        let (ky0, ky1, y0) = window.taps(oy, h);
        let (kx0, kx1, x0) = window.taps(ox, w);
        for ky in ky0..ky1 {
            let iy = (y0 + ky as isize) as usize;
            for kx in kx0..kx1 {
                let ix = (x0 + kx as isize) as usize;
                let dst = &mut row[(ky * k + kx) * c..][..c];
                for (ch, d) in dst.iter_mut().enumerate() {
                    *d = input[(ch * h + iy) * w + ix];
                }
            }
        }
    }
}

/// `c = a b` for row-major `a` (`[m, k]`), `b` (`[k, n]`) and `c` (`[m, n]`), on the calling
/// thread.
pub(crate) fn matmul(m: usize, k: usize, n: usize, a: &[f32], b: &[f32], c: &mut [f32]) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
    // SAFETY: the three buffers hold at least the row-major extents passed, as checked
    // above; `c` does not alias `a` or `b` (it is a unique borrow).
    unsafe { matmul_strided(m, k, n, a, b.as_ptr(), n, c.as_mut_ptr(), n) }
}

/// `c = a b` on the calling thread, for row-major `a` (`[m, k]`) and `n` columns of `b` and
/// `c` whose rows are `ldb` and `ldc` values apart (a column block of wider matrices).
///
/// # Safety
///
/// `a` holds `m * k` values; `b + p * ldb + j` is readable and `c + i * ldc + j` writable
/// for `p < k`, `i < m`, `j < n`; `c`'s elements alias neither `a` nor `b` nor anything
/// another thread touches meanwhile.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn matmul_strided(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: *const f32,
    ldb: usize,
    c: *mut f32,
    ldc: usize,
) {
    debug_assert!(a.len() >= m * k);
    // SAFETY: the caller's contract.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            c,
            1,
            ldc as isize,
            false,
            a.as_ptr(),
            1,
            k as isize,
            b,
            1,
            ldb as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Rows per GEMM call in [`matmul_then`]: small enough that a block of the early layers'
/// output stays in L2 for its epilogue (256 rows of 96 channels are 96 KB, where the whole
/// 48x48 activation is 0.9 MB and a core's L2 here 512 KB; the late layers have fewer
/// rows than one block).
const GEMM_BLOCK_ROWS: usize = 256;

/// `c = a b` as [`matmul`], in blocks of rows, calling `epilogue(block, first_row)` on each
/// block of `c` right after it is computed (while it is still in cache).
pub(crate) fn matmul_then(
    m: usize,
    k: usize,
    n: usize,
    a: &[f32],
    b: &[f32],
    c: &mut [f32],
    mut epilogue: impl FnMut(&mut [f32], usize),
) {
    for (i, block) in c[..m * n].chunks_mut(GEMM_BLOCK_ROWS * n).enumerate() {
        let r0 = i * GEMM_BLOCK_ROWS;
        let rows = block.len() / n;
        matmul(rows, k, n, &a[r0 * k..(r0 + rows) * k], b, block);
        epilogue(block, r0);
    }
}

/// Least rows a thread gets in [`for_row_chunks`]: below it, a fork-join costs more than
/// the work it shares.
const MIN_ROWS_PER_THREAD: usize = 2;

/// Splits `out` (`rows` rows of `row_len` values) into contiguous row ranges, one per
/// thread of rayon's pool when `parallel` (and the rows and `min_work` allow), and calls
/// `f(first_row, rows_chunk, scratch_part)` on each, where `scratch` holds one
/// `scratch_len` part per chunk (zeroed) and is summed into `scratch[..scratch_len]` at
/// the end. Without `parallel` it is one call on the calling thread.
pub(crate) fn for_row_chunks(
    rows: usize,
    row_len: usize,
    out: &mut [f32],
    scratch: &mut Vec<f32>,
    scratch_len: usize,
    parallel: bool,
    f: impl Fn(usize, &mut [f32], &mut [f32]) + Sync,
) {
    let threads = if parallel {
        rayon::current_num_threads()
    } else {
        1
    };
    let parts = threads.min(rows / MIN_ROWS_PER_THREAD).max(1);
    let per = rows.div_ceil(parts);
    let parts = rows.div_ceil(per.max(1)).max(1);
    if scratch.len() < parts * scratch_len {
        scratch.resize(parts * scratch_len, 0.0);
    }
    scratch[..parts * scratch_len].fill(0.0);
    let out = &mut out[..rows * row_len];
    if parts == 1 {
        f(0, out, &mut scratch[..scratch_len]);
        return;
    }
    use rayon::prelude::*;
    let mut parts_scratch: Vec<&mut [f32]> = if scratch_len == 0 {
        std::iter::repeat_with(<&mut [f32]>::default)
            .take(parts)
            .collect()
    } else {
        scratch[..parts * scratch_len]
            .chunks_mut(scratch_len)
            .collect()
    };
    out.par_chunks_mut(per * row_len)
        .zip(parts_scratch.par_iter_mut())
        .enumerate()
        .for_each(|(i, (chunk, part))| f(i * per, chunk, part));
    let (total, rest) = scratch.split_at_mut(scratch_len);
    for part in rest[..(parts - 1) * scratch_len].chunks_exact(scratch_len.max(1)) {
        for (t, v) in total.iter_mut().zip(part) {
            *t += v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    simd_kernel! {
        fn silu_all<FMA>(x: &mut [f32]) {
            for v in x.iter_mut() {
                *v = silu::<FMA>(*v);
            }
        }
    }

    #[test]
    fn exp_fast_matches_std_in_both_builds() {
        let mut worst = 0.0f32;
        for i in -8700..8800 {
            let x = i as f32 / 100.0;
            for got in [exp_fast::<false>(x), exp_fast::<true>(x)] {
                let want = x.exp();
                worst = worst.max(((got - want) / want).abs());
            }
        }
        assert!(worst < 5e-7, "worst relative error {worst}");
        assert_eq!(exp_fast::<false>(-1000.0), (-87.0f32).exp());
    }

    #[test]
    fn dispatched_silu_matches_reference() {
        let mut x: Vec<f32> = (-300..300).map(|i| i as f32 / 17.0).collect();
        let want: Vec<f32> = x.iter().map(|v| v / (1.0 + (-v).exp())).collect();
        silu_all(&mut x);
        for (g, w) in x.iter().zip(&want) {
            assert!((g - w).abs() <= 1e-6 * w.abs().max(1.0), "{g} vs {w}");
        }
    }

    #[test]
    fn window_geometry() {
        let w = Window::same(3, 2);
        assert_eq!(w.out(96), 48);
        assert_eq!(w.out(5), 3);
        assert_eq!(Window::same(5, 1).out(7), 7);
        // Output 0 of a 3x3 stride-2 window starts one pixel over the border.
        assert_eq!(w.taps(0, 96), (1, 3, -1));
        // The last output of 5 inputs covers inputs 3, 4 and one past the end.
        assert_eq!(w.taps(2, 5), (0, 2, 3));
    }

    /// Deterministic values in about `[-2, 2]`.
    fn wave(n: usize, phase: f32) -> Vec<f32> {
        (0..n)
            .map(|i| 2.0 * (i as f32 * 0.37 + phase).sin())
            .collect()
    }

    fn close(got: &[f32], want: &[f32]) {
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() <= 2e-6 * (1.0 + w.abs()), "{g} vs {w}");
        }
    }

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

    #[test]
    fn bias_silu_paths_agree() {
        for n in [16, 13] {
            let bias = wave(n, 0.2);
            let mut x: Vec<f32> = wave(5 * n, 0.9).iter().map(|v| v * 20.0).collect();
            let want: Vec<f32> = x
                .iter()
                .enumerate()
                .map(|(i, v)| {
                    let y = v + bias[i % n];
                    y / (1.0 + (-y).exp())
                })
                .collect();
            bias_silu(&mut x, &bias);
            close(&x, &want);
        }
    }

    #[test]
    fn matmul_small_by_hand() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]; // [2, 3]
        let b = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]; // [3, 2]
        let mut c = [0.0; 4];
        matmul(2, 3, 2, &a, &b, &mut c);
        assert_eq!(c, [4.0, 5.0, 10.0, 11.0]);
    }
}
