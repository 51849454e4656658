//! The encoder prepared for inference: its backbones folded ([`crate::folded`]) where
//! that applies, behind the same methods.

use burn::module::Module;
use burn::tensor::Tensor;

use super::encoder::ObservationEncoder;
use super::io::{EncoderInput, EncoderOutput, Frame};
use crate::error::Result;
use crate::folded::FoldedEfficientNet;

impl ObservationEncoder {
    /// The backbones folded for inference ([`EfficientNet::fold_for_inference`]).
    ///
    /// [`EfficientNet::fold_for_inference`]: crate::EfficientNet::fold_for_inference
    pub fn fold_backbones(&self) -> Result<FoldedBackbones> {
        Ok(FoldedBackbones {
            rgb: self.rgb.fold_for_inference()?,
            depth: self
                .depth
                .as_ref()
                .map(|net| net.fold_for_inference())
                .transpose()?,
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
}

/// The three backbones of an [`ObservationEncoder`] folded for inference
/// ([`ObservationEncoder::fold_backbones`]).
#[derive(Clone, Debug)]
pub struct FoldedBackbones {
    /// The RGB backbone.
    pub rgb: FoldedEfficientNet,
    /// The depth backbone (`None` for an encoder without depth).
    pub depth: Option<FoldedEfficientNet>,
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
