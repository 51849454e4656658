//! NoMaD's `ConditionalUnet1D`, conditioned through FiLM on `C_t` and the two MeanFlow times.
//!
//! Layout (Chi et al.'s diffusion-policy UNet as NoMaD instantiates it, `down_dims
//! [64, 128, 256]`, kernel 3, GroupNorm with 8 groups, Mish):
//!
//! ```text
//! z [B, T, D] -> [B, D, T]
//! down  level i: ResBlock(c_{i-1} -> c_i), ResBlock(c_i -> c_i), Downsample (not the last)
//! mid:           ResBlock(c_L -> c_L) x 2
//! up    level j: ResBlock(2 c_{j+1} -> c_j) on [x, skip], ResBlock(c_j -> c_j), Upsample
//! final:         Conv1d(c_0 -> c_0, k) + GroupNorm + Mish, Conv1d(c_0 -> D, 1)
//! ```
//!
//! Downsample is `Conv1d(k 3, stride 2, pad 1)`, Upsample `ConvTranspose1d(k 4, stride 2,
//! pad 1)`; T = 8 goes 8 -> 4 -> 2 -> 4 -> 8, so T must be divisible by
//! `2^(levels - 1)`. As in the original, the skip of the first level is stored but not
//! used.
//!
//! Each residual block is `Conv1dBlock -> FiLM -> Conv1dBlock`, plus a 1x1 convolution on
//! the residual path when the width changes; a `Conv1dBlock` is `Conv1d -> GroupNorm ->
//! Mish`. FiLM predicts both a scale and a bias from the condition vector
//! (`Mish -> Linear(cond -> 2 C)`) and applies `(1 + scale) h + bias`, so that a
//! zero-initialised FiLM is the identity (NoMaD itself uses bias-only FiLM,
//! `cond_predict_scale=False`).
//!
//! The condition vector is `[time features, C_t]`, the time features being
//! `Linear(2E -> 4E) -> Mish -> Linear(4E -> E)` over the two sinusoidal time embeddings
//! (NoMaD's `diffusion_step_encoder`, with two times instead of one).
//!
//! Every layer has a tangent pass ([`crate::dual`]), so the UNet gives MeanFlow the exact
//! JVP.

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::dual::{self, Dual};
use crate::embedding::TimeEmbeddingConfig;
use crate::error::{MeanFlowError, Result};
use crate::layers::{Conv1dLayer, ConvTranspose1dLayer, GroupNormLayer, seeded_linear};
use crate::model::{ModelShape, VelocityModel};

/// Configuration of a [`ConditionalUnet1D`]. `Default` is the paper-size network (NoMaD's).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UnetConfig {
    /// T, waypoints per trajectory. Default 8.
    pub horizon: usize,
    /// D, dimensions per waypoint. Default 2.
    pub action_dim: usize,
    /// C, width of the condition `C_t`. Default 256 (NoMaD's observation/goal encoding).
    pub cond_dim: usize,
    /// Channel widths of the levels. Default `[64, 128, 256]` (NoMaD).
    pub down_dims: Vec<usize>,
    /// Convolution kernel size (odd). Default 3 (NoMaD).
    pub kernel_size: usize,
    /// GroupNorm groups (must divide every width). Default 8.
    pub n_groups: usize,
    /// Width E of the time features. Default 256 (NoMaD's `diffusion_step_embed_dim`).
    pub time_feature_dim: usize,
    /// Sinusoidal embedding of the two times. Default `(t, t - r)`, 128 sinusoids each,
    /// scale 10.
    pub time_embedding: TimeEmbeddingConfig,
    /// Seed of the initial weights. Default 0.
    pub seed: u64,
}

impl Default for UnetConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl UnetConfig {
    /// The paper's (NoMaD's) sizes: `down_dims [64, 128, 256]`, E = 256, C = 256.
    pub fn paper() -> Self {
        Self {
            horizon: 8,
            action_dim: 2,
            cond_dim: 256,
            down_dims: vec![64, 128, 256],
            kernel_size: 3,
            n_groups: 8,
            time_feature_dim: 256,
            time_embedding: TimeEmbeddingConfig::with_dim(128),
            seed: 0,
        }
    }

    /// Half the paper's widths, for training on a CPU: `[32, 64, 128]`, E = 64, C = 128.
    pub fn small() -> Self {
        Self {
            cond_dim: 128,
            down_dims: vec![32, 64, 128],
            time_feature_dim: 64,
            time_embedding: TimeEmbeddingConfig::with_dim(32),
            ..Self::paper()
        }
    }

    /// A network small enough for tests (milliseconds per pass): `[16, 32]`, E = 16,
    /// C = 16, 4 groups.
    pub fn tiny() -> Self {
        Self {
            cond_dim: 16,
            down_dims: vec![16, 32],
            n_groups: 4,
            time_feature_dim: 16,
            time_embedding: TimeEmbeddingConfig::with_dim(8),
            ..Self::paper()
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<()> {
        if self.action_dim == 0 {
            return Err(MeanFlowError::config("action_dim", "must be >= 1"));
        }
        if self.cond_dim == 0 {
            return Err(MeanFlowError::config("cond_dim", "must be >= 1"));
        }
        if self.down_dims.is_empty() {
            return Err(MeanFlowError::config(
                "down_dims",
                "needs at least one level",
            ));
        }
        if self.n_groups == 0 {
            return Err(MeanFlowError::config("n_groups", "must be >= 1"));
        }
        for (i, &c) in self.down_dims.iter().enumerate() {
            if c == 0 || !c.is_multiple_of(self.n_groups) {
                return Err(MeanFlowError::config(
                    format!("down_dims[{i}]"),
                    format!(
                        "{c} is not a positive multiple of n_groups = {}",
                        self.n_groups
                    ),
                ));
            }
        }
        if self.kernel_size == 0 || self.kernel_size.is_multiple_of(2) {
            return Err(MeanFlowError::config(
                "kernel_size",
                format!("must be odd, got {}", self.kernel_size),
            ));
        }
        let factor = 1usize << (self.down_dims.len() - 1);
        if self.horizon == 0 || !self.horizon.is_multiple_of(factor) {
            return Err(MeanFlowError::config(
                "horizon",
                format!(
                    "{} is not a positive multiple of 2^(levels - 1) = {factor}",
                    self.horizon
                ),
            ));
        }
        if self.time_feature_dim == 0 {
            return Err(MeanFlowError::config("time_feature_dim", "must be >= 1"));
        }
        self.time_embedding.validate("time_embedding")
    }

    /// Builds the network on `device` (give an autodiff device to train it).
    pub fn init(&self, device: &Device) -> Result<ConditionalUnet1D> {
        self.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let rng = &mut rng;
        let e = self.time_feature_dim;
        let cond = e + self.cond_dim;
        let k = self.kernel_size;
        let g = self.n_groups;
        let levels = self.down_dims.len();

        let time_in = seeded_linear(self.time_embedding.output_dim(), 4 * e, rng, device);
        let time_out = seeded_linear(4 * e, e, rng, device);

        let mut down = Vec::with_capacity(levels);
        let mut c_prev = self.action_dim;
        for (i, &c) in self.down_dims.iter().enumerate() {
            down.push(DownLevel {
                block1: ResBlock::new(c_prev, c, cond, k, g, rng, device),
                block2: ResBlock::new(c, c, cond, k, g, rng, device),
                downsample: (i + 1 < levels).then(|| Conv1dLayer::new(c, c, 3, 2, 1, rng, device)),
            });
            c_prev = c;
        }
        let c_mid = *self.down_dims.last().expect("validated non-empty");
        let mid = vec![
            ResBlock::new(c_mid, c_mid, cond, k, g, rng, device),
            ResBlock::new(c_mid, c_mid, cond, k, g, rng, device),
        ];
        let mut up = Vec::with_capacity(levels.saturating_sub(1));
        for j in (0..levels - 1).rev() {
            let c_in = self.down_dims[j + 1];
            let c_out = self.down_dims[j];
            up.push(UpLevel {
                block1: ResBlock::new(2 * c_in, c_out, cond, k, g, rng, device),
                block2: ResBlock::new(c_out, c_out, cond, k, g, rng, device),
                upsample: ConvTranspose1dLayer::new(c_out, c_out, 4, 2, 1, rng, device),
            });
        }
        let c0 = self.down_dims[0];
        let final_block = ConvBlock::new(c0, c0, k, g, rng, device);
        let final_conv = Conv1dLayer::new(c0, self.action_dim, 1, 1, 0, rng, device);

        Ok(ConditionalUnet1D {
            time_in,
            time_out,
            down,
            mid,
            up,
            final_block,
            final_conv,
            horizon: self.horizon,
            action_dim: self.action_dim,
            cond_dim: self.cond_dim,
            time_embedding: self.time_embedding.clone(),
        })
    }
}

/// `Conv1d -> GroupNorm -> Mish`.
#[derive(Module, Debug)]
pub struct ConvBlock {
    /// The convolution (same padding).
    pub conv: Conv1dLayer,
    /// The normalisation.
    pub norm: GroupNormLayer,
}

impl ConvBlock {
    fn new(
        c_in: usize,
        c_out: usize,
        k: usize,
        groups: usize,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Self {
            conv: Conv1dLayer::new(c_in, c_out, k, 1, k / 2, rng, device),
            norm: GroupNormLayer::new(groups, c_out, device),
        }
    }

    fn forward(&self, x: Dual<3>) -> Dual<3> {
        dual::mish(self.norm.forward(self.conv.forward(x)))
    }
}

/// Appends `extra` zero channels to `conv`'s weight along `axis` (0: outputs, with zero
/// biases; 1: inputs).
fn grow_conv(conv: &mut Conv1dLayer, axis: usize, extra: usize) {
    let weight = conv.weight.val();
    let mut shape = weight.dims();
    shape[axis] = extra;
    let device = weight.device();
    let zeros = Tensor::<3>::zeros(shape, &device);
    conv.weight = Param::from_tensor(Tensor::cat(vec![weight, zeros], axis));
    if axis == 0 {
        let bias = conv.bias.val();
        conv.bias = Param::from_tensor(Tensor::cat(
            vec![bias, Tensor::<1>::zeros([extra], &device)],
            0,
        ));
    }
}

/// NoMaD's `ConditionalResidualBlock1D` with scale-and-bias FiLM.
#[derive(Module, Debug)]
pub struct ResBlock {
    /// First convolution block.
    pub block1: ConvBlock,
    /// Second convolution block.
    pub block2: ConvBlock,
    /// FiLM encoder `Mish -> Linear(cond -> 2 C_out)`: the first half is the scale, the
    /// second the bias.
    pub film: Linear,
    /// 1x1 convolution on the residual path when the width changes.
    pub residual: Option<Conv1dLayer>,
    channels: usize,
}

impl ResBlock {
    fn new(
        c_in: usize,
        c_out: usize,
        cond: usize,
        k: usize,
        groups: usize,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Self {
            block1: ConvBlock::new(c_in, c_out, k, groups, rng, device),
            block2: ConvBlock::new(c_out, c_out, k, groups, rng, device),
            film: seeded_linear(cond, 2 * c_out, rng, device),
            residual: (c_in != c_out).then(|| Conv1dLayer::new(c_in, c_out, 1, 1, 0, rng, device)),
            channels: c_out,
        }
    }

    /// `x: [B * group, C_in, L]`, `cond_act = Mish(cond)`: `[B, cond]`; each condition row
    /// modulates the `group` consecutive rows of `x` that belong to it.
    fn forward(&self, x: Dual<3>, cond_act: &Dual<2>, group: usize) -> Dual<3> {
        let c = self.channels;
        let h = self.block1.forward(x.clone());
        let [rows, _, l] = h.primal.dims();
        let film = dual::linear(&self.film, cond_act.clone());
        let [b, _] = film.primal.dims();
        let scale = film
            .clone()
            .map_linear(|f| f.slice([0..b, 0..c]).reshape([b, 1, c, 1]));
        let bias = film.map_linear(|f| f.slice([0..b, c..2 * c]).reshape([b, 1, c, 1]));
        // (1 + scale) * h + bias, broadcast over the rows of a group.
        let one_plus = Dual::with_tangent(scale.primal.add_scalar(1.0), scale.tangent);
        let h = h.map_linear(|h| h.reshape([b, group, c, l]));
        let h = (h * one_plus + bias).map_linear(|h| h.reshape([rows, c, l]));
        let h = self.block2.forward(h);
        let res = match &self.residual {
            Some(conv) => conv.forward(x),
            None => x,
        };
        h + res
    }
}

/// One level of the down path.
#[derive(Module, Debug)]
pub struct DownLevel {
    /// First residual block (changes the width).
    pub block1: ResBlock,
    /// Second residual block.
    pub block2: ResBlock,
    /// Stride-2 convolution, absent at the last level.
    pub downsample: Option<Conv1dLayer>,
}

/// One level of the up path.
#[derive(Module, Debug)]
pub struct UpLevel {
    /// First residual block, on `[x, skip]`.
    pub block1: ResBlock,
    /// Second residual block.
    pub block2: ResBlock,
    /// Transposed convolution doubling the length.
    pub upsample: ConvTranspose1dLayer,
}

/// The conditional 1-D UNet over action sequences (see the [module docs](self)).
#[derive(Module, Debug)]
pub struct ConditionalUnet1D {
    /// Time MLP, first layer.
    pub time_in: Linear,
    /// Time MLP, second layer.
    pub time_out: Linear,
    /// Down path.
    pub down: Vec<DownLevel>,
    /// Middle blocks.
    pub mid: Vec<ResBlock>,
    /// Up path.
    pub up: Vec<UpLevel>,
    /// Final convolution block.
    pub final_block: ConvBlock,
    /// Final 1x1 projection to the action dimensions.
    pub final_conv: Conv1dLayer,
    horizon: usize,
    action_dim: usize,
    cond_dim: usize,
    #[module(skip)]
    time_embedding: TimeEmbeddingConfig,
}

impl ConditionalUnet1D {
    /// The same network over `action_dim >= D` values per step, for fine-tuning with
    /// more action dimensions than it was trained on (say a heading after each position).
    /// The new input channels enter through zero weights and the new outputs come from
    /// zero weights and biases, so the first `D` outputs are the trained network's,
    /// whatever the new inputs hold, and the new ones start at zero.
    pub fn with_action_dim(mut self, action_dim: usize) -> Result<Self> {
        let old = self.action_dim;
        if action_dim < old {
            return Err(MeanFlowError::config(
                "action_dim",
                format!("can only grow, from {old} to {action_dim}"),
            ));
        }
        if action_dim == old {
            return Ok(self);
        }
        let extra = action_dim - old;
        let first = &mut self.down[0].block1;
        grow_conv(&mut first.block1.conv, 1, extra);
        match &mut first.residual {
            Some(conv) => grow_conv(conv, 1, extra),
            None => {
                return Err(MeanFlowError::config(
                    "action_dim",
                    "the first block has no residual projection to grow",
                ));
            }
        }
        grow_conv(&mut self.final_conv, 0, extra);
        self.action_dim = action_dim;
        Ok(self)
    }

    /// `z: [B * group, T, D]`, `r, t: [B]`, `cond: [B, C]`: the time and condition path
    /// runs once per condition row and is shared by the `group` rows of `z` after it.
    fn run(&self, z: Dual<3>, r: Dual<1>, t: Dual<1>, cond: Tensor<2>, group: usize) -> Dual<3> {
        let emb = self.time_embedding.embed(r, t);
        let time = dual::linear(&self.time_out, dual::mish(dual::linear(&self.time_in, emb)));
        let cond = dual::cat(vec![time, Dual::constant(cond)], 1);
        // Every FiLM encoder starts with Mish: compute it once.
        let cond_act = dual::mish(cond);

        let mut x = z.map_linear(|z| z.swap_dims(1, 2));
        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            x = level.block1.forward(x, &cond_act, group);
            x = level.block2.forward(x, &cond_act, group);
            skips.push(x.clone());
            if let Some(down) = &level.downsample {
                x = down.forward(x);
            }
        }
        for block in &self.mid {
            x = block.forward(x, &cond_act, group);
        }
        for level in &self.up {
            let skip = skips.pop().expect("one skip per down level");
            x = dual::cat(vec![x, skip], 1);
            x = level.block1.forward(x, &cond_act, group);
            x = level.block2.forward(x, &cond_act, group);
            x = level.upsample.forward(x);
        }
        let x = self.final_conv.forward(self.final_block.forward(x));
        x.map_linear(|x| x.swap_dims(1, 2))
    }
}

impl VelocityModel for ConditionalUnet1D {
    fn shape(&self) -> ModelShape {
        ModelShape {
            horizon: self.horizon,
            action_dim: self.action_dim,
            cond_dim: self.cond_dim,
        }
    }

    fn forward(&self, z: Tensor<3>, r: Tensor<1>, t: Tensor<1>, cond: Tensor<2>) -> Tensor<3> {
        self.run(
            Dual::constant(z),
            Dual::constant(r),
            Dual::constant(t),
            cond,
            1,
        )
        .primal
    }

    fn forward_dual(&self, z: Dual<3>, r: Dual<1>, t: Dual<1>, cond: Tensor<2>) -> Option<Dual<3>> {
        Some(self.run(z, r, t, cond, 1))
    }

    /// Runs the time MLP and every FiLM encoder once per condition, not once per candidate.
    fn forward_candidates(
        &self,
        z: Tensor<3>,
        r: Tensor<1>,
        t: Tensor<1>,
        cond: Tensor<2>,
        candidates: usize,
    ) -> Tensor<3> {
        self.run(
            Dual::constant(z),
            Dual::constant(r),
            Dual::constant(t),
            cond,
            candidates,
        )
        .primal
    }
}
