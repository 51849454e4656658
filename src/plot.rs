//! PNG line charts of training curves, drawn with the `image` crate alone.
//!
//! A [`Chart`] is one panel: a title, two axis labels and any number of [`Series`] of
//! `(x, y)` points, drawn as 2 px anti-aliased lines in a colour-blind-friendly palette
//! ([`PALETTE`], Okabe-Ito) with a legend, light grid lines and "nice" ticks (1-2-5 steps
//! on a linear axis, powers of ten on a logarithmic one). A [`Figure`] lays several charts
//! out in a grid and writes the whole thing as one PNG.
//!
//! Everything is drawn here, text included (a built-in 5x7 bitmap font for printable
//! ASCII), so there are no font files and no dependency beyond `image`. Rendering never
//! fails and never panics: non-finite points (and non-positive ones on a log axis) leave a
//! gap in their line, a constant series gets a padded range, and a chart with nothing
//! to draw shows an empty panel marked "no data". Only writing the file can fail, with a
//! [`PlotError`] that names the path.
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
//! # std::fs::remove_file(&path).ok();
//! # Ok::<(), roamflow::plot::PlotError>(())
//! ```

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, ImageEncoder, Rgb, RgbImage};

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
    /// coordinate (or, on a log axis, a non-positive `y`) is skipped and breaks the line.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series from a name and its points.
    pub fn new(name: impl Into<String>, points: impl IntoIterator<Item = (f64, f64)>) -> Self {
        Self {
            name: name.into(),
            points: points.into_iter().collect(),
        }
    }
}

/// One panel: a line chart with a title, axis labels, ticks and a legend.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Chart {
    /// The title, drawn above the plot area (empty for none).
    pub title: String,
    /// The label under the x axis (empty for none).
    pub x_label: String,
    /// The label beside the y axis, written bottom to top (empty for none).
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

    /// Draws the chart on a white image of `width` x `height` pixels.
    ///
    /// Text is drawn at 1x with 2x titles (1x titles on panels under 400x240); from
    /// 1280x800 on, text and line widths grow by whole factors (2x, 3x, ...). An image
    /// too small for a plot area keeps only what fits: the title, or nothing.
    pub fn render(&self, width: u32, height: u32) -> RgbImage {
        let mut img = RgbImage::from_pixel(width, height, BG);
        let (w, h) = (i64::from(width), i64::from(height));
        let s = (w / 640).min(h / 400).max(1);
        let ts = if w >= 400 && h >= 240 { 2 * s } else { s };
        let pad = 8 * s;
        let gap = 3 * s;
        let tick_len = 4 * s;
        let line_h = GLYPH_H * s;

        // Points in transformed space (log10 y on a log axis); `None` is a gap.
        let runs: Vec<Vec<Option<(f64, f64)>>> = self
            .series
            .iter()
            .map(|series| {
                series
                    .points
                    .iter()
                    .map(|&(x, y)| {
                        let ok = x.is_finite() && y.is_finite() && (!self.log_y || y > 0.0);
                        ok.then(|| (x, if self.log_y { y.log10() } else { y }))
                    })
                    .collect()
            })
            .collect();
        let x_range = range(runs.iter().flatten().flatten().map(|p| p.0));
        let y_range = range(runs.iter().flatten().flatten().map(|p| p.1));
        let axes = match (x_range, y_range) {
            (Some(xr), Some(yr)) => {
                Some((Axis::fit(xr, 0.03, false), Axis::fit(yr, 0.05, self.log_y)))
            }
            _ => None,
        };

        let top = pad
            + if self.title.is_empty() {
                0
            } else {
                GLYPH_H * ts + 2 * gap
            };
        let bottom = pad
            + tick_len
            + gap
            + line_h
            + if self.x_label.is_empty() {
                0
            } else {
                2 * gap + line_h
            };
        let y_label_w = if self.y_label.is_empty() {
            0
        } else {
            line_h + 2 * gap
        };
        let ph = h - top - bottom;

        let y_ticks = match axes {
            Some((_, ya)) => ya.ticks(usize::try_from((ph / 50).clamp(2, 8)).unwrap_or(2)),
            None => Vec::new(),
        };
        let label_w = y_ticks
            .iter()
            .map(|t| text_width(&t.label, s))
            .max()
            .unwrap_or(0);
        let left = pad + y_label_w + label_w + gap + tick_len;
        let right = pad + 18 * s;
        let plot = Rect {
            x: left,
            y: top,
            w: w - left - right,
            h: ph,
        };

        // Title over the plot area (or the panel when there is no room for one).
        let title = fit_text(&self.title, w - 2 * pad, ts);
        let tw = text_width(&title, ts);
        let centre = if plot.w > 0 {
            plot.x + plot.w / 2
        } else {
            w / 2
        };
        let tx = (centre - tw / 2).min(w - pad - tw).max(pad.min(w));
        draw_text(&mut img, tx, pad, &title, ts, INK);

        if plot.w < 16 || plot.h < 16 {
            return img;
        }

        // Axis labels.
        let xl = fit_text(&self.x_label, plot.w, s);
        let xw = text_width(&xl, s);
        let xl_y = plot.bottom() + tick_len + gap + line_h + 2 * gap;
        draw_text(&mut img, plot.x + plot.w / 2 - xw / 2, xl_y, &xl, s, INK);
        let yl = fit_text(&self.y_label, plot.h, s);
        let yw = text_width(&yl, s);
        draw_text_up(&mut img, pad, plot.y + plot.h / 2 + yw / 2, &yl, s, INK);

        let Some((xa, ya)) = axes else {
            frame(&mut img, plot);
            let msg = "no data";
            let mw = text_width(msg, s);
            let (mx, my) = (
                plot.x + plot.w / 2 - mw / 2,
                plot.y + plot.h / 2 - line_h / 2,
            );
            draw_text(&mut img, mx, my, msg, s, MUTED);
            return img;
        };

        let to_px = |x: f64, y: f64| {
            let px = plot.x as f64 + xa.frac(x) * plot.w as f64;
            let py = plot.y as f64 + (1.0 - ya.frac(y)) * plot.h as f64;
            (px.clamp(-1e7, 1e7), py.clamp(-1e7, 1e7))
        };
        let col = |x: f64| to_px(x, ya.lo).0.floor() as i64;
        let row = |y: f64| to_px(xa.lo, y).1.floor() as i64;

        // x ticks: fewer until their labels do not overlap.
        let mut target = usize::try_from((plot.w / 100).clamp(2, 8)).unwrap_or(2);
        let x_ticks = loop {
            let ticks = xa.ticks(target);
            let overlap = ticks.windows(2).any(|p| {
                let room =
                    (text_width(&p[0].label, s) + text_width(&p[1].label, s)) / 2 + 2 * 6 * s;
                col(p[1].pos) - col(p[0].pos) < room
            });
            if !overlap || target <= 1 {
                break ticks;
            }
            target -= 1;
        };

        // Grid.
        for t in &x_ticks {
            let c = col(t.pos);
            if c > plot.x && c < plot.right() - 1 {
                fill_rect(&mut img, c, plot.y + 1, 1, plot.h - 2, GRID);
            }
        }
        for t in &y_ticks {
            let r = row(t.pos);
            if r > plot.y && r < plot.bottom() - 1 {
                fill_rect(&mut img, plot.x + 1, r, plot.w - 2, 1, GRID);
            }
        }

        // Lines.
        let inner = Rect {
            x: plot.x + 1,
            y: plot.y + 1,
            w: plot.w - 2,
            h: plot.h - 2,
        };
        for (i, run) in runs.iter().enumerate() {
            let mut mask = Mask::new(inner);
            let pts: Vec<Option<(f64, f64)>> =
                run.iter().map(|p| p.map(|(x, y)| to_px(x, y))).collect();
            for (j, p) in pts.iter().enumerate() {
                let Some(a) = *p else { continue };
                let prev = j.checked_sub(1).and_then(|k| pts[k]);
                let next = pts.get(j + 1).copied().flatten();
                match next {
                    Some(b) => mask.segment(a, b, LINE_HALF_WIDTH * s as f64),
                    None if prev.is_none() => mask.segment(a, a, DOT_RADIUS * s as f64),
                    None => {}
                }
            }
            mask.apply(&mut img, series_colour(i));
        }

        frame(&mut img, plot);

        // Tick marks and labels.
        for t in &x_ticks {
            let c = col(t.pos);
            if c < plot.x || c >= plot.right() {
                continue;
            }
            fill_rect(&mut img, c, plot.bottom(), 1, tick_len, INK);
            let lw = text_width(&t.label, s);
            draw_text(
                &mut img,
                c - lw / 2,
                plot.bottom() + tick_len + gap,
                &t.label,
                s,
                INK,
            );
        }
        for t in &y_ticks {
            let r = row(t.pos);
            if r < plot.y || r >= plot.bottom() {
                continue;
            }
            fill_rect(&mut img, plot.x - tick_len, r, tick_len, 1, INK);
            let lw = text_width(&t.label, s);
            let lx = plot.x - tick_len - gap - lw;
            draw_text(&mut img, lx, r - CAP_H * s / 2, &t.label, s, INK);
        }

        let entries: Vec<(&str, Rgb<u8>)> = self
            .series
            .iter()
            .enumerate()
            .filter(|(_, series)| !series.name.is_empty())
            .map(|(i, series)| (series.name.as_str(), series_colour(i)))
            .collect();
        draw_legend(&mut img, inner, &entries, s);
        img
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
    /// Draws every chart into a `panel_w` x `panel_h` cell of one image.
    ///
    /// A figure without charts draws a single empty panel.
    pub fn render(&self, panel_w: u32, panel_h: u32) -> RgbImage {
        if self.charts.is_empty() {
            return Chart::default().render(panel_w, panel_h);
        }
        let n = self.charts.len();
        let cols = self.columns.clamp(1, n);
        let rows = n.div_ceil(cols);
        let side = |count: usize, size: u32| {
            u32::try_from(count)
                .unwrap_or(u32::MAX)
                .saturating_mul(size)
        };
        let mut img = RgbImage::from_pixel(side(cols, panel_w), side(rows, panel_h), BG);
        for (i, chart) in self.charts.iter().enumerate() {
            let panel = chart.render(panel_w, panel_h);
            let x = (i % cols) as i64 * i64::from(panel_w);
            let y = (i / cols) as i64 * i64::from(panel_h);
            image::imageops::replace(&mut img, &panel, x, y);
        }
        img
    }

    /// Renders the figure with [`PANEL_WIDTH`] x [`PANEL_HEIGHT`] panels and writes it to
    /// `path` as a PNG, replacing any file there.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<(), PlotError> {
        write_png(&self.render(PANEL_WIDTH, PANEL_HEIGHT), path.as_ref())
    }
}

fn write_png(img: &RgbImage, path: &Path) -> Result<(), PlotError> {
    let io = |source| PlotError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut out = BufWriter::new(File::create(path).map_err(io)?);
    PngEncoder::new(&mut out)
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
    out.flush().map_err(io)
}

// ---------------------------------------------------------------------------------------
// Colours and geometry.

const BG: Rgb<u8> = Rgb([255, 255, 255]);
const INK: Rgb<u8> = Rgb([40, 40, 40]);
const GRID: Rgb<u8> = Rgb([228, 228, 228]);
const MUTED: Rgb<u8> = Rgb([128, 128, 128]);
const LEGEND_BORDER: Rgb<u8> = Rgb([190, 190, 190]);
/// Half the line width: lines are 2 px wide (times the text scale on big panels).
const LINE_HALF_WIDTH: f64 = 1.0;
/// Radius of the dot drawn for a point with no neighbour to join.
const DOT_RADIUS: f64 = 2.0;

fn series_colour(i: usize) -> Rgb<u8> {
    Rgb(PALETTE[i % PALETTE.len()])
}

#[derive(Debug, Clone, Copy)]
struct Rect {
    x: i64,
    y: i64,
    w: i64,
    h: i64,
}

impl Rect {
    fn right(&self) -> i64 {
        self.x + self.w
    }
    fn bottom(&self) -> i64 {
        self.y + self.h
    }
}

fn fill_rect(img: &mut RgbImage, x: i64, y: i64, w: i64, h: i64, colour: Rgb<u8>) {
    let (iw, ih) = (i64::from(img.width()), i64::from(img.height()));
    let (x0, x1) = (x.max(0), x.saturating_add(w).min(iw));
    let (y0, y1) = (y.max(0), y.saturating_add(h).min(ih));
    for py in y0..y1 {
        for px in x0..x1 {
            // In bounds by construction, so the casts are lossless.
            img.put_pixel(px as u32, py as u32, colour);
        }
    }
}

/// A one-pixel outline just inside `r`.
fn frame(img: &mut RgbImage, r: Rect) {
    fill_rect(img, r.x, r.y, r.w, 1, INK);
    fill_rect(img, r.x, r.bottom() - 1, r.w, 1, INK);
    fill_rect(img, r.x, r.y, 1, r.h, INK);
    fill_rect(img, r.right() - 1, r.y, 1, r.h, INK);
}

/// Per-pixel coverage of one series over the plot area, so that overlapping segments
/// of the same line do not darken their joints.
struct Mask {
    area: Rect,
    cov: Vec<f32>,
}

impl Mask {
    fn new(area: Rect) -> Self {
        let len = usize::try_from(area.w.max(0) * area.h.max(0)).unwrap_or(0);
        Self {
            area,
            cov: vec![0.0; len],
        }
    }

    /// Adds an anti-aliased segment from `a` to `b` (pixel coordinates, pixel `(i, j)`
    /// centred at `(i + 0.5, j + 0.5)`) of half-width `hw`; `a == b` gives a dot.
    fn segment(&mut self, a: (f64, f64), b: (f64, f64), hw: f64) {
        if ![a.0, a.1, b.0, b.1].iter().all(|v| v.is_finite()) || self.cov.is_empty() {
            return;
        }
        let steep = (b.1 - a.1).abs() > (b.0 - a.0).abs();
        // (u, v): u along the major axis.
        let swap = |p: (f64, f64)| if steep { (p.1, p.0) } else { p };
        let (a, b) = (swap(a), swap(b));
        let r = self.area;
        let (u_min, u_max, v_min, v_max) = if steep {
            (r.y, r.bottom() - 1, r.x, r.right() - 1)
        } else {
            (r.x, r.right() - 1, r.y, r.bottom() - 1)
        };
        let reach = hw + 1.0;
        let ext = 2.0 * reach + 1.0;
        let (du, dv) = (b.0 - a.0, b.1 - a.1);
        let u_lo = ((a.0.min(b.0) - reach).floor() as i64).max(u_min);
        let u_hi = ((a.0.max(b.0) + reach).ceil() as i64).min(u_max);
        for u in u_lo..=u_hi {
            let cu = u as f64 + 0.5;
            let t = if du != 0.0 {
                ((cu - a.0) / du).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let vc = a.1 + t * dv;
            let v_lo = ((vc - ext).floor() as i64).max(v_min);
            let v_hi = ((vc + ext).ceil() as i64).min(v_max);
            for v in v_lo..=v_hi {
                let d = distance_to_segment((cu, v as f64 + 0.5), a, b);
                let c = (hw + 0.5 - d).clamp(0.0, 1.0) as f32;
                if c > 0.0 {
                    let (x, y) = if steep { (v, u) } else { (u, v) };
                    let idx = (y - r.y) * r.w + (x - r.x);
                    if let Some(slot) = usize::try_from(idx).ok().and_then(|i| self.cov.get_mut(i))
                    {
                        *slot = slot.max(c);
                    }
                }
            }
        }
    }

    /// Blends `colour` into `img` by the coverage.
    fn apply(&self, img: &mut RgbImage, colour: Rgb<u8>) {
        let r = self.area;
        for (i, &c) in self.cov.iter().enumerate() {
            if c <= 0.0 {
                continue;
            }
            let i = i as i64;
            let (x, y) = (r.x + i % r.w, r.y + i / r.w);
            if x < 0 || y < 0 || x >= i64::from(img.width()) || y >= i64::from(img.height()) {
                continue;
            }
            let px = img.get_pixel_mut(x as u32, y as u32);
            for (p, &q) in px.0.iter_mut().zip(colour.0.iter()) {
                *p = (f32::from(*p) * (1.0 - c) + f32::from(q) * c).round() as u8;
            }
        }
    }
}

fn distance_to_segment(p: (f64, f64), a: (f64, f64), b: (f64, f64)) -> f64 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (qx, qy) = (a.0 + t * dx, a.1 + t * dy);
    ((p.0 - qx).powi(2) + (p.1 - qy).powi(2)).sqrt()
}

/// Draws the legend in whichever corner of `area` hides the fewest drawn pixels.
fn draw_legend(img: &mut RgbImage, area: Rect, entries: &[(&str, Rgb<u8>)], s: i64) {
    let (inset, padding, swatch, row) = (6 * s, 4 * s, 14 * s, 10 * s);
    let max_rows = (area.h - 2 * inset - 2 * padding + 2 * s) / row;
    let shown = entries.len().min(usize::try_from(max_rows).unwrap_or(0));
    if shown == 0 {
        return;
    }
    let names: Vec<String> = entries[..shown]
        .iter()
        .map(|(name, _)| fit_text(name, area.w / 2, s))
        .collect();
    let text_w = names.iter().map(|n| text_width(n, s)).max().unwrap_or(0);
    let bw = 2 * padding + swatch + 4 * s + text_w;
    let bh = 2 * padding + shown as i64 * row - 2 * s;
    if bw > area.w - 2 * inset || bh > area.h - 2 * inset {
        return;
    }
    let (l, r) = (area.x + inset, area.right() - inset - bw);
    let (t, b) = (area.y + inset, area.bottom() - inset - bh);
    let busy = |img: &RgbImage, x: i64, y: i64| {
        let mut n = 0usize;
        for py in y..y + bh {
            for px in x..x + bw {
                if let (Ok(px), Ok(py)) = (u32::try_from(px), u32::try_from(py))
                    && let Some(p) = img.get_pixel_checked(px, py)
                    && *p != BG
                    && *p != GRID
                {
                    n += 1;
                }
            }
        }
        n
    };
    let corners = [(r, t), (l, t), (r, b), (l, b)];
    let (bx, by) = corners
        .iter()
        .copied()
        .min_by_key(|&(x, y)| busy(img, x, y))
        .unwrap_or((r, t));
    fill_rect(img, bx, by, bw, bh, BG);
    frame_with(
        img,
        Rect {
            x: bx,
            y: by,
            w: bw,
            h: bh,
        },
        LEGEND_BORDER,
    );
    for (j, (name, &(_, colour))) in names.iter().zip(entries).enumerate() {
        let y = by + padding + j as i64 * row;
        fill_rect(img, bx + padding, y + 2 * s, swatch, 3 * s, colour);
        draw_text(img, bx + padding + swatch + 4 * s, y, name, s, INK);
    }
}

fn frame_with(img: &mut RgbImage, r: Rect, colour: Rgb<u8>) {
    fill_rect(img, r.x, r.y, r.w, 1, colour);
    fill_rect(img, r.x, r.bottom() - 1, r.w, 1, colour);
    fill_rect(img, r.x, r.y, 1, r.h, colour);
    fill_rect(img, r.right() - 1, r.y, 1, r.h, colour);
}

// ---------------------------------------------------------------------------------------
// Axes and ticks.

/// One axis in transformed space (log10 of the value on a log axis).
#[derive(Debug, Clone, Copy)]
struct Axis {
    lo: f64,
    hi: f64,
    log: bool,
}

/// A tick: its position in transformed space and its label.
#[derive(Debug, Clone, PartialEq)]
struct Tick {
    pos: f64,
    label: String,
}

impl Axis {
    /// The axis for data spanning `range` (transformed), widened by `margin` of the
    /// span on each side; a (near-)constant range is padded first.
    fn fit((lo, hi): (f64, f64), margin: f64, log: bool) -> Self {
        let lim = f64::MAX / 4.0;
        let (lo, hi) = (lo.clamp(-lim, lim), hi.clamp(-lim, lim));
        let mid = lo / 2.0 + hi / 2.0;
        let (lo, hi) = if hi - lo <= mid.abs() * 1e-12 {
            let pad = if log {
                0.5
            } else if mid != 0.0 {
                mid.abs() * 0.1
            } else {
                1.0
            };
            (mid - pad, mid + pad)
        } else {
            (lo, hi)
        };
        let span = hi - lo;
        Self {
            lo: lo - margin * span,
            hi: hi + margin * span,
            log,
        }
    }

    /// Where `t` (transformed) falls: 0 at `lo`, 1 at `hi`.
    fn frac(&self, t: f64) -> f64 {
        (t - self.lo) / (self.hi - self.lo)
    }

    /// About `target` ticks inside the axis.
    fn ticks(&self, target: usize) -> Vec<Tick> {
        if self.log {
            return log_ticks(self.lo, self.hi, target);
        }
        let (values, step) = linear_ticks(self.lo, self.hi, target);
        let labels = format_linear(&values, step);
        values
            .into_iter()
            .zip(labels)
            .map(|(pos, label)| Tick { pos, label })
            .collect()
    }
}

/// A tick step `m * 10^e` and the multiples `k0..=k1` of it that fall in a range.
#[derive(Debug, Clone, Copy)]
struct Step {
    m: i64,
    e: i32,
    k0: i64,
    k1: i64,
}

/// The step for about `target` ticks inside `[lo, hi]`: of the steps 1, 2 or 5 times a power of ten, the one whose
/// tick count is nearest `target`, preferring (in this order) two ticks or more, at most
/// `target + 1` ticks, and the finer step on a tie.
fn nice_step(lo: f64, hi: f64, target: usize) -> Option<Step> {
    let target = target.max(1) as i64;
    let raw = (hi - lo) / target as f64;
    if !(raw.is_finite() && raw > 0.0) {
        return None;
    }
    let e = raw.log10().floor() as i32;
    let mut best: Option<((bool, bool, i64), Step)> = None;
    for e in e - 1..=e + 1 {
        for m in [1, 2, 5] {
            let step = scaled(m as f64, e);
            let k0 = (lo / step - 1e-9).ceil();
            let k1 = (hi / step + 1e-9).floor();
            if !(step > 0.0
                && k0.is_finite()
                && k1.is_finite()
                && k0.abs() < 1e15
                && k1.abs() < 1e15)
            {
                continue;
            }
            let count = k1 as i64 - k0 as i64 + 1;
            if count < 1 || count > 2 * target + 2 {
                continue;
            }
            // Lower is better; candidates come finest first, so ties keep the finer.
            let score = (count < 2, count > target + 1, (count - target).abs());
            if best.is_none_or(|(b, _)| score < b) {
                best = Some((
                    score,
                    Step {
                        m,
                        e,
                        k0: k0 as i64,
                        k1: k1 as i64,
                    },
                ));
            }
        }
    }
    best.map(|(_, step)| step)
}

/// `n * 10^e`, exact whenever the result is (`10^e` is exact up to `e = 22`).
fn scaled(n: f64, e: i32) -> f64 {
    if e >= 0 {
        n * 10f64.powi(e)
    } else if e >= -300 {
        n / 10f64.powi(-e)
    } else {
        n * 10f64.powi(e)
    }
}

/// Multiples of a 1-2-5 step inside `[lo, hi]`, about `target` of them (see
/// [`nice_step`]), and the step. Gives the two ends (and a NaN step) when no such step exists.
fn linear_ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, f64) {
    let fallback = || {
        let ends: Vec<f64> = [lo, hi].into_iter().filter(|v| v.is_finite()).collect();
        (ends, f64::NAN)
    };
    let Some(Step { m, e, k0, k1 }) = nice_step(lo, hi, target) else {
        return fallback();
    };
    let ticks = (k0..=k1).map(|k| scaled((k * m) as f64, e) + 0.0).collect();
    (ticks, scaled(m as f64, e))
}

/// Ticks for a log axis spanning `lo..hi` in log10 space: powers of ten (every n-th
/// decade when there are many), else 1-2-5 times powers of ten, else linear ticks.
fn log_ticks(lo: f64, hi: f64, target: usize) -> Vec<Tick> {
    if !(lo.is_finite() && hi.is_finite() && lo < hi) {
        return Vec::new();
    }
    let target = target.max(1);
    let lo_c = lo.clamp(-400.0, 400.0);
    let hi_c = hi.clamp(-400.0, 400.0);
    let k_min = (lo_c - 1e-9).ceil() as i64;
    let k_max = (hi_c + 1e-9).floor() as i64;
    let mut cands = Vec::new();
    if k_max - k_min <= 2 {
        for k in lo_c.floor() as i64..=hi_c.ceil() as i64 {
            for m in [1u8, 2, 5] {
                let pos = k as f64 + f64::from(m).log10();
                if pos >= lo - 1e-9 && pos <= hi + 1e-9 {
                    cands.push((m, k));
                }
            }
        }
    }
    if k_max > k_min && !(2..=target + 1).contains(&cands.len()) {
        let every = ((k_max - k_min) as f64 / target as f64).ceil().max(1.0) as i64;
        let first = k_min.div_euclid(every) * every;
        let first = if first < k_min { first + every } else { first };
        let ks: Vec<i64> = (first..=k_max).step_by(every as usize).collect();
        let plain = ks.iter().all(|k| (-2..=4).contains(k));
        return ks
            .into_iter()
            .map(|k| Tick {
                pos: k as f64,
                label: log_label(1, k, plain),
            })
            .collect();
    }
    if (2..=target + 1).contains(&cands.len()) {
        let plain = cands.iter().all(|(_, k)| (-2..=4).contains(k));
        return cands
            .into_iter()
            .map(|(m, k)| Tick {
                pos: k as f64 + f64::from(m).log10(),
                label: log_label(m, k, plain),
            })
            .collect();
    }
    let (values, step) = linear_ticks(10f64.powf(lo), 10f64.powf(hi), target);
    let values: Vec<f64> = values.into_iter().filter(|v| *v > 0.0).collect();
    let labels = format_linear(&values, step);
    values
        .into_iter()
        .zip(labels)
        .map(|(v, label)| Tick {
            pos: v.log10(),
            label,
        })
        .collect()
}

/// `m * 10^k` as `0.05` / `2000` (plain) or `5e-2` / `2e3`.
fn log_label(m: u8, k: i64, plain: bool) -> String {
    if plain {
        let decimals = usize::try_from(-k).unwrap_or(0);
        format!("{:.*}", decimals, scaled(f64::from(m), k as i32))
    } else {
        format!("{m}e{k}")
    }
}

/// Labels for the ticks of a linear axis, all in one style: plain (`0.25`, `1500`),
/// thousands or millions (`20k`, `1.5M`) or scientific (`2e-4`, `1.5e9`); zero is `0`.
fn format_linear(ticks: &[f64], step: f64) -> Vec<String> {
    enum Style {
        Plain,
        Suffix(f64, char),
        Sci,
    }
    let max = ticks.iter().fold(0.0f64, |a, t| a.max(t.abs()));
    let step = if step.is_finite() && step > 0.0 {
        step
    } else {
        // No regular step: label with enough digits to tell the ticks apart.
        ticks
            .windows(2)
            .map(|p| (p[1] - p[0]).abs())
            .fold(max, f64::min)
            .max(f64::MIN_POSITIVE)
    };
    let style = if !max.is_finite() || max == 0.0 {
        Style::Plain
    } else if !(1e-3..1e9).contains(&max) {
        Style::Sci
    } else if max >= 1e6 && step >= 1e5 {
        Style::Suffix(1e6, 'M')
    } else if max >= 1e4 && step >= 100.0 {
        Style::Suffix(1e3, 'k')
    } else if max >= 1e7 {
        Style::Sci
    } else {
        Style::Plain
    };
    let step_exp = (step.log10() + 1e-9).floor();
    ticks
        .iter()
        .map(|&v| {
            if !v.is_finite() {
                return "?".to_string();
            }
            if v.abs() <= step * 1e-6 {
                return "0".to_string();
            }
            match style {
                Style::Plain => format!("{:.*}", decimals(step), v),
                Style::Suffix(div, suffix) => {
                    format!("{:.*}{suffix}", decimals(step / div), v / div)
                }
                Style::Sci => {
                    let e = (v.abs().log10() + 1e-9).floor();
                    let digits = (e - step_exp).clamp(0.0, 6.0) as usize;
                    let text = format!("{:.*e}", digits, v);
                    match text.split_once('e') {
                        Some((mant, exp)) if mant.contains('.') => {
                            format!("{}e{exp}", mant.trim_end_matches('0').trim_end_matches('.'))
                        }
                        _ => text,
                    }
                }
            }
        })
        .collect()
}

/// Decimals needed to show multiples of `step`.
fn decimals(step: f64) -> usize {
    if !(step.is_finite() && step > 0.0) {
        return 0;
    }
    (-step.log10() - 1e-9).ceil().clamp(0.0, 17.0) as usize
}

/// Bounds of the values, or `None` when there are none.
fn range(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

// ---------------------------------------------------------------------------------------
// Text: a 5x7 bitmap font (plus one descender row) for ASCII 32..=126.

/// Rows in a glyph cell, the descender row included.
const GLYPH_H: i64 = 8;
/// Rows above the baseline.
const CAP_H: i64 = 7;
/// Horizontal advance per character, one column of spacing included.
const ADVANCE: i64 = 6;

/// Glyphs for ASCII 32..=126: eight rows each, top to bottom, bit 4 the leftmost of
/// five columns. Rows 0..7 sit on the baseline; row 7 is for descenders.
#[rustfmt::skip]
const FONT: [[u8; 8]; 95] = [
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00], // ' '
    [0x04, 0x04, 0x04, 0x04, 0x04, 0x00, 0x04, 0x00], // '!'
    [0x0A, 0x0A, 0x0A, 0x00, 0x00, 0x00, 0x00, 0x00], // '"'
    [0x0A, 0x0A, 0x1F, 0x0A, 0x1F, 0x0A, 0x0A, 0x00], // '#'
    [0x04, 0x0F, 0x14, 0x0E, 0x05, 0x1E, 0x04, 0x00], // '$'
    [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03, 0x00], // '%'
    [0x0C, 0x12, 0x14, 0x08, 0x15, 0x12, 0x0D, 0x00], // '&'
    [0x0C, 0x04, 0x08, 0x00, 0x00, 0x00, 0x00, 0x00], // '\''
    [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02, 0x00], // '('
    [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08, 0x00], // ')'
    [0x00, 0x04, 0x15, 0x0E, 0x15, 0x04, 0x00, 0x00], // '*'
    [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00, 0x00], // '+'
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x04, 0x08], // ','
    [0x00, 0x00, 0x00, 0x1F, 0x00, 0x00, 0x00, 0x00], // '-'
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x0C, 0x0C, 0x00], // '.'
    [0x00, 0x01, 0x02, 0x04, 0x08, 0x10, 0x00, 0x00], // '/'
    [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E, 0x00], // '0'
    [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E, 0x00], // '1'
    [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F, 0x00], // '2'
    [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E, 0x00], // '3'
    [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02, 0x00], // '4'
    [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E, 0x00], // '5'
    [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E, 0x00], // '6'
    [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08, 0x00], // '7'
    [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E, 0x00], // '8'
    [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C, 0x00], // '9'
    [0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x0C, 0x00, 0x00], // ':'
    [0x00, 0x0C, 0x0C, 0x00, 0x0C, 0x04, 0x08, 0x00], // ';'
    [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02, 0x00], // '<'
    [0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00, 0x00], // '='
    [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08, 0x00], // '>'
    [0x0E, 0x11, 0x01, 0x02, 0x04, 0x00, 0x04, 0x00], // '?'
    [0x0E, 0x11, 0x01, 0x0D, 0x15, 0x15, 0x0E, 0x00], // '@'
    [0x0E, 0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x00], // 'A'
    [0x1E, 0x11, 0x11, 0x1E, 0x11, 0x11, 0x1E, 0x00], // 'B'
    [0x0E, 0x11, 0x10, 0x10, 0x10, 0x11, 0x0E, 0x00], // 'C'
    [0x1C, 0x12, 0x11, 0x11, 0x11, 0x12, 0x1C, 0x00], // 'D'
    [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x1F, 0x00], // 'E'
    [0x1F, 0x10, 0x10, 0x1E, 0x10, 0x10, 0x10, 0x00], // 'F'
    [0x0E, 0x11, 0x10, 0x17, 0x11, 0x11, 0x0F, 0x00], // 'G'
    [0x11, 0x11, 0x11, 0x1F, 0x11, 0x11, 0x11, 0x00], // 'H'
    [0x0E, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E, 0x00], // 'I'
    [0x07, 0x02, 0x02, 0x02, 0x02, 0x12, 0x0C, 0x00], // 'J'
    [0x11, 0x12, 0x14, 0x18, 0x14, 0x12, 0x11, 0x00], // 'K'
    [0x10, 0x10, 0x10, 0x10, 0x10, 0x10, 0x1F, 0x00], // 'L'
    [0x11, 0x1B, 0x15, 0x15, 0x11, 0x11, 0x11, 0x00], // 'M'
    [0x11, 0x11, 0x19, 0x15, 0x13, 0x11, 0x11, 0x00], // 'N'
    [0x0E, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E, 0x00], // 'O'
    [0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10, 0x10, 0x00], // 'P'
    [0x0E, 0x11, 0x11, 0x11, 0x15, 0x12, 0x0D, 0x00], // 'Q'
    [0x1E, 0x11, 0x11, 0x1E, 0x14, 0x12, 0x11, 0x00], // 'R'
    [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E, 0x00], // 'S'
    [0x1F, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x00], // 'T'
    [0x11, 0x11, 0x11, 0x11, 0x11, 0x11, 0x0E, 0x00], // 'U'
    [0x11, 0x11, 0x11, 0x11, 0x11, 0x0A, 0x04, 0x00], // 'V'
    [0x11, 0x11, 0x11, 0x15, 0x15, 0x15, 0x0A, 0x00], // 'W'
    [0x11, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x11, 0x00], // 'X'
    [0x11, 0x11, 0x11, 0x0A, 0x04, 0x04, 0x04, 0x00], // 'Y'
    [0x1F, 0x01, 0x02, 0x04, 0x08, 0x10, 0x1F, 0x00], // 'Z'
    [0x0E, 0x08, 0x08, 0x08, 0x08, 0x08, 0x0E, 0x00], // '['
    [0x00, 0x10, 0x08, 0x04, 0x02, 0x01, 0x00, 0x00], // '\\'
    [0x0E, 0x02, 0x02, 0x02, 0x02, 0x02, 0x0E, 0x00], // ']'
    [0x04, 0x0A, 0x11, 0x00, 0x00, 0x00, 0x00, 0x00], // '^'
    [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F], // '_'
    [0x08, 0x04, 0x02, 0x00, 0x00, 0x00, 0x00, 0x00], // '`'
    [0x00, 0x00, 0x0E, 0x01, 0x0F, 0x11, 0x0F, 0x00], // 'a'
    [0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x1E, 0x00], // 'b'
    [0x00, 0x00, 0x0E, 0x10, 0x10, 0x11, 0x0E, 0x00], // 'c'
    [0x01, 0x01, 0x0D, 0x13, 0x11, 0x11, 0x0F, 0x00], // 'd'
    [0x00, 0x00, 0x0E, 0x11, 0x1F, 0x10, 0x0E, 0x00], // 'e'
    [0x06, 0x09, 0x08, 0x1C, 0x08, 0x08, 0x08, 0x00], // 'f'
    [0x00, 0x00, 0x0F, 0x11, 0x11, 0x0F, 0x01, 0x0E], // 'g'
    [0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x11, 0x00], // 'h'
    [0x04, 0x00, 0x0C, 0x04, 0x04, 0x04, 0x0E, 0x00], // 'i'
    [0x02, 0x00, 0x06, 0x02, 0x02, 0x02, 0x12, 0x0C], // 'j'
    [0x10, 0x10, 0x12, 0x14, 0x18, 0x14, 0x12, 0x00], // 'k'
    [0x0C, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E, 0x00], // 'l'
    [0x00, 0x00, 0x1A, 0x15, 0x15, 0x11, 0x11, 0x00], // 'm'
    [0x00, 0x00, 0x16, 0x19, 0x11, 0x11, 0x11, 0x00], // 'n'
    [0x00, 0x00, 0x0E, 0x11, 0x11, 0x11, 0x0E, 0x00], // 'o'
    [0x00, 0x00, 0x1E, 0x11, 0x11, 0x1E, 0x10, 0x10], // 'p'
    [0x00, 0x00, 0x0F, 0x11, 0x11, 0x0F, 0x01, 0x01], // 'q'
    [0x00, 0x00, 0x16, 0x19, 0x10, 0x10, 0x10, 0x00], // 'r'
    [0x00, 0x00, 0x0E, 0x10, 0x0E, 0x01, 0x1E, 0x00], // 's'
    [0x08, 0x08, 0x1C, 0x08, 0x08, 0x09, 0x06, 0x00], // 't'
    [0x00, 0x00, 0x11, 0x11, 0x11, 0x13, 0x0D, 0x00], // 'u'
    [0x00, 0x00, 0x11, 0x11, 0x11, 0x0A, 0x04, 0x00], // 'v'
    [0x00, 0x00, 0x11, 0x11, 0x15, 0x15, 0x0A, 0x00], // 'w'
    [0x00, 0x00, 0x11, 0x0A, 0x04, 0x0A, 0x11, 0x00], // 'x'
    [0x00, 0x00, 0x11, 0x11, 0x11, 0x0F, 0x01, 0x0E], // 'y'
    [0x00, 0x00, 0x1F, 0x02, 0x04, 0x08, 0x1F, 0x00], // 'z'
    [0x02, 0x04, 0x04, 0x08, 0x04, 0x04, 0x02, 0x00], // '{'
    [0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x04, 0x00], // '|'
    [0x08, 0x04, 0x04, 0x02, 0x04, 0x04, 0x08, 0x00], // '}'
    [0x00, 0x00, 0x08, 0x15, 0x02, 0x00, 0x00, 0x00], // '~'
];

/// The glyph for `c`; anything outside printable ASCII is drawn as `?`.
fn glyph(c: char) -> &'static [u8; 8] {
    let i = u32::from(c).wrapping_sub(32);
    FONT.get(i as usize)
        .unwrap_or(&FONT[usize::from(b'?' - 32)])
}

/// Width in pixels of `text` at `scale`.
fn text_width(text: &str, scale: i64) -> i64 {
    let n = text.chars().count() as i64;
    if n == 0 {
        0
    } else {
        n * ADVANCE * scale - scale
    }
}

/// `text`, cut and ended with `...` if wider than `max_w` pixels at `scale`.
fn fit_text(text: &str, max_w: i64, scale: i64) -> String {
    let fits = ((max_w + scale) / (ADVANCE * scale)).max(0) as usize;
    if text.chars().count() <= fits {
        return text.to_string();
    }
    if fits < 4 {
        return text.chars().take(fits).collect();
    }
    let mut cut: String = text.chars().take(fits - 3).collect();
    cut.push_str("...");
    cut
}

/// Draws `text` with its top-left corner at `(x, y)`, clipped to the image.
fn draw_text(img: &mut RgbImage, x: i64, y: i64, text: &str, scale: i64, colour: Rgb<u8>) {
    for (i, c) in text.chars().enumerate() {
        let ox = x + i as i64 * ADVANCE * scale;
        for (r, bits) in glyph(c).iter().enumerate() {
            for col in 0..5 {
                if bits >> (4 - col) & 1 == 1 {
                    let (px, py) = (ox + col * scale, y + r as i64 * scale);
                    fill_rect(img, px, py, scale, scale, colour);
                }
            }
        }
    }
}

/// Draws `text` turned a quarter turn anticlockwise (read bottom to top), starting at
/// the bottom with the tops of the glyphs facing left at `x`.
fn draw_text_up(img: &mut RgbImage, x: i64, bottom: i64, text: &str, scale: i64, colour: Rgb<u8>) {
    for (i, c) in text.chars().enumerate() {
        let base = i as i64 * ADVANCE;
        for (r, bits) in glyph(c).iter().enumerate() {
            for col in 0..5 {
                if bits >> (4 - col) & 1 == 1 {
                    let (px, py) = (x + r as i64 * scale, bottom - (base + col + 1) * scale);
                    fill_rect(img, px, py, scale, scale, colour);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn count(img: &RgbImage, colour: [u8; 3]) -> usize {
        img.pixels().filter(|p| p.0 == colour).count()
    }

    fn close(a: &[f64], b: &[f64]) -> bool {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| (x - y).abs() <= 1e-9 * (1.0 + y.abs()))
    }

    fn curve(n: usize, f: impl Fn(f64) -> f64) -> Vec<(f64, f64)> {
        (0..n).map(|i| (i as f64, f(i as f64))).collect()
    }

    #[test]
    fn two_series_have_size_and_both_colours() {
        let chart = Chart::new("loss", "step", "value")
            .series("train", curve(100, |x| 1.0 / (1.0 + x)))
            .series("val", curve(100, |x| 1.2 / (1.0 + x) + 0.05));
        let img = chart.render(640, 400);
        assert_eq!(img.dimensions(), (640, 400));
        assert!(count(&img, PALETTE[0]) > 50, "first series colour missing");
        assert!(count(&img, PALETTE[1]) > 50, "second series colour missing");
        assert!(count(&img, INK.0) > 200, "no frame or text");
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
        let chart = Chart::new("gaps", "x", "y").series("s", pts.clone());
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
            assert!(count(&img, MUTED.0) > 10, "no `no data` message");
        }
    }

    #[test]
    fn degenerate_inputs_do_not_panic() {
        let charts = [
            Chart::new("one", "x", "y").series("p", vec![(3.0, 4.0)]),
            Chart::new("const", "x", "y").series("c", curve(10, |_| 2.5)),
            Chart::new("zero", "x", "y")
                .series("z", curve(10, |_| 0.0))
                .log_y(false),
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
    fn linear_ticks_are_one_two_five_and_cover_the_range() {
        assert!(close(
            &linear_ticks(0.0, 0.93, 5).0,
            &[0.0, 0.2, 0.4, 0.6, 0.8]
        ));
        assert!(close(
            &linear_ticks(-3.0, 17.0, 5).0,
            &[0.0, 5.0, 10.0, 15.0]
        ));
        assert!(close(
            &linear_ticks(0.0, 1000.0, 5).0,
            &[0.0, 200.0, 400.0, 600.0, 800.0, 1000.0]
        ));
        assert!(close(
            &linear_ticks(0.98, 1.02, 4).0,
            &[0.98, 0.99, 1.0, 1.01, 1.02]
        ));
        for (lo, hi) in [
            (0.0, 0.93),
            (-3.0, 17.0),
            (1e-7, 3e-7),
            (-5e9, 2.5e9),
            (123.4, 123.45),
            (-1.0, 1.0),
        ] {
            for target in 2..=8 {
                let (ticks, step) = linear_ticks(lo, hi, target);
                let m = nice_step(lo, hi, target).unwrap().m;
                assert!([1, 2, 5].contains(&m));
                assert!(
                    ticks.len() >= 2 && ticks.len() <= target + 1,
                    "{lo}..{hi} / {target}: {ticks:?}"
                );
                assert!(ticks[0] >= lo - 1e-9 * step && ticks[0] - lo < step);
                let last = ticks[ticks.len() - 1];
                assert!(last <= hi + 1e-9 * step && hi - last < step);
                for t in &ticks {
                    let k = t / step;
                    assert!(
                        (k - k.round()).abs() < 1e-6,
                        "{t} is not a multiple of {step}"
                    );
                }
            }
        }
        // No usable step: the ends come back.
        assert_eq!(linear_ticks(1.0, 1.0, 5).0, vec![1.0, 1.0]);
        assert!(linear_ticks(f64::NAN, 1.0, 5).0.len() <= 1);
    }

    #[test]
    fn log_ticks_at_powers_of_ten() {
        let ticks = log_ticks(1e-3f64.log10(), 0.0, 5);
        let pos: Vec<f64> = ticks.iter().map(|t| t.pos).collect();
        let labels: Vec<&str> = ticks.iter().map(|t| t.label.as_str()).collect();
        assert!(close(&pos, &[-3.0, -2.0, -1.0, 0.0]));
        assert_eq!(labels, ["1e-3", "1e-2", "1e-1", "1e0"]);
        // Small decades read plainly.
        let labels: Vec<String> = log_ticks(-2.2, 3.1, 6)
            .into_iter()
            .map(|t| t.label)
            .collect();
        assert_eq!(labels, ["0.01", "0.1", "1", "10", "100", "1000"]);
        // Two decades with room for more ticks: 1-2-5 in each.
        let labels: Vec<String> = log_ticks(-2.05, 0.05, 8)
            .into_iter()
            .map(|t| t.label)
            .collect();
        assert_eq!(labels, ["0.01", "0.02", "0.05", "0.1", "0.2", "0.5", "1"]);
        // Many decades: every n-th.
        let pos: Vec<f64> = log_ticks(-30.0, 30.0, 6)
            .into_iter()
            .map(|t| t.pos)
            .collect();
        assert!(close(&pos, &[-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0]));
        // Less than a decade: 1-2-5.
        let labels: Vec<String> = log_ticks(0.15f64.log10(), 8f64.log10(), 5)
            .into_iter()
            .map(|t| t.label)
            .collect();
        assert_eq!(labels, ["0.2", "0.5", "1", "2", "5"]);
        // Narrower still: linear ticks on the values.
        let ticks = log_ticks(1f64.log10(), 1.5f64.log10(), 5);
        assert!(ticks.len() >= 2);
        assert!(ticks.iter().all(|t| t.pos.is_finite()));
        assert!(log_ticks(f64::NAN, 1.0, 5).is_empty());
    }

    #[test]
    fn tick_labels_are_compact_and_consistent() {
        let f = |ticks: &[f64], step| format_linear(ticks, step);
        assert_eq!(f(&[0.0, 0.2, 0.4], 0.2), ["0", "0.2", "0.4"]);
        assert_eq!(f(&[0.0, 0.5, 1.0], 0.5), ["0", "0.5", "1.0"]);
        assert_eq!(f(&[-5.0, 0.0, 5.0, 10.0], 5.0), ["-5", "0", "5", "10"]);
        assert_eq!(f(&[0.0, 2500.0, 5000.0], 2500.0), ["0", "2500", "5000"]);
        assert_eq!(
            f(&[0.0, 5000.0, 10000.0, 15000.0], 5000.0),
            ["0", "5k", "10k", "15k"]
        );
        assert_eq!(f(&[0.0, 2e6, 4e6], 2e6), ["0", "2M", "4M"]);
        assert_eq!(f(&[0.0, 2e-4, 4e-4], 2e-4), ["0", "2e-4", "4e-4"]);
        assert_eq!(f(&[1e9, 1.5e9, 2e9], 5e8), ["1e9", "1.5e9", "2e9"]);
        assert_eq!(f(&[0.001, 0.002], 0.001), ["0.001", "0.002"]);
    }

    #[test]
    fn save_png_round_trips() {
        let path =
            std::env::temp_dir().join(format!("roamflow-plot-test-{}.png", std::process::id()));
        let chart = Chart::new("t", "x", "y").series("s", curve(10, |x| x * x));
        let figure = Figure {
            charts: vec![chart.clone(), chart.clone(), chart],
            columns: 2,
        };
        figure.save_png(&path).unwrap();
        let img = image::open(&path).unwrap();
        std::fs::remove_file(&path).ok();
        assert_eq!(
            (img.width(), img.height()),
            (2 * PANEL_WIDTH, 2 * PANEL_HEIGHT)
        );
    }

    #[test]
    fn save_png_into_missing_directory_names_the_path() {
        let path = std::env::temp_dir()
            .join(format!("roamflow-plot-missing-{}", std::process::id()))
            .join("out.png");
        let figure = Figure {
            charts: vec![Chart::new("t", "x", "y")],
            columns: 1,
        };
        let err = figure.save_png(&path).unwrap_err();
        assert!(matches!(&err, PlotError::Io { path: p, .. } if *p == path));
        assert!(err.to_string().contains(&*path.to_string_lossy()), "{err}");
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

    #[test]
    fn font_covers_the_required_characters() {
        for c in
            "0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.-+e_:()/%,=".chars()
        {
            assert!(glyph(c).iter().any(|&row| row != 0), "{c:?} is blank");
            assert!(
                glyph(c).iter().all(|&row| row < 32),
                "{c:?} is wider than 5"
            );
        }
        assert_eq!(glyph('\u{1F600}'), glyph('?'));
        assert_eq!(text_width("ab", 2), 22);
        assert_eq!(fit_text("abcdefgh", 6 * 6 - 1, 1), "abc...");
    }
}
