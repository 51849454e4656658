//! The one error type of this crate.

use roamflow_meanflow::MeanFlowError;

/// Everything that can go wrong in `roamflow-baselines`: an invalid configuration, or an
/// error of the shared network and samplers (bad shapes, non-finite inputs), which keeps
/// its own message.
#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    /// A configuration value is out of range.
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig {
        /// The field, as a path such as `ddpm.train_steps`.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A checkpoint or configuration written for one method was given to another.
    #[error("method mismatch: expected {expected}, found {found}")]
    WrongMethod {
        /// The method that was asked for.
        expected: String,
        /// The method the input was written for.
        found: String,
    },
    /// A guidance cost failed or answered with the wrong shape.
    #[error("guidance cost: {reason}")]
    Cost {
        /// What went wrong.
        reason: String,
    },
    /// An error of the shared network, objective or samplers.
    #[error(transparent)]
    MeanFlow(#[from] MeanFlowError),
}

impl BaselineError {
    pub(crate) fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidConfig {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// This crate's result type.
pub type Result<T> = std::result::Result<T, BaselineError>;
