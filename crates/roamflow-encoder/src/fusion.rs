//! The observation encoder: three EfficientNets, projections to tokens, sinusoidal
//! positions and a Transformer whose pooled output is the context `C_t`.
//!
//! Tokens, in order (NoMaD's layout with the paper's RGB-D observation):
//! `[past_1 .. past_n, current observation, goal]`, where an observation token is
//! `Linear(concat(rgb_feature, depth_feature))` and the goal token is
//! `Linear(goal_backbone(concat(current_rgb, goal_rgb)))` (early fusion on 6 channels).
//! After a pre-norm GELU Transformer encoder, `C_t` is the mean over tokens; with goal
//! masking the goal token is excluded from attention (`src_key_padding_mask`) and from the
//! mean (NoMaD's `avg_pool_mask`).

use burn::module::Module;
use burn::nn::transformer::{
    TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput,
};
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Bool, Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::efficientnet::{EfficientNet, EfficientNetConfig, NormKind, count_params};
use crate::error::{EncoderError, Result, shape_err};
use crate::folded::FoldedEfficientNet;
use crate::init::SeededInit;

/// Configuration of the whole observation encoder.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EncoderConfig {
    /// Backbone width multiplier (1.0 = B0). Default 1.0.
    pub width_mult: f64,
    /// Backbone depth multiplier (1.0 = B0). Default 1.0.
    pub depth_mult: f64,
    /// Backbone normalisation. Default BatchNorm.
    pub norm: NormKind,
    /// Backbone stochastic depth (last block). Default 0.2.
    pub stochastic_depth: f64,
    /// Input image size `[height, width]`; inputs of another size are errors. Default 96x96.
    pub image_size: [usize; 2],
    /// Token width. Default 256 (NoMaD).
    pub d_model: usize,
    /// Transformer layers. Default 4.
    pub n_layers: usize,
    /// Attention heads. Default 4.
    pub n_heads: usize,
    /// Feed-forward width. Default 1024.
    pub d_ff: usize,
    /// Transformer dropout. Default 0.1 (PyTorch's `TransformerEncoderLayer`).
    pub dropout: f64,
    /// Past RGB-D frames given besides the current one. Default 0 (the paper).
    pub context_frames: usize,
    /// Whether the encoder has a [`GoalPoseHead`] (an auxiliary regression of where the
    /// goal was taken, which makes `C_t` carry the goal's geometry). Default false.
    pub goal_pose_head: bool,
    /// Seed of every weight initialisation. Default 0.
    pub seed: u64,
}

impl Default for EncoderConfig {
    fn default() -> Self {
        Self::paper()
    }
}

impl EncoderConfig {
    /// The paper's: B0 backbones at 96x96, NoMaD's Transformer (256-d, 4 layers, 4 heads,
    /// feed-forward 1024).
    pub fn paper() -> Self {
        Self {
            width_mult: 1.0,
            depth_mult: 1.0,
            norm: NormKind::Batch,
            stochastic_depth: 0.2,
            image_size: [96, 96],
            d_model: 256,
            n_layers: 4,
            n_heads: 4,
            d_ff: 1024,
            dropout: 0.1,
            context_frames: 0,
            goal_pose_head: false,
            seed: 0,
        }
    }

    /// Trainable on a 2-core CPU: width 0.5, depth 0.5, 64x64, 128-d tokens, 2 layers.
    pub fn small() -> Self {
        Self {
            width_mult: 0.5,
            depth_mult: 0.5,
            stochastic_depth: 0.1,
            image_size: [64, 64],
            d_model: 128,
            n_layers: 2,
            n_heads: 4,
            d_ff: 512,
            ..Self::paper()
        }
    }

    /// For tests and CI (a training step in tens of milliseconds): width 0.25, depth 0.25
    /// (one block per stage), 32x32, 32-d tokens, one layer, no dropout.
    pub fn tiny() -> Self {
        Self {
            width_mult: 0.25,
            depth_mult: 0.25,
            stochastic_depth: 0.0,
            image_size: [32, 32],
            d_model: 32,
            n_layers: 1,
            n_heads: 2,
            d_ff: 64,
            dropout: 0.0,
            ..Self::paper()
        }
    }

    /// The backbone configuration for `in_channels` inputs.
    pub fn backbone(&self, in_channels: usize, seed: u64) -> EfficientNetConfig {
        EfficientNetConfig {
            in_channels,
            width_mult: self.width_mult,
            depth_mult: self.depth_mult,
            norm: self.norm,
            stochastic_depth: self.stochastic_depth,
            seed,
        }
    }

    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(EncoderError::InvalidConfig(m));
        if self.d_model == 0 || self.n_heads == 0 || !self.d_model.is_multiple_of(self.n_heads) {
            return bad(format!(
                "d_model ({}) must be a positive multiple of n_heads ({})",
                self.d_model, self.n_heads
            ));
        }
        if self.n_layers == 0 || self.d_ff == 0 {
            return bad("n_layers and d_ff must be positive".into());
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad(format!("dropout must be in [0, 1), got {}", self.dropout));
        }
        if self.image_size[0] == 0 || self.image_size[1] == 0 {
            return bad("image_size must be positive".into());
        }
        Ok(())
    }

    /// Builds the encoder on `device`.
    pub fn init(&self, device: &Device) -> Result<ObservationEncoder> {
        self.validate()?;
        let s = self.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        let rgb = self.backbone(3, s ^ 1).init(device)?;
        let depth = self.backbone(1, s ^ 2).init(device)?;
        let goal = self.backbone(6, s ^ 3).init(device)?;
        let f = rgb.feature_dim;
        let d = self.d_model;
        let mut head = FusionHead {
            obs_proj: LinearConfig::new(2 * f, d).init(device),
            goal_proj: LinearConfig::new(f, d).init(device),
            transformer: TransformerEncoderConfig::new(d, self.d_ff, self.n_heads, self.n_layers)
                .with_norm_first(true)
                .with_dropout(self.dropout)
                .init(device),
            distance: {
                let (h1, h2) = DistanceHead::widths(d);
                DistanceHead {
                    fc1: LinearConfig::new(d, h1).init(device),
                    fc2: LinearConfig::new(h1, h2).init(device),
                    fc3: LinearConfig::new(h2, 1).init(device),
                }
            },
            goal_pose: None,
        };
        head = head.map(&mut SeededInit::new(s ^ 4));
        if self.goal_pose_head {
            head.goal_pose = Some(GoalPoseHead::init(d, s ^ 5, device));
        }
        Ok(ObservationEncoder {
            rgb,
            depth,
            goal,
            head,
            config: self.clone(),
        })
    }
}

/// NoMaD's `dist_pred_net`: `d -> d/4 -> ReLU -> d/16 -> ReLU -> 1`, regressing the number
/// of steps between the observation and the goal. The hidden widths are at least 16 and 8
/// (see [`DistanceHead::widths`]): at `d = 32` NoMaD's rule gives a 2-unit ReLU bottleneck
/// that dies in training.
#[derive(Module, Debug)]
pub struct DistanceHead {
    /// First layer.
    pub fc1: Linear,
    /// Second layer.
    pub fc2: Linear,
    /// Output layer.
    pub fc3: Linear,
}

impl DistanceHead {
    /// The hidden widths for token width `d`: `(max(d / 4, 16), max(d / 16, 8))`, NoMaD's
    /// `(64, 16)` at `d = 256`.
    pub fn widths(d: usize) -> (usize, usize) {
        ((d / 4).max(16), (d / 16).max(8))
    }

    /// `[B, d]` to `[B]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<1> {
        let y = self
            .fc3
            .forward(relu(self.fc2.forward(relu(self.fc1.forward(x)))));
        let b = y.dims()[0];
        y.reshape([b])
    }
}

/// The relative pose of the goal image in the observation's robot frame, regressed from
/// `C_t`: `d -> d/2 -> ReLU -> 4`, the outputs `[x / R, y / R, cos Δθ, sin Δθ]` where
/// `(x, y)` is where the goal view was taken, shortened to at most `R` metres (the
/// training's range, see the root package's `SampleConfig::goal_pose_range_m`), and `Δθ`
/// its heading relative to the robot's.
///
/// The paper's losses (MeanFlow, evaluator) pass the goal's information to the encoder
/// only through the trajectories it changes; this head is an auxiliary, dense target
/// that makes the goal branch compare the two images geometrically.
#[derive(Module, Debug)]
pub struct GoalPoseHead {
    /// Hidden layer.
    pub fc1: Linear,
    /// Output layer (4 values).
    pub fc2: Linear,
}

impl GoalPoseHead {
    /// The number of outputs.
    pub const OUTPUTS: usize = 4;

    /// A seeded head for tokens of width `d`. The output bias starts at `[0, 0, 1, 0]`,
    /// the goal at the robot, so that the heading outputs do not begin a unit away from
    /// every target (Adam moves a bias by about the learning rate per step).
    pub fn init(d: usize, seed: u64, device: &Device) -> Self {
        let h = (d / 2).max(16);
        let mut head = Self {
            fc1: LinearConfig::new(d, h).init(device),
            fc2: LinearConfig::new(h, Self::OUTPUTS).init(device),
        }
        .map(&mut SeededInit::new(seed));
        head.fc2.bias = Some(burn::module::Param::from_tensor(Tensor::from_data(
            TensorData::new(vec![0.0f32, 0.0, 1.0, 0.0], [Self::OUTPUTS]),
            device,
        )));
        head
    }

    /// `[B, d]` to `[B, 4]`.
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.fc2.forward(relu(self.fc1.forward(x)))
    }
}

/// Everything after the backbones.
#[derive(Module, Debug)]
pub struct FusionHead {
    /// `concat(rgb, depth)` features to an observation token.
    pub obs_proj: Linear,
    /// Goal-backbone features to the goal token.
    pub goal_proj: Linear,
    /// The token mixer.
    pub transformer: TransformerEncoder,
    /// The temporal-distance head.
    pub distance: DistanceHead,
    /// The relative goal pose head (when the configuration asks for one).
    pub goal_pose: Option<GoalPoseHead>,
}

/// One RGB-D frame, already preprocessed (see [`crate::preprocess`]).
#[derive(Clone, Debug)]
pub struct Frame {
    /// `[B, 3, H, W]`, ImageNet-normalised.
    pub rgb: Tensor<4>,
    /// `[B, 1, H, W]`, in `[0, 1]`.
    pub depth: Tensor<4>,
}

/// The encoder's input for a batch.
#[derive(Clone, Debug)]
pub struct EncoderInput {
    /// The current frame.
    pub current: Frame,
    /// The goal image `[B, 3, H, W]`, ImageNet-normalised.
    pub goal: Tensor<4>,
    /// Past frames, oldest first; exactly `context_frames` of them.
    pub past: Vec<Frame>,
    /// Per sample, whether the goal is hidden (NoMaD's goal masking; `None`: all visible).
    pub goal_mask: Option<Vec<bool>>,
}

impl EncoderInput {
    /// A current frame and a goal, no past frames, goal visible.
    pub fn new(rgb: Tensor<4>, depth: Tensor<4>, goal: Tensor<4>) -> Self {
        Self {
            current: Frame { rgb, depth },
            goal,
            past: Vec::new(),
            goal_mask: None,
        }
    }
}

/// What the encoder produces.
#[derive(Clone, Debug)]
pub struct EncoderOutput {
    /// `C_t`, `[B, d_model]`: the condition of the generator and the evaluator.
    pub context: Tensor<2>,
    /// The Transformer's output tokens `[B, context_frames + 2, d_model]`.
    pub tokens: Tensor<3>,
}

/// Parameter counts of the encoder, by component.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EncoderParams {
    /// The RGB backbone.
    pub rgb_backbone: usize,
    /// The depth backbone.
    pub depth_backbone: usize,
    /// The observation + goal backbone.
    pub goal_backbone: usize,
    /// The observation projection.
    pub obs_projection: usize,
    /// The goal projection.
    pub goal_projection: usize,
    /// The Transformer.
    pub transformer: usize,
    /// The temporal-distance head.
    pub distance_head: usize,
    /// The relative goal pose head (0 without one).
    #[serde(default)]
    pub goal_pose_head: usize,
    /// Sum of all.
    pub total: usize,
}

/// RGB, depth and observation+goal EfficientNets with the fusion Transformer.
#[derive(Module, Debug)]
pub struct ObservationEncoder {
    /// RGB backbone (3 channels).
    pub rgb: EfficientNet,
    /// Depth backbone (1 channel).
    pub depth: EfficientNet,
    /// Observation + goal backbone (6 channels).
    pub goal: EfficientNet,
    /// Projections, Transformer, distance head.
    pub head: FusionHead,
    /// The configuration it was built from.
    #[module(skip)]
    pub config: EncoderConfig,
}

fn check_image(what: &str, t: &Tensor<4>, b: usize, c: usize, hw: [usize; 2]) -> Result<()> {
    let dims = t.dims();
    if dims != [b, c, hw[0], hw[1]] {
        return Err(shape_err(
            what,
            format!("{:?}", [b, c, hw[0], hw[1]]),
            format!("{dims:?}"),
        ));
    }
    Ok(())
}

fn check_finite(what: &str, t: &Tensor<4>) -> Result<()> {
    let bad = t.clone().is_nan().any().into_scalar::<bool>()
        || t.clone().abs().max().into_scalar::<f32>().is_infinite();
    if bad {
        return Err(EncoderError::NonFinite {
            what: what.to_string(),
        });
    }
    Ok(())
}

/// Sinusoidal positions `[n, d]` (Vaswani et al.; NoMaD's `PositionalEncoding`).
pub fn sinusoidal_positions(n: usize, d: usize, device: &Device) -> Tensor<2> {
    let mut v = vec![0.0f32; n * d];
    for p in 0..n {
        for i in 0..d {
            let k = (i / 2 * 2) as f32;
            let angle = p as f32 / 10000f32.powf(k / d as f32);
            v[p * d + i] = if i % 2 == 0 { angle.sin() } else { angle.cos() };
        }
    }
    Tensor::from_data(TensorData::new(v, [n, d]), device)
}

impl ObservationEncoder {
    /// Checks the input: every image `[B, C, H, W]` with the configured size, the right
    /// channel counts, one batch size, finite values, `context_frames` past frames.
    pub fn validate(&self, input: &EncoderInput) -> Result<()> {
        let hw = self.config.image_size;
        let b = input.current.rgb.dims()[0];
        if b == 0 {
            return Err(shape_err("batch", "at least one sample", "0"));
        }
        if input.past.len() != self.config.context_frames {
            return Err(shape_err(
                "past frames",
                self.config.context_frames.to_string(),
                input.past.len().to_string(),
            ));
        }
        let mut images = vec![
            ("current RGB", &input.current.rgb, 3),
            ("current depth", &input.current.depth, 1),
            ("goal RGB", &input.goal, 3),
        ];
        for f in &input.past {
            images.push(("past RGB", &f.rgb, 3));
            images.push(("past depth", &f.depth, 1));
        }
        for (what, t, c) in images {
            check_image(what, t, b, c, hw)?;
            check_finite(what, t)?;
        }
        if let Some(mask) = &input.goal_mask
            && mask.len() != b
        {
            return Err(shape_err(
                "goal mask",
                b.to_string(),
                mask.len().to_string(),
            ));
        }
        Ok(())
    }

    /// Encodes a batch: `C_t` and the output tokens.
    pub fn forward(&self, input: &EncoderInput) -> Result<EncoderOutput> {
        self.forward_with(input, None)
    }

    fn forward_with(
        &self,
        input: &EncoderInput,
        folded: Option<&FoldedBackbones>,
    ) -> Result<EncoderOutput> {
        self.validate(input)?;
        let device = input.current.rgb.device();
        let b = input.current.rgb.dims()[0];
        let n_obs = input.past.len() + 1;
        // All observation frames through the RGB and depth backbones in one batch each.
        let frames: Vec<&Frame> = input
            .past
            .iter()
            .chain(std::iter::once(&input.current))
            .collect();
        let rgb = Tensor::cat(frames.iter().map(|f| f.rgb.clone()).collect(), 0);
        let depth = Tensor::cat(frames.iter().map(|f| f.depth.clone()).collect(), 0);
        let stacked = Tensor::cat(vec![input.current.rgb.clone(), input.goal.clone()], 1);
        let [rgb_f, depth_f, goal_f] = self.backbone_features(rgb, depth, stacked, folded)?;
        let feats = Tensor::cat(vec![rgb_f, depth_f], 1);
        let obs = self.head.obs_proj.forward(feats); // [n_obs * B, d]
        let d = self.config.d_model;
        let obs = obs.reshape([n_obs, b, d]).swap_dims(0, 1); // [B, n_obs, d]
        let goal = self.head.goal_proj.forward(goal_f).reshape([b, 1, d]);
        let n = n_obs + 1;
        let tokens =
            Tensor::cat(vec![obs, goal], 1) + sinusoidal_positions(n, d, &device).unsqueeze::<3>();
        let mut tin = TransformerEncoderInput::new(tokens);
        let masked: Option<&Vec<bool>> = input.goal_mask.as_ref().filter(|m| m.iter().any(|&x| x));
        if let Some(mask) = masked {
            let pad: Vec<bool> = mask
                .iter()
                .flat_map(|&m| (0..n).map(move |i| m && i == n - 1))
                .collect();
            tin = tin.mask_pad(Tensor::<2, Bool>::from_data(
                TensorData::new(pad, [b, n]),
                &device,
            ));
        }
        let out = self.head.transformer.forward(tin);
        let context = match masked {
            None => out.clone().mean_dim(1).reshape([b, d]),
            Some(mask) => {
                // Zero the goal token where masked and rescale by n / (n - 1).
                let w: Vec<f32> = mask
                    .iter()
                    .flat_map(|&m| {
                        (0..n).map(move |i| {
                            if !m {
                                1.0
                            } else if i == n - 1 {
                                0.0
                            } else {
                                n as f32 / (n - 1) as f32
                            }
                        })
                    })
                    .collect();
                let w = Tensor::<3>::from_data(TensorData::new(w, [b, n, 1]), &device);
                (out.clone() * w).mean_dim(1).reshape([b, d])
            }
        };
        Ok(EncoderOutput {
            context,
            tokens: out,
        })
    }

    /// The contexts of one current frame (`rgb [1, 3, H, W]`, `depth [1, 1, H, W]`, no past
    /// frames) against `G` goal images `[G, 3, H, W]`: the same numbers as
    /// [`forward`](Self::forward) on the frame repeated `G` times, but the RGB and depth
    /// backbones run once instead of `G` times (what localizing one observation against
    /// many graph nodes needs).
    pub fn forward_one_to_many(&self, current: &Frame, goals: Tensor<4>) -> Result<EncoderOutput> {
        self.forward_one_to_many_with(current, goals, None)
    }

    fn forward_one_to_many_with(
        &self,
        current: &Frame,
        goals: Tensor<4>,
        folded: Option<&FoldedBackbones>,
    ) -> Result<EncoderOutput> {
        let g = goals.dims()[0];
        if self.config.context_frames != 0 {
            return Err(EncoderError::InvalidConfig(
                "forward_one_to_many needs context_frames = 0".into(),
            ));
        }
        let hw = self.config.image_size;
        check_image("current RGB", &current.rgb, 1, 3, hw)?;
        check_image("current depth", &current.depth, 1, 1, hw)?;
        check_image("goal images", &goals, g.max(1), 3, hw)?;
        check_finite("current RGB", &current.rgb)?;
        check_finite("current depth", &current.depth)?;
        check_finite("goal images", &goals)?;
        let device = current.rgb.device();
        let d = self.config.d_model;
        let stacked = Tensor::cat(vec![current.rgb.clone().repeat_dim(0, g), goals], 1);
        let [rgb_f, depth_f, goal_f] =
            self.backbone_features(current.rgb.clone(), current.depth.clone(), stacked, folded)?;
        let obs = self
            .head
            .obs_proj
            .forward(Tensor::cat(vec![rgb_f, depth_f], 1))
            .reshape([1, 1, d])
            .repeat_dim(0, g);
        let goal = self.head.goal_proj.forward(goal_f).reshape([g, 1, d]);
        let tokens =
            Tensor::cat(vec![obs, goal], 1) + sinusoidal_positions(2, d, &device).unsqueeze::<3>();
        let out = self
            .head
            .transformer
            .forward(TransformerEncoderInput::new(tokens));
        Ok(EncoderOutput {
            context: out.clone().mean_dim(1).reshape([g, d]),
            tokens: out,
        })
    }

    /// The pooled features of the RGB, depth and goal (6-channel) backbones: through burn's
    /// ops, or through `folded` copies, the three at once on rayon's threads.
    fn backbone_features(
        &self,
        rgb: Tensor<4>,
        depth: Tensor<4>,
        stacked: Tensor<4>,
        folded: Option<&FoldedBackbones>,
    ) -> Result<[Tensor<2>; 3]> {
        let Some(f) = folded else {
            return Ok([
                self.rgb.forward_unchecked(rgb),
                self.depth.forward_unchecked(depth),
                self.goal.forward_unchecked(stacked),
            ]);
        };
        let device = rgb.device();
        let host = |t: Tensor<4>| {
            let dims = t.dims();
            let v = t.into_data().convert::<f32>().try_into_vec::<f32>();
            (v.unwrap_or_default(), dims)
        };
        let run = |net: &FoldedEfficientNet, (v, [b, _, h, w]): (Vec<f32>, [usize; 4])| {
            net.forward(&v, b, h, w)
                .map(|out| (out, b, net.feature_dim()))
        };
        let (x_rgb, x_depth, x_goal) = (host(rgb), host(depth), host(stacked));
        let (r, (d, g)) = rayon::join(
            || run(&f.rgb, x_rgb),
            || rayon::join(|| run(&f.depth, x_depth), || run(&f.goal, x_goal)),
        );
        let tensor = |(out, b, n): (Vec<f32>, usize, usize)| {
            Tensor::<2>::from_data(TensorData::new(out, [b, n]), &device)
        };
        Ok([tensor(r?), tensor(d?), tensor(g?)])
    }

    /// The three backbones folded for inference ([`EfficientNet::fold_for_inference`]).
    pub fn fold_backbones(&self) -> Result<FoldedBackbones> {
        Ok(FoldedBackbones {
            rgb: self.rgb.fold_for_inference()?,
            depth: self.depth.fold_for_inference()?,
            goal: self.goal.fold_for_inference()?,
        })
    }

    /// This encoder prepared for inference: on plain Flex the backbones run folded
    /// ([`crate::folded`]; the same numbers up to float rounding, 2.5 to 3 times faster
    /// at batch 1 on a 2-core CPU); elsewhere (autodiff, other devices) it is the encoder
    /// itself. It borrows the encoder, so the weights cannot
    /// change under it.
    pub fn for_inference(&self) -> Result<InferenceEncoder<'_>> {
        let device = self.devices().into_iter().next().unwrap_or_default();
        let folded = crate::fast::applies(&device)
            .then(|| self.fold_backbones())
            .transpose()?;
        Ok(InferenceEncoder {
            encoder: self,
            folded,
        })
    }

    /// This encoder as an [`InferenceEncoder`] that runs burn's ops (no folding).
    pub fn unfolded(&self) -> InferenceEncoder<'_> {
        InferenceEncoder {
            encoder: self,
            folded: None,
        }
    }

    /// Predicted temporal distance (steps) from a context `[B, d_model]` computed with the
    /// goal visible.
    pub fn distance(&self, context: Tensor<2>) -> Result<Tensor<1>> {
        self.check_context(&context)?;
        Ok(self.head.distance.forward(context))
    }

    fn check_context(&self, context: &Tensor<2>) -> Result<()> {
        let dims = context.dims();
        if dims[1] != self.config.d_model || dims[0] == 0 {
            return Err(shape_err(
                "context",
                format!("[B>0, {}]", self.config.d_model),
                format!("{dims:?}"),
            ));
        }
        Ok(())
    }

    /// The relative goal pose `[B, 4]` (see [`GoalPoseHead`]) from a context `[B, d_model]`
    /// computed with the goal visible; an error when the encoder has no such head.
    pub fn goal_pose(&self, context: Tensor<2>) -> Result<Tensor<2>> {
        let Some(head) = &self.head.goal_pose else {
            return Err(EncoderError::InvalidConfig(
                "this encoder has no goal pose head (config.goal_pose_head = false)".into(),
            ));
        };
        self.check_context(&context)?;
        Ok(head.forward(context))
    }

    /// The same encoder with a freshly initialised goal pose head (seeded by the
    /// configuration), keeping every other weight: to add the auxiliary target to a
    /// trained encoder. An encoder that has one keeps it.
    pub fn with_goal_pose_head(mut self) -> Self {
        if self.head.goal_pose.is_none() {
            let device = self.head.distance.fc1.weight.val().device();
            let seed = self.config.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 5;
            self.head.goal_pose = Some(GoalPoseHead::init(self.config.d_model, seed, &device));
        }
        self.config.goal_pose_head = true;
        self
    }

    /// Parameter counts by component.
    pub fn param_counts(&self) -> EncoderParams {
        let p = EncoderParams {
            rgb_backbone: count_params(&self.rgb),
            depth_backbone: count_params(&self.depth),
            goal_backbone: count_params(&self.goal),
            obs_projection: count_params(&self.head.obs_proj),
            goal_projection: count_params(&self.head.goal_proj),
            transformer: count_params(&self.head.transformer),
            distance_head: count_params(&self.head.distance),
            goal_pose_head: self.head.goal_pose.as_ref().map_or(0, count_params),
            total: 0,
        };
        EncoderParams {
            total: p.rgb_backbone
                + p.depth_backbone
                + p.goal_backbone
                + p.obs_projection
                + p.goal_projection
                + p.transformer
                + p.distance_head
                + p.goal_pose_head,
            ..p
        }
    }
}

/// The three backbones of an [`ObservationEncoder`] folded for inference
/// ([`ObservationEncoder::fold_backbones`]).
#[derive(Clone, Debug)]
pub struct FoldedBackbones {
    /// The RGB backbone.
    pub rgb: FoldedEfficientNet,
    /// The depth backbone.
    pub depth: FoldedEfficientNet,
    /// The observation + goal backbone.
    pub goal: FoldedEfficientNet,
}

/// An [`ObservationEncoder`] prepared for inference ([`ObservationEncoder::for_inference`]):
/// the same methods, with folded backbones where they apply.
#[derive(Clone, Debug)]
pub struct InferenceEncoder<'a> {
    encoder: &'a ObservationEncoder,
    folded: Option<FoldedBackbones>,
}

impl InferenceEncoder<'_> {
    /// The encoder.
    pub fn encoder(&self) -> &ObservationEncoder {
        self.encoder
    }

    /// Whether the backbones run folded.
    pub fn is_folded(&self) -> bool {
        self.folded.is_some()
    }

    /// [`ObservationEncoder::forward`].
    pub fn forward(&self, input: &EncoderInput) -> Result<EncoderOutput> {
        self.encoder.forward_with(input, self.folded.as_ref())
    }

    /// [`ObservationEncoder::forward_one_to_many`].
    pub fn forward_one_to_many(&self, current: &Frame, goals: Tensor<4>) -> Result<EncoderOutput> {
        self.encoder
            .forward_one_to_many_with(current, goals, self.folded.as_ref())
    }
}
