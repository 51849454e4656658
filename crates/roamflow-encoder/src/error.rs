//! The crate's error type.

use std::path::PathBuf;

/// Everything that can go wrong in `roamflow-encoder`.
#[derive(Debug, thiserror::Error)]
pub enum EncoderError {
    /// A configuration value is out of range.
    #[error("invalid encoder configuration: {0}")]
    InvalidConfig(String),
    /// An input tensor or buffer has the wrong shape, channel count or length.
    #[error("shape mismatch for {what}: expected {expected}, found {found}")]
    Shape {
        /// Which input.
        what: String,
        /// What was expected.
        expected: String,
        /// What was given.
        found: String,
    },
    /// An input contains NaN or an infinity.
    #[error("{what} contains NaN or infinite values")]
    NonFinite {
        /// Which input.
        what: String,
    },
    /// A checkpoint could not be written or read (missing, truncated, another architecture).
    #[error("checkpoint {path}: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What went wrong, as burn reported it.
        message: String,
    },
    /// A weight file (torchvision `.pth` or safetensors) could not be opened or parsed.
    #[error("weight file {path}: {message}")]
    WeightFile {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A tensor the model needs is absent from the weight file.
    #[error("weight file lacks tensor `{key}`")]
    MissingWeight {
        /// The torchvision key.
        key: String,
    },
    /// A tensor in the weight file has a shape the model cannot use.
    #[error("tensor `{key}` has shape {found:?}, the model needs {expected:?}")]
    WeightShape {
        /// The torchvision key.
        key: String,
        /// The model's shape.
        expected: Vec<usize>,
        /// The file's shape.
        found: Vec<usize>,
    },
    /// torchvision weights only fit the BatchNorm variant.
    #[error("torchvision weights need the BatchNorm backbone, this one uses {0}")]
    UnsupportedNorm(String),
}

/// `Result` with [`EncoderError`].
pub type Result<T, E = EncoderError> = std::result::Result<T, E>;

pub(crate) fn shape_err(
    what: impl Into<String>,
    expected: impl Into<String>,
    found: impl Into<String>,
) -> EncoderError {
    EncoderError::Shape {
        what: what.into(),
        expected: expected.into(),
        found: found.into(),
    }
}
