//! The one error type of this crate.

use std::path::PathBuf;

/// Everything that can go wrong in `roamflow-world`.
///
/// Bad input (a scene file that does not parse, a degenerate polygon, a NaN pose, an
/// unreachable goal) always comes back as one of these, never as a panic.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A scene file is not valid JSON for a [`Scene`](crate::Scene).
    #[error("{path}: not a valid scene file: {source}")]
    Parse {
        /// The file (or `<string>` for in-memory JSON).
        path: PathBuf,
        /// serde's message, with line and column.
        source: serde_json::Error,
    },
    /// The scene parsed but describes something impossible.
    #[error("invalid scene at `{location}`: {reason}")]
    InvalidScene {
        /// Where in the scene, as a path such as `walls[3].b`.
        location: String,
        /// What is wrong there.
        reason: String,
    },
    /// A scene whose format version this build cannot read.
    #[error("scene format version {found} is not supported (this build reads version {supported})")]
    UnsupportedVersion {
        /// The version in the file.
        found: u32,
        /// The version this build writes and reads.
        supported: u32,
    },
    /// The scene leaves no room for the robot anywhere.
    #[error("scene `{scene}` has no free space for a robot of radius {radius} m")]
    NoFreeSpace {
        /// The scene's name.
        scene: String,
        /// The robot radius used.
        radius: f32,
    },
    /// A pose, point or command that is not finite.
    #[error("non-finite {what}: {value}")]
    NonFinite {
        /// What was given (for example `pose` or `velocity command`).
        what: &'static str,
        /// The offending value, printed.
        value: String,
    },
    /// The navmesh could not be built.
    #[error("navmesh construction failed: {reason}")]
    NavMesh {
        /// What went wrong.
        reason: String,
    },
    /// A query point outside the navigable space.
    #[error("point ({x:.3}, {y:.3}) is not navigable")]
    NotNavigable {
        /// x in metres.
        x: f32,
        /// y in metres.
        y: f32,
    },
    /// No collision-free path joins the two poses.
    #[error("no path from ({from_x:.2}, {from_y:.2}) to ({to_x:.2}, {to_y:.2}): {reason}")]
    Unreachable {
        /// Start x.
        from_x: f32,
        /// Start y.
        from_y: f32,
        /// Goal x.
        to_x: f32,
        /// Goal y.
        to_y: f32,
        /// Why (disconnected, search budget exhausted, ...).
        reason: String,
    },
    /// The episode sampler could not find an episode within its attempt budget.
    #[error("could not sample an episode after {attempts} attempts: {reason}")]
    SamplingFailed {
        /// How many attempts were made.
        attempts: usize,
        /// What kept failing.
        reason: String,
    },
    /// A configuration value out of its valid range.
    #[error("invalid configuration `{field}`: {reason}")]
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// Encoding or writing an image failed.
    #[error("{path}: cannot write image: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: image::ImageError,
    },
}

/// `Result` with [`WorldError`].
pub type Result<T, E = WorldError> = std::result::Result<T, E>;
