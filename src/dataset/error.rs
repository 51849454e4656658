//! The one error type of the dataset module.

use std::path::PathBuf;

use roamflow_world::WorldError;

/// Everything that can go wrong while collecting, writing or loading a dataset.
///
/// Every variant about a file names it, so a message alone says where to look.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// Reading, writing or listing a file or folder failed.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The folder has no `dataset.json`.
    #[error(
        "not a dataset: {path} is missing (dataset.json is written last, so the collection \
         into this folder may have been interrupted)"
    )]
    NotADataset {
        /// The missing `dataset.json`.
        path: PathBuf,
    },
    /// A file written by another format version.
    #[error("{path} has format version {found}, this build reads version {supported}")]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
        /// The version this build reads ([`FORMAT_VERSION`](super::FORMAT_VERSION)).
        supported: u32,
    },
    /// A JSON file that does not parse into what it should hold.
    #[error("{path}: invalid JSON: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// serde's message, with line and column.
        source: serde_json::Error,
    },
    /// A PNG that cannot be decoded.
    #[error("{path}: cannot decode PNG: {source}")]
    PngDecode {
        /// The file.
        path: PathBuf,
        /// The decoder's error.
        source: image::ImageError,
    },
    /// A PNG that cannot be encoded.
    #[error("{path}: cannot encode PNG: {source}")]
    PngEncode {
        /// The file.
        path: PathBuf,
        /// The encoder's error.
        source: image::ImageError,
    },
    /// A frame whose size or pixel format differs from the trajectory's camera.
    #[error("{path}: expected {expected}, found {found}")]
    FrameFormat {
        /// The PNG.
        path: PathBuf,
        /// What the camera in `meta.json` implies, e.g. `96x96 8-bit RGB`.
        expected: String,
        /// What the file holds.
        found: String,
    },
    /// The number of frames on disk differs from the poses in `meta.json`.
    #[error("{path}: holds {found} frames but meta.json lists {expected} poses")]
    FrameCount {
        /// The `rgb/` or `depth/` folder.
        path: PathBuf,
        /// Number of poses in `meta.json`.
        expected: usize,
        /// Number of PNG files found.
        found: usize,
    },
    /// A trajectory refers to a scene the dataset does not list.
    #[error("{path}: unknown scene `{scene}` (not listed in dataset.json)")]
    UnknownScene {
        /// The `meta.json`.
        path: PathBuf,
        /// The scene name it gives.
        scene: String,
    },
    /// A pose, timestamp or command that is not finite.
    #[error("{path}: non-finite {what} at index {index}")]
    NonFinite {
        /// The `meta.json`.
        path: PathBuf,
        /// `pose`, `timestamp` or `command`.
        what: &'static str,
        /// Its index in the list.
        index: usize,
    },
    /// A file that parses but is inconsistent (list lengths, names, sizes).
    #[error("{path}: {reason}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// A scene file that the simulator rejects.
    #[error("scene file {path}: {source}")]
    Scene {
        /// The scene JSON.
        path: PathBuf,
        /// The simulator's error.
        source: WorldError,
    },
    /// A configuration value out of range.
    #[error("invalid dataset configuration `{field}`: {reason}")]
    Config {
        /// The field, e.g. `episodes` or `camera.width`.
        field: String,
        /// Why.
        reason: String,
    },
    /// A simulator error that stops a collection (not a failed plan, which is skipped).
    #[error("{context}: {source}")]
    World {
        /// What was being done.
        context: String,
        /// The simulator's error.
        source: WorldError,
    },
    /// The scene budget ran out before enough trajectories were collected.
    #[error(
        "collected only {got} of {wanted} trajectories from {scenes} scenes; the episode \
         and expert settings may be infeasible for this scene family"
    )]
    NotEnoughTrajectories {
        /// Trajectories asked for.
        wanted: usize,
        /// Trajectories obtained.
        got: usize,
        /// Scenes tried.
        scenes: usize,
    },
    /// `collect` was pointed at a folder that already holds files.
    #[error("{path} is not empty: collect into a new or empty folder")]
    OutputNotEmpty {
        /// The output folder.
        path: PathBuf,
    },
}

impl DatasetError {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.into(),
            source,
        }
    }
}
