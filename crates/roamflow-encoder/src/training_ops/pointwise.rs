//! 1x1 convolution (stride 1, no padding) on NCHW `f32` tensors as GEMMs, forward and
//! backward.
//!
//! burn takes a convolution's weight gradient as another convolution, of the input with the
//! output gradient as its kernel, which for a 1x1 layer over a 32x32 map is a 32x32-kernel
//! direct convolution. Per image, with `X` as `[c_in, hw]` and `W` as `[c_out, c_in]`,
//! the three products are plain GEMMs in NCHW: `Y = W X`, `dX = W^T dY`, `dW = sum dY X^T`.

use rayon::prelude::*;

/// Images a rayon task takes at least: about 64k multiply-adds each.
fn min_images(g: Pointwise) -> usize {
    (65_536 / (g.c_in * g.c_out * g.hw).max(1)).max(1)
}

/// The extents of one 1x1 convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Pointwise {
    pub batch: usize,
    pub c_in: usize,
    pub c_out: usize,
    pub hw: usize,
}

/// One row-major or transposed operand of [`gemm`]: a pointer with its column and row
/// strides.
#[derive(Clone, Copy)]
struct Operand {
    ptr: *const f32,
    col_stride: isize,
    row_stride: isize,
}

/// `dst (m x n) = [dst +] lhs (m x k) * rhs (k x n)`, `dst` row-major with `n` columns.
///
/// # Safety
///
/// `lhs` and `rhs` address `m x k` and `k x n` readable values through their strides;
/// `dst` holds `m * n` values and aliases neither.
#[allow(clippy::too_many_arguments)]
unsafe fn gemm(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    accumulate: bool,
    lhs: Operand,
    rhs: Operand,
    parallel: bool,
) {
    assert!(dst.len() >= m * n);
    let parallelism = if parallel && m * n * k >= 1 << 18 {
        gemm::Parallelism::Rayon(0)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the caller's contract.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            lhs.ptr,
            lhs.col_stride,
            lhs.row_stride,
            rhs.ptr,
            rhs.col_stride,
            rhs.row_stride,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// Row-major `[rows, cols]`.
fn row_major(v: &[f32], cols: usize) -> Operand {
    Operand {
        ptr: v.as_ptr(),
        col_stride: 1,
        row_stride: cols as isize,
    }
}

/// The transpose of row-major `[rows, cols]`, as `[cols, rows]`.
fn transposed(v: &[f32], cols: usize) -> Operand {
    Operand {
        ptr: v.as_ptr(),
        col_stride: cols as isize,
        row_stride: 1,
    }
}

/// Forward: `x` `[b, c_in, hw]`, `weight` `[c_out, c_in]`, `bias` `[c_out]`; returns
/// `[b, c_out, hw]`. Images are shared between threads.
pub(crate) fn forward(x: &[f32], weight: &[f32], bias: &[f32], g: Pointwise) -> Vec<f32> {
    assert!(x.len() >= g.batch * g.c_in * g.hw && weight.len() >= g.c_out * g.c_in);
    let mut y = vec![0.0f32; g.batch * g.c_out * g.hw];
    y.par_chunks_mut(g.c_out * g.hw)
        .with_min_len(min_images(g))
        .enumerate()
        .for_each(|(b, yb)| {
            let xb = &x[b * g.c_in * g.hw..(b + 1) * g.c_in * g.hw];
            for (row, &v) in yb.chunks_exact_mut(g.hw).zip(bias) {
                row.fill(v);
            }
            // SAFETY: `weight` is `[c_out, c_in]`, `xb` `[c_in, hw]`, `yb` `[c_out, hw]`, as
            // asserted and sliced above.
            unsafe {
                gemm(
                    g.c_out,
                    g.hw,
                    g.c_in,
                    yb,
                    true,
                    row_major(weight, g.c_in),
                    row_major(xb, g.hw),
                    false,
                )
            };
        });
    y
}

/// The gradients given `dy` (`[b, c_out, hw]`): with respect to the input (`[b, c_in,
/// hw]`) when `input`, the weight (`[c_out, c_in]`) when `weight_grad`, the bias
/// (`[c_out]`) when `bias_grad`. The weight gradient adds the images up in batch order
/// (each GEMM shares its output tiles between threads; the order of the sum over `hw`
/// does not depend on how many), so results do not depend on the
/// thread count.
#[allow(clippy::type_complexity)]
pub(crate) fn backward(
    x: &[f32],
    weight: &[f32],
    dy: &[f32],
    g: Pointwise,
    input: bool,
    weight_grad: bool,
    bias_grad: bool,
) -> (Option<Vec<f32>>, Option<Vec<f32>>, Option<Vec<f32>>) {
    assert!(
        x.len() >= g.batch * g.c_in * g.hw
            && weight.len() >= g.c_out * g.c_in
            && dy.len() >= g.batch * g.c_out * g.hw
    );
    let (xin, yout) = (g.c_in * g.hw, g.c_out * g.hw);
    let dx = input.then(|| {
        let mut dx = vec![0.0f32; g.batch * xin];
        dx.par_chunks_mut(xin)
            .with_min_len(min_images(g))
            .enumerate()
            .for_each(|(b, dxb)| {
                let dyb = &dy[b * yout..(b + 1) * yout];
                // SAFETY: `weight^T` is `[c_in, c_out]`, `dyb` `[c_out, hw]`, `dxb` `[c_in, hw]`.
                unsafe {
                    gemm(
                        g.c_in,
                        g.hw,
                        g.c_out,
                        dxb,
                        false,
                        transposed(weight, g.c_in),
                        row_major(dyb, g.hw),
                        false,
                    )
                };
            });
        dx
    });
    let dw = weight_grad.then(|| {
        let mut dw = vec![0.0f32; g.c_out * g.c_in];
        for b in 0..g.batch {
            let (dyb, xb) = (&dy[b * yout..(b + 1) * yout], &x[b * xin..(b + 1) * xin]);
            // SAFETY: `dyb` is `[c_out, hw]`, `xb^T` `[hw, c_in]`, `dw` `[c_out, c_in]`.
            unsafe {
                gemm(
                    g.c_out,
                    g.c_in,
                    g.hw,
                    &mut dw,
                    b > 0,
                    row_major(dyb, g.hw),
                    transposed(xb, g.hw),
                    true,
                )
            };
        }
        dw
    });
    let db = bias_grad.then(|| {
        let mut db = vec![0.0f32; g.c_out];
        for image in dy[..g.batch * yout].chunks_exact(yout) {
            for (d, row) in db.iter_mut().zip(image.chunks_exact(g.hw)) {
                *d += row.iter().sum::<f32>();
            }
        }
        db
    });
    (dx, dw, db)
}
