//! What follows the backbones: the token projections and Transformer ([`FusionHead`]),
//! and the heads on `C_t`, the temporal distance and the relative goal pose.

use burn::module::Module;
use burn::nn::transformer::TransformerEncoder;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

use super::encoder::ObservationEncoder;
use crate::error::{EncoderError, Result, shape_err};
use crate::init::SeededInit;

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

impl ObservationEncoder {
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

    /// The same encoder, every weight kept, taking `[height, width]` images: its backbones
    /// pool globally and its tokens do not depend on the image size, so a trained encoder
    /// runs (and can be fine-tuned) at another resolution. A zero size is an error.
    pub fn with_image_size(mut self, size: [usize; 2]) -> Result<Self> {
        let mut config = self.config.clone();
        config.image_size = size;
        config.validate()?;
        self.config = config;
        Ok(self)
    }
}
