//! The geometry of a square convolution window over one plane, and the im2col unfolding
//! that turns the stem's dense convolution into a GEMM.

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

#[cfg(test)]
mod tests {
    use super::*;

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
}
