//! The run-time AVX2 + FMA dispatch (`simd_kernel!`) and the scalar building blocks the
//! kernels are written in, whose `FMA` parameter says which build they are in.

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
}
