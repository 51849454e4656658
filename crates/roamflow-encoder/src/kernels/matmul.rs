//! Single-threaded GEMMs through the `gemm` crate (which picks its own SIMD build at run
//! time): whole matrices, column blocks of wider ones, and row blocks with an epilogue.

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matmul_small_by_hand() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]; // [2, 3]
        let b = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0]; // [3, 2]
        let mut c = [0.0; 4];
        matmul(2, 3, 2, &a, &b, &mut c);
        assert_eq!(c, [4.0, 5.0, 10.0, 11.0]);
    }
}
