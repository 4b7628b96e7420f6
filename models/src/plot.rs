//! PNG figures with plotters. Text needs a TrueType font: DejaVu Sans from Debian's
//! `fonts-dejavu-core` (part of this machine image), or the file named by `BILATERAL_FONT`.

use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};
use std::path::Path;
use std::sync::OnceLock;

/// Where the font is looked for when `BILATERAL_FONT` is not set.
pub const DEFAULT_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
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
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        let path = std::env::var("BILATERAL_FONT").unwrap_or_else(|_| DEFAULT_FONT.into());
        let bytes = std::fs::read(&path).map_err(|e| format!("{path}: {e}"))?;
        let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
        register_font("sans-serif", FontStyle::Normal, bytes)
            .map_err(|_| format!("{path} is not a usable font"))
    })
    .clone()
    .map_err(PlotError::Font)
}

/// The error of drawing the figure at `path`.
pub fn draw_err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError::Draw {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// Training and validation loss against the step, log scale, with the baseline as a line.
pub fn loss_curves(
    path: &Path,
    title: &str,
    train: &[f32],
    validation: &[(usize, f32)],
    baseline: f32,
) -> Result<(), PlotError> {
    ensure_font()?;
    let root = BitMapBackend::new(path, (900, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let all = train
        .iter()
        .copied()
        .chain(validation.iter().map(|v| v.1))
        .chain([baseline]);
    let (lo, hi) = all.fold((f32::MAX, f32::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
    let (lo, hi) = ((lo.max(1e-9) * 0.8) as f64, (hi * 1.25) as f64);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0usize..train.len().max(1), (lo..hi).log_scale())
        .map_err(|e| draw_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("training step")
        .y_desc("MSE (normalised units)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| draw_err(path, e))?;
    chart
        .draw_series(LineSeries::new(
            train.iter().enumerate().map(|(i, v)| (i, f64::from(*v))),
            BLUE.mix(0.5),
        ))
        .map_err(|e| draw_err(path, e))?
        .label("training (batch)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLUE));
    chart
        .draw_series(LineSeries::new(
            validation.iter().map(|(i, v)| (*i, f64::from(*v))),
            RED.stroke_width(2),
        ))
        .map_err(|e| draw_err(path, e))?
        .label("validation (held-out demonstration)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
    chart
        .draw_series(LineSeries::new(
            [(0, f64::from(baseline)), (train.len(), f64::from(baseline))],
            BLACK.stroke_width(1),
        ))
        .map_err(|e| draw_err(path, e))?
        .label("hold-last-value baseline (validation)")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
    legend(&mut chart, path)?;
    root.present().map_err(|e| draw_err(path, e))?;
    Ok(())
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
