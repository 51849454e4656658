//! Checkpoint files: a JSON header (format version, what the file is, the configuration,
//! training state) beside binary sections (burnpack weights, optimizer state).
//!
//! Three layouts ([`read`](fn@read) takes each: a folder, or a file told apart by its first
//! bytes):
//!
//! - **A burnpack file** ([`write_pack`]), what weights-only policy files are: burn's own
//!   format, so any burn tool opens it (`burn_store::BurnpackStore`, `burn_pack::Reader`).
//!   The JSON header is the metadata entry [`HEADER_KEY`], and [`CHECKSUM_KEY`] holds an
//!   FNV-1a checksum of the header and the tensors (names, dtypes, shapes and bytes), since
//!   burnpack has none.
//!   It reads back as one section: the file's bytes, which `ModuleRecord::from_bytes` takes.
//! - **A folder** ([`write_folder`]), what resumable training checkpoints are since session
//!   15, laid out as burn's own training checkpoints are, a file per part: `model.bpk` (the
//!   weights as a burnpack policy file: `navigate --checkpoint RUN/checkpoint/model.bpk`
//!   runs it), one file per further part (optimizer states, Stage II's heads) and
//!   [`FOLDER_INDEX`] (`state.json`: the header with the training counters and curves, and
//!   each part's length and checksum).
//! - **The container** ([`write`](fn@write)), the layout of resumable checkpoints
//!   (`checkpoint.rfp`: weights, optimizer states and training state in sections) and of
//!   policy files written before sessions 15 and 14; still read. All integers
//!   little-endian:
//!
//! ```text
//! magic      8 bytes   "RFLOWCKP"
//! version    u32       CHECKPOINT_VERSION
//! header     u64 length, then UTF-8 JSON
//! sections   u32 count, then per section: u64 length, u64 FNV-1a checksum, bytes
//! ```
//!
//! Files are written to a temporary name and renamed ([`crate::atomic`]), and a folder is
//! written beside the old one and swapped in, so an interrupted save leaves the previous
//! checkpoint intact. A truncated, damaged or missing file, another format, another
//! version or a checksum mismatch is an [`Error::Checkpoint`] naming the file.

use std::path::Path;

use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::optim::record::OptimizerRecord;
use burn::store::ModuleRecord;
use burn::tensor::Bytes;

use crate::error::{Error, Result};

mod folder;
pub use folder::{FOLDER_INDEX, FOLDER_MODEL, resumable_in, write_folder};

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

/// The burnpack metadata key holding a policy file's JSON header.
pub const HEADER_KEY: &str = "roamflow.header";

/// The burnpack metadata key holding the checksum of a policy file's header and tensors.
pub const CHECKSUM_KEY: &str = "roamflow.fnv1a";

/// FNV-1a over the header and the tensors (in the reader's order): each name, dtype and
/// dimension with its length, then the data, so that no field can run into the next.
fn pack_checksum(
    header: &str,
    tensors: &[burn_pack::Tensor],
) -> std::result::Result<u64, burn_pack::Error> {
    let mut all = Vec::new();
    let mut field = |bytes: &[u8]| {
        all.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
        all.extend_from_slice(bytes);
    };
    field(header.as_bytes());
    for t in tensors {
        field(t.name.as_bytes());
        field(format!("{:?}", t.dtype).as_bytes());
        let dims: Vec<u8> = t
            .shape
            .to_vec()
            .iter()
            .flat_map(|&d| (d as u64).to_le_bytes())
            .collect();
        field(&dims);
        field(&t.to_bytes()?);
    }
    Ok(fnv1a(&all))
}

/// Writes `weights` (burnpack bytes, [`module_bytes`]) to `path` as a burnpack file whose
/// metadata holds `header` ([`HEADER_KEY`]) and a checksum of both ([`CHECKSUM_KEY`]),
/// through a temporary file and a rename.
pub fn write_pack(path: &Path, header: &str, weights: Vec<u8>) -> Result<()> {
    let bytes = pack_bytes(path, header, weights)?;
    crate::atomic::write_atomic(path, &bytes).map_err(|(p, e)| Error::io(&p, e))
}

/// The bytes [`write_pack`] writes; `path` names the file in errors.
fn pack_bytes(path: &Path, header: &str, weights: Vec<u8>) -> Result<Vec<u8>> {
    let bad = |e: burn_pack::Error| Error::checkpoint(path, format!("burnpack: {e}"));
    let tensors = burn_pack::Reader::from_bytes(Bytes::from_bytes_vec(weights))
        .and_then(burn_pack::Reader::into_tensors)
        .map_err(bad)?;
    let checksum = pack_checksum(header, &tensors).map_err(bad)?;
    let bytes = burn_pack::Writer::new(tensors)
        .with_metadata(HEADER_KEY, header)
        .with_metadata(CHECKSUM_KEY, &format!("{checksum:016x}"))
        .into_bytes()
        .map_err(bad)?;
    Ok(bytes.to_vec())
}

/// Reads a burnpack policy file written by [`write_pack`]: its header and one section, the
/// file's bytes.
fn parse_pack(path: &Path, bytes: Vec<u8>) -> Result<Container> {
    let bad = |reason: String| Error::checkpoint(path, reason);
    let reader =
        burn_pack::Reader::from_bytes(Bytes::from_bytes_vec(bytes.clone())).map_err(|e| {
            bad(format!(
                "not a RoamFlow checkpoint (neither layout reads it: {e})"
            ))
        })?;
    let metadata = reader.metadata().clone();
    let header = metadata.get(HEADER_KEY).cloned().ok_or_else(|| {
        bad(format!(
            "a burnpack file without a RoamFlow header (metadata key `{HEADER_KEY}`)"
        ))
    })?;
    let want = metadata.get(CHECKSUM_KEY).ok_or_else(|| {
        bad(format!(
            "no tensor checksum (metadata key `{CHECKSUM_KEY}`)"
        ))
    })?;
    let tensors = reader
        .into_tensors()
        .map_err(|e| bad(format!("damaged tensors: {e}")))?;
    let got = pack_checksum(&header, &tensors).map_err(|e| bad(format!("damaged tensors: {e}")))?;
    if format!("{got:016x}") != *want {
        return Err(bad(
            "the header or the tensors are damaged (checksum mismatch)".into(),
        ));
    }
    Ok(Container {
        header,
        sections: vec![bytes],
    })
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

/// Reads a checkpoint of any layout: a folder written by [`write_folder`] (or the copy an
/// interrupted [`write_folder`] left beside it), a container written by
/// [`write`](fn@write), or a burnpack file written by [`write_pack`] (its one section is
/// the whole file).
pub fn read(path: &Path) -> Result<Container> {
    if let Some(folder) = folder::existing(path) {
        return folder::read(&folder);
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if bytes.starts_with(MAGIC) {
        parse(path, &bytes)
    } else {
        parse_pack(path, bytes)
    }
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

    pub(super) fn pack_of(values: &[f32]) -> Vec<u8> {
        let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let t = burn_pack::Tensor::new(
            "w".to_string(),
            burn_pack::DType::F32,
            vec![values.len()],
            Some(7),
            Bytes::from_bytes_vec(raw),
        );
        burn_pack::Writer::new(vec![t])
            .into_bytes()
            .unwrap()
            .to_vec()
    }

    #[test]
    fn a_burnpack_policy_file_round_trips_and_its_damage_is_caught() {
        let dir = std::env::temp_dir().join(format!("roamflow-pack-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.rfp");
        let weights: Vec<f32> = (0..300).map(|i| i as f32 * 0.5).collect();
        write_pack(&path, "{\"kind\":\"policy\"}", pack_of(&weights)).unwrap();
        let c = read(&path).unwrap();
        assert_eq!(c.header, "{\"kind\":\"policy\"}");
        assert_eq!(c.sections.len(), 1);
        // It is a plain burnpack file: burn's reader opens it, header and tensors alike.
        let reader = burn_pack::Reader::from_file(&path).unwrap();
        assert_eq!(reader.metadata()[HEADER_KEY], c.header);
        let back = reader.tensor_data("w").unwrap();
        let back: Vec<f32> = back
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
            .collect();
        assert_eq!(back, weights);

        let bytes = std::fs::read(&path).unwrap();
        let n = bytes.len();
        // A flipped byte in the tensor data (the file ends with it): checksum error.
        let mut flipped = bytes.clone();
        flipped[n - 8] ^= 0x40;
        std::fs::write(&path, &flipped).unwrap();
        let err = read(&path).unwrap_err().to_string();
        assert!(err.contains("damaged") && err.contains("p.rfp"), "{err}");
        // An edited header that still parses: the checksum covers it too.
        let reader = burn_pack::Reader::from_bytes(Bytes::from_bytes_vec(bytes.clone())).unwrap();
        let sum = reader.metadata()[CHECKSUM_KEY].clone();
        let edited = burn_pack::Writer::new(reader.into_tensors().unwrap())
            .with_metadata(HEADER_KEY, "{\"kind\":\"stage1\"}")
            .with_metadata(CHECKSUM_KEY, &sum)
            .into_bytes()
            .unwrap();
        std::fs::write(&path, &*edited).unwrap();
        let err = read(&path).unwrap_err().to_string();
        assert!(err.contains("damaged"), "{err}");
        // Truncated.
        std::fs::write(&path, &bytes[..n / 2]).unwrap();
        let err = read(&path).unwrap_err().to_string();
        assert!(err.contains("p.rfp"), "{err}");
        // A burnpack file of someone else's, without a header.
        std::fs::write(&path, pack_of(&weights)).unwrap();
        let err = read(&path).unwrap_err().to_string();
        assert!(err.contains(HEADER_KEY), "{err}");
        // Neither layout.
        std::fs::write(&path, b"\x89PNG\r\n\x1a\n rest of a png").unwrap();
        let err = read(&path).unwrap_err().to_string();
        assert!(err.contains("not a RoamFlow checkpoint"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
