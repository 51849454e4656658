//! Configuration files: any of the project's serde config structs as TOML or JSON (by the
//! file's extension), read strictly and written back.
//!
//! A field the struct does not have is an error naming it (dotted, `benchmark.graph_kind`),
//! and so is a value of the wrong type (`benchmark.episodes: invalid type: string "x",
//! expected usize`): a typo never silently falls back to a default. Every example writes the
//! configuration it ran with into its output folder with [`save`], and [`load`] reads it
//! back to the same values.
//!
//! ```
//! use roamflow::config_file::{Format, parse};
//! use roamflow::navigation::BenchmarkConfig;
//!
//! let config: BenchmarkConfig = parse("episodes = 30\ngraph = \"coverage\"", Format::Toml)?;
//! assert_eq!(config.episodes, 30);
//! let typo = parse::<BenchmarkConfig>("episods = 30", Format::Toml).unwrap_err();
//! assert!(typo.to_string().contains("episods"));
//! # Ok::<(), roamflow::Error>(())
//! ```

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{Error, Result};

/// A configuration file's format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// TOML (`.toml`).
    Toml,
    /// JSON (`.json`).
    Json,
}

impl Format {
    /// The format of `path` by its extension; anything but `.json` is TOML.
    pub fn of(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("json") => Self::Json,
            _ => Self::Toml,
        }
    }
}

/// Parses `text`; unknown fields and wrong types are errors naming the field.
pub fn parse<T: DeserializeOwned>(text: &str, format: Format) -> Result<T> {
    let mut unknown: Vec<String> = Vec::new();
    let value: T = match format {
        Format::Toml => {
            let de = toml::Deserializer::parse(text)
                .map_err(|e| Error::config("config file", e.to_string()))?;
            strict(de, &mut unknown)?
        }
        Format::Json => {
            let mut de = serde_json::Deserializer::from_str(text);
            let value = strict(&mut de, &mut unknown)?;
            de.end()
                .map_err(|e| Error::config("config file", e.to_string()))?;
            value
        }
    };
    if let Some(field) = unknown.first() {
        return Err(Error::config(
            field.clone(),
            format!("unknown field `{field}`"),
        ));
    }
    Ok(value)
}

fn strict<'de, D, T>(de: D, unknown: &mut Vec<String>) -> Result<T>
where
    D: serde::Deserializer<'de>,
    T: DeserializeOwned,
{
    let mut record = |path: serde_ignored::Path<'_>| unknown.push(path.to_string());
    let de = serde_ignored::Deserializer::new(de, &mut record);
    serde_path_to_error::deserialize(de).map_err(|e| {
        let path = e.path().to_string();
        Error::config(path, e.into_inner().to_string())
    })
}

/// Reads a configuration file (TOML, or JSON for `.json`).
pub fn load<T: DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse(&text, Format::of(path)).map_err(|e| match e {
        Error::Config { field, reason } => {
            Error::config(field, format!("{reason} (in {})", path.display()))
        }
        other => other,
    })
}

/// Writes `value` to `path` (TOML, or JSON for `.json`), through a temporary file renamed
/// into place so that a stopped run never leaves half a file.
pub fn save<T: Serialize>(value: &T, path: &Path) -> Result<()> {
    let text = match Format::of(path) {
        Format::Toml => toml::to_string_pretty(value)
            .map_err(|e| Error::config("config file", e.to_string()))?,
        Format::Json => serde_json::to_string_pretty(value)
            .map_err(|e| Error::config("config file", e.to_string()))?,
    };
    crate::atomic::write_atomic(path, text.as_bytes()).map_err(|(p, e)| Error::io(&p, e))
}
