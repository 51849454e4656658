//! The look of every figure: panel size, the series palette, the font, the ink and grid
//! colours.

use plotters::style::RGBColor;

/// Width in pixels of one panel of a figure written by
/// [`Figure::save_png`](super::Figure::save_png).
pub const PANEL_WIDTH: u32 = 640;
/// Height in pixels of one panel of a figure written by
/// [`Figure::save_png`](super::Figure::save_png).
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
pub(super) const FONT: &str = "sans-serif";
pub(super) const INK: RGBColor = RGBColor(40, 40, 40);
pub(super) const GRID: RGBColor = RGBColor(232, 232, 232);
pub(super) const MUTED: RGBColor = RGBColor(128, 128, 128);
/// Below this a panel has no room for axes: it stays blank.
pub(super) const MIN_PANEL: (u32, u32) = (160, 100);
