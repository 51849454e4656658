//! The squeeze-excitation gate of the folded blocks: two small dense layers on the pooled
//! channel means.

use super::simd::{madd, sigmoid, silu};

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
