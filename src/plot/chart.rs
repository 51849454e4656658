//! One panel: [`Chart`], its [`Series`], and drawing it with plotters (axes, grid, lines,
//! legend, or "no data").

use image::RgbImage;
use plotters::coord::Shift;
use plotters::coord::ranged1d::{Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use super::axes::{compact, log_ticks, padded_range, sanitize};
use super::figure::Figure;
use super::style::{FONT, GRID, INK, MIN_PANEL, MUTED, PALETTE};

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
pub(super) fn usable(v: f64) -> bool {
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
    pub(super) fn runs(&self, log_y: bool) -> Vec<Vec<(f64, f64)>> {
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
    pub(super) fn draw<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) {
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
