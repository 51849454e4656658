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

/// Sends the library's log lines ([`tracing`] events at `info` and above) to stdout as
/// plain lines, without time or level, as the examples print them: what a training log
/// file holds. Call it once at the start of a binary; a second call does nothing.
pub fn init_logging() {
    let _ = tracing_subscriber::fmt()
        .with_writer(std::io::stdout)
        .with_target(false)
        .with_level(false)
        .without_time()
        .with_max_level(tracing::Level::INFO)
        .try_init();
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
