//! Parameter counts of the encoder, by component.

use serde::{Deserialize, Serialize};

use super::encoder::ObservationEncoder;
use crate::efficientnet::count_params;

/// Parameter counts of the encoder, by component.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct EncoderParams {
    /// The RGB backbone.
    pub rgb_backbone: usize,
    /// The depth backbone (0 without depth).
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

impl ObservationEncoder {
    /// Parameter counts by component.
    pub fn param_counts(&self) -> EncoderParams {
        let p = EncoderParams {
            rgb_backbone: count_params(&self.rgb),
            depth_backbone: self.depth.as_ref().map_or(0, count_params),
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
