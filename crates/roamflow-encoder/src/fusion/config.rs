//! The encoder's configuration, its named scales (paper, small, tiny), and building the
//! encoder from it.

use burn::module::Module;
use burn::nn::LinearConfig;
use burn::nn::transformer::TransformerEncoderConfig;
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use super::encoder::ObservationEncoder;
use super::heads::{DistanceHead, FusionHead, GoalPoseHead};
use crate::efficientnet::{EfficientNetConfig, NormKind};
use crate::error::{EncoderError, Result};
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
    /// Whether the observation token has a depth backbone (RGB-D, the paper's). Default
    /// true; false for the baselines the paper runs without depth (NoMaD, NaviBridger),
    /// whose observation token is the RGB features alone (the input still carries a
    /// depth image, which is then unused).
    pub depth: bool,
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
            depth: true,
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

    pub(crate) fn validate(&self) -> Result<()> {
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
        let depth = if self.depth {
            Some(self.backbone(1, s ^ 2).init(device)?)
        } else {
            None
        };
        let goal = self.backbone(6, s ^ 3).init(device)?;
        let f = rgb.feature_dim;
        let d = self.d_model;
        let mut head = FusionHead {
            obs_proj: LinearConfig::new(if self.depth { 2 * f } else { f }, d).init(device),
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
