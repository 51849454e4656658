//! Scenes on disk: JSON with a format version, read, parsed and validated, and written.

use std::path::Path;

use serde::Deserialize;

use super::data::{SCENE_FORMAT_VERSION, Scene};
use super::validate::invalid;
use crate::error::{Result, WorldError};

impl Scene {
    /// Reads a scene from a JSON file and validates it.
    pub fn load(path: impl AsRef<Path>) -> Result<Scene> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_json_named(&text, path)
    }

    /// Parses and validates a scene from a JSON string.
    pub fn from_json(text: &str) -> Result<Scene> {
        Self::from_json_named(text, Path::new("<string>"))
    }

    fn from_json_named(text: &str, path: &Path) -> Result<Scene> {
        // Check the version before the body so that a newer file says so instead of
        // failing on a field this build does not know.
        #[derive(Deserialize)]
        struct Version {
            format_version: Option<u32>,
        }
        let version: Version = serde_json::from_str(text).map_err(|source| WorldError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        match version.format_version {
            Some(SCENE_FORMAT_VERSION) => {}
            Some(found) => {
                return Err(WorldError::UnsupportedVersion {
                    found,
                    supported: SCENE_FORMAT_VERSION,
                });
            }
            None => return Err(invalid("format_version", "missing")),
        }
        let scene: Scene = serde_json::from_str(text).map_err(|source| WorldError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        scene.validate()?;
        Ok(scene)
    }

    /// The scene as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a scene always serializes")
    }

    /// Writes the scene as JSON.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        std::fs::write(path, self.to_json()).map_err(|source| WorldError::Io {
            path: path.to_path_buf(),
            source,
        })
    }
}
