//! The scene families ([`SceneFamily`]) and the train / val / test seed splits
//! ([`Split`]), with their names and parsing.

use std::ops::Range;

use serde::{Deserialize, Serialize};

use crate::error::{Result, WorldError};

/// The scene families.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SceneFamily {
    /// Small flats, in-domain (Gibson's stand-in).
    Apartment,
    /// Large office floors, cross-domain (MP3D's stand-in).
    Office,
}

impl SceneFamily {
    /// `"apartment"` or `"office"`.
    pub fn name(&self) -> &'static str {
        match self {
            SceneFamily::Apartment => "apartment",
            SceneFamily::Office => "office",
        }
    }

    /// Parses `"apartment"` or `"office"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "apartment" => Ok(SceneFamily::Apartment),
            "office" => Ok(SceneFamily::Office),
            other => Err(WorldError::InvalidConfig {
                field: "family",
                reason: format!("unknown scene family `{other}`: expected `apartment` or `office`"),
            }),
        }
    }

    /// The names [`SceneFamily::parse`] (and `FromStr`) take.
    pub const NAMES: &'static [&'static str] = &["apartment", "office"];

    pub(super) fn stream(&self) -> u64 {
        match self {
            SceneFamily::Apartment => 0x0A9A_47E0,
            SceneFamily::Office => 0x0FF1_CE00,
        }
    }
}

/// Train, validation and test seed ranges.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Seeds 0 – 999,999.
    Train,
    /// Seeds 1,000,000 – 1,000,999.
    Val,
    /// Seeds 2,000,000 – 2,000,999.
    Test,
}

impl Split {
    /// The seeds of this split (the same for both families).
    pub fn seeds(&self) -> Range<u64> {
        match self {
            Split::Train => 0..1_000_000,
            Split::Val => 1_000_000..1_001_000,
            Split::Test => 2_000_000..2_001_000,
        }
    }

    /// The `index`-th seed of the split.
    pub fn seed(&self, index: u64) -> Result<u64> {
        let range = self.seeds();
        let seed = range.start + index;
        if range.contains(&seed) {
            Ok(seed)
        } else {
            Err(WorldError::InvalidConfig {
                field: "split index",
                reason: format!(
                    "{self:?} has {} seeds, index {index} is past its end",
                    range.end - range.start
                ),
            })
        }
    }

    /// Which split a seed belongs to, if any.
    pub fn of_seed(seed: u64) -> Option<Split> {
        [Split::Train, Split::Val, Split::Test]
            .into_iter()
            .find(|s| s.seeds().contains(&seed))
    }

    /// Parses `"train"`, `"val"` or `"test"`.
    pub fn parse(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "train" => Ok(Split::Train),
            "val" | "validation" => Ok(Split::Val),
            "test" => Ok(Split::Test),
            other => Err(WorldError::InvalidConfig {
                field: "split",
                reason: format!("unknown split `{other}`: expected `train`, `val` or `test`"),
            }),
        }
    }

    /// The names [`Split::parse`] (and `FromStr`) take.
    pub const NAMES: &'static [&'static str] = &["train", "val", "test"];

    /// `"train"`, `"val"` or `"test"`.
    pub fn name(&self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Test => "test",
        }
    }
}

impl std::str::FromStr for SceneFamily {
    type Err = WorldError;

    fn from_str(s: &str) -> Result<Self> {
        Self::parse(s)
    }
}

impl std::str::FromStr for Split {
    type Err = WorldError;

    fn from_str(s: &str) -> Result<Self> {
        Self::parse(s)
    }
}
