//! What every PNG figure of the project shares (plotters): the font, registered once (DejaVu
//! Sans from Debian's `fonts-dejavu-core`, part of this machine image, or the file named by
//! `BILATERAL_FONT`), the error of a figure that could not be drawn, and the legend's style.
//! Its own crate, so that the evaluation's and the identification's figures do not link the
//! trainer.

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::path::Path;
use std::sync::OnceLock;

/// Where the font is looked for when `BILATERAL_FONT` is not set.
pub const DEFAULT_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Why a figure could not be drawn.
#[derive(Debug, Clone, thiserror::Error)]
pub enum PlotError {
    /// No font to draw text with.
    #[error("no font for figures: {0} (install Debian's fonts-dejavu-core or set BILATERAL_FONT to a .ttf file)")]
    Font(String),
    /// plotters failed.
    #[error("cannot draw {path}: {reason}")]
    Draw {
        /// The figure.
        path: String,
        /// The reason.
        reason: String,
    },
}

/// Registers the font once per process.
pub fn ensure_font() -> Result<(), PlotError> {
    // The first attempt's outcome, for every caller (a font is registered once).
    static FONT: OnceLock<Result<(), PlotError>> = OnceLock::new();
    FONT.get_or_init(|| {
        let path = std::env::var("BILATERAL_FONT").unwrap_or_else(|_| DEFAULT_FONT.into());
        let bytes = std::fs::read(&path).map_err(|e| PlotError::Font(format!("{path}: {e}")))?;
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| PlotError::Font(format!("{path} is not a usable font")))
    })
    .clone()
}

/// The error of drawing the figure at `path`.
pub fn draw_err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// Draws the legend of the labelled series of `chart` (the figure at `path`), in the style of
/// every figure of the project.
pub fn legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    path: &Path,
) -> Result<(), PlotError> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(|e| draw_err(path, e))
}
