//! The root package's error type: one enum that wraps each component crate's error and
//! adds the failures of composition (checkpoints, datasets, configurations).

use std::path::PathBuf;

/// Everything that can go wrong in the root package.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// From the simulator.
    #[error(transparent)]
    World(#[from] roamflow_world::WorldError),
    /// From the observation encoder.
    #[error(transparent)]
    Encoder(#[from] roamflow_encoder::EncoderError),
    /// From the baselines' generators.
    #[error(transparent)]
    Baseline(#[from] roamflow_baselines::BaselineError),
    /// From the MeanFlow generator.
    #[error(transparent)]
    MeanFlow(#[from] roamflow_meanflow::MeanFlowError),
    /// From the trajectory evaluator.
    #[error(transparent)]
    Evaluator(#[from] roamflow_evaluator::EvaluatorError),
    /// From the PPO pieces of Stage II.
    #[error(transparent)]
    Rl(#[from] roamflow_rl::RlError),
    /// From reading or writing an expert dataset.
    #[error(transparent)]
    Dataset(#[from] crate::dataset::DatasetError),
    /// From the device selection.
    #[error(transparent)]
    Device(#[from] crate::device::DeviceError),
    /// A configuration value out of range, or two parts that do not fit together.
    #[error("invalid configuration `{field}`: {reason}")]
    Config {
        /// The field, dotted (`generator.cond_dim`).
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// A checkpoint that cannot be read, is of another version, or does not fit.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// An observation or goal that cannot be used (wrong size, NaN).
    #[error("invalid {what}: {reason}")]
    Input {
        /// Which input.
        what: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A file that could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A figure that could not be drawn or saved.
    #[error(transparent)]
    Plot(#[from] crate::plot::PlotError),
}

/// `Result` with the root package's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// A [`Error::Config`].
    pub fn config(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Config {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// A [`Error::Checkpoint`].
    pub fn checkpoint(path: impl Into<PathBuf>, reason: impl Into<String>) -> Self {
        Self::Checkpoint {
            path: path.into(),
            reason: reason.into(),
        }
    }

    /// A [`Error::Io`].
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }
}
