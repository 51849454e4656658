//! Sharing a pass over the rows of an activation between rayon's threads, each with its
//! own part of a scratch buffer summed at the end.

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
