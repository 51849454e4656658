//! Saving and loading weights (burn's burnpack format).
//!
//! Only parameters and norm statistics are stored; build the module from its configuration
//! (a serde struct) first, then load. A missing, truncated or foreign file is an error.

use std::path::Path;

use burn::module::Module;

use crate::error::{EncoderError, Result};

/// Writes `module`'s weights to `path` (`.bpk` is customary).
pub fn save_weights<M: Module>(module: &M, path: impl AsRef<Path>) -> Result<()> {
    let path = path.as_ref();
    module
        .clone()
        .save_file(path)
        .map_err(|e| EncoderError::Checkpoint {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
}

/// Loads weights written by [`save_weights`] into `module` (which fixes the architecture
/// and the device).
pub fn load_weights<M: Module>(module: M, path: impl AsRef<Path>) -> Result<M> {
    let path = path.as_ref();
    module
        .try_load_file(path)
        .map_err(|e| EncoderError::Checkpoint {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
}
