//! Per-channel passes over channels-last rows (`[rows, c]`): bias (+ SiLU, + residual),
//! column sums, centred squares and scaling, the epilogues of the GEMMs and the steps of
//! the folded GroupNorm.

#[cfg(target_arch = "x86_64")]
use super::avx2;
use super::simd::{madd, silu};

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::testing::{close, wave};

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
}
