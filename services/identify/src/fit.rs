//! The least-squares fit of the controller's own model over a recorded run, per arm and
//! joint `j`, on the rows where the plan moves joint `j`:
//!
//! ```text
//! τ_j = J_j θ̈_j + D_j θ̇_j + C_j tanh(θ̇_j / ε) + G_j g_j(θ_j),   g_2 = cos θ2, g_3 = sin θ3, g_1 = 0
//! ```
//!
//! (`ε` the nominal model's Coulomb smoothing; the other joints are held, so no coupling term
//! appears). The measured angles are low-passed without phase (a 2nd-order Butterworth at
//! `identify.filter_hz`, run forwards and backwards) and differentiated by central
//! differences; the applied torque, averaged over the two periods around each sample, goes
//! through the same filter, and so do the nonlinear regressors, so both sides of the equation
//! see the same filter. Rows slower than `identify.min_fit_speed_rad_s` are left out (the
//! smoothed Coulomb term cannot tell stiction there), and so are the rows near a sample the
//! device took off its period (a late wake-up gives the derivatives a wrong time step).
//!
//! Behind an asynchronous servo loop (the Touch's HD scheduler, the stand-in's) a command acts
//! a tick or so after the device records it; the fit shifts the torque by the delay whose fit
//! leaves the smallest residual ([`estimate_delay`], 0 on the in-process simulator) and
//! reports it. The standard errors are least squares' with the Newey-West correction for the
//! residuals' correlation over the filter's memory; they do not include errors of the model
//! itself (joint 1's inertia changes with the reach, which the constant nominal inertia cannot
//! follow). No clock, no I/O.

use crate::excitation::{Row, NO_SEGMENT};
use crate::plan::{arm_index, Plan, SegmentKind};
use control::nominal_model::COULOMB_SMOOTHING_RAD_S;
use nalgebra::{DMatrix, DVector};
use serde::Serialize;
use shared::config::{ArmNominal, ArmRole, Config};
use std::f64::consts::PI;

/// A fitted value and its standard error.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Estimate {
    /// The value (SI units).
    pub value: f64,
    /// Its standard error.
    pub std_error: f64,
}

/// One joint's fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointFit {
    /// Inertia J (kg·m²).
    pub inertia: Estimate,
    /// Viscous friction D (N·m·s/rad).
    pub viscous: Estimate,
    /// Coulomb friction C (N·m).
    pub coulomb: Estimate,
    /// Gravity amplitude G (N·m); `None` for joint 1, whose axis is vertical.
    pub gravity: Option<Estimate>,
    /// Rows fitted.
    pub rows: usize,
    /// RMS of the residual torque (N·m).
    pub residual_rms_nm: f64,
    /// Robust standard deviation of the residual (1.4826 × its median magnitude) (N·m).
    pub residual_sigma_nm: f64,
    /// RMS of the fitted (filtered) torque (N·m).
    pub torque_rms_nm: f64,
}

/// One arm's fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ArmFit {
    /// Which arm.
    pub arm: ArmRole,
    /// Joints 1 to 3.
    pub joints: [JointFit; 3],
    /// The actuation delay the fit used: ticks by which the applied torque acts after the
    /// tick the device recorded it for.
    pub delay_ticks: f64,
}

impl ArmFit {
    /// The fitted values as the controller's nominal model.
    pub fn nominal(&self) -> ArmNominal {
        let j = &self.joints;
        ArmNominal {
            inertia_kg_m2: j.map(|f| f.inertia.value),
            gravity_nm: j.map(|f| f.gravity.map_or(0.0, |g| g.value)),
            viscous_nms_per_rad: j.map(|f| f.viscous.value),
            coulomb_nm: j.map(|f| f.coulomb.value),
        }
    }
}

/// Measured and modelled torque of one joint over its fitted rows, for the figure.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointTrace {
    /// Time of each point into the run (s).
    pub time_s: Vec<f64>,
    /// The filtered applied torque (N·m).
    pub measured_nm: Vec<f64>,
    /// The fitted model's torque (N·m).
    pub modelled_nm: Vec<f64>,
}

/// Why a fit gave no parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Too few rows moved the joint fast enough.
    #[error("the {arm} arm's joint {joint} has {rows} usable samples, too few to fit (did the run end early?)")]
    TooFewRows {
        /// master or slave.
        arm: &'static str,
        /// 1-based joint.
        joint: usize,
        /// Rows found.
        rows: usize,
    },
    /// The regressors do not determine the parameters.
    #[error("the {arm} arm's joint {joint}: the excitation does not determine the parameters (singular least squares)")]
    Singular {
        /// master or slave.
        arm: &'static str,
        /// 1-based joint.
        joint: usize,
    },
    /// A fitted value no physical arm has.
    #[error("the {arm} arm's joint {joint}: fitted {what} = {value:.3e} is not physical; the arm did not move as the model says (blocked, touching something?)")]
    NotPhysical {
        /// master or slave.
        arm: &'static str,
        /// 1-based joint.
        joint: usize,
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
    },
}

/// What the fit needs to know besides the rows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitSettings {
    /// Sample period (s).
    pub period_s: f64,
    /// Cut-off of the zero-phase low-pass (Hz).
    pub filter_hz: f64,
    /// Rows slower than this are left out (rad/s).
    pub min_speed_rad_s: f64,
    /// Ticks by which the applied torque acts after the tick the device recorded it for (the
    /// actuation delay of an asynchronous servo loop, fractional); `None`: estimated, the
    /// delay whose fit leaves the smallest residual ([`estimate_delay`]).
    pub delay_ticks: Option<f64>,
    /// Rows within this many ticks of a sample taken off its period are left out (0: none).
    pub irregular_guard_ticks: usize,
}

/// A sample interval further than this share of the period from it is irregular.
const IRREGULAR_FRACTION: f64 = 0.2;

/// How many of `rows`' sample intervals are irregular (further than 20 % from `period_s`).
pub fn irregular_intervals(rows: &[Row], period_s: f64) -> usize {
    let period_ns = period_s * 1e9;
    rows.windows(2)
        .filter(|w| {
            let dt = w[1].stamp_ns.saturating_sub(w[0].stamp_ns) as f64;
            (dt - period_ns).abs() > IRREGULAR_FRACTION * period_ns
        })
        .count()
}

impl FitSettings {
    /// The settings of a configuration.
    pub fn of(config: &Config) -> Self {
        Self {
            period_s: config.control.period_s,
            filter_hz: config.identify.filter_hz,
            min_speed_rad_s: config.identify.min_fit_speed_rad_s,
            delay_ticks: None,
            // The filter's memory: about two time constants.
            irregular_guard_ticks: (0.3 / (config.identify.filter_hz * config.control.period_s))
                .round() as usize,
        }
    }
}

/// A 2nd-order Butterworth low-pass (RBJ biquad), normalised coefficients.
#[derive(Debug, Clone, Copy)]
struct Biquad {
    b: [f64; 3],
    a: [f64; 2],
}

impl Biquad {
    fn low_pass(cutoff_hz: f64, period_s: f64) -> Self {
        let w0 = 2.0 * PI * cutoff_hz * period_s;
        let alpha = w0.sin() / (2.0 * std::f64::consts::FRAC_1_SQRT_2);
        let c = w0.cos();
        let a0 = 1.0 + alpha;
        Self {
            b: [(1.0 - c) / 2.0 / a0, (1.0 - c) / a0, (1.0 - c) / 2.0 / a0],
            a: [-2.0 * c / a0, (1.0 - alpha) / a0],
        }
    }

    /// Runs over `x` in place, starting at rest at its first value.
    fn run(&self, x: &mut [f64], reverse: bool) {
        let n = x.len();
        if n == 0 {
            return;
        }
        let first = if reverse { x[n - 1] } else { x[0] };
        let [b0, b1, b2] = self.b;
        let [a1, a2] = self.a;
        let (mut z1, mut z2) = (first * (1.0 - b0), first * (b2 - a2));
        for k in 0..n {
            let i = if reverse { n - 1 - k } else { k };
            let v = x[i];
            let y = b0 * v + z1;
            z1 = b1 * v - a1 * y + z2;
            z2 = b2 * v - a2 * y;
            x[i] = y;
        }
    }

    /// Forwards then backwards: no phase, the squared magnitude.
    fn zero_phase(&self, x: &mut [f64]) {
        self.run(x, false);
        self.run(x, true);
    }
}

/// Rows left out at each end of a contiguous stretch, where the filter starts (ticks).
const EDGE_TICKS: usize = 200;

/// One regression row: the filtered torque and the regressors, with the time of its tick.
#[derive(Debug, Clone, Copy)]
struct Sample {
    tick: u64,
    torque: f64,
    x: [f64; 4],
}

/// The rows of joint `j` of `arm` usable for its fit, the torque taken `delay` ticks late.
fn samples(
    rows: &[Row],
    plan: &Plan,
    arm: usize,
    j: usize,
    s: &FitSettings,
    delay: f64,
) -> Vec<Sample> {
    let filter = Biquad::low_pass(s.filter_hz, s.period_s);
    let t = s.period_s;
    let mut out = Vec::new();
    let mut begin = 0;
    while begin < rows.len() {
        let mut end = begin + 1;
        // A stretch of consecutive samples about a period apart (a device that skipped
        // deadlines breaks it, whatever the sequence numbers say).
        let gap = (10.0 * s.period_s * 1e9) as u64;
        while end < rows.len()
            && rows[end].seq == rows[end - 1].seq + 1
            && rows[end].stamp_ns.saturating_sub(rows[end - 1].stamp_ns) <= gap
        {
            end += 1;
        }
        let chunk = &rows[begin..end];
        begin = end;
        let n = chunk.len();
        if n < 2 * EDGE_TICKS + 3 {
            continue;
        }
        let mut q: Vec<f64> = chunk.iter().map(|r| r.angle[arm][j]).collect();
        let centred: Vec<f64> = (0..n)
            .map(|k| {
                let next = chunk[(k + 1).min(n - 1)].applied[arm][j];
                (chunk[k].applied[arm][j] + next) / 2.0
            })
            .collect();
        // The torque acting at tick k is the one recorded `delay` ticks before it.
        let (whole, part) = (delay.floor(), delay - delay.floor());
        let at = |i: i64| centred[i.clamp(0, n as i64 - 1) as usize];
        let mut tau: Vec<f64> = (0..n as i64)
            .map(|k| {
                let i = k - whole as i64;
                (1.0 - part) * at(i) + part * at(i - 1)
            })
            .collect();
        filter.zero_phase(&mut q);
        filter.zero_phase(&mut tau);
        let mut w = vec![0.0; n];
        let mut a = vec![0.0; n];
        for k in 1..n - 1 {
            w[k] = (q[k + 1] - q[k - 1]) / (2.0 * t);
            a[k] = (q[k + 1] - 2.0 * q[k] + q[k - 1]) / (t * t);
        }
        let mut coulomb: Vec<f64> = w
            .iter()
            .map(|v| (v / COULOMB_SMOOTHING_RAD_S).tanh())
            .collect();
        let mut gravity: Vec<f64> = q
            .iter()
            .map(|x| match j {
                1 => x.cos(),
                2 => x.sin(),
                _ => 0.0,
            })
            .collect();
        filter.zero_phase(&mut coulomb);
        filter.zero_phase(&mut gravity);
        // Samples the device took off its period (a late wake-up, a skipped deadline) give
        // the derivatives a wrong time step; the filter spreads that over its memory, so the
        // rows within `guard` ticks of one are left out of the regression.
        let period_ns = s.period_s * 1e9;
        let guard = s.irregular_guard_ticks;
        let mut clean = vec![true; n];
        if guard > 0 {
            for k in 1..n {
                let dt = chunk[k].stamp_ns.saturating_sub(chunk[k - 1].stamp_ns) as f64;
                if (dt - period_ns).abs() > IRREGULAR_FRACTION * period_ns {
                    for c in &mut clean[k.saturating_sub(guard)..(k + guard).min(n)] {
                        *c = false;
                    }
                }
            }
        }
        for k in EDGE_TICKS..n - EDGE_TICKS {
            let r = &chunk[k];
            if r.segment == NO_SEGMENT || !clean[k] {
                continue;
            }
            let seg = &plan.segments()[r.segment as usize];
            let moving = matches!(
                seg.kind,
                SegmentKind::Sweep
                    | SegmentKind::Dwell
                    | SegmentKind::Move
                    | SegmentKind::Oscillate
            );
            if seg.joint != Some(j) || !moving || w[k].abs() < s.min_speed_rad_s {
                continue;
            }
            out.push(Sample {
                tick: r.tick,
                torque: tau[k],
                x: [a[k], w[k], coulomb[k], gravity[k]],
            });
        }
    }
    out
}

/// Least squares `y ≈ X β`, with Newey-West standard errors over lags up to `lags` ticks
/// (`None`: no errors, for the delay search). The parameters, their standard errors, the RMS
/// residual and its robust standard deviation (1.4826 × the median magnitude).
fn least_squares(
    samples: &[Sample],
    p: usize,
    lags: Option<u64>,
) -> Option<(Vec<f64>, Vec<f64>, f64, f64)> {
    let n = samples.len();
    let x = DMatrix::from_fn(n, p, |r, c| samples[r].x[c]);
    let y = DVector::from_fn(n, |r, _| samples[r].torque);
    // Columns scaled to unit RMS for the conditioning of the solve.
    let scale: Vec<f64> = (0..p)
        .map(|c| (x.column(c).norm_squared() / n as f64).sqrt().max(1e-300))
        .collect();
    let mut xs = x.clone();
    for c in 0..p {
        xs.column_mut(c).scale_mut(1.0 / scale[c]);
    }
    let xtx = xs.transpose() * &xs;
    let svd = xtx.clone().svd(false, false);
    let cond = svd.singular_values.max() / svd.singular_values.min().max(1e-300);
    if !cond.is_finite() || cond > 1e12 {
        return None;
    }
    let inverse = xtx.try_inverse()?;
    let beta_s = &inverse * (xs.transpose() * &y);
    let residual = &y - &xs * &beta_s;
    let mut magnitudes: Vec<f64> = residual.iter().map(|e| e.abs()).collect();
    magnitudes.sort_by(f64::total_cmp);
    let sigma = 1.4826 * magnitudes[n / 2];
    let beta: Vec<f64> = (0..p).map(|c| beta_s[c] / scale[c]).collect();
    let rms = (residual.norm_squared() / n as f64).sqrt();
    let Some(lags) = lags else {
        return Some((beta, vec![f64::NAN; p], rms, sigma));
    };
    // Newey-West: S = Σ_t Σ_{|t-s| ≤ L} k(t - s) e_t e_s x_t x_sᵀ, Bartlett weights k.
    let score = residual;
    let mut meat = DMatrix::<f64>::zeros(p, p);
    for t in 0..n {
        let xt = xs.row(t);
        let et = score[t];
        meat += xt.transpose() * xt * (et * et);
        let mut s = t;
        while s > 0 {
            s -= 1;
            let lag = samples[t].tick - samples[s].tick;
            if lag > lags {
                break;
            }
            let k = 1.0 - lag as f64 / (lags + 1) as f64;
            let cross = xt.transpose() * xs.row(s);
            meat += (&cross + cross.transpose()) * (k * et * score[s]);
        }
    }
    let covariance = &inverse * meat * &inverse;
    let se: Vec<f64> = (0..p)
        .map(|c| covariance[(c, c)].max(0.0).sqrt() / scale[c])
        .collect();
    Some((beta, se, rms, sigma))
}

/// Fewest rows a joint's fit needs (ticks): a second of motion.
const MIN_ROWS: usize = 1000;

/// The delays [`estimate_delay`] tries first (ticks), then finer about the best.
const DELAY_GRID: [f64; 13] = [
    0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0,
];

/// The actuation delay of `arm` (ticks): the one whose fit leaves the smallest robust
/// residual, summed over the joints each relative to its own at no delay; searched over
/// [`DELAY_GRID`] and then in steps of 0.05 tick about the best.
pub fn estimate_delay(rows: &[Row], plan: &Plan, arm: ArmRole, settings: &FitSettings) -> f64 {
    let a = arm_index(arm);
    let sigma = |d: f64| -> [f64; 3] {
        std::array::from_fn(|j| {
            let samples = samples(rows, plan, a, j, settings, d);
            if samples.len() < MIN_ROWS {
                return f64::NAN;
            }
            least_squares(&samples, if j == 0 { 3 } else { 4 }, None).map_or(f64::NAN, |r| r.3)
        })
    };
    let reference = sigma(0.0);
    let score = |d: f64| -> f64 {
        let s = sigma(d);
        (0..3)
            .map(|j| s[j] / reference[j])
            .filter(|v| v.is_finite())
            .sum()
    };
    let best = |candidates: &mut dyn Iterator<Item = f64>| {
        candidates
            .map(|d| (d, score(d)))
            .fold((0.0, f64::INFINITY), |b, c| if c.1 < b.1 { c } else { b })
            .0
    };
    let coarse = best(&mut DELAY_GRID.into_iter());
    best(&mut (-5..=5).map(|k| (coarse + 0.05 * f64::from(k)).max(0.0)))
}

/// Fits `arm`'s model over `rows` of a run of `plan`; the trace of each joint for the figure.
pub fn fit(
    rows: &[Row],
    plan: &Plan,
    arm: ArmRole,
    settings: &FitSettings,
) -> Result<(ArmFit, [JointTrace; 3]), FitError> {
    let delay = settings
        .delay_ticks
        .unwrap_or_else(|| estimate_delay(rows, plan, arm, settings));
    let a = arm_index(arm);
    // The residuals are correlated over the filter's memory: a few of its time constants.
    let lags = (3.0 / (settings.filter_hz * settings.period_s)).ceil() as u64;
    let mut joints = Vec::with_capacity(3);
    let mut traces: [JointTrace; 3] = Default::default();
    for j in 0..3 {
        let samples = samples(rows, plan, a, j, settings, delay);
        let name = arm.name();
        if samples.len() < MIN_ROWS {
            return Err(FitError::TooFewRows {
                arm: name,
                joint: j + 1,
                rows: samples.len(),
            });
        }
        let p = if j == 0 { 3 } else { 4 };
        let (beta, se, rms, sigma) =
            least_squares(&samples, p, Some(lags)).ok_or(FitError::Singular {
                arm: name,
                joint: j + 1,
            })?;
        let est = |i: usize| Estimate {
            value: beta[i],
            std_error: se[i],
        };
        let fit = JointFit {
            inertia: est(0),
            viscous: est(1),
            coulomb: est(2),
            gravity: (p == 4).then(|| est(3)),
            rows: samples.len(),
            residual_rms_nm: rms,
            residual_sigma_nm: sigma,
            torque_rms_nm: (samples.iter().map(|s| s.torque * s.torque).sum::<f64>()
                / samples.len() as f64)
                .sqrt(),
        };
        for (what, v) in [
            ("inertia", fit.inertia.value),
            ("viscous friction", fit.viscous.value),
            ("gravity", fit.gravity.map_or(1.0, |g| g.value)),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(FitError::NotPhysical {
                    arm: name,
                    joint: j + 1,
                    what,
                    value: v,
                });
            }
        }
        if !(fit.coulomb.value.is_finite() && fit.coulomb.value >= 0.0) {
            return Err(FitError::NotPhysical {
                arm: name,
                joint: j + 1,
                what: "Coulomb friction",
                value: fit.coulomb.value,
            });
        }
        let trace = &mut traces[j];
        for s in samples.iter().step_by(10) {
            trace.time_s.push(s.tick as f64 * settings.period_s);
            trace.measured_nm.push(s.torque);
            trace
                .modelled_nm
                .push((0..p).map(|i| beta[i] * s.x[i]).sum::<f64>());
        }
        joints.push(fit);
    }
    Ok((
        ArmFit {
            arm,
            joints: [joints[0], joints[1], joints[2]],
            delay_ticks: delay,
        },
        traces,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plan::{ArmSet, Program};

    #[test]
    fn the_zero_phase_filter_passes_slow_signals_without_delay_and_stops_fast_ones() {
        let f = Biquad::low_pass(15.0, 0.001);
        let n = 4000;
        let slow: Vec<f64> = (0..n)
            .map(|k| (2.0 * PI * 1.0 * k as f64 * 1e-3).sin())
            .collect();
        let fast: Vec<f64> = (0..n)
            .map(|k| (2.0 * PI * 100.0 * k as f64 * 1e-3).sin())
            .collect();
        let (mut a, mut b) = (slow.clone(), fast.clone());
        f.zero_phase(&mut a);
        f.zero_phase(&mut b);
        let mid = 1000..3000;
        let err = mid
            .clone()
            .map(|k| (a[k] - slow[k]).abs())
            .fold(0.0, f64::max);
        let left = mid.map(|k| b[k].abs()).fold(0.0, f64::max);
        assert!(err < 1e-3, "slow sine changed by {err}");
        assert!(left < 0.03, "fast sine kept {left}");
    }

    /// Rows of a joint that is exactly the model, moved along the plan's reference, its torque
    /// acting `delay` ticks after the tick it is recorded for (as behind an asynchronous servo
    /// loop): the fit finds the delay and gives the model's parameters back.
    #[test]
    fn a_joint_that_is_the_model_is_fitted_back() {
        for delay in [0u64, 1] {
            fitted_back(delay);
        }
    }

    fn fitted_back(delay: u64) {
        let c = Config::default();
        let pose = c.identify.pose_rad;
        let plan = Plan::new(&c, ArmSet::MASTER, Program::Identify, [pose; 2]).unwrap();
        let (j, d, coul, g) = (
            [4.3e-3, 8.5e-3, 3.1e-3],
            [0.013, 0.010, 0.015],
            [0.0035, 0.0028, 0.0041],
            [0.0, 0.091, 0.102],
        );
        let mut rows = Vec::new();
        let mut seg = 0;
        // Torque that produces the reference's motion exactly, from the reference's own
        // derivatives (the arm follows perfectly).
        let torque = |r: &crate::plan::Reference| -> [f64; 3] {
            std::array::from_fn(|i| {
                let grav = match i {
                    1 => g[1] * r.angle[1].cos(),
                    2 => g[2] * r.angle[2].sin(),
                    _ => 0.0,
                };
                j[i] * r.acceleration[i]
                    + d[i] * r.velocity[i]
                    + coul[i] * (r.velocity[i] / COULOMB_SMOOTHING_RAD_S).tanh()
                    + grav
            })
        };
        let total = plan.total_ticks();
        for tick in 0..total {
            seg = plan.segment_at(tick, seg).unwrap();
            let now = plan.reference(0, seg, tick);
            // Recorded at `tick`: the torque that acts over [tick-1+delay, tick+delay], the
            // model's at the middle of it.
            let at = |t: u64| {
                let t = t.min(total - 1);
                plan.reference(0, plan.segment_at(t, 0).unwrap(), t)
            };
            let (a, b) = (at((tick + delay).saturating_sub(1)), at(tick + delay));
            let applied: [f64; 3] = std::array::from_fn(|i| (torque(&a)[i] + torque(&b)[i]) / 2.0);
            rows.push(Row {
                seq: tick,
                stamp_ns: tick * 1_000_000,
                tick,
                angle: [now.angle, pose],
                applied: [applied, [0.0; 3]],
                segment: seg as u32,
                ..Row::default()
            });
        }
        let (fit, traces) = fit(&rows, &plan, ArmRole::Master, &FitSettings::of(&c)).unwrap();
        assert!(
            (fit.delay_ticks - delay as f64).abs() < 0.11,
            "delay {delay}: estimated {}",
            fit.delay_ticks
        );
        let got = fit.nominal();
        for i in 0..3 {
            let close = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol * b.abs();
            assert!(
                close(got.inertia_kg_m2[i], j[i], 0.01),
                "J{i}: {:?}",
                fit.joints[i]
            );
            assert!(
                close(got.viscous_nms_per_rad[i], d[i], 0.02),
                "D{i}: {:?}",
                fit.joints[i]
            );
            assert!(
                close(got.coulomb_nm[i], coul[i], 0.03),
                "C{i}: {:?}",
                fit.joints[i]
            );
            if i > 0 {
                assert!(
                    close(got.gravity_nm[i], g[i], 0.01),
                    "G{i}: {:?}",
                    fit.joints[i]
                );
            }
            assert!(!traces[i].time_s.is_empty());
        }
        // The slave did not move: nothing to fit there.
        assert!(matches!(
            super::fit(&rows, &plan, ArmRole::Slave, &FitSettings::of(&c)),
            Err(FitError::TooFewRows { .. })
        ));
    }
}
