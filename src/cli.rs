//! Command-line helpers shared by the examples.

use std::path::PathBuf;
use std::str::FromStr;

use clap::builder::{PossibleValuesParser, TypedValueParser};

/// A clap value parser for an enum with these `names` (its `FromStr` spellings), so that
/// `--help` lists the choices and a wrong one is refused with them:
///
/// ```
/// use clap::Parser;
/// use roamflow_world::SceneFamily;
///
/// #[derive(Parser)]
/// struct Args {
///     #[arg(long, value_parser = roamflow::cli::choice::<SceneFamily>(SceneFamily::NAMES))]
///     family: SceneFamily,
/// }
/// let args = Args::parse_from(["x", "--family", "office"]);
/// assert_eq!(args.family, SceneFamily::Office);
/// assert!(Args::try_parse_from(["x", "--family", "castle"]).is_err());
/// ```
pub fn choice<T>(names: &'static [&'static str]) -> impl TypedValueParser<Value = T>
where
    T: FromStr + Clone + Send + Sync + 'static,
    T::Err: std::fmt::Display,
{
    PossibleValuesParser::new(names).try_map(|s| s.parse::<T>().map_err(|e| e.to_string()))
}

/// A named scale (`tiny`, `small`, `paper`) or a configuration file (TOML or JSON) in its
/// place: what `train_il --config` takes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ScaleOrFile {
    /// One of [`crate::policy::Scale`]'s names.
    Scale(crate::policy::Scale),
    /// Anything else: a file to read with [`crate::config_file::load`].
    File(PathBuf),
}

impl FromStr for ScaleOrFile {
    type Err = std::convert::Infallible;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Ok(match s.parse() {
            Ok(scale) => Self::Scale(scale),
            Err(_) => Self::File(PathBuf::from(s)),
        })
    }
}
