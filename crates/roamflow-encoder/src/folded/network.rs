//! The folded network: its input checks, the per-image pass through the folded layers on
//! reused buffers, and the sharing of a batch (or of one image's layers) between threads.

use std::sync::Mutex;

use burn::tensor::{Tensor, TensorData};

use super::fold::values;
use super::layers::{Block, Pointwise, Stem};
use super::pointwise_gemm::{Epilogue, Gemm, PARALLEL_MIN_MACS};
use super::workspace::{Workspace, slot};
use crate::error::{EncoderError, Result, shape_err};
use crate::kernels;

/// An [`EfficientNet`] folded for inference (see the [module docs](super)); made by
/// [`EfficientNet::fold_for_inference`].
///
/// [`EfficientNet`]: crate::EfficientNet
/// [`EfficientNet::fold_for_inference`]: crate::EfficientNet::fold_for_inference
pub struct FoldedEfficientNet {
    pub(super) stem: Stem,
    pub(super) blocks: Vec<Block>,
    pub(super) head: Pointwise,
    pub(super) workspaces: Mutex<Vec<Workspace>>,
}

impl std::fmt::Debug for FoldedEfficientNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FoldedEfficientNet")
            .field("in_channels", &self.in_channels())
            .field("feature_dim", &self.feature_dim())
            .field("blocks", &self.blocks.len())
            .finish_non_exhaustive()
    }
}

impl Clone for FoldedEfficientNet {
    fn clone(&self) -> Self {
        Self {
            stem: self.stem.clone(),
            blocks: self.blocks.clone(),
            head: self.head.clone(),
            workspaces: Mutex::new(Vec::new()),
        }
    }
}

impl FoldedEfficientNet {
    /// Expected input channels.
    pub fn in_channels(&self) -> usize {
        self.stem.c_in
    }

    /// Width of the pooled feature.
    pub fn feature_dim(&self) -> usize {
        self.head.c_out
    }

    /// Pooled features `[batch, feature_dim]` (row-major) of `batch` NCHW images
    /// (`images.len() == batch * in_channels * height * width`, all finite).
    pub fn forward(
        &self,
        images: &[f32],
        batch: usize,
        height: usize,
        width: usize,
    ) -> Result<Vec<f32>> {
        // Checked products: the kernels' bounds checks rely on sizes that did not wrap.
        let per_image = self
            .in_channels()
            .checked_mul(height)
            .and_then(|v| v.checked_mul(width));
        let total = per_image.and_then(|v| v.checked_mul(batch));
        let widest = self.widest_activation(height, width);
        let (Some(per_image), Some(total), Some(_)) = (per_image, total, widest) else {
            return Err(shape_err(
                "backbone input",
                "a size whose activations fit in memory",
                format!(
                    "{batch} images of {} x {height} x {width}",
                    self.in_channels()
                ),
            ));
        };
        if batch == 0 || height == 0 || width == 0 || images.len() != total {
            return Err(shape_err(
                "backbone input",
                format!("B>0 images of {} x H>0 x W>0 values", self.in_channels()),
                format!(
                    "{} values for {batch} images of {} x {height} x {width}",
                    images.len(),
                    self.in_channels()
                ),
            ));
        }
        if images.iter().any(|v| !v.is_finite()) {
            return Err(EncoderError::NonFinite {
                what: "backbone input".into(),
            });
        }
        let mut out = vec![0.0; batch * self.feature_dim()];
        if batch == 1 {
            // One image: its layers are shared between threads.
            let mut ws = self.workspace();
            self.forward_one(images, height, width, &mut ws, &mut out, true);
            self.give_back(ws);
        } else {
            // Several: one image per thread.
            use rayon::prelude::*;
            images
                .par_chunks_exact(per_image)
                .zip(out.par_chunks_exact_mut(self.feature_dim()))
                .for_each(|(image, feature)| {
                    let mut ws = self.workspace();
                    self.forward_one(image, height, width, &mut ws, feature, false);
                    self.give_back(ws);
                });
        }
        Ok(out)
    }

    fn workspace(&self) -> Workspace {
        self.workspaces
            .lock()
            .ok()
            .and_then(|mut pool| pool.pop())
            .unwrap_or_default()
    }

    fn give_back(&self, ws: Workspace) {
        if let Ok(mut pool) = self.workspaces.lock() {
            pool.push(ws);
        }
    }

    /// [`forward`](Self::forward) on a `[B, C, H, W]` tensor, returning `[B, feature_dim]` on
    /// the tensor's device.
    pub fn forward_tensor(&self, x: Tensor<4>) -> Result<Tensor<2>> {
        let [b, c, h, w] = x.dims();
        if c != self.in_channels() {
            return Err(shape_err(
                "backbone input",
                format!("[B, {}, H, W]", self.in_channels()),
                format!("{:?}", [b, c, h, w]),
            ));
        }
        let device = x.device();
        let features = self.forward(&values(x), b, h, w)?;
        Ok(Tensor::from_data(
            TensorData::new(features, [b, self.feature_dim()]),
            &device,
        ))
    }

    /// The largest activation (values) of one `height x width` image, including the stem's
    /// patches; `None` when it overflows.
    fn widest_activation(&self, height: usize, width: usize) -> Option<usize> {
        let s = &self.stem;
        let (mut h, mut w) = (s.window.out(height), s.window.out(width));
        let patch = s.window.kernel * s.window.kernel * s.c_in;
        let mut widest = h.checked_mul(w)?.checked_mul(patch.max(s.c_out))?;
        for b in &self.blocks {
            let c_exp = b.depthwise.bias.len();
            widest = widest.max(h.checked_mul(w)?.checked_mul(c_exp)?);
            (h, w) = (b.depthwise.window.out(h), b.depthwise.window.out(w));
        }
        widest = widest.max(h.checked_mul(w)?.checked_mul(self.head.c_out)?);
        Some(widest)
    }

    /// Every layer's input width is the previous layer's output width.
    pub(super) fn check_widths(&self) -> Result<()> {
        let mut c = self.stem.c_out;
        let expect = |what: &str, c_in: usize, c: usize| {
            if c_in == c {
                Ok(())
            } else {
                Err(shape_err(
                    format!("folded {what} input"),
                    format!("{c} channels"),
                    format!("{c_in} channels"),
                ))
            }
        };
        for b in &self.blocks {
            let c_exp = match &b.expand {
                Some(e) => {
                    expect("expand", e.c_in, c)?;
                    e.c_out
                }
                None => c,
            };
            expect("depthwise", b.depthwise.bias.len(), c_exp)?;
            expect("excitation", b.se.b2.len(), c_exp)?;
            expect("project", b.project.c_in, c_exp)?;
            if b.residual {
                expect("residual", b.project.c_out, c)?;
            }
            c = b.project.c_out;
        }
        expect("head", self.head.c_in, c)
    }

    fn forward_one(
        &self,
        image: &[f32],
        height: usize,
        width: usize,
        ws: &mut Workspace,
        feature: &mut [f32],
        parallel: bool,
    ) {
        // Stem: patches, then one GEMM with bias + SiLU.
        let s = &self.stem;
        let (mut h, mut w) = (s.window.out(height), s.window.out(width));
        let patch = s.window.kernel * s.window.kernel * s.c_in;
        let cols = slot(&mut ws.expanded, h * w * patch);
        kernels::im2col_nchw(image, s.c_in, height, width, s.window, cols);
        let cur = slot(&mut ws.cur, h * w * s.c_out);
        let cols = &ws.expanded[..h * w * patch];
        let layer = Gemm::new(h * w, patch, s.c_out, parallel);
        layer.run(
            cols,
            &s.weight,
            cur,
            Epilogue::silu(&s.bias, &s.group),
            &mut ws.partial,
        );
        if let Some(g) = &s.group {
            g.apply(cur, true, &mut ws.norm);
        }
        let mut c = s.c_out;

        for b in &self.blocks {
            let hw = h * w;
            // Expand (1x1 + SiLU), or the block input itself.
            let c_exp = match &b.expand {
                Some(e) => {
                    let exp = slot(&mut ws.expanded, hw * e.c_out);
                    let layer = Gemm::new(hw, c, e.c_out, parallel);
                    let epilogue = Epilogue::silu(&e.bias, &e.group);
                    layer.run(&ws.cur[..hw * c], &e.weight, exp, epilogue, &mut ws.partial);
                    if let Some(g) = &e.group {
                        g.apply(exp, true, &mut ws.norm);
                    }
                    e.c_out
                }
                None => c,
            };
            let exp: &[f32] = match b.expand {
                Some(_) => &ws.expanded[..hw * c_exp],
                None => &ws.cur[..hw * c_exp],
            };
            // Depthwise + SiLU, summing the outputs for the excitation.
            let dw = &b.depthwise;
            let (ho, wo) = (dw.window.out(h), dw.window.out(w));
            let taps = dw.window.kernel * dw.window.kernel;
            let dw_out = slot(&mut ws.depthwise, ho * wo * c_exp);
            kernels::for_row_chunks(
                ho,
                wo * c_exp,
                dw_out,
                &mut ws.partial,
                c_exp,
                parallel && ho * wo * c_exp * taps >= PARALLEL_MIN_MACS,
                |oy0, rows, sums| {
                    let act = dw.group.is_none();
                    kernels::depthwise(
                        exp, h, w, dw.window, &dw.weight, &dw.bias, oy0, act, rows, sums,
                    )
                },
            );
            if let Some(g) = &dw.group {
                // Normalised after the whole plane is known; the sums are taken again.
                g.apply(dw_out, true, &mut ws.norm);
                let sums = &mut ws.partial[..c_exp];
                sums.fill(0.0);
                kernels::add_column_sums(dw_out, sums);
            }
            // Squeeze-excitation gate on the channel means.
            let inv = 1.0 / (ho * wo) as f32;
            let means = slot(&mut ws.sums, c_exp);
            for (m, s) in means.iter_mut().zip(&ws.partial[..c_exp]) {
                *m = s * inv;
            }
            let hidden = slot(&mut ws.hidden, b.se.c_se);
            let gate = slot(&mut ws.gate, c_exp);
            kernels::se_gate(means, &b.se.w1, &b.se.b1, &b.se.w2t, &b.se.b2, hidden, gate);
            kernels::scale_columns(dw_out, gate);
            // Project (1x1, no activation), residual from the block input.
            let p = &b.project;
            let next = slot(&mut ws.next, ho * wo * p.c_out);
            let residual = b.residual.then(|| &ws.cur[..hw * c]);
            let layer = Gemm::new(ho * wo, c_exp, p.c_out, parallel);
            let epilogue = match p.group {
                None => Epilogue::Bias(&p.bias, residual),
                Some(_) => Epilogue::None,
            };
            layer.run(
                &ws.depthwise[..ho * wo * c_exp],
                &p.weight,
                next,
                epilogue,
                &mut ws.partial,
            );
            if let Some(g) = &p.group {
                g.apply(next, false, &mut ws.norm);
                kernels::bias_add(next, &p.bias, residual);
            }
            std::mem::swap(&mut ws.cur, &mut ws.next);
            (h, w, c) = (ho, wo, p.c_out);
        }
        // Head: 1x1 + SiLU, summed over the image for the global average.
        let hw = h * w;
        let p = &self.head;
        let out = slot(&mut ws.expanded, hw * p.c_out);
        let layer = Gemm::new(hw, c, p.c_out, parallel);
        let epilogue = match p.group {
            None => Epilogue::SiluSums(&p.bias),
            Some(_) => Epilogue::None,
        };
        layer.run(&ws.cur[..hw * c], &p.weight, out, epilogue, &mut ws.partial);
        if let Some(g) = &p.group {
            g.apply(out, true, &mut ws.norm);
            let sums = slot(&mut ws.partial, p.c_out);
            sums.fill(0.0);
            kernels::add_column_sums(out, sums);
        }
        let inv = 1.0 / hw as f32;
        for (f, s) in feature.iter_mut().zip(&ws.partial[..p.c_out]) {
            *f = s * inv;
        }
    }
}
