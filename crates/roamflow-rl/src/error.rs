//! The crate's error type.

/// Everything that can go wrong in this crate: bad settings or inputs, never a panic.
#[derive(Debug, thiserror::Error)]
pub enum RlError {
    /// A setting out of its range.
    #[error("invalid setting {field}: {reason}")]
    InvalidConfig {
        /// The setting's name.
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// Inputs that should have one value per step and do not.
    #[error("{what}: {got} values for {want} steps")]
    LengthMismatch {
        /// Which input.
        what: &'static str,
        /// Its length.
        got: usize,
        /// The number of steps.
        want: usize,
    },
    /// A NaN or infinite input value.
    #[error("{what} at step {index} is not finite ({value})")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// The step.
        index: usize,
        /// The value.
        value: f32,
    },
}

/// `Result` with [`RlError`].
pub type Result<T> = std::result::Result<T, RlError>;

/// `Err(NonFinite)` for the first value of `values` that is NaN or infinite.
pub(crate) fn check_finite(what: &'static str, values: &[f32]) -> Result<()> {
    match values.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(RlError::NonFinite {
            what,
            index,
            value: values[index],
        }),
        None => Ok(()),
    }
}
