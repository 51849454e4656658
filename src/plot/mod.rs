//! Line charts of training curves, drawn with `plotters`: PNG (through `image`) and SVG.
//!
//! A [`Chart`] is one panel: a title, two axis labels and any number of [`Series`] of
//! `(x, y)` points, drawn as lines in a colour-blind-friendly palette ([`PALETTE`],
//! Okabe-Ito) with a legend and a light grid, on a linear or logarithmic y axis. A
//! [`Figure`] lays several charts out in a grid and writes the whole thing as one PNG
//! ([`Figure::save_png`]) or SVG ([`Figure::save_svg`]).
//!
//! Text is set in DejaVu Sans, embedded in the binary (the `dejavu` crate), so headless
//! machines need no system fonts. Rendering never fails and never panics on data:
//! non-finite points (and non-positive ones on a log axis) leave a gap in their line, a
//! constant series gets a padded range, and a chart with nothing to draw shows an empty
//! panel marked "no data". Only writing the file can fail, with a [`PlotError`] that
//! names the path.
//!
//! ```
//! use roamflow::plot::{Chart, Figure};
//!
//! let loss: Vec<(f64, f64)> = (1..=200).map(|s| (s as f64, 2.0 / s as f64)).collect();
//! let val: Vec<(f64, f64)> = (1..=20).map(|i| (10.0 * i as f64, 2.5 / (10 * i) as f64)).collect();
//! let chart = Chart::new("loss", "step", "loss")
//!     .series("train", loss)
//!     .series("val", val)
//!     .log_y(true);
//! let image = chart.render(640, 400);
//! assert_eq!(image.dimensions(), (640, 400));
//!
//! let figure = Figure { charts: vec![chart], columns: 1 };
//! let path = std::env::temp_dir().join(format!("roamflow-plot-doc-{}.png", std::process::id()));
//! figure.save_png(&path)?;
//! figure.save_svg(path.with_extension("svg"))?;
//! # std::fs::remove_file(&path).ok();
//! # std::fs::remove_file(path.with_extension("svg")).ok();
//! # Ok::<(), roamflow::plot::PlotError>(())
//! ```

mod axes;
mod chart;
mod figure;
mod files;
mod style;
#[cfg(test)]
mod tests;

pub use chart::{Chart, Series};
pub use figure::Figure;
pub use files::PlotError;
pub use style::{PALETTE, PANEL_HEIGHT, PANEL_WIDTH};
