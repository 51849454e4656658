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
