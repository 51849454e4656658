//! Folded inference backbones: an [`EfficientNet`] with every BatchNorm folded into its
//! convolution, run on the host by the kernels of [`crate::kernels`] instead of burn's ops.
//!
//! Why: on a CPU, burn-flex spends B0's batch-1 time in per-op overheads (one NCHW tensor
//! per layer, a host round trip for the fused norm, page faults on fresh buffers) and in
//! scalar depthwise loops. A folded copy keeps the activations channels-last in reused
//! buffers, makes every 1x1 convolution one GEMM, and fuses bias + SiLU (and the
//! squeeze-excitation pooling) into the pass that produces each activation.
//!
//! A [`FoldedEfficientNet`] is a snapshot: it does not follow later changes to the module it
//! was made from. Make it after training (or loading), for inference only.
//!
//! ```
//! use burn::tensor::{Device, Distribution, Tensor};
//! use roamflow_encoder::EfficientNetConfig;
//!
//! let device = Device::flex();
//! let net = EfficientNetConfig { width_mult: 0.25, depth_mult: 0.25, ..EfficientNetConfig::b0(3) }
//!     .init(&device)?;
//! let folded = net.fold_for_inference()?;
//! let x = Tensor::<4>::random([2, 3, 32, 32], Distribution::Normal(0.0, 1.0), &device);
//! let want = net.forward(x.clone())?.into_data().to_vec::<f32>().unwrap();
//! let got = folded.forward_tensor(x)?.into_data().to_vec::<f32>().unwrap();
//! for (g, w) in got.iter().zip(&want) {
//!     assert!((g - w).abs() <= 1e-4 * (1.0 + w.abs()));
//! }
//! # Ok::<(), roamflow_encoder::EncoderError>(())
//! ```

use std::sync::Mutex;

use burn::module::Param;
use burn::nn::BatchNorm;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::{Tensor, TensorData};

use crate::efficientnet::{ConvNormAct, EfficientNet, MbConv, Norm};
use crate::error::{EncoderError, Result, shape_err};
use crate::kernels::{self, Window};

/// A 1x1 convolution with its norm folded in: `y = x w + bias`, `w` row-major
/// `[c_in, c_out]`.
#[derive(Clone, Debug)]
struct Pointwise {
    c_in: usize,
    c_out: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
    /// A GroupNorm after the convolution (then `weight` is unscaled and `bias` zero).
    group: Option<GroupStats>,
}

/// A depthwise kxk convolution with its norm folded in; `weight` is `[k * k, c]`.
#[derive(Clone, Debug)]
struct Depthwise {
    window: Window,
    weight: Vec<f32>,
    bias: Vec<f32>,
    /// As in [`Pointwise`].
    group: Option<GroupStats>,
}

/// The stem: a dense kxk convolution as a GEMM over patches, `weight` `[k * k * c_in,
/// c_out]` with rows ordered `(ky, kx, channel)`.
#[derive(Clone, Debug)]
struct Stem {
    window: Window,
    c_in: usize,
    c_out: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
    /// As in [`Pointwise`].
    group: Option<GroupStats>,
}

/// A GroupNorm, which cannot be folded (its statistics come from the input): normalised
/// per sample over each group of `c / groups` channels and all pixels, then `gamma`,
/// `beta` per channel.
#[derive(Clone, Debug)]
struct GroupStats {
    groups: usize,
    gamma: Vec<f32>,
    beta: Vec<f32>,
    eps: f32,
}

impl GroupStats {
    /// Normalises `x` (`[rows, c]`, one sample's activation) in place, then SiLU when `act`.
    /// `scratch` holds `4 c` values.
    fn apply(&self, x: &mut [f32], act: bool, scratch: &mut Vec<f32>) {
        let c = self.gamma.len();
        let rows = x.len() / c;
        let per_group = c / self.groups;
        let count = (rows * per_group) as f32;
        let buf = slot(scratch, 4 * c);
        buf.fill(0.0);
        let (sums, rest) = buf.split_at_mut(c);
        let (mean, rest) = rest.split_at_mut(c);
        let (scale, shift) = rest.split_at_mut(c);
        kernels::add_column_sums(x, sums);
        for g in 0..self.groups {
            let channels = g * per_group..(g + 1) * per_group;
            let m = sums[channels.clone()].iter().sum::<f32>() / count;
            mean[channels].fill(m);
        }
        // Two passes, as burn: the variance of the centred values.
        sums.fill(0.0);
        kernels::add_centered_squares(x, mean, sums);
        for g in 0..self.groups {
            let channels = g * per_group..(g + 1) * per_group;
            let var = sums[channels.clone()].iter().sum::<f32>() / count;
            let inv = 1.0 / (var + self.eps).sqrt();
            for ch in channels {
                scale[ch] = self.gamma[ch] * inv;
                shift[ch] = self.beta[ch] - mean[ch] * scale[ch];
            }
        }
        kernels::scale_columns(x, scale);
        if act {
            kernels::bias_silu(x, shift);
        } else {
            kernels::bias_add(x, shift, None);
        }
    }
}

/// Squeeze-excitation: `w1` `[c_se, c]`, `w2t` `[c_se, c]` (the excite weight transposed).
#[derive(Clone, Debug)]
struct SqueezeExcite {
    c_se: usize,
    w1: Vec<f32>,
    b1: Vec<f32>,
    w2t: Vec<f32>,
    b2: Vec<f32>,
}

#[derive(Clone, Debug)]
struct Block {
    expand: Option<Pointwise>,
    depthwise: Depthwise,
    se: SqueezeExcite,
    project: Pointwise,
    residual: bool,
}

/// Reused activation buffers (allocating them per call costs page faults on every layer).
#[derive(Default)]
struct Workspace {
    cur: Vec<f32>,
    next: Vec<f32>,
    expanded: Vec<f32>,
    depthwise: Vec<f32>,
    sums: Vec<f32>,
    partial: Vec<f32>,
    norm: Vec<f32>,
    hidden: Vec<f32>,
    gate: Vec<f32>,
}

/// `buf[..n]`, growing `buf` when it is shorter.
fn slot(buf: &mut Vec<f32>, n: usize) -> &mut [f32] {
    if buf.len() < n {
        buf.resize(n, 0.0);
    }
    &mut buf[..n]
}

/// An [`EfficientNet`] folded for inference (see the [module docs](self)); made by
/// [`EfficientNet::fold_for_inference`].
pub struct FoldedEfficientNet {
    stem: Stem,
    blocks: Vec<Block>,
    head: Pointwise,
    workspaces: Mutex<Vec<Workspace>>,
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

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap_or_default()
}

fn param_values<const D: usize>(p: &Param<Tensor<D>>) -> Vec<f32> {
    values(p.val())
}

/// BatchNorm in inference mode as `x * scale + shift` per channel.
pub(crate) fn bn_affine(bn: &BatchNorm) -> (Vec<f32>, Vec<f32>) {
    let (g, b) = (param_values(&bn.gamma), param_values(&bn.beta));
    let (m, v) = (
        values(bn.running_mean.value()),
        values(bn.running_var.value()),
    );
    let scale: Vec<f32> = g
        .iter()
        .zip(&v)
        .map(|(g, v)| g / (v + bn.epsilon as f32).sqrt())
        .collect();
    let shift = b
        .iter()
        .zip(&m)
        .zip(&scale)
        .map(|((b, m), s)| b - m * s)
        .collect();
    (scale, shift)
}

/// A convolution's weight `[c_out, c_in / groups, kh, kw]` (row-major) with the per-output-
/// channel `scale` and `shift` of the BatchNorm that follows it, or that GroupNorm.
struct ConvAndNorm {
    weight: Vec<f32>,
    dims: [usize; 4],
    scale: Vec<f32>,
    shift: Vec<f32>,
    /// A GroupNorm (then `scale` is one and `shift` zero).
    group: Option<GroupStats>,
}

fn folded(layer: &ConvNormAct) -> Result<ConvAndNorm> {
    let weight = param_values(&layer.conv.weight);
    let dims = layer.conv.weight.shape().dims::<4>();
    let conv = &layer.conv;
    let pad = (dims[2].saturating_sub(1) / 2, dims[3].saturating_sub(1) / 2);
    let padding_ok = matches!(conv.padding, PaddingConfig2d::Explicit(t, l, b, r)
        if t == pad.0 && b == pad.0 && l == pad.1 && r == pad.1);
    if conv.dilation != [1, 1] || !padding_ok {
        return Err(EncoderError::InvalidConfig(format!(
            "folding needs undilated convolutions with (k - 1) / 2 padding, found dilation \
             {:?} and padding {:?}",
            conv.dilation, conv.padding
        )));
    }
    if conv.bias.is_some() && matches!(layer.norm, Norm::Group(_)) {
        return Err(EncoderError::InvalidConfig(
            "folding does not handle a convolution bias before a GroupNorm".into(),
        ));
    }
    let conv_bias = conv.bias.as_ref().map(param_values);
    Ok(match &layer.norm {
        Norm::Batch(bn) => {
            let (scale, mut shift) = bn_affine(bn);
            // A convolution bias goes through the norm's scale.
            if let Some(b) = conv_bias {
                for ((t, s), b) in shift.iter_mut().zip(&scale).zip(b) {
                    *t += s * b;
                }
            }
            ConvAndNorm {
                weight,
                dims,
                scale,
                shift,
                group: None,
            }
        }
        Norm::Group(gn) => {
            let c = gn.num_channels;
            let get = |p: &Option<Param<Tensor<1>>>, default: f32| {
                p.as_ref()
                    .map(param_values)
                    .unwrap_or_else(|| vec![default; c])
            };
            if c != dims[0] || gn.num_groups == 0 || !c.is_multiple_of(gn.num_groups) {
                return Err(EncoderError::InvalidConfig(format!(
                    "a GroupNorm of {c} channels in {} groups after {} output channels",
                    gn.num_groups, dims[0]
                )));
            }
            ConvAndNorm {
                weight,
                dims,
                scale: vec![1.0; c],
                shift: vec![0.0; c],
                group: Some(GroupStats {
                    groups: gn.num_groups,
                    gamma: get(&gn.gamma, 1.0),
                    beta: get(&gn.beta, 0.0),
                    eps: gn.epsilon as f32,
                }),
            }
        }
    })
}

/// An error unless the layer's activation is `act` (the folded block layout fixes which
/// layers have SiLU: all but the projections).
fn expect_act(layer: &ConvNormAct, act: bool, what: &str) -> Result<()> {
    if layer.act == act {
        Ok(())
    } else {
        Err(EncoderError::InvalidConfig(format!(
            "the {what} convolution {} SiLU",
            if act { "lacks" } else { "has" }
        )))
    }
}

fn pointwise(layer: &ConvNormAct) -> Result<Pointwise> {
    let ConvAndNorm {
        weight: w,
        dims: [c_out, c_in, kh, kw],
        scale,
        shift,
        group,
    } = folded(layer)?;
    if kh * kw != 1 || layer.conv.groups != 1 {
        return Err(EncoderError::InvalidConfig(format!(
            "expected a dense 1x1 convolution, found {kh}x{kw} with {} groups",
            layer.conv.groups
        )));
    }
    let mut weight = vec![0.0; c_in * c_out];
    for o in 0..c_out {
        for i in 0..c_in {
            weight[i * c_out + o] = w[o * c_in + i] * scale[o];
        }
    }
    Ok(Pointwise {
        c_in,
        c_out,
        weight,
        bias: shift,
        group,
    })
}

fn square_window(conv: &Conv2d, kh: usize, kw: usize) -> Result<Window> {
    if kh != kw || conv.stride[0] != conv.stride[1] || kh.is_multiple_of(2) {
        return Err(EncoderError::InvalidConfig(format!(
            "expected an odd square kernel with equal strides, found {kh}x{kw}, stride {:?}",
            conv.stride
        )));
    }
    Ok(Window::same(kh, conv.stride[0]))
}

fn depthwise(layer: &ConvNormAct) -> Result<Depthwise> {
    let ConvAndNorm {
        weight: w,
        dims: [c, per_group, kh, kw],
        scale,
        shift,
        group,
    } = folded(layer)?;
    if per_group != 1 || layer.conv.groups != c {
        return Err(EncoderError::InvalidConfig(
            "expected a depthwise convolution".into(),
        ));
    }
    let window = square_window(&layer.conv, kh, kw)?;
    let taps = kh * kw;
    let mut weight = vec![0.0; taps * c];
    for ch in 0..c {
        for t in 0..taps {
            weight[t * c + ch] = w[ch * taps + t] * scale[ch];
        }
    }
    Ok(Depthwise {
        window,
        weight,
        bias: shift,
        group,
    })
}

fn stem(layer: &ConvNormAct) -> Result<Stem> {
    let ConvAndNorm {
        weight: w,
        dims: [c_out, c_in, kh, kw],
        scale,
        shift,
        group,
    } = folded(layer)?;
    if layer.conv.groups != 1 {
        return Err(EncoderError::InvalidConfig(
            "expected a dense stem convolution".into(),
        ));
    }
    let window = square_window(&layer.conv, kh, kw)?;
    let k = kh;
    let mut weight = vec![0.0; k * k * c_in * c_out];
    for o in 0..c_out {
        for i in 0..c_in {
            for ky in 0..k {
                for kx in 0..k {
                    let row = (ky * k + kx) * c_in + i;
                    weight[row * c_out + o] = w[((o * c_in + i) * k + ky) * k + kx] * scale[o];
                }
            }
        }
    }
    Ok(Stem {
        window,
        c_in,
        c_out,
        weight,
        bias: shift,
        group,
    })
}

fn block(b: &MbConv) -> Result<Block> {
    if let Some(e) = &b.expand {
        expect_act(e, true, "expand")?;
    }
    expect_act(&b.depthwise, true, "depthwise")?;
    expect_act(&b.project, false, "project")?;
    let expand = b.expand.as_ref().map(pointwise).transpose()?;
    let depthwise = depthwise(&b.depthwise)?;
    let [c_se, c, _, _] = b.se.fc1.weight.shape().dims::<4>();
    let [c2, c_se2, _, _] = b.se.fc2.weight.shape().dims::<4>();
    if c2 != c || c_se2 != c_se || depthwise.bias.len() != c {
        return Err(shape_err(
            "folded squeeze-excitation",
            format!(
                "{} -> c_se -> {}",
                depthwise.bias.len(),
                depthwise.bias.len()
            ),
            format!("{c} -> {c_se} / {c_se2} -> {c2}"),
        ));
    }
    if b.residual && depthwise.window.stride != 1 {
        return Err(EncoderError::InvalidConfig(
            "a residual block with a strided depthwise convolution".into(),
        ));
    }
    let bias = |conv: &Conv2d, n: usize| {
        conv.bias
            .as_ref()
            .map(param_values)
            .unwrap_or_else(|| vec![0.0; n])
    };
    let w2 = param_values(&b.se.fc2.weight); // [c, c_se]
    let mut w2t = vec![0.0; c * c_se];
    for ch in 0..c {
        for j in 0..c_se {
            w2t[j * c + ch] = w2[ch * c_se + j];
        }
    }
    let se = SqueezeExcite {
        c_se,
        w1: param_values(&b.se.fc1.weight),
        b1: bias(&b.se.fc1, c_se),
        w2t,
        b2: bias(&b.se.fc2, c),
    };
    Ok(Block {
        expand,
        depthwise,
        se,
        project: pointwise(&b.project)?,
        residual: b.residual,
    })
}

impl EfficientNet {
    /// A folded copy for fast inference on the CPU (BatchNorm running statistics folded
    /// into the convolutions; see [`crate::folded`]). A GroupNorm backbone keeps its norms,
    /// computed per image after each convolution (its statistics depend on the input).
    pub fn fold_for_inference(&self) -> Result<FoldedEfficientNet> {
        expect_act(&self.stem, true, "stem")?;
        expect_act(&self.head, true, "head")?;
        let folded = FoldedEfficientNet {
            stem: stem(&self.stem)?,
            blocks: self
                .stages
                .iter()
                .flat_map(|s| &s.blocks)
                .map(block)
                .collect::<Result<_>>()?,
            head: pointwise(&self.head)?,
            workspaces: Mutex::new(Vec::new()),
        };
        folded.check_widths()?;
        if folded.in_channels() != self.in_channels || folded.feature_dim() != self.feature_dim {
            return Err(shape_err(
                "folded backbone",
                format!("{} -> {} channels", self.in_channels, self.feature_dim),
                format!("{} -> {}", folded.in_channels(), folded.feature_dim()),
            ));
        }
        Ok(folded)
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
    fn check_widths(&self) -> Result<()> {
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

/// Least multiply-adds of a layer worth sharing between threads (below it the fork-join
/// costs about as much as it saves).
const PARALLEL_MIN_MACS: usize = 100_000;

/// What follows a 1x1 convolution's GEMM, per block of output rows.
#[derive(Clone, Copy)]
enum Epilogue<'a> {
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
    fn silu(bias: &'a [f32], group: &Option<GroupStats>) -> Self {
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
struct Gemm {
    m: usize,
    k: usize,
    n: usize,
    parallel: bool,
}

impl Gemm {
    fn new(m: usize, k: usize, n: usize, parallel: bool) -> Self {
        Self {
            m,
            k,
            n,
            parallel: parallel && m * k * n >= PARALLEL_MIN_MACS,
        }
    }

    fn run(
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
