//! The policy checkpoint's header ([`PolicyHeader`]) and its reader.

use super::*;

/// What a policy checkpoint file holds (`kind` in its header: `"policy"`, `"stage1"` or
/// `"stage2"`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CheckpointKind {
    /// Weights only (`RoamFlowPolicy::save`): what inference and `--init` read.
    Policy,
    /// A resumable Stage I run: weights, both optimizer states and the training state.
    Stage1,
    /// A resumable Stage II run: the policy, the noise and value heads, both optimizer
    /// states and the training state.
    Stage2,
}

impl std::fmt::Display for CheckpointKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Policy => "policy",
            Self::Stage1 => "stage1",
            Self::Stage2 => "stage2",
        })
    }
}

/// The header of a policy checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PolicyHeader {
    /// [`CHECKPOINT_VERSION`].
    pub format_version: u32,
    /// What the file holds.
    pub kind: CheckpointKind,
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
        kind: CheckpointKind,
        stage: u8,
        config: &PolicyConfig,
        state: &impl Serialize,
        path: &Path,
    ) -> Result<String> {
        let header = Self {
            format_version: CHECKPOINT_VERSION,
            kind,
            config: config.clone(),
            training: Some(
                serde_json::to_value(state).map_err(|e| Error::checkpoint(path, e.to_string()))?,
            ),
            stage,
        };
        serde_json::to_string(&header).map_err(|e| Error::checkpoint(path, e.to_string()))
    }

    /// The JSON header of a weights-only policy file of `config` at `stage` (what
    /// [`RoamFlowPolicy::save_stage`] writes, and a checkpoint folder's model file holds);
    /// `path` names the file in errors.
    pub fn policy_json(config: &PolicyConfig, stage: u8, path: &Path) -> Result<String> {
        let header = Self {
            format_version: CHECKPOINT_VERSION,
            kind: CheckpointKind::Policy,
            config: config.clone(),
            training: None,
            stage,
        };
        serde_json::to_string_pretty(&header).map_err(|e| Error::checkpoint(path, e.to_string()))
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
