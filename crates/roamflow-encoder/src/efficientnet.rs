//! EfficientNet-B0 with torchvision's topology, width/depth multipliers, a configurable
//! input channel count and BatchNorm (torchvision) or GroupNorm (NoMaD) normalisation.
//!
//! Layout (torchvision `_efficientnet_conf("efficientnet_b0")`, before the multipliers):
//!
//! | stage | expand | kernel | stride | in -> out | repeats |
//! |---|---|---|---|---|---|
//! | stem | conv 3x3 | 3 | 2 | C_in -> 32 | 1 |
//! | 1 | 1 | 3 | 1 | 32 -> 16 | 1 |
//! | 2 | 6 | 3 | 2 | 16 -> 24 | 2 |
//! | 3 | 6 | 5 | 2 | 24 -> 40 | 2 |
//! | 4 | 6 | 3 | 2 | 40 -> 80 | 3 |
//! | 5 | 6 | 5 | 1 | 80 -> 112 | 3 |
//! | 6 | 6 | 5 | 2 | 112 -> 192 | 4 |
//! | 7 | 6 | 3 | 1 | 192 -> 320 | 1 |
//! | head | conv 1x1 | 1 | 1 | 320 -> 1280 | 1 |
//!
//! Widths are scaled with torchvision's `_make_divisible(c * width, 8)`, repeats with
//! `ceil(n * depth)`, and the head is four times the last stage's width (1280 for B0). Each
//! MBConv block is: 1x1 expand (only when the expanded width differs from the input) ->
//! depthwise kxk -> squeeze-excitation (width `max(1, c_in / 4)`) -> 1x1 project (no
//! activation), with a residual when stride is 1 and widths match, dropped per sample with
//! probability `stochastic_depth * block_index / total_blocks` during training.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, GroupNorm, GroupNormConfig, PaddingConfig2d};
use burn::tensor::activation::{sigmoid, silu};
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::error::{EncoderError, Result, shape_err};
use crate::init::SeededInit;

/// The normalisation layer after every convolution.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NormKind {
    /// BatchNorm (eps 1e-5, momentum 0.1), as torchvision; required for loading its weights.
    #[default]
    Batch,
    /// GroupNorm with `C / 16` groups (NoMaD's `replace_bn_with_gn`); for widths where that
    /// does not divide `C`, the largest divisor of `C` not above `max(1, C / 16)`.
    Group,
}

/// Configuration of one EfficientNet backbone.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EfficientNetConfig {
    /// Input channels: 3 (RGB), 1 (depth), 6 (observation + goal). Default 3.
    pub in_channels: usize,
    /// Width multiplier; 1.0 (default) is B0.
    pub width_mult: f64,
    /// Depth multiplier; 1.0 (default) is B0.
    pub depth_mult: f64,
    /// Normalisation. Default [`NormKind::Batch`].
    pub norm: NormKind,
    /// Stochastic-depth probability of the last block (torchvision: 0.2, the default).
    pub stochastic_depth: f64,
    /// Seed of the weight initialisation. Default 0.
    pub seed: u64,
}

impl Default for EfficientNetConfig {
    fn default() -> Self {
        Self {
            in_channels: 3,
            width_mult: 1.0,
            depth_mult: 1.0,
            norm: NormKind::Batch,
            stochastic_depth: 0.2,
            seed: 0,
        }
    }
}

/// One stage of the B0 table: (expand ratio, kernel, stride, in, out, repeats).
pub const B0_STAGES: [(usize, usize, usize, usize, usize, usize); 7] = [
    (1, 3, 1, 32, 16, 1),
    (6, 3, 2, 16, 24, 2),
    (6, 5, 2, 24, 40, 2),
    (6, 3, 2, 40, 80, 3),
    (6, 5, 1, 80, 112, 3),
    (6, 5, 2, 112, 192, 4),
    (6, 3, 1, 192, 320, 1),
];

/// torchvision's `_make_divisible(v, 8)`.
pub fn make_divisible(v: f64, divisor: usize) -> usize {
    let d = divisor as f64;
    let mut new_v = (((v + d / 2.0) as usize) / divisor * divisor).max(divisor);
    if (new_v as f64) < 0.9 * v {
        new_v += divisor;
    }
    new_v
}

/// The resolved layout of one MBConv block.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlockSpec {
    /// Input width.
    pub c_in: usize,
    /// Expanded width.
    pub c_exp: usize,
    /// Output width.
    pub c_out: usize,
    /// Squeeze-excitation width.
    pub c_se: usize,
    /// Depthwise kernel size.
    pub kernel: usize,
    /// Depthwise stride.
    pub stride: usize,
}

impl EfficientNetConfig {
    /// B0 with `in_channels` inputs.
    pub fn b0(in_channels: usize) -> Self {
        Self {
            in_channels,
            ..Self::default()
        }
    }

    fn validate(&self) -> Result<()> {
        if self.in_channels == 0 {
            return Err(EncoderError::InvalidConfig(
                "in_channels must be positive".into(),
            ));
        }
        for (name, v) in [
            ("width_mult", self.width_mult),
            ("depth_mult", self.depth_mult),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 8.0) {
                return Err(EncoderError::InvalidConfig(format!(
                    "{name} must be in (0, 8], got {v}"
                )));
            }
        }
        if !(0.0..1.0).contains(&self.stochastic_depth) {
            return Err(EncoderError::InvalidConfig(format!(
                "stochastic_depth must be in [0, 1), got {}",
                self.stochastic_depth
            )));
        }
        Ok(())
    }

    /// Width of the stem (32 for B0).
    pub fn stem_channels(&self) -> usize {
        make_divisible(32.0 * self.width_mult, 8)
    }

    /// The blocks of every stage, after the multipliers.
    pub fn stage_specs(&self) -> Vec<Vec<BlockSpec>> {
        B0_STAGES
            .iter()
            .map(|&(expand, kernel, stride, c_in, c_out, n)| {
                let c_in = make_divisible(c_in as f64 * self.width_mult, 8);
                let c_out = make_divisible(c_out as f64 * self.width_mult, 8);
                let repeats = (n as f64 * self.depth_mult).ceil() as usize;
                (0..repeats.max(1))
                    .map(|j| {
                        let c_in = if j == 0 { c_in } else { c_out };
                        BlockSpec {
                            c_in,
                            c_exp: make_divisible((c_in * expand) as f64, 8),
                            c_out,
                            c_se: (c_in / 4).max(1),
                            kernel,
                            stride: if j == 0 { stride } else { 1 },
                        }
                    })
                    .collect()
            })
            .collect()
    }

    /// Width of the pooled feature (1280 for B0).
    pub fn feature_dim(&self) -> usize {
        4 * make_divisible(320.0 * self.width_mult, 8)
    }

    /// Builds the backbone on `device`.
    pub fn init(&self, device: &Device) -> Result<EfficientNet> {
        self.validate()?;
        let norm = self.norm;
        let stem = ConvNormAct::new(
            self.in_channels,
            self.stem_channels(),
            3,
            2,
            1,
            norm,
            true,
            device,
        );
        let specs = self.stage_specs();
        let total: usize = specs.iter().map(Vec::len).sum();
        let mut idx = 0;
        let stages = specs
            .iter()
            .map(|blocks| Stage {
                blocks: blocks
                    .iter()
                    .map(|s| {
                        let p = self.stochastic_depth * idx as f64 / total as f64;
                        idx += 1;
                        MbConv::new(*s, p, norm, device)
                    })
                    .collect(),
            })
            .collect();
        let last = specs
            .last()
            .and_then(|s| s.last())
            .map(|s| s.c_out)
            .unwrap_or(1);
        let head = ConvNormAct::new(last, self.feature_dim(), 1, 1, 1, norm, true, device);
        let net = EfficientNet {
            stem,
            stages,
            head,
            in_channels: self.in_channels,
            feature_dim: self.feature_dim(),
            norm: match norm {
                NormKind::Batch => "batch".into(),
                NormKind::Group => "group".into(),
            },
        };
        Ok(net.map(&mut SeededInit::new(self.seed)))
    }
}

/// A BatchNorm or a GroupNorm.
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum Norm {
    /// torchvision's.
    Batch(BatchNorm),
    /// NoMaD's.
    Group(GroupNorm),
}

impl Norm {
    fn new(kind: NormKind, c: usize, device: &Device) -> Self {
        match kind {
            NormKind::Batch => Norm::Batch(BatchNormConfig::new(c).init(device)),
            NormKind::Group => Norm::Group(GroupNormConfig::new(group_count(c), c).init(device)),
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Norm::Batch(n) => n.forward(x),
            Norm::Group(n) => n.forward(x),
        }
    }
}

/// The number of GroupNorm groups for `c` channels: the largest divisor of `c` that is at
/// most `max(1, c / 16)`.
pub fn group_count(c: usize) -> usize {
    let target = (c / 16).max(1);
    (1..=target)
        .rev()
        .find(|g| c.is_multiple_of(*g))
        .unwrap_or(1)
}

/// Convolution (no bias) -> norm -> optional SiLU (torchvision's `Conv2dNormActivation`).
#[derive(Module, Debug)]
pub struct ConvNormAct {
    /// The convolution.
    pub conv: Conv2d,
    /// The normalisation.
    pub norm: Norm,
    /// Whether SiLU follows.
    #[module(skip)]
    pub act: bool,
}

impl ConvNormAct {
    #[allow(clippy::too_many_arguments)]
    fn new(
        c_in: usize,
        c_out: usize,
        kernel: usize,
        stride: usize,
        groups: usize,
        norm: NormKind,
        act: bool,
        device: &Device,
    ) -> Self {
        let p = (kernel - 1) / 2;
        let conv = Conv2dConfig::new([c_in, c_out], [kernel, kernel])
            .with_stride([stride, stride])
            .with_groups(groups)
            .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
            .with_bias(false)
            .init(device);
        Self {
            conv,
            norm: Norm::new(norm, c_out, device),
            act,
        }
    }

    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        if crate::training_ops::applies(&x.device()) {
            return self.forward_training_ops(x);
        }
        let y = self.conv.forward(x);
        if crate::fast::applies(&y.device()) {
            match &self.norm {
                Norm::Batch(bn) => {
                    let (scale, shift) = crate::folded::bn_affine(bn);
                    return crate::fast::norm_act(y, Some((&scale, &shift)), self.act);
                }
                Norm::Group(gn) if self.act => return crate::fast::norm_silu(gn.forward(y), None),
                Norm::Group(_) => {}
            }
        }
        let y = self.norm.forward(y);
        if self.act { silu(y) } else { y }
    }
}

impl ConvNormAct {
    /// [`Self::forward`] on Flex with autodiff: the depthwise and 1x1 convolutions and a
    /// training BatchNorm or a GroupNorm (+ SiLU) through [`crate::training_ops`], whose
    /// backward passes are hand-written; the stem convolution stays burn's.
    fn forward_training_ops(&self, x: Tensor<4>) -> Tensor<4> {
        let y = conv_training_ops(&self.conv, x);
        match &self.norm {
            Norm::Batch(bn)
                if bn.training.is_enabled() && crate::training_ops::batch_norm_applies(bn, &y) =>
            {
                crate::training_ops::batch_norm_act(bn, y, self.act)
            }
            Norm::Group(gn) if y.dtype() == burn::tensor::DType::F32 => {
                match crate::training_ops::group_norm_act(gn, y.clone(), self.act) {
                    Some(out) => out,
                    None => {
                        let y = gn.forward(y);
                        if self.act { silu(y) } else { y }
                    }
                }
            }
            _ => {
                let y = self.norm.forward(y);
                if self.act { silu(y) } else { y }
            }
        }
    }
}

/// `conv.forward(x)` on Flex with autodiff: depthwise and 1x1 layers through
/// [`crate::training_ops`], whose backward passes are hand-written; any other layer (the
/// stem) through burn.
fn conv_training_ops(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    use crate::training_ops as ops;
    let weight = conv.weight.val();
    let [k, _] = conv.kernel_size;
    let p = (k - 1) / 2;
    let square = conv.kernel_size[0] == conv.kernel_size[1]
        && conv.stride[0] == conv.stride[1]
        && conv.dilation == [1, 1];
    if square
        && conv.groups > 1
        && conv.groups == weight.dims()[0]
        && conv.bias.is_none()
        && conv.padding == PaddingConfig2d::Explicit(p, p, p, p)
        && ops::depthwise_applies(&x, &weight)
    {
        return ops::depthwise_conv2d(x, weight, conv.stride[0], p);
    }
    let unpadded = matches!(
        conv.padding,
        PaddingConfig2d::Valid | PaddingConfig2d::Explicit(0, 0, 0, 0)
    );
    if square
        && k == 1
        && conv.groups == 1
        && conv.stride == [1, 1]
        && unpadded
        && conv
            .bias
            .as_ref()
            .is_none_or(|b| b.val().dtype() == burn::tensor::DType::F32)
        && ops::pointwise_applies(&x, &weight)
    {
        return ops::pointwise_conv2d(x, weight, conv.bias.as_ref().map(|b| b.val()));
    }
    conv.forward(x)
}

/// Squeeze-excitation: global average -> 1x1 conv -> SiLU -> 1x1 conv -> sigmoid -> scale.
#[derive(Module, Debug)]
pub struct SqueezeExcitation {
    /// Squeeze (`c_exp -> c_se`, with bias).
    pub fc1: Conv2d,
    /// Excite (`c_se -> c_exp`, with bias).
    pub fc2: Conv2d,
}

impl SqueezeExcitation {
    fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        if crate::training_ops::applies(&x.device()) && x.dtype() == burn::tensor::DType::F32 {
            return crate::training_ops::squeeze_excite(x, |s| {
                let h = silu(conv_training_ops(&self.fc1, s));
                sigmoid(conv_training_ops(&self.fc2, h))
            });
        }
        let s = x.clone().mean_dim(3).mean_dim(2);
        let s = sigmoid(self.fc2.forward(silu(self.fc1.forward(s))));
        x * s
    }
}

/// One MBConv block.
#[derive(Module, Debug)]
pub struct MbConv {
    /// 1x1 expansion (absent when the expand ratio is 1).
    pub expand: Option<ConvNormAct>,
    /// Depthwise kxk.
    pub depthwise: ConvNormAct,
    /// Squeeze-excitation.
    pub se: SqueezeExcitation,
    /// 1x1 projection, no activation.
    pub project: ConvNormAct,
    /// Whether the block has a residual connection.
    #[module(skip)]
    pub residual: bool,
    /// Stochastic-depth drop probability.
    #[module(skip)]
    pub drop_prob: f64,
}

impl MbConv {
    fn new(s: BlockSpec, drop_prob: f64, norm: NormKind, device: &Device) -> Self {
        let expand = (s.c_exp != s.c_in)
            .then(|| ConvNormAct::new(s.c_in, s.c_exp, 1, 1, 1, norm, true, device));
        let depthwise = ConvNormAct::new(
            s.c_exp, s.c_exp, s.kernel, s.stride, s.c_exp, norm, true, device,
        );
        let se = SqueezeExcitation {
            fc1: Conv2dConfig::new([s.c_exp, s.c_se], [1, 1]).init(device),
            fc2: Conv2dConfig::new([s.c_se, s.c_exp], [1, 1]).init(device),
        };
        let project = ConvNormAct::new(s.c_exp, s.c_out, 1, 1, 1, norm, false, device);
        Self {
            expand,
            depthwise,
            se,
            project,
            residual: s.stride == 1 && s.c_in == s.c_out,
            drop_prob,
        }
    }

    /// With `drop_rng`, the stochastic depth mask is drawn from it on the host instead of
    /// from the device's generator.
    fn forward(&self, x: Tensor<4>, drop_rng: Option<&mut ChaCha8Rng>) -> Tensor<4> {
        let mut y = match &self.expand {
            Some(e) => e.forward(x.clone()),
            None => x.clone(),
        };
        y = self
            .project
            .forward(self.se.forward(self.depthwise.forward(y)));
        if !self.residual {
            return y;
        }
        if self.drop_prob > 0.0 && x.device().is_autodiff() {
            let keep = 1.0 - self.drop_prob;
            let b = y.dims()[0];
            let mask = match drop_rng {
                Some(rng) => {
                    let kept: Vec<f32> = (0..b)
                        .map(|_| f32::from(u8::from(rng.random_bool(keep))))
                        .collect();
                    Tensor::<4>::from_data(TensorData::new(kept, [b, 1, 1, 1]), &y.device())
                }
                None => {
                    Tensor::<4>::random([b, 1, 1, 1], Distribution::Bernoulli(keep), &y.device())
                }
            };
            y = y * mask.div_scalar(keep);
        }
        y + x
    }
}

/// One stage: a run of MBConv blocks.
#[derive(Module, Debug)]
pub struct Stage {
    /// The blocks.
    pub blocks: Vec<MbConv>,
}

/// An EfficientNet feature extractor: `[B, C_in, H, W]` images to `[B, feature_dim]`
/// globally average-pooled features (torchvision's `features` + `avgpool`).
#[derive(Module, Debug)]
pub struct EfficientNet {
    /// 3x3 stride-2 stem (torchvision `features.0`).
    pub stem: ConvNormAct,
    /// The seven MBConv stages (`features.1` .. `features.7`).
    pub stages: Vec<Stage>,
    /// 1x1 head (`features.8`).
    pub head: ConvNormAct,
    /// Expected input channels.
    #[module(skip)]
    pub in_channels: usize,
    /// Output width.
    #[module(skip)]
    pub feature_dim: usize,
    /// `"batch"` or `"group"`.
    #[module(skip)]
    pub norm: String,
}

/// Counts the learnable parameters of `m`: every float tensor except norm running
/// statistics (`running_mean`, `running_var`), which burn stores as module state and its
/// `num_params` includes, but PyTorch counts as buffers.
pub fn count_params<M: Module>(m: &M) -> usize {
    struct Counter {
        path: Vec<String>,
        n: usize,
    }
    impl burn::module::ModuleVisitor for Counter {
        fn enter_module(&mut self, name: &str, _container_type: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container_type: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
            if !self.path.last().is_some_and(|n| n.starts_with("running_")) {
                self.n += param.shape().num_elements();
            }
        }
    }
    let mut c = Counter {
        path: Vec::new(),
        n: 0,
    };
    m.visit(&mut c);
    c.n
}

/// Parameter counts of one backbone, by part.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct BackboneParams {
    /// The stem conv and norm.
    pub stem: usize,
    /// Each of the seven stages.
    pub stages: Vec<usize>,
    /// The 1x1 head conv and norm.
    pub head: usize,
    /// Everything (norm running statistics are buffers, not parameters, and are excluded).
    pub total: usize,
}

impl EfficientNet {
    /// Pooled features `[B, feature_dim]`; the input must be `[B, in_channels, H, W]`
    /// with `B, H, W >= 1`.
    pub fn forward(&self, x: Tensor<4>) -> Result<Tensor<2>> {
        let [b, c, h, w] = x.dims();
        if c != self.in_channels || b == 0 || h == 0 || w == 0 {
            return Err(shape_err(
                "backbone input",
                format!("[B>0, {}, H>0, W>0]", self.in_channels),
                format!("{:?}", [b, c, h, w]),
            ));
        }
        Ok(self.forward_unchecked(x))
    }

    pub(crate) fn forward_unchecked(&self, x: Tensor<4>) -> Tensor<2> {
        self.forward_drop_seeded(x, None)
    }

    /// [`forward`](Self::forward) unchecked, the stochastic depth masks (in training)
    /// drawn from `drop_rng` when given.
    pub(crate) fn forward_drop_seeded(
        &self,
        x: Tensor<4>,
        mut drop_rng: Option<&mut ChaCha8Rng>,
    ) -> Tensor<2> {
        let mut x = self.stem.forward(x);
        for stage in &self.stages {
            for block in &stage.blocks {
                x = block.forward(x, drop_rng.as_deref_mut());
            }
        }
        let x = self.head.forward(x);
        let [b, c, _, _] = x.dims();
        x.mean_dim(3).mean_dim(2).reshape([b, c])
    }

    /// Parameter counts by part.
    pub fn param_counts(&self) -> BackboneParams {
        let stem = count_params(&self.stem);
        let stages: Vec<usize> = self.stages.iter().map(count_params).collect();
        let head = count_params(&self.head);
        BackboneParams {
            stem,
            total: stem + head + stages.iter().sum::<usize>(),
            stages,
            head,
        }
    }
}
