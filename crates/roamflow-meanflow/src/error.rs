//! The one error type of this crate.

use std::path::PathBuf;

/// Everything that can go wrong in `roamflow-meanflow`.
///
/// Bad input (a tensor of the wrong shape, a NaN condition, an invalid configuration, a
/// checkpoint that does not fit the model) always comes back as one of these, never as a
/// panic.
#[derive(Debug, thiserror::Error)]
pub enum MeanFlowError {
    /// A tensor does not have the shape the operation needs.
    #[error("shape mismatch for {what}: expected {expected}, found {found:?}")]
    Shape {
        /// Which argument, for example `z` or `cond`.
        what: String,
        /// The expected shape, written out (for example `[B, 8, 2]`).
        expected: String,
        /// The shape that was passed.
        found: Vec<usize>,
    },
    /// An input holds NaN or infinite values.
    #[error("{what} contains NaN or infinite values")]
    NonFinite {
        /// Which argument.
        what: String,
    },
    /// A configuration value is out of range or inconsistent with another one.
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig {
        /// The field, as a path such as `down_dims[1]`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The operation needs something this model or method does not provide (for example an
    /// exact JVP from a model without a tangent pass).
    #[error("unsupported: {0}")]
    Unsupported(String),
    /// Saving or loading model weights failed (I/O, format, or a record that does not fit the
    /// module).
    #[error("{path}: checkpoint error: {source}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// burn's record error.
        source: burn::store::RecordError,
    },
    /// Reading tensor data back to the host failed.
    #[error("could not read tensor data: {0}")]
    Data(String),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// Drawing a figure failed.
    #[error("{path}: cannot draw: {reason}")]
    Plot {
        /// The file.
        path: PathBuf,
        /// What the drawing backend said.
        reason: String,
    },
}

/// `Result` with [`MeanFlowError`].
pub type Result<T> = std::result::Result<T, MeanFlowError>;

impl MeanFlowError {
    /// An [`InvalidConfig`](Self::InvalidConfig) error.
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidConfig {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// A [`Shape`](Self::Shape) error.
    pub fn shape(what: impl Into<String>, expected: impl Into<String>, found: &[usize]) -> Self {
        Self::Shape {
            what: what.into(),
            expected: expected.into(),
            found: found.to_vec(),
        }
    }
}
