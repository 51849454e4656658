//! The checkpoint container: one file holding a JSON header (format version, what the
//! file is, the configuration, training state) and binary sections (burnpack weights,
//! optimizer state).
//!
//! Layout, all integers little-endian:
//!
//! ```text
//! magic      8 bytes   "RFLOWCKP"
//! version    u32       CHECKPOINT_VERSION
//! header     u64 length, then UTF-8 JSON
//! sections   u32 count, then per section: u64 length, u64 FNV-1a checksum, bytes
//! ```
//!
//! Files are written to a temporary name and renamed, so an interrupted save leaves the
//! previous checkpoint intact. A truncated or damaged file, another magic, another version
//! or a checksum mismatch is an [`Error::Checkpoint`] naming the file.

use std::path::Path;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::optim::record::OptimizerRecord;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;

use crate::error::{Error, Result};

/// A module's weights as burnpack bytes (one checkpoint section).
pub fn module_bytes<M: Module>(module: &M) -> Result<Vec<u8>> {
    let bytes = module
        .clone()
        .into_record()
        .into_bytes()
        .map_err(|e| Error::checkpoint("<memory>", e.to_string()))?;
    Ok(bytes.to_vec())
}

/// An optimizer's state as bytes (one section of a resumable checkpoint); `path` names the
/// file in errors.
pub fn optimizer_bytes(optimizer: &ModuleOptimizer, path: &Path) -> Result<Vec<u8>> {
    let bytes = optimizer
        .to_record()
        .into_bytes()
        .map_err(|e| Error::checkpoint(path, format!("optimizer state: {e}")))?;
    Ok(bytes.to_vec())
}

/// An optimizer state read back from [`optimizer_bytes`]'s bytes.
pub fn optimizer_record(bytes: Vec<u8>, path: &Path) -> Result<OptimizerRecord> {
    OptimizerRecord::from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| Error::checkpoint(path, format!("optimizer state: {e}")))
}

/// Loads burnpack `bytes` ([`module_bytes`]) into `module`; `path` and `what` name the
/// source in errors.
pub fn with_module_bytes<M: Module>(
    module: M,
    bytes: Vec<u8>,
    path: &Path,
    what: &str,
) -> Result<M> {
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes))
        .map_err(|e| Error::checkpoint(path, format!("{what}: {e}")))?;
    module
        .try_load_record(record)
        .map_err(|e| Error::checkpoint(path, format!("{what} do not fit the model: {e}")))
}

/// Version of the container and of the headers written into it.
pub const CHECKPOINT_VERSION: u32 = 1;

const MAGIC: &[u8; 8] = b"RFLOWCKP";

/// The parts of a checkpoint file.
#[derive(Clone, Debug, PartialEq)]
pub struct Container {
    /// The JSON header.
    pub header: String,
    /// The binary sections, in order.
    pub sections: Vec<Vec<u8>>,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Writes `header` and `sections` to `path` (through a temporary file and a rename).
pub fn write(path: &Path, header: &str, sections: &[&[u8]]) -> Result<()> {
    let mut buf = Vec::with_capacity(
        64 + header.len() + sections.iter().map(|s| s.len() + 16).sum::<usize>(),
    );
    buf.extend_from_slice(MAGIC);
    buf.extend_from_slice(&CHECKPOINT_VERSION.to_le_bytes());
    buf.extend_from_slice(&(header.len() as u64).to_le_bytes());
    buf.extend_from_slice(header.as_bytes());
    buf.extend_from_slice(&(sections.len() as u32).to_le_bytes());
    for s in sections {
        buf.extend_from_slice(&(s.len() as u64).to_le_bytes());
        buf.extend_from_slice(&fnv1a(s).to_le_bytes());
        buf.extend_from_slice(s);
    }
    crate::atomic::write_atomic(path, &buf).map_err(|(p, e)| Error::io(&p, e))
}

/// Reads a container written by [`write`](fn@write).
pub fn read(path: &Path) -> Result<Container> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse(path, &bytes)
}

fn parse(path: &Path, bytes: &[u8]) -> Result<Container> {
    let bad = |reason: String| Error::checkpoint(path, reason);
    let mut at = 0usize;
    let mut take = |n: usize, what: &str| -> Result<&[u8]> {
        let end = at
            .checked_add(n)
            .filter(|&e| e <= bytes.len())
            .ok_or_else(|| {
                bad(format!(
                    "truncated: the {what} needs {n} bytes at offset {at}, the file has {}",
                    bytes.len()
                ))
            })?;
        let s = &bytes[at..end];
        at = end;
        Ok(s)
    };
    if take(8, "magic")? != MAGIC {
        return Err(bad("not a RoamFlow checkpoint (wrong magic bytes)".into()));
    }
    let version = u32::from_le_bytes(take(4, "version")?.try_into().expect("4 bytes"));
    if version != CHECKPOINT_VERSION {
        return Err(bad(format!(
            "format version {version}, this build reads version {CHECKPOINT_VERSION}"
        )));
    }
    let header_len = u64::from_le_bytes(take(8, "header length")?.try_into().expect("8 bytes"));
    let header = take(usize::try_from(header_len).unwrap_or(usize::MAX), "header")?;
    let header = std::str::from_utf8(header)
        .map_err(|_| bad("the header is not UTF-8".into()))?
        .to_string();
    let count = u32::from_le_bytes(take(4, "section count")?.try_into().expect("4 bytes"));
    let mut sections = Vec::with_capacity(count.min(16) as usize);
    for i in 0..count {
        let len = u64::from_le_bytes(take(8, "section length")?.try_into().expect("8 bytes"));
        let sum = u64::from_le_bytes(take(8, "section checksum")?.try_into().expect("8 bytes"));
        let data = take(usize::try_from(len).unwrap_or(usize::MAX), "section")?;
        if fnv1a(data) != sum {
            return Err(bad(format!("section {i} is damaged (checksum mismatch)")));
        }
        sections.push(data.to_vec());
    }
    if at != bytes.len() {
        return Err(bad(format!(
            "{} unexpected bytes after the last section",
            bytes.len() - at
        )));
    }
    Ok(Container { header, sections })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_damage_detection() {
        let dir = std::env::temp_dir().join(format!("roamflow-ckpt-{}", std::process::id()));
        let path = dir.join("a.rfp");
        write(&path, "{\"x\":1}", &[b"hello", b"", b"world!"]).unwrap();
        let c = read(&path).unwrap();
        assert_eq!(c.header, "{\"x\":1}");
        assert_eq!(
            c.sections,
            vec![b"hello".to_vec(), vec![], b"world!".to_vec()]
        );

        let mut bytes = std::fs::read(&path).unwrap();
        let n = bytes.len();
        // Flip one payload byte: checksum error.
        bytes[n - 2] ^= 0x40;
        let err = parse(&path, &bytes).unwrap_err().to_string();
        assert!(err.contains("damaged") && err.contains("a.rfp"), "{err}");
        // Truncate: truncation error.
        let err = parse(&path, &bytes[..n - 3]).unwrap_err().to_string();
        assert!(err.contains("truncated"), "{err}");
        // Another version.
        let mut other = std::fs::read(&path).unwrap();
        other[8] = 9;
        let err = parse(&path, &other).unwrap_err().to_string();
        assert!(err.contains("format version 9"), "{err}");
        // Not a checkpoint at all.
        let err = parse(&path, b"PNG....").unwrap_err().to_string();
        assert!(err.contains("truncated") || err.contains("magic"), "{err}");
        let err = parse(&path, b"\x89PNG\r\n\x1a\n rest of a png")
            .unwrap_err()
            .to_string();
        assert!(err.contains("magic"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
