//! Reductions and the affine + SiLU sweep that the norm and squeeze-excitation kernels share,
//! each with eight partial sums so that the loops vectorise (the compiler does not reorder a
//! plain float sum).

use crate::kernels::{madd, sigmoid};

simd_kernel! {
    /// Sum of `v`, with eight partial sums so that it vectorises.
    fn sum<FMA>(v: &[f32]) -> f32 {
        let mut acc = [0.0f32; 8];
        let body = v.len() - v.len() % 8;
        for c in v[..body].chunks_exact(8) {
            for l in 0..8 {
                acc[l] += c[l];
            }
        }
        acc.iter().sum::<f32>() + v[body..].iter().sum::<f32>()
    }
}

simd_kernel! {
    /// Sum of `(v - mean)^2`.
    fn centered_squares<FMA>(v: &[f32], mean: f32) -> f32 {
        let mut acc = [0.0f32; 8];
        let body = v.len() - v.len() % 8;
        for c in v[..body].chunks_exact(8) {
            for l in 0..8 {
                let d = c[l] - mean;
                acc[l] = madd::<FMA>(d, d, acc[l]);
            }
        }
        let mut t = 0.0;
        for &x in &v[body..] {
            let d = x - mean;
            t = madd::<FMA>(d, d, t);
        }
        acc.iter().sum::<f32>() + t
    }
}

simd_kernel! {
    /// `sum(a * b)` in eight lanes.
    fn dot<FMA>(a: &[f32], b: &[f32]) -> f32 {
        let mut acc = [0.0f32; 8];
        let body = a.len() - a.len() % 8;
        for (x, y) in a[..body].chunks_exact(8).zip(b[..body].chunks_exact(8)) {
            for l in 0..8 {
                acc[l] = madd::<FMA>(x[l], y[l], acc[l]);
            }
        }
        let mut t = 0.0;
        for (x, y) in a[body..].iter().zip(&b[body..]) {
            t = madd::<FMA>(*x, *y, t);
        }
        acc.iter().sum::<f32>() + t
    }
}

simd_kernel! {
    /// `out = act(x * scale + shift)` over one plane.
    fn affine_act<FMA>(x: &[f32], scale: f32, shift: f32, act: bool, out: &mut [f32]) {
        if act {
            for (o, &v) in out.iter_mut().zip(x) {
                let y = madd::<FMA>(v, scale, shift);
                *o = y * sigmoid::<FMA>(y);
            }
        } else {
            for (o, &v) in out.iter_mut().zip(x) {
                *o = madd::<FMA>(v, scale, shift);
            }
        }
    }
}
