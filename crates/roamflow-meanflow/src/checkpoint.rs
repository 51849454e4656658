//! Saving and loading network weights (burn's burnpack format).
//!
//! Only the parameters are stored; build the module from its configuration first (the
//! configurations are serde structs, see for example [`UnetConfig`](crate::UnetConfig)),
//! then load the weights into it. A file whose tensors do not fit the module (another
//! configuration) is an error, not a panic.

use std::path::Path;

use burn::module::Module;

use crate::error::{MeanFlowError, Result};

/// Writes `module`'s parameters to `path` (burnpack; the extension `.bpk` is customary).
pub fn save_weights<M: Module>(module: &M, path: impl AsRef<Path>) -> Result<()> {
    let path = path.as_ref();
    module
        .clone()
        .save_file(path)
        .map_err(|source| MeanFlowError::Checkpoint {
            path: path.to_path_buf(),
            source,
        })
}

/// Loads parameters saved by [`save_weights`] into `module` (which fixes the architecture
/// and the device) and returns it.
pub fn load_weights<M: Module>(module: M, path: impl AsRef<Path>) -> Result<M> {
    let path = path.as_ref();
    module
        .try_load_file(path)
        .map_err(|source| MeanFlowError::Checkpoint {
            path: path.to_path_buf(),
            source,
        })
}
