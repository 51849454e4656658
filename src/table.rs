//! CSV tables from serde row types: the header is the row type's field names, so a
//! column can never drift from the value written under it. Files are written atomically
//! ([`crate::atomic`]).

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// Writes `rows` to `path`, one line per row after the header (the header alone for no
/// rows).
pub fn write_csv<T: Serialize + Default>(path: &Path, rows: &[T]) -> Result<()> {
    let mut writer = csv::Writer::from_writer(Vec::new());
    for row in rows {
        writer.serialize(row).map_err(|e| csv_error(path, e))?;
    }
    if rows.is_empty() {
        // The csv writer takes its header from the first row: a default row gives it, and
        // is cut off below, so an empty table still names its columns.
        writer
            .serialize(T::default())
            .map_err(|e| csv_error(path, e))?;
    }
    let mut bytes = writer
        .into_inner()
        .map_err(|e| csv_error(path, e.into_error().into()))?;
    if rows.is_empty() {
        let header_end = bytes
            .iter()
            .position(|&b| b == b'\n')
            .map_or(bytes.len(), |i| i + 1);
        bytes.truncate(header_end);
    }
    crate::atomic::write_atomic(path, &bytes).map_err(|(p, e)| Error::io(&p, e))
}

/// Reads a table written by [`write_csv`] back into its rows.
pub fn read_csv<T: DeserializeOwned>(path: &Path) -> Result<Vec<T>> {
    let mut reader = csv::Reader::from_path(path).map_err(|e| csv_error(path, e))?;
    reader
        .deserialize()
        .collect::<std::result::Result<Vec<T>, _>>()
        .map_err(|e| csv_error(path, e))
}

fn csv_error(path: &Path, e: csv::Error) -> Error {
    Error::Input {
        what: "CSV table",
        reason: format!("{}: {e}", path.display()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Default, PartialEq, Serialize, Deserialize)]
    struct Row {
        step: usize,
        loss: f64,
    }

    #[test]
    fn round_trip_and_header_from_the_fields() {
        let dir = std::env::temp_dir().join(format!("roamflow-table-{}", std::process::id()));
        let path = dir.join("t.csv");
        let rows = vec![
            Row { step: 0, loss: 1.5 },
            Row {
                step: 1,
                loss: 0.25,
            },
        ];
        write_csv(&path, &rows).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().next(), Some("step,loss"));
        assert_eq!(read_csv::<Row>(&path).unwrap(), rows);
        std::fs::write(&path, "step,loss\n1,not-a-number\n").unwrap();
        let err = read_csv::<Row>(&path).unwrap_err().to_string();
        assert!(err.contains("t.csv"), "{err}");
        // No rows: the header alone, which reads back as an empty table.
        write_csv::<Row>(&path, &[]).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "step,loss\n");
        assert!(read_csv::<Row>(&path).unwrap().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
