//! The GEMM of a 1x1 convolution (and of the stem's patches), shared between threads by
//! rows (pixels) or, for the late layers' few pixels, by columns, with its bias + SiLU (or
//! residual) epilogue fused into each block while it is in cache.

use super::layers::GroupStats;
use crate::kernels;

/// Least multiply-adds of a layer worth sharing between threads (below it the fork-join
/// costs about as much as it saves).
pub(super) const PARALLEL_MIN_MACS: usize = 100_000;

/// What follows a 1x1 convolution's GEMM, per block of output rows.
#[derive(Clone, Copy)]
pub(super) enum Epilogue<'a> {
    /// Nothing (a GroupNorm follows, on the whole output).
    None,
    /// `silu(y + bias)`.
    Silu(&'a [f32]),
    /// `silu(y + bias)`, with the column sums left in the first part of the scratch.
    SiluSums(&'a [f32]),
    /// `y + bias (+ residual)`.
    Bias(&'a [f32], Option<&'a [f32]>),
}

impl<'a> Epilogue<'a> {
    /// `Silu(bias)`, or `None` before a GroupNorm.
    pub(super) fn silu(bias: &'a [f32], group: &Option<GroupStats>) -> Self {
        match group {
            None => Epilogue::Silu(bias),
            Some(_) => Epilogue::None,
        }
    }

    /// Applies to `block`: whole rows of the output's columns `cols`, with `residual` the
    /// matching values of the residual and `sums` the column sums of `cols`.
    fn apply(
        &self,
        block: &mut [f32],
        cols: std::ops::Range<usize>,
        residual: Option<&[f32]>,
        sums: &mut [f32],
    ) {
        match *self {
            Epilogue::None => {}
            Epilogue::Silu(bias) => kernels::bias_silu(block, &bias[cols]),
            Epilogue::SiluSums(bias) => {
                kernels::bias_silu(block, &bias[cols]);
                kernels::add_column_sums(block, sums);
            }
            Epilogue::Bias(bias, _) => kernels::bias_add(block, &bias[cols], residual),
        }
    }
}

/// The residual values `at..at + len` of a [`Epilogue::Bias`], if it has a residual.
fn residual_rows<'a>(epilogue: Epilogue<'a>, at: usize, len: usize) -> Option<&'a [f32]> {
    match epilogue {
        Epilogue::Bias(_, Some(r)) => Some(&r[at..at + len]),
        _ => None,
    }
}

/// A raw pointer that threads writing disjoint parts of one buffer share.
#[derive(Clone, Copy)]
struct SharedMut(*mut f32);

// SAFETY: only used to write disjoint ranges from scoped rayon tasks (see `run_by_columns`).
unsafe impl Send for SharedMut {}
// SAFETY: as above.
unsafe impl Sync for SharedMut {}

impl SharedMut {
    /// The pointer (a method, so that closures capture the whole `Sync` wrapper).
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// Below this many output rows (pixels), threads split a GEMM by columns instead.
const MIN_ROWS_TO_SPLIT: usize = 128;

/// Least output channels a thread gets in a column split.
const MIN_COLUMNS_PER_THREAD: usize = 32;

/// A `[m, k] x [k, n]` GEMM, shared between threads by rows when `parallel` and big enough.
pub(super) struct Gemm {
    m: usize,
    k: usize,
    n: usize,
    parallel: bool,
}

impl Gemm {
    pub(super) fn new(m: usize, k: usize, n: usize, parallel: bool) -> Self {
        Self {
            m,
            k,
            n,
            parallel: parallel && m * k * n >= PARALLEL_MIN_MACS,
        }
    }

    pub(super) fn run(
        &self,
        a: &[f32],
        b: &[f32],
        c: &mut [f32],
        epilogue: Epilogue<'_>,
        scratch: &mut Vec<f32>,
    ) {
        if self.parallel && self.m < MIN_ROWS_TO_SPLIT && self.n >= 2 * MIN_COLUMNS_PER_THREAD {
            self.run_by_columns(a, b, c, epilogue, scratch);
        } else {
            self.run_by_rows(a, b, c, epilogue, scratch);
        }
    }

    /// Threads take blocks of rows (pixels); each block's epilogue follows its GEMM.
    fn run_by_rows(
        &self,
        a: &[f32],
        b: &[f32],
        c: &mut [f32],
        epilogue: Epilogue<'_>,
        scratch: &mut Vec<f32>,
    ) {
        let (k, n) = (self.k, self.n);
        let sums = if matches!(epilogue, Epilogue::SiluSums(_)) {
            n
        } else {
            0
        };
        kernels::for_row_chunks(
            self.m,
            n,
            c,
            scratch,
            sums,
            self.parallel,
            |r0, chunk, part| {
                let rows = chunk.len() / n;
                let a = &a[r0 * k..(r0 + rows) * k];
                kernels::matmul_then(rows, k, n, a, b, chunk, |block, b0| {
                    let at = (r0 + b0) * n;
                    epilogue.apply(block, 0..n, residual_rows(epilogue, at, block.len()), part);
                });
            },
        );
    }

    /// Threads take blocks of output channels (for the late layers, whose few pixels would
    /// leave each thread a sliver of rows).
    fn run_by_columns(
        &self,
        a: &[f32],
        b: &[f32],
        c: &mut [f32],
        epilogue: Epilogue<'_>,
        scratch: &mut Vec<f32>,
    ) {
        let (m, k, n) = (self.m, self.k, self.n);
        assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n);
        let sums_len = if matches!(epilogue, Epilogue::SiluSums(_)) {
            n
        } else {
            0
        };
        if scratch.len() < sums_len {
            scratch.resize(sums_len, 0.0);
        }
        scratch[..sums_len].fill(0.0);
        let parts = rayon::current_num_threads()
            .min(n / MIN_COLUMNS_PER_THREAD)
            .max(1);
        let per = n.div_ceil(parts).next_multiple_of(8);
        let (c_ptr, sums_ptr) = (SharedMut(c.as_mut_ptr()), SharedMut(scratch.as_mut_ptr()));
        use rayon::prelude::*;
        (0..parts).into_par_iter().for_each(|p| {
            let (j0, j1) = (p * per, ((p + 1) * per).min(n));
            if j0 >= j1 {
                return;
            }
            let (c_ptr, sums_ptr) = (c_ptr.get(), sums_ptr.get());
            // SAFETY: `c` holds `m * n` values and `b` `k * n` (checked above); this thread
            // writes only columns `j0..j1` of `c` (and of the sums), which no other thread
            // touches, and nothing else borrows `c` or `scratch` until the join.
            unsafe {
                kernels::matmul_strided(m, k, j1 - j0, a, b.as_ptr().add(j0), n, c_ptr.add(j0), n);
                let sums: &mut [f32] = if sums_len > 0 {
                    std::slice::from_raw_parts_mut(sums_ptr.add(j0), j1 - j0)
                } else {
                    &mut []
                };
                for r in 0..m {
                    let row = std::slice::from_raw_parts_mut(c_ptr.add(r * n + j0), j1 - j0);
                    let residual = residual_rows(epilogue, r * n + j0, j1 - j0);
                    epilogue.apply(row, j0..j1, residual, sums);
                }
            }
        });
    }
}
