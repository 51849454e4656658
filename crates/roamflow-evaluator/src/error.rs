//! The one error type of this crate.

/// Everything that can go wrong in `roamflow-evaluator`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvaluatorError {
    /// A tensor or slice with the wrong shape.
    #[error("shape mismatch in {what}: expected {expected}, got {got}")]
    Shape {
        /// Which input.
        what: &'static str,
        /// The shape expected, in words.
        expected: String,
        /// The shape given.
        got: String,
    },
    /// An input containing NaN (or infinity).
    #[error("{what} contains a NaN or infinite value")]
    NonFinite {
        /// Which input.
        what: &'static str,
    },
    /// A configuration value out of range.
    #[error("invalid configuration `{field}`: {reason}")]
    Config {
        /// The field.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// Selection among zero candidates.
    #[error("cannot select among zero candidates")]
    NoCandidates,
}

/// `Result` with [`EvaluatorError`].
pub type Result<T, E = EvaluatorError> = std::result::Result<T, E>;
