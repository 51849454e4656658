//! Folding an [`EfficientNet`] for inference: each convolution's weight with the scale and
//! shift of the BatchNorm after it (a GroupNorm is kept), laid out for the kernels.

use std::sync::Mutex;

use burn::module::Param;
use burn::nn::BatchNorm;
use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::Tensor;

use super::layers::{Block, Depthwise, GroupStats, Pointwise, SqueezeExcite, Stem};
use super::network::FoldedEfficientNet;
use crate::efficientnet::{ConvNormAct, EfficientNet, MbConv, Norm};
use crate::error::{EncoderError, Result, shape_err};
use crate::kernels::Window;

pub(super) fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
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
