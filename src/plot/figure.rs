//! [`Figure`]: charts laid out in a grid, rendered to an image or an SVG document and
//! written as PNG or SVG; and the embedded font.

use std::path::Path;
use std::sync::Once;

use image::RgbImage;
use plotters::coord::Shift;
use plotters::prelude::*;

use super::chart::Chart;
use super::files::{PlotError, write_file, write_png};
use super::style::{FONT, PANEL_HEIGHT, PANEL_WIDTH};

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
