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

mod config;
mod encoder;
mod heads;
mod inference;
mod io;
mod params;
mod positions;

pub use config::EncoderConfig;
pub use encoder::ObservationEncoder;
pub use heads::{DistanceHead, FusionHead, GoalPoseHead};
pub use inference::{FoldedBackbones, InferenceEncoder};
pub use io::{EncoderInput, EncoderOutput, Frame, FusionTokens};
pub use params::EncoderParams;
pub use positions::sinusoidal_positions;
