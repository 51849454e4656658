//! The policy checkpoint's header ([`PolicyHeader`]) and its reader.

use super::*;

/// The header of a policy checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PolicyHeader {
    /// [`CHECKPOINT_VERSION`].
    pub format_version: u32,
    /// `"policy"` (weights only) or `"stage1"` (weights, optimizer and training state).
    pub kind: String,
    /// The architecture.
    pub config: PolicyConfig,
    /// Training state for a resumable checkpoint.
    #[serde(default)]
    pub training: Option<serde_json::Value>,
    /// The training stage the weights come from: 1 (imitation; files written before the
    /// field existed read as 1) or 2 (PPO fine-tuning).
    #[serde(default = "first_stage")]
    pub stage: u8,
}

fn first_stage() -> u8 {
    1
}

impl PolicyHeader {
    /// The JSON header of a resumable training checkpoint of `kind` at `stage`, with the
    /// trainer's `state`; `path` names the file in errors.
    pub fn training_json(
        kind: &str,
        stage: u8,
        config: &PolicyConfig,
        state: &impl Serialize,
        path: &Path,
    ) -> Result<String> {
        let header = Self {
            format_version: CHECKPOINT_VERSION,
            kind: kind.into(),
            config: config.clone(),
            training: Some(
                serde_json::to_value(state).map_err(|e| Error::checkpoint(path, e.to_string()))?,
            ),
            stage,
        };
        serde_json::to_string(&header).map_err(|e| Error::checkpoint(path, e.to_string()))
    }
}

/// Reads and checks a policy checkpoint's header; returns it with the binary sections.
pub fn read_policy_checkpoint(path: &Path) -> Result<(PolicyHeader, Vec<Vec<u8>>)> {
    let container = checkpoint::read(path)?;
    let header: PolicyHeader = serde_json::from_str(&container.header)
        .map_err(|e| Error::checkpoint(path, format!("header: {e}")))?;
    if header.format_version != CHECKPOINT_VERSION {
        return Err(Error::checkpoint(
            path,
            format!(
                "header format version {}, this build reads {CHECKPOINT_VERSION}",
                header.format_version
            ),
        ));
    }
    header
        .config
        .validate()
        .map_err(|e| Error::checkpoint(path, format!("its configuration is invalid: {e}")))?;
    Ok((header, container.sections))
}

/// The training stage (1 or 2) of the weights in the policy checkpoint at `path`.
pub fn policy_stage(path: &Path) -> Result<u8> {
    Ok(read_policy_checkpoint(path)?.0.stage)
}
