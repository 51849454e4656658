//! The encoder's input (frames, goal, goal mask) and output (`C_t` and the tokens).

use burn::tensor::Tensor;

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
    /// Draw the backbones' stochastic depth masks (in training) from ChaCha streams of this
    /// seed instead of the device's generator, which is one per process: what threads that
    /// train concurrently need for reproducible runs. `None` (the default): the device's.
    pub drop_path_seed: Option<u64>,
}

impl EncoderInput {
    /// A current frame and a goal, no past frames, goal visible.
    pub fn new(rgb: Tensor<4>, depth: Tensor<4>, goal: Tensor<4>) -> Self {
        Self {
            current: Frame { rgb, depth },
            goal,
            past: Vec::new(),
            goal_mask: None,
            drop_path_seed: None,
        }
    }
}

/// The Transformer's input: what [`ObservationEncoder::tokens`] hands to
/// [`ObservationEncoder::fuse`].
///
/// [`ObservationEncoder::tokens`]: super::ObservationEncoder::tokens
/// [`ObservationEncoder::fuse`]: super::ObservationEncoder::fuse
#[derive(Clone, Debug)]
pub struct FusionTokens {
    /// The observation tokens and the goal token, with positions, `[B, context_frames + 2,
    /// d_model]`.
    pub tokens: Tensor<3>,
    /// The goal mask, where it hides at least one goal.
    pub goal_mask: Option<Vec<bool>>,
}

/// What the encoder produces.
#[derive(Clone, Debug)]
pub struct EncoderOutput {
    /// `C_t`, `[B, d_model]`: the condition of the generator and the evaluator.
    pub context: Tensor<2>,
    /// The Transformer's output tokens `[B, context_frames + 2, d_model]`.
    pub tokens: Tensor<3>,
}
