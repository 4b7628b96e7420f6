//! The evaluation's figures (PNG, plotters): the pencil traces of every trial over the edge,
//! seen from above (the whole ruler or protractor, each trial's placement of it in grey), one
//! trial's tip trajectory with the force the policy commands and the force the slave exerts,
//! drawn as vectors along the path (as in the paper's last figures), and the generalisation
//! curve (success and line length against the ruler's inclination).

use crate::trial::TrialOutcome;
use device::sim::edge::Edge;
use plot::{draw_err, ensure_font, legend, PlotError};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use shared::config::{EdgeKind, WorldConfig};
use std::path::Path;

/// A chart of the top view.
type TopView<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

/// The top view on `root` (mm; horizontal y to the left, so the figure shows what the operator
/// sees, vertical x forward; equal scale over `points` and the edge), with its mesh and the
/// edge of `world` drawn and labelled.
fn top_view<'a, 'b>(
    root: &'a DrawingArea<BitMapBackend<'b>, Shift>,
    path: &Path,
    title: &str,
    x_desc: &str,
    world: &WorldConfig,
    points: impl Iterator<Item = (f64, f64)>,
) -> Result<TopView<'a, 'b>, PlotError> {
    let [from, to] = Edge::from_config(world).extent();
    let edge = edge_line(world, from, to);
    let ((x0, x1), (y0, y1)) = bounds(points.chain(edge.iter().copied()));
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let mut chart = ChartBuilder::on(root)
        .caption(title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x1..x0, y0..y1)
        .map_err(|e| draw_err(path, e))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("x, forward (mm)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| draw_err(path, e))?;
    chart
        .draw_series(LineSeries::new(edge, BLACK.stroke_width(4)))
        .map_err(|e| draw_err(path, e))?
        .label("edge")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.stroke_width(4)));
    Ok(chart)
}

/// Edge points (mm) from arc length `from` to `to` (m).
fn edge_line(world: &WorldConfig, from: f64, to: f64) -> Vec<(f64, f64)> {
    let edge = Edge::from_config(world);
    (0..=200)
        .map(|i| {
            let (p, _) = edge.point_at(from + (to - from) * f64::from(i) / 200.0);
            (p[1] * 1e3, p[0] * 1e3)
        })
        .collect()
}

/// Axis ranges (mm) that hold every point, with a margin, in equal scale.
fn bounds(points: impl Iterator<Item = (f64, f64)>) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    let span = (x1 - x0).max(y1 - y0).max(10.0) * 1.1;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    (
        (cx - span / 2.0, cx + span / 2.0),
        (cy - span / 2.0, cy + span / 2.0),
    )
}

/// Every trial's pencil path over the edge, in the top view. Marking parts in green for a
/// success and red for a failure, moves above the paper in grey.
pub fn traces(
    path: &Path,
    world: &WorldConfig,
    trials: &[&TrialOutcome],
    title: &str,
) -> Result<(), PlotError> {
    ensure_font()?;
    let all = trials
        .iter()
        .flat_map(|t| t.trace.iter().map(|p| (p.tip[1] * 1e3, p.tip[0] * 1e3)));
    let root = BitMapBackend::new(path, (800, 800)).into_drawing_area();
    let mut chart = top_view(&root, path, title, "y, to the left (mm)", world, all)?;
    // Each trial's own placement of the edge (placed by hand), thin.
    for t in trials {
        if let Some(d) = &t.draws {
            let mut placed = world.clone();
            placed.ruler_angle_deg = d.ruler_angle_deg;
            placed.paper_height_m = d.paper_height_m;
            match placed.edge {
                EdgeKind::Ruler => placed.ruler_pivot_m = d.edge_position_m,
                EdgeKind::Protractor => placed.protractor_center_m = d.edge_position_m,
            }
            let [from, to] = Edge::from_config(&placed).extent();
            chart
                .draw_series(LineSeries::new(
                    edge_line(&placed, from, to),
                    BLACK.mix(0.2),
                ))
                .map_err(|e| draw_err(path, e))?;
        }
    }
    for t in trials {
        let color = if t.success { GREEN } else { RED };
        chart
            .draw_series(LineSeries::new(
                t.trace.iter().map(|p| (p.tip[1] * 1e3, p.tip[0] * 1e3)),
                BLACK.mix(0.15),
            ))
            .map_err(|e| draw_err(path, e))?;
        for w in t.trace.windows(2).filter(|w| w[0].marking && w[1].marking) {
            chart
                .draw_series(LineSeries::new(
                    w.iter().map(|p| (p.tip[1] * 1e3, p.tip[0] * 1e3)),
                    color.stroke_width(2),
                ))
                .map_err(|e| draw_err(path, e))?;
        }
    }
    root.present().map_err(|e| draw_err(path, e))?;
    Ok(())
}

/// One trial's tip path with force vectors every 0.2 s: the force the policy commands (blue)
/// and the force the slave exerts on its surroundings (red), `mm_per_n` millimetres per newton.
pub fn trajectory(
    path: &Path,
    world: &WorldConfig,
    trial: &TrialOutcome,
    title: &str,
) -> Result<(), PlotError> {
    ensure_font()?;
    let mm_per_n = 10.0;
    let at = |p: &[f64; 3]| (p[1] * 1e3, p[0] * 1e3);
    let arrows: Vec<_> = trial.trace.iter().step_by(20).collect();
    let tips = |f: fn(&crate::trial::TracePoint) -> [f64; 3]| {
        arrows
            .iter()
            .map(move |p| {
                let (x, y) = at(&p.tip);
                let v = f(p);
                [(x, y), (x + v[1] * mm_per_n, y + v[0] * mm_per_n)]
            })
            .collect::<Vec<_>>()
    };
    let commanded = tips(|p| p.force_command);
    let response = tips(|p| p.force_response);
    let all = trial
        .trace
        .iter()
        .map(|p| at(&p.tip))
        .chain(commanded.iter().chain(&response).map(|a| a[1]));
    let root = BitMapBackend::new(path, (800, 800)).into_drawing_area();
    let x_desc = format!("y, to the left (mm); forces {mm_per_n} mm per N");
    let mut chart = top_view(&root, path, title, &x_desc, world, all)?;
    chart
        .draw_series(LineSeries::new(
            trial.trace.iter().map(|p| at(&p.tip)),
            BLACK.stroke_width(1),
        ))
        .map_err(|e| draw_err(path, e))?
        .label("pencil tip")
        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK));
    for (arrows, color, label) in [
        (
            &commanded,
            BLUE,
            "force commanded by the policy (horizontal part)",
        ),
        (&response, RED, "force the slave exerts (horizontal part)"),
    ] {
        chart
            .draw_series(
                arrows
                    .iter()
                    .map(|a| PathElement::new(a.to_vec(), color.stroke_width(2))),
            )
            .map_err(|e| draw_err(path, e))?
            .label(label)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    legend(&mut chart, path)?;
    root.present().map_err(|e| draw_err(path, e))?;
    Ok(())
}

/// One policy's points on the generalisation curve.
#[derive(Debug, Clone)]
pub struct Curve {
    /// Its name in the legend.
    pub label: String,
    /// Baselines are drawn dashed.
    pub baseline: bool,
    /// (inclination deg, mean success rate 0..1, lowest and highest rate over the files, mean
    /// drawn mm).
    pub points: Vec<(f64, f64, [f64; 2], f64)>,
}

/// The generalisation curve: success rate (mean over the training seeds, bars from the lowest
/// to the highest) and mean line length against the ruler's inclination, one line per policy,
/// the training inclinations marked.
pub fn generalisation(
    path: &Path,
    curves: &[Curve],
    training_deg: &[f64],
    title: &str,
) -> Result<(), PlotError> {
    ensure_font()?;
    let angles = curves.iter().flat_map(|c| c.points.iter().map(|p| p.0));
    let (lo, hi) = angles.fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
    let (lo, hi) = if lo <= hi {
        (lo - 2.5, hi + 2.5)
    } else {
        (-30.0, 90.0)
    };
    let longest = curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.3))
        .fold(10.0f64, f64::max)
        * 1.1;
    let root = BitMapBackend::new(path, (1000, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| draw_err(path, e))?;
    let (upper, lower) = root.split_vertically(450);
    let palette = [
        BLUE,
        RED,
        GREEN,
        MAGENTA,
        CYAN,
        BLACK,
        RGBColor(255, 140, 0),
    ];
    for (area, rate) in [(&upper, true), (&lower, false)] {
        let (y_max, y_desc) = if rate {
            (105.0, "success rate (%)")
        } else {
            (longest, "mean line drawn along the ruler (mm)")
        };
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(lo..hi, 0.0..y_max)
            .map_err(|e| draw_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("ruler inclination (deg)")
            .y_desc(y_desc)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| draw_err(path, e))?;
        for (k, t) in training_deg.iter().enumerate() {
            let series = chart
                .draw_series(LineSeries::new(
                    [(*t, 0.0), (*t, y_max)],
                    BLACK.mix(0.35).stroke_width(2),
                ))
                .map_err(|e| draw_err(path, e))?;
            if k == 0 && rate {
                series
                    .label("training inclinations")
                    .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], BLACK.mix(0.35)));
            }
        }
        for (i, c) in curves.iter().enumerate() {
            let color = palette[i % palette.len()];
            let style = if c.baseline {
                color.mix(0.6).stroke_width(1)
            } else {
                color.stroke_width(3)
            };
            let value = |p: &(f64, f64, [f64; 2], f64)| if rate { p.1 * 100.0 } else { p.3 };
            let series = chart
                .draw_series(LineSeries::new(
                    c.points.iter().map(|p| (p.0, value(p))),
                    style,
                ))
                .map_err(|e| draw_err(path, e))?;
            if rate {
                series
                    .label(c.label.as_str())
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], style));
                chart
                    .draw_series(c.points.iter().filter(|p| p.2[1] > p.2[0]).map(|p| {
                        PathElement::new(
                            [(p.0, p.2[0] * 100.0), (p.0, p.2[1] * 100.0)],
                            color.stroke_width(1),
                        )
                    }))
                    .map_err(|e| draw_err(path, e))?;
            }
            chart
                .draw_series(
                    c.points
                        .iter()
                        .map(|p| Circle::new((p.0, value(p)), 3, color.filled())),
                )
                .map_err(|e| draw_err(path, e))?;
        }
        if rate {
            legend(&mut chart, path)?;
        }
    }
    root.present().map_err(|e| draw_err(path, e))?;
    Ok(())
}

/// One line of [`rounds`]: a label and a value per correction round.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundSeries {
    /// What the line shows (`excursions > 10 mm, 15 deg`).
    pub label: String,
    /// (round, value).
    pub points: Vec<(f64, f64)>,
}

/// The correction rounds' figure: `upper` (counts of 20 trials: clean successes, excursions)
/// and `lower` (interventions per assisted run) against the round.
pub fn rounds(
    path: &Path,
    title: &str,
    upper: &[RoundSeries],
    lower: &[RoundSeries],
) -> Result<(), PlotError> {
    ensure_font()?;
    let last = upper
        .iter()
        .chain(lower)
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let root = BitMapBackend::new(path, (900, 800)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let root = root
        .titled(title, ("sans-serif", 20))
        .map_err(|e| draw_err(path, e))?;
    let (top, bottom) = root.split_vertically(400);
    let palette = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];
    for (area, series, y_desc, y_max) in [
        (&top, upper, "trials of 20", 21.0),
        (
            &bottom,
            lower,
            "interventions per assisted run",
            lower
                .iter()
                .flat_map(|s| s.points.iter().map(|p| p.1))
                .fold(1.0f64, f64::max)
                * 1.2,
        ),
    ] {
        let mut chart = ChartBuilder::on(area)
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(-0.2..last + 0.2, 0.0..y_max)
            .map_err(|e| draw_err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("correction round")
            .y_desc(y_desc)
            .x_labels(last as usize + 1)
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(|e| draw_err(path, e))?;
        for (i, s) in series.iter().enumerate() {
            let color = palette[i % palette.len()];
            chart
                .draw_series(LineSeries::new(s.points.clone(), color.stroke_width(2)))
                .map_err(|e| draw_err(path, e))?
                .label(s.label.clone())
                .legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2))
                });
            chart
                .draw_series(s.points.iter().map(|p| Circle::new(*p, 4, color.filled())))
                .map_err(|e| draw_err(path, e))?;
        }
        legend(&mut chart, path)?;
    }
    root.present().map_err(|e| draw_err(path, e))?;
    Ok(())
}
