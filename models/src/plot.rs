//! The trainer's figures (PNG, plotters): the loss curves. The font, the drawing error and the
//! legend every figure shares are the `plot` crate's, re-exported here.

pub use ::plot::{draw_err, ensure_font, legend, PlotError, DEFAULT_FONT};
use plotters::prelude::*;
use std::path::Path;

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
