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

use std::path::{Path, PathBuf};
use std::sync::Once;

use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder, RgbImage};
use plotters::coord::Shift;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Width in pixels of one panel of a figure written by [`Figure::save_png`].
pub const PANEL_WIDTH: u32 = 640;
/// Height in pixels of one panel of a figure written by [`Figure::save_png`].
pub const PANEL_HEIGHT: u32 = 400;

/// The series colours, in the order series are given them (the ninth reuses the first).
///
/// The Okabe-Ito palette, reordered so that the colours that show best on white come
/// first: blue, vermillion, bluish green, orange, sky blue, reddish purple, black, yellow.
pub const PALETTE: [[u8; 3]; 8] = [
    [0x00, 0x72, 0xB2],
    [0xD5, 0x5E, 0x00],
    [0x00, 0x9E, 0x73],
    [0xE6, 0x9F, 0x00],
    [0x56, 0xB4, 0xE9],
    [0xCC, 0x79, 0xA7],
    [0x00, 0x00, 0x00],
    [0xF0, 0xE4, 0x42],
];

/// The family name the embedded font is registered under.
const FONT: &str = "sans-serif";
const INK: RGBColor = RGBColor(40, 40, 40);
const GRID: RGBColor = RGBColor(232, 232, 232);
const MUTED: RGBColor = RGBColor(128, 128, 128);
/// Below this a panel has no room for axes: it stays blank.
const MIN_PANEL: (u32, u32) = (160, 100);

/// Why a figure could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Creating or writing the file failed (for example, its directory does not exist).
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The PNG encoder refused the image (for example, one with a zero side).
    #[error("{path}: cannot encode PNG: {source}")]
    Encode {
        /// The file.
        path: PathBuf,
        /// The encoder's error.
        source: image::ImageError,
    },
}

/// One named line of a chart.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Series {
    /// The name shown in the legend; a series with an empty name is left out of it.
    pub name: String,
    /// The points `(x, y)`, joined in the order given. A point with a non-finite
    /// coordinate (or one beyond ±1e300, or, on a log axis, a non-positive `y`) is skipped
    /// and breaks the line.
    pub points: Vec<(f64, f64)>,
}

/// Whether a coordinate can be drawn: finite and small enough that an axis span over it
/// stays finite (pixel positions of larger ones overflow).
fn usable(v: f64) -> bool {
    v.is_finite() && v.abs() <= 1e300
}

impl Series {
    /// A series from a name and its points.
    pub fn new(name: impl Into<String>, points: impl IntoIterator<Item = (f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points: points.into_iter().collect(),
        }
    }

    /// The drawable stretches of the line: runs of consecutive valid points.
    fn runs(&self, log_y: bool) -> Vec<Vec<(f64, f64)>> {
        let mut runs = vec![Vec::new()];
        for &(x, y) in &self.points {
            if usable(x) && usable(y) && (!log_y || y > 0.0) {
                runs.last_mut().expect("never empty").push((x, y));
            } else if !runs.last().expect("never empty").is_empty() {
                runs.push(Vec::new());
            }
        }
        runs.retain(|r| !r.is_empty());
        runs
    }
}

/// One panel: a line chart with a title, axis labels, ticks and a legend.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Chart {
    /// The title, drawn above the plot area (empty for none).
    pub title: String,
    /// The label under the x axis (empty for none).
    pub x_label: String,
    /// The label beside the y axis (empty for none).
    pub y_label: String,
    /// The lines, coloured in order from [`PALETTE`].
    pub series: Vec<Series>,
    /// Whether the y axis is logarithmic (base 10).
    pub log_y: bool,
}

impl Chart {
    /// An empty chart with a linear y axis.
    pub fn new(
        title: impl Into<String>,
        x_label: impl Into<String>,
        y_label: impl Into<String>,
    ) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            log_y: false,
        }
    }

    /// Adds a series (builder style).
    pub fn series(
        mut self,
        name: impl Into<String>,
        points: impl IntoIterator<Item = (f64, f64)>,
    ) -> Self {
        self.series.push(Series::new(name, points));
        self
    }

    /// Makes the y axis logarithmic or linear (builder style).
    pub fn log_y(mut self, on: bool) -> Self {
        self.log_y = on;
        self
    }

    /// Draws the chart on a white image of `width` x `height` pixels. Text and lines
    /// grow by whole factors from 1280x800 on; a panel under 160x100 stays blank.
    pub fn render(&self, width: u32, height: u32) -> RgbImage {
        Figure {
            charts: vec![self.clone()],
            columns: 1,
        }
        .render(width, height)
    }

    /// Draws the chart into `area`. Errors of the backend are given up on quietly (what
    /// was drawn stays): a chart is a diagnostic, not worth failing a run for.
    fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) {
        let (w, h) = area.dim_in_pixel();
        if w < MIN_PANEL.0 || h < MIN_PANEL.1 {
            return;
        }
        let _ = self.try_draw(area, (w / 640).min(h / 400).max(1));
    }

    fn try_draw<DB: DrawingBackend>(
        &self,
        area: &DrawingArea<DB, Shift>,
        scale: u32,
    ) -> Result<(), String> {
        let s = scale as i32;
        let runs: Vec<Vec<Vec<(f64, f64)>>> =
            self.series.iter().map(|x| x.runs(self.log_y)).collect();
        let points = || runs.iter().flatten().flatten();
        let caption = (FONT, 16 * s).into_font().color(&INK);
        let (Some(xr), Some(yr)) = (
            padded_range(points().map(|p| p.0), 0.03, false),
            padded_range(points().map(|p| p.1), 0.05, self.log_y),
        ) else {
            let inner = area
                .titled(&sanitize(&self.title), caption)
                .map_err(|e| e.to_string())?;
            let (w, h) = inner.dim_in_pixel();
            let style = (FONT, 14 * s)
                .into_font()
                .color(&MUTED)
                .pos(Pos::new(HPos::Center, VPos::Center));
            inner
                .draw_text("no data", &style, (w as i32 / 2, h as i32 / 2))
                .map_err(|e| e.to_string())?;
            return Ok(());
        };
        let mut builder = ChartBuilder::on(area);
        builder
            .caption(sanitize(&self.title), caption)
            .margin(10 * s)
            .x_label_area_size(34 * s)
            .y_label_area_size(62 * s);
        if self.log_y {
            let ticks = log_ticks(yr.0, yr.1);
            let ctx = builder
                .build_cartesian_2d(xr.0..xr.1, (yr.0..yr.1).log_scale().with_key_points(ticks))
                .map_err(|e| e.to_string())?;
            self.finish(ctx, &runs, s)
        } else {
            let ctx = builder
                .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
                .map_err(|e| e.to_string())?;
            self.finish(ctx, &runs, s)
        }
    }

    /// The grid, the lines and the legend on a built coordinate system.
    fn finish<'a, DB: DrawingBackend + 'a, Y>(
        &self,
        mut ctx: ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
        runs: &[Vec<Vec<(f64, f64)>>],
        s: i32,
    ) -> Result<(), String>
    where
        Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
    {
        let label = (FONT, 12 * s).into_font().color(&INK);
        ctx.configure_mesh()
            .x_desc(sanitize(&self.x_label))
            .y_desc(sanitize(&self.y_label))
            .label_style(label.clone())
            .axis_desc_style(label.clone())
            .bold_line_style(GRID)
            .max_light_lines(0)
            .x_label_formatter(&|v| compact(*v))
            .y_label_formatter(&|v| compact(*v))
            .x_labels(6)
            .y_labels(6)
            .draw()
            .map_err(|e| e.to_string())?;
        let mut named = false;
        for (k, (series, runs)) in self.series.iter().zip(runs).enumerate() {
            let [r, g, b] = PALETTE[k % PALETTE.len()];
            let colour = RGBColor(r, g, b);
            let style = colour.stroke_width(2 * s as u32);
            for (j, run) in runs.iter().enumerate() {
                let drawn = if run.len() == 1 {
                    ctx.draw_series(std::iter::once(Circle::new(run[0], 3 * s, colour.filled())))
                } else {
                    ctx.draw_series(LineSeries::new(run.iter().copied(), style))
                }
                .map_err(|e| e.to_string())?;
                if j == 0 && !series.name.is_empty() {
                    named = true;
                    drawn
                        .label(sanitize(&series.name))
                        .legend(move |(x, y)| PathElement::new([(x, y), (x + 18 * s, y)], style));
                }
            }
        }
        if named {
            ctx.configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(GRID)
                .label_font(label)
                .draw()
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// A grid of charts drawn into one image, filled row by row.
#[derive(Debug, Clone, PartialEq)]
pub struct Figure {
    /// The panels, left to right and then top to bottom.
    pub charts: Vec<Chart>,
    /// Panels per row; 0 is taken as 1, and more than there are charts as one row.
    pub columns: usize,
}

impl Figure {
    /// `(columns, rows)` of the grid (one empty panel for a figure without charts).
    fn grid(&self) -> (usize, usize) {
        let n = self.charts.len().max(1);
        let cols = self.columns.clamp(1, n);
        (cols, n.div_ceil(cols))
    }

    fn size(&self, panel_w: u32, panel_h: u32) -> (u32, u32) {
        let (cols, rows) = self.grid();
        let side = |count: usize, size: u32| {
            u32::try_from(count)
                .unwrap_or(u32::MAX)
                .saturating_mul(size)
        };
        (side(cols, panel_w), side(rows, panel_h))
    }

    fn draw<DB: DrawingBackend>(&self, root: DrawingArea<DB, Shift>) {
        register_font();
        let _ = root.fill(&WHITE);
        let (cols, rows) = self.grid();
        let panels = root.split_evenly((rows, cols));
        let empty = Chart::default();
        let charts = if self.charts.is_empty() {
            std::slice::from_ref(&empty)
        } else {
            &self.charts[..]
        };
        for (chart, panel) in charts.iter().zip(&panels) {
            chart.draw(panel);
        }
        let _ = root.present();
    }

    /// Draws every chart into a `panel_w` x `panel_h` cell of one image.
    ///
    /// A figure without charts draws a single empty panel.
    pub fn render(&self, panel_w: u32, panel_h: u32) -> RgbImage {
        let (w, h) = self.size(panel_w, panel_h);
        let mut buffer = vec![255u8; w as usize * h as usize * 3];
        if w > 0 && h > 0 {
            self.draw(BitMapBackend::with_buffer(&mut buffer, (w, h)).into_drawing_area());
        }
        RgbImage::from_raw(w, h, buffer).expect("the buffer has w * h * 3 bytes")
    }

    /// The figure as an SVG document with [`PANEL_WIDTH`] x [`PANEL_HEIGHT`] panels.
    pub fn render_svg(&self) -> String {
        let mut text = String::new();
        let size = self.size(PANEL_WIDTH, PANEL_HEIGHT);
        self.draw(SVGBackend::with_string(&mut text, size).into_drawing_area());
        text
    }

    /// Renders the figure with [`PANEL_WIDTH`] x [`PANEL_HEIGHT`] panels and writes it to
    /// `path` as a PNG, replacing any file there (atomically).
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), PlotError> {
        write_png(&self.render(PANEL_WIDTH, PANEL_HEIGHT), path.as_ref())
    }

    /// Writes [`Figure::render_svg`] to `path`, replacing any file there (atomically).
    pub fn save_svg(&self, path: impl AsRef<Path>) -> Result<(), PlotError> {
        write_file(path.as_ref(), self.render_svg().as_bytes())
    }

    /// Writes both: the PNG at `path` and the SVG beside it (`path` with `.svg`).
    pub fn save_png_and_svg(&self, path: impl AsRef<Path>) -> Result<(), PlotError> {
        let path = path.as_ref();
        self.save_png(path)?;
        self.save_svg(path.with_extension("svg"))
    }
}

/// Makes the embedded font the one plotters sets every text in.
fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid font; were they not, text would be left out, nothing else.
        let _ = plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular());
    });
}

fn write_png(img: &RgbImage, path: &Path) -> Result<(), PlotError> {
    let mut bytes = Vec::new();
    PngEncoder::new(&mut bytes)
        .write_image(
            img.as_raw(),
            img.width(),
            img.height(),
            ExtendedColorType::Rgb8,
        )
        .map_err(|source| PlotError::Encode {
            path: path.to_path_buf(),
            source,
        })?;
    write_file(path, &bytes)
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty())
        && !parent.is_dir()
    {
        // Unlike the other writers, a figure does not create folders: a missing one is
        // almost always a mistyped output path.
        return Err(PlotError::Io {
            path: path.to_path_buf(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such folder"),
        });
    }
    crate::atomic::write_atomic(path, bytes).map_err(|(_, source)| PlotError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The axis range of `values` with a margin of `pad` of its span on each side (in
/// log10 space on a log axis); a single value gets a range around it. `None` without a
/// finite value.
fn padded_range(values: impl Iterator<Item = f64>, pad: f64, log: bool) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        let v = if log { v.log10() } else { v };
        if usable(v) {
            lo = lo.min(v);
            hi = hi.max(v);
        }
    }
    if lo > hi {
        return None;
    }
    // A log axis shows at most this many decades below its top (plotters' log ticks
    // over hundreds of decades take minutes); lower points fall below the frame.
    const MAX_DECADES: f64 = 60.0;
    if log {
        lo = lo.max(hi - MAX_DECADES);
    }
    let span = hi - lo;
    let least = 1e-9 * lo.abs().max(hi.abs()).max(if log { 1.0 } else { 1e-300 });
    let (lo, hi) = if span > least {
        (lo - pad * span, hi + pad * span)
    } else {
        let half = if log {
            0.5
        } else {
            (0.1 * lo.abs()).max(f64::MIN_POSITIVE.sqrt())
        };
        (lo - half, hi + half)
    };
    Some(if log {
        // Padding must not carry a bound past what f64 holds.
        (10f64.powf(lo.max(-300.0)), 10f64.powf(hi.min(300.0)))
    } else {
        (lo, hi)
    })
}

/// Ticks of a log axis over `[lo, hi]`: 1-2-5 times powers of ten, thinned to at most
/// eight (powers of ten only, then every few of them); every integer multiple inside a
/// single decade.
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let within = |m: &[f64], every: i32| -> Vec<f64> {
        let (a, b) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
        (a..=b)
            .filter(|k| k.rem_euclid(every) == 0)
            .flat_map(|k| m.iter().map(move |&m| m * 10f64.powi(k)))
            .filter(|&v| v >= lo && v <= hi)
            .collect()
    };
    let ticks = within(&[1.0, 2.0, 5.0], 1);
    if ticks.len() < 2 {
        let fine = within(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0], 1);
        if fine.len() >= 2 {
            return fine;
        }
        // Narrower still: four steps evenly spaced in log, at two significant digits.
        return (1..=4)
            .map(|i| {
                let v = lo * (hi / lo).powf(f64::from(i) / 5.0);
                let unit = 10f64.powi(v.log10().floor() as i32 - 1);
                (v / unit).round() * unit
            })
            .collect();
    }
    if ticks.len() <= 8 {
        return ticks;
    }
    let decades = within(&[1.0], 1);
    if decades.len() <= 8 {
        return decades;
    }
    within(&[1.0], decades.len().div_ceil(8) as i32)
}

/// A short tick label: up to four significant digits, scientific outside 1e-3..1e5.
fn compact(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let text = format!("{v:.1e}");
        return text.replace(".0e", "e");
    }
    let digits = (3 - a.log10().floor() as i32).clamp(0, 6) as usize;
    let text = format!("{v:.digits$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// Text as one line of printable characters, at most 120 of them.
fn sanitize(text: &str) -> String {
    let flat: String = text
        .chars()
        .map(|c| if c.is_control() { ' ' } else { c })
        .collect();
    if flat.chars().count() > 120 {
        flat.chars().take(117).chain("...".chars()).collect()
    } else {
        flat
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(img: &RgbImage, colour: [u8; 3]) -> usize {
        img.pixels().filter(|p| p.0 == colour).count()
    }

    fn curve(n: usize, f: impl Fn(f64) -> f64) -> Vec<(f64, f64)> {
        (0..n).map(|i| (i as f64, f(i as f64))).collect()
    }

    fn not_white(img: &RgbImage) -> usize {
        img.pixels().filter(|p| p.0 != [255, 255, 255]).count()
    }

    #[test]
    fn two_series_have_size_both_colours_and_text() {
        let chart = Chart::new("loss", "step", "value")
            .series("train", curve(100, |x| 1.0 / (1.0 + x)))
            .series("val", curve(100, |x| 1.2 / (1.0 + x) + 0.05));
        let img = chart.render(640, 400);
        assert_eq!(img.dimensions(), (640, 400));
        assert!(count(&img, PALETTE[0]) > 50, "first series colour missing");
        assert!(count(&img, PALETTE[1]) > 50, "second series colour missing");
        // The title, ticks and legend are drawn with the embedded font.
        let dark = img
            .pixels()
            .filter(|p| p.0.iter().all(|&c| c < 100) && p.0 != PALETTE[0])
            .count();
        assert!(dark > 200, "no text: {dark} dark pixels");
    }

    #[test]
    fn log_y_over_three_decades() {
        let chart = Chart::new("log", "step", "loss")
            .series("a", curve(200, |x| 10f64.powf(-3.0 * x / 199.0)))
            .log_y(true);
        let img = chart.render(640, 400);
        assert_eq!(img.dimensions(), (640, 400));
        assert!(count(&img, PALETTE[0]) > 50);
    }

    #[test]
    fn non_finite_and_non_positive_points_are_gaps() {
        let mut pts = curve(50, |x| x.sin());
        pts[10].1 = f64::NAN;
        pts[20].0 = f64::INFINITY;
        pts[30].1 = f64::NEG_INFINITY;
        pts.push((f64::NAN, f64::NAN));
        let series = Series::new("s", pts.clone());
        assert_eq!(series.runs(false).len(), 4, "three gaps, four stretches");
        let chart = Chart::new("gaps", "x", "y").series("s", pts);
        assert!(count(&chart.render(320, 200), PALETTE[0]) > 20);
        // On a log axis the negative half of the sine is skipped too.
        let log = chart.log_y(true);
        assert!(count(&log.render(320, 200), PALETTE[0]) > 5);
    }

    #[test]
    fn empty_charts_render_no_data() {
        let nan = Chart::new("nan", "x", "y").series("s", vec![(f64::NAN, 1.0); 3]);
        let negative_log = Chart::new("neg", "x", "y")
            .series("s", curve(5, |x| -x))
            .log_y(true);
        for chart in [
            Chart::new("empty", "x", "y"),
            Chart::default(),
            nan,
            negative_log,
        ] {
            let img = chart.render(640, 400);
            assert_eq!(img.dimensions(), (640, 400));
            assert_eq!(count(&img, PALETTE[0]), 0);
            assert!(not_white(&img) > 10, "no `no data` message");
        }
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let charts = [
            Chart::new("one", "x", "y").series("p", vec![(3.0, 4.0)]),
            Chart::new("const", "x", "y").series("c", curve(10, |_| 2.5)),
            Chart::new("zero", "x", "y").series("z", curve(10, |_| 0.0)),
            Chart::new("const log", "x", "y")
                .series("c", curve(10, |_| 1e-4))
                .log_y(true),
            Chart::new("huge", "x", "y")
                .series("h", vec![(-f64::MAX, f64::MAX), (f64::MAX, -f64::MAX)]),
            Chart::new("tiny", "x", "y").series("t", vec![(0.0, 5e-324), (1e-320, 1e-321)]),
            Chart::new("tiny log", "x", "y")
                .series("t", vec![(0.0, 5e-324), (1.0, f64::MAX)])
                .log_y(true),
            Chart::new("narrow", "x", "y").series("n", vec![(0.0, 1.0), (1.0, 1.0 + 1e-15)]),
            Chart::new("offset", "x", "y").series("o", curve(10, |x| 1e6 + x * 1e-3)),
            Chart::new("many", "x", "y")
                .series("a", curve(3, |x| x))
                .series("", curve(3, |x| x))
                .series("b".repeat(300), curve(3, |x| x)),
            Chart::new("\u{e9}\u{1F600}", "\t\n", "x".repeat(1000)).series("s", curve(5, |x| x)),
        ];
        let mut many = Chart::new("twenty", "x", "y");
        for i in 0..20 {
            many = many.series(format!("s{i}"), curve(10, move |x| x * i as f64));
        }
        for chart in charts.iter().chain([&many]) {
            for (w, h) in [
                (0, 0),
                (1, 1),
                (10, 10),
                (50, 30),
                (200, 120),
                (640, 400),
                (1300, 820),
            ] {
                let img = chart.render(w, h);
                assert_eq!(img.dimensions(), (w, h), "{}", chart.title);
            }
        }
        assert!(
            count(&charts[0].render(640, 400), PALETTE[0]) > 3,
            "single point not drawn"
        );
        assert!(
            count(&charts[1].render(640, 400), PALETTE[0]) > 50,
            "constant series not drawn"
        );
        let figure = Figure {
            charts: Vec::new(),
            columns: 0,
        };
        assert_eq!(figure.render(100, 80).dimensions(), (100, 80));
        let figure = Figure {
            charts: charts.to_vec(),
            columns: 0,
        };
        assert_eq!(
            figure.render(64, 40).dimensions(),
            (64, 40 * charts.len() as u32)
        );
    }

    #[test]
    fn ranges_are_padded_and_finite() {
        assert_eq!(
            padded_range([1.0, 3.0].into_iter(), 0.0, false),
            Some((1.0, 3.0))
        );
        let (lo, hi) = padded_range([2.0, 2.0].into_iter(), 0.05, false).unwrap();
        assert!(lo < 2.0 && hi > 2.0);
        let (lo, hi) = padded_range([1e-3, 1.0].into_iter(), 0.0, true).unwrap();
        assert!((lo - 1e-3).abs() < 1e-12 && (hi - 1.0).abs() < 1e-12);
        let (lo, hi) = padded_range([-1e300, 1e300].into_iter(), 0.05, false).unwrap();
        assert!(lo.is_finite() && hi.is_finite() && lo < hi);
        assert_eq!(padded_range([f64::MAX].into_iter(), 0.05, false), None);
        assert_eq!(padded_range([f64::NAN].into_iter(), 0.05, false), None);
    }

    #[test]
    fn log_ticks_are_one_two_five_and_thinned() {
        assert_eq!(
            log_ticks(0.15, 30.0),
            vec![0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0]
        );
        assert_eq!(log_ticks(1e-3, 1e3).len(), 7);
        assert_eq!(log_ticks(3.5, 8.5), vec![4.0, 5.0, 6.0, 7.0, 8.0]);
        let narrow = log_ticks(10.5, 27.0);
        assert_eq!(narrow.len(), 4, "{narrow:?}");
        assert!(narrow.windows(2).all(|w| w[0] < w[1]) && narrow[0] > 10.5 && narrow[3] < 27.0);
        let wide = log_ticks(1e-100, 1e100);
        assert!((2..=9).contains(&wide.len()), "{wide:?}");
    }

    #[test]
    fn tick_labels_are_compact() {
        assert_eq!(compact(0.0), "0");
        assert_eq!(compact(1500.0), "1500");
        assert_eq!(compact(0.25), "0.25");
        assert_eq!(compact(2.0), "2");
        assert_eq!(compact(1e6), "1e6");
        assert_eq!(compact(-2.5e-5), "-2.5e-5");
        assert_eq!(sanitize("a\tb"), "a b");
        assert_eq!(sanitize(&"x".repeat(200)).chars().count(), 120);
    }

    #[test]
    fn png_and_svg_round_trip() {
        let dir = std::env::temp_dir().join(format!("roamflow-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("f.png");
        let chart = Chart::new("t", "x", "y").series("s", curve(10, |x| x * x));
        let figure = Figure {
            charts: vec![chart.clone(), chart.clone(), chart],
            columns: 2,
        };
        figure.save_png_and_svg(&path).unwrap();
        let img = image::open(&path).unwrap();
        assert_eq!(
            (img.width(), img.height()),
            (2 * PANEL_WIDTH, 2 * PANEL_HEIGHT)
        );
        let svg = std::fs::read_to_string(path.with_extension("svg")).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("<text"),
            "{}",
            &svg[..200]
        );
        assert!(svg.contains(">\nt\n</text>"), "the title is text");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn save_into_missing_directory_names_the_path() {
        let path = std::env::temp_dir()
            .join(format!("roamflow-plot-missing-{}", std::process::id()))
            .join("out.png");
        let figure = Figure {
            charts: vec![Chart::new("t", "x", "y")],
            columns: 1,
        };
        for err in [
            figure.save_png(&path).unwrap_err(),
            figure.save_svg(&path).unwrap_err(),
        ] {
            assert!(matches!(&err, PlotError::Io { path: p, .. } if *p == path));
            assert!(err.to_string().contains(&*path.to_string_lossy()), "{err}");
        }
    }

    #[test]
    fn zero_sized_image_is_an_encode_error() {
        let path =
            std::env::temp_dir().join(format!("roamflow-plot-empty-{}.png", std::process::id()));
        let result = write_png(&RgbImage::new(0, 0), &path);
        std::fs::remove_file(&path).ok();
        assert!(
            matches!(result, Err(PlotError::Encode { .. })),
            "{result:?}"
        );
    }
}
