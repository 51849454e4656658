//! Checkpoint folders: a resumable training state as a file per part (see the
//! [module](super) docs for the layout).
//!
//! A save writes the whole folder under `<name>.partial`, then swaps it in: the old folder
//! is renamed to `<name>.old`, the new one to `<name>`, and the old one is removed. A save
//! interrupted between the two renames leaves only `<name>.old`, which [`super::read`]
//! then reads, so some complete checkpoint is always on disk.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::{CHECKPOINT_VERSION, Container, fnv1a, pack_bytes, parse_pack};
use crate::error::{Error, Result};

/// The file of a checkpoint folder that lists its parts and holds its header.
pub const FOLDER_INDEX: &str = "state.json";

/// The weights' file of a checkpoint folder: a burnpack policy file.
pub const FOLDER_MODEL: &str = "model.bpk";

/// What [`FOLDER_INDEX`] holds.
#[derive(Debug, Serialize, Deserialize)]
struct Index {
    format_version: u32,
    /// The checkpoint's header (kind, configuration, training state), as JSON.
    header: serde_json::Value,
    /// The parts in section order, the weights first.
    parts: Vec<Part>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Part {
    file: String,
    bytes: u64,
    fnv1a: String,
}

/// Writes a checkpoint folder at `dir`: `weights` (burnpack bytes) as [`FOLDER_MODEL`], a
/// policy file whose own header is `model_header`; each of `parts` (`(file name, bytes)`)
/// as its file; and [`FOLDER_INDEX`] with `header` (JSON) and every part's length and
/// checksum. [`super::read`] returns `header` and the sections in that order (the weights
/// as [`FOLDER_MODEL`]'s bytes). Swapped in whole (see the module docs).
pub fn write_folder(
    dir: &Path,
    header: &str,
    model_header: &str,
    weights: Vec<u8>,
    parts: &[(&str, &[u8])],
) -> Result<()> {
    let header: serde_json::Value = serde_json::from_str(header)
        .map_err(|e| Error::checkpoint(dir, format!("the header is not JSON: {e}")))?;
    for (name, _) in parts {
        let plain = !name.is_empty()
            && name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
            && !name.starts_with('.');
        if !plain || *name == FOLDER_INDEX || *name == FOLDER_MODEL {
            return Err(Error::checkpoint(
                dir,
                format!(
                    "`{name}` cannot name a part (a plain file name, not {FOLDER_INDEX} or {FOLDER_MODEL})"
                ),
            ));
        }
    }
    let model = pack_bytes(&dir.join(FOLDER_MODEL), model_header, weights)?;
    let all: Vec<(&str, &[u8])> = std::iter::once((FOLDER_MODEL, model.as_slice()))
        .chain(parts.iter().copied())
        .collect();
    let index = Index {
        format_version: CHECKPOINT_VERSION,
        header,
        parts: all
            .iter()
            .map(|(file, bytes)| Part {
                file: file.to_string(),
                bytes: bytes.len() as u64,
                fnv1a: format!("{:016x}", fnv1a(bytes)),
            })
            .collect(),
    };
    let index = serde_json::to_vec_pretty(&index)
        .map_err(|e| Error::checkpoint(dir, format!("{FOLDER_INDEX}: {e}")))?;
    let partial = sibling(dir, "partial");
    remove_any(&partial)?;
    let write = |name: &str, bytes: &[u8]| {
        crate::atomic::write_atomic(&partial.join(name), bytes).map_err(|(p, e)| Error::io(&p, e))
    };
    for (file, bytes) in &all {
        write(file, bytes)?;
    }
    write(FOLDER_INDEX, &index)?;
    let old = sibling(dir, "old");
    if dir.exists() {
        remove_any(&old)?;
        std::fs::rename(dir, &old).map_err(|e| Error::io(dir, e))?;
    }
    std::fs::rename(&partial, dir).map_err(|e| Error::io(dir, e))?;
    // The swap is two entries of the parent folder: on disk before the old one goes.
    crate::atomic::sync_parent(dir).map_err(|(p, e)| Error::io(&p, e))?;
    remove_any(&old)
}

/// Removes what stands at `path` (a folder or a file), if anything.
fn remove_any(path: &Path) -> Result<()> {
    let removed = if path.is_dir() {
        std::fs::remove_dir_all(path)
    } else if path.exists() {
        std::fs::remove_file(path)
    } else {
        return Ok(());
    };
    removed.map_err(|e| Error::io(path, e))
}

/// `<dir>.<suffix>` beside `dir`.
/// Built from the last component, so that `RUN/checkpoint/` (a trailing slash) names
/// `RUN/checkpoint.old`, not a folder inside the checkpoint.
fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let mut name = dir.file_name().map(|n| n.to_owned()).unwrap_or_default();
    name.push(".");
    name.push(suffix);
    dir.with_file_name(name)
}

/// The checkpoint folder `path` names: `path` itself if it is a folder, or the `.old` copy
/// an interrupted save left where `path` is missing; `None` if neither is a folder.
pub(super) fn existing(path: &Path) -> Option<PathBuf> {
    if path.is_dir() {
        return Some(path.to_path_buf());
    }
    let old = sibling(path, "old");
    (!path.exists() && old.is_dir()).then_some(old)
}

/// The resumable checkpoint of the run folder `out`: `out/checkpoint` (a folder, or the
/// copy an interrupted save left), else the `out/checkpoint.rfp` file that runs wrote
/// before checkpoints were folders (session 15); `out/checkpoint` if there is neither (so
/// that the error names the folder a run writes).
pub fn resumable_in(out: &Path) -> PathBuf {
    let folder = out.join("checkpoint");
    let file = out.join("checkpoint.rfp");
    if existing(&folder).is_none() && file.is_file() {
        file
    } else {
        folder
    }
}

/// Reads the folder `dir` (see [`write_folder`]).
pub(super) fn read(dir: &Path) -> Result<Container> {
    let index_path = dir.join(FOLDER_INDEX);
    let text = std::fs::read(&index_path).map_err(|e| Error::io(&index_path, e))?;
    let index: Index = serde_json::from_slice(&text)
        .map_err(|e| Error::checkpoint(&index_path, format!("not a checkpoint index: {e}")))?;
    if index.format_version != CHECKPOINT_VERSION {
        return Err(Error::checkpoint(
            &index_path,
            format!(
                "format version {}, this build reads version {CHECKPOINT_VERSION}",
                index.format_version
            ),
        ));
    }
    if index.parts.first().map(|p| p.file.as_str()) != Some(FOLDER_MODEL) {
        return Err(Error::checkpoint(
            &index_path,
            format!("the first part must be {FOLDER_MODEL}"),
        ));
    }
    let mut sections = Vec::with_capacity(index.parts.len());
    for part in &index.parts {
        if part.file.contains(['/', '\\']) || part.file.starts_with('.') {
            return Err(Error::checkpoint(
                &index_path,
                format!("part `{}` is not a file of the folder", part.file),
            ));
        }
        let path = dir.join(&part.file);
        let bytes = std::fs::read(&path).map_err(|e| {
            Error::checkpoint(&path, format!("a part of the checkpoint is missing: {e}"))
        })?;
        if bytes.len() as u64 != part.bytes || format!("{:016x}", fnv1a(&bytes)) != part.fnv1a {
            return Err(Error::checkpoint(
                &path,
                "damaged (its length or checksum differs from state.json's)",
            ));
        }
        sections.push(bytes);
    }
    // The weights are also a policy file of their own: check it reads as one.
    let weights = sections.remove(0);
    let weights = parse_pack(&dir.join(FOLDER_MODEL), weights)?
        .sections
        .remove(0);
    sections.insert(0, weights);
    let header = serde_json::to_string(&index.header)
        .map_err(|e| Error::checkpoint(&index_path, e.to_string()))?;
    Ok(Container { header, sections })
}

#[cfg(test)]
mod tests {
    use super::super::tests::pack_of;
    use super::*;

    fn temp(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("roamflow-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn a_folder_round_trips_and_its_model_is_a_policy_file() {
        let tmp = temp("folder");
        let dir = tmp.join("checkpoint");
        let weights = pack_of(&[1.0, 2.0, 3.0]);
        let header = r#"{"kind":"stage1","training":{"step":7}}"#;
        write_folder(
            &dir,
            header,
            r#"{"kind":"policy"}"#,
            weights,
            &[("optimizer.bin", b"adam"), ("evaluator_optimizer.bin", b"")],
        )
        .unwrap();
        let c = super::super::read(&dir).unwrap();
        assert_eq!(
            serde_json::from_str::<serde_json::Value>(&c.header).unwrap(),
            serde_json::from_str::<serde_json::Value>(header).unwrap()
        );
        assert_eq!(c.sections.len(), 3);
        assert_eq!(
            (c.sections[1].as_slice(), c.sections[2].as_slice()),
            (&b"adam"[..], &b""[..])
        );
        // The model file alone reads as a policy file with its own header.
        let model = super::super::read(&dir.join(FOLDER_MODEL)).unwrap();
        assert_eq!(model.header, r#"{"kind":"policy"}"#);
        assert_eq!(model.sections[0], c.sections[0]);
        // A second save replaces the first and leaves nothing beside it.
        write_folder(
            &dir,
            r#"{"step":8}"#,
            "{}",
            pack_of(&[4.0]),
            &[("optimizer.bin", b"sgd")],
        )
        .unwrap();
        let c = super::super::read(&dir).unwrap();
        assert_eq!((c.header.as_str(), c.sections.len()), (r#"{"step":8}"#, 2));
        let mut names: Vec<String> = std::fs::read_dir(&tmp)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["checkpoint"]);
        std::fs::remove_dir_all(&tmp).ok();
    }

    #[test]
    fn damaged_missing_or_half_swapped_folders() {
        let tmp = temp("folder-damage");
        let dir = tmp.join("checkpoint");
        let save = || {
            write_folder(
                &dir,
                r#"{"step":1}"#,
                "{}",
                pack_of(&[1.0, 2.0]),
                &[("optimizer.bin", b"adam state")],
            )
            .unwrap()
        };
        save();
        // A flipped byte in a part.
        let opt = dir.join("optimizer.bin");
        std::fs::write(&opt, b"adam stat3").unwrap();
        let err = super::super::read(&dir).unwrap_err().to_string();
        assert!(
            err.contains("damaged") && err.contains("optimizer.bin"),
            "{err}"
        );
        // A missing part.
        std::fs::remove_file(&opt).unwrap();
        let err = super::super::read(&dir).unwrap_err().to_string();
        assert!(
            err.contains("missing") && err.contains("optimizer.bin"),
            "{err}"
        );
        // A damaged model (its own checksum and the index's).
        save();
        let model = dir.join(FOLDER_MODEL);
        let mut bytes = std::fs::read(&model).unwrap();
        let n = bytes.len();
        bytes[n - 3] ^= 1;
        std::fs::write(&model, &bytes).unwrap();
        let err = super::super::read(&dir).unwrap_err().to_string();
        assert!(
            err.contains("damaged") && err.contains(FOLDER_MODEL),
            "{err}"
        );
        // An index that is not one, or of another version.
        save();
        let index = dir.join(FOLDER_INDEX);
        std::fs::write(&index, b"{ not json").unwrap();
        let err = super::super::read(&dir).unwrap_err().to_string();
        assert!(err.contains("not a checkpoint index"), "{err}");
        save();
        let text = std::fs::read_to_string(&index)
            .unwrap()
            .replace("\"format_version\": 1", "\"format_version\": 9");
        std::fs::write(&index, text).unwrap();
        let err = super::super::read(&dir).unwrap_err().to_string();
        assert!(err.contains("format version 9"), "{err}");
        // A save interrupted between its renames left only `.old`: that is read.
        save();
        std::fs::rename(&dir, sibling(&dir, "old")).unwrap();
        let c = super::super::read(&dir).unwrap();
        assert_eq!(c.sections[1], b"adam state");
        assert_eq!(resumable_in(&tmp), dir);
        // ... and the next save replaces it.
        save();
        assert!(dir.is_dir() && !sibling(&dir, "old").exists());
        // A trailing slash names the same folder and the same siblings.
        let slashed = PathBuf::from(format!("{}/", dir.display()));
        assert_eq!(sibling(&slashed, "old"), sibling(&dir, "old"));
        write_folder(&slashed, r#"{"step":2}"#, "{}", pack_of(&[1.0]), &[]).unwrap();
        assert_eq!(super::super::read(&dir).unwrap().header, r#"{"step":2}"#);
        assert!(!dir.join(".partial").exists() && !sibling(&dir, "partial").exists());
        // A file standing where the folder goes is replaced by the folder.
        std::fs::remove_dir_all(&dir).unwrap();
        std::fs::write(&dir, b"not a folder").unwrap();
        save();
        assert!(dir.is_dir() && !sibling(&dir, "old").exists());
        // Part names that are not plain file names are refused, and nothing is written.
        let err = write_folder(&dir, "{}", "{}", pack_of(&[1.0]), &[("../x", b"")])
            .unwrap_err()
            .to_string();
        assert!(err.contains("cannot name a part"), "{err}");
        assert!(super::super::read(&dir).is_ok());
        std::fs::remove_dir_all(&tmp).ok();
    }

    #[test]
    fn resumable_in_prefers_the_folder_and_falls_back_to_the_old_file() {
        let tmp = temp("resumable");
        assert_eq!(resumable_in(&tmp), tmp.join("checkpoint"));
        std::fs::write(tmp.join("checkpoint.rfp"), b"x").unwrap();
        assert_eq!(resumable_in(&tmp), tmp.join("checkpoint.rfp"));
        write_folder(&tmp.join("checkpoint"), "{}", "{}", pack_of(&[1.0]), &[]).unwrap();
        assert_eq!(resumable_in(&tmp), tmp.join("checkpoint"));
        std::fs::remove_dir_all(&tmp).ok();
    }
}
