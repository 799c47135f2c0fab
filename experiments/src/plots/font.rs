//! The charts' one typeface, DejaVu Sans, compiled into the binary so a chart looks the same
//! on every machine, with or without system fonts (licence: `experiments/assets/`).

use std::sync::Once;

use plotters::prelude::{IntoFont, TextStyle, BLACK};
use plotters::style::text_anchor::Pos;
use plotters::style::FontStyle;

/// The family name charts ask for: the bundled DejaVu Sans in PNGs, and in SVGs whatever
/// sans-serif face the viewer has.
pub const FAMILY: &str = "sans-serif";

static DEJAVU_SANS: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Black text in the charts' family at `size`, anchored at `pos`.
pub fn text(size: f64, pos: Pos) -> TextStyle<'static> {
    TextStyle::from((FAMILY, size).into_font()).color(&BLACK).pos(pos)
}

/// Registers the bundled font with plotters (once per process). The font is a fixed,
/// valid file, so registration cannot fail at run time; a test draws text with it.
pub fn register() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // A bad font would surface as PlotError::Draw (font unavailable) on the first text.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, DEJAVU_SANS);
    });
}
