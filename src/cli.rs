//! Command-line helpers shared by the examples.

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
