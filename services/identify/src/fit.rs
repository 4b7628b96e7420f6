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
//! smoothed Coulomb term cannot tell stiction there). The standard errors are least squares'
//! with the Newey-West correction for the residuals' correlation over the filter's memory;
//! they do not include errors of the model itself (joint 1's inertia changes with the reach,
//! which the constant nominal inertia cannot follow). No clock, no I/O.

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
}

impl FitSettings {
    /// The settings of a configuration.
    pub fn of(config: &Config) -> Self {
        Self {
            period_s: config.control.period_s,
            filter_hz: config.identify.filter_hz,
            min_speed_rad_s: config.identify.min_fit_speed_rad_s,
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

/// The rows of joint `j` of `arm` usable for its fit.
fn samples(rows: &[Row], plan: &Plan, arm: usize, j: usize, s: &FitSettings) -> Vec<Sample> {
    let filter = Biquad::low_pass(s.filter_hz, s.period_s);
    let t = s.period_s;
    let mut out = Vec::new();
    let mut begin = 0;
    while begin < rows.len() {
        let mut end = begin + 1;
        while end < rows.len() && rows[end].seq == rows[end - 1].seq + 1 {
            end += 1;
        }
        let chunk = &rows[begin..end];
        begin = end;
        let n = chunk.len();
        if n < 2 * EDGE_TICKS + 3 {
            continue;
        }
        let mut q: Vec<f64> = chunk.iter().map(|r| r.angle[arm][j]).collect();
        let mut tau: Vec<f64> = (0..n)
            .map(|k| {
                let next = chunk[(k + 1).min(n - 1)].applied[arm][j];
                (chunk[k].applied[arm][j] + next) / 2.0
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
        for k in EDGE_TICKS..n - EDGE_TICKS {
            let r = &chunk[k];
            if r.segment == NO_SEGMENT {
                continue;
            }
            let seg = &plan.segments()[r.segment as usize];
            let moving = matches!(
                seg.kind,
                SegmentKind::Sweep
                    | SegmentKind::Dwell
                    | SegmentKind::Oscillate
                    | SegmentKind::Move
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

/// Least squares `y ≈ X β` with Newey-West standard errors over lags up to `lags` ticks.
fn least_squares(samples: &[Sample], p: usize, lags: u64) -> Option<(Vec<f64>, Vec<f64>, f64)> {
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
    let inverse = xtx.clone().try_inverse()?;
    let svd = xtx.clone().svd(false, false);
    let cond = svd.singular_values.max() / svd.singular_values.min().max(1e-300);
    if !cond.is_finite() || cond > 1e12 {
        return None;
    }
    let beta_s = &inverse * (xs.transpose() * &y);
    let residual = &y - &xs * &beta_s;
    // Newey-West: S = Σ_t Σ_{|t-s| ≤ L} w(t - s) e_t e_s x_t x_sᵀ, Bartlett weights.
    let mut meat = DMatrix::<f64>::zeros(p, p);
    for t in 0..n {
        let xt = xs.row(t);
        let et = residual[t];
        meat += xt.transpose() * xt * (et * et);
        let mut s = t;
        while s > 0 {
            s -= 1;
            let lag = samples[t].tick - samples[s].tick;
            if lag > lags {
                break;
            }
            let weight = 1.0 - lag as f64 / (lags + 1) as f64;
            let xs_row = xs.row(s);
            let cross = xt.transpose() * xs_row;
            meat += (&cross + cross.transpose()) * (weight * et * residual[s]);
        }
    }
    let covariance = &inverse * meat * &inverse;
    let beta: Vec<f64> = (0..p).map(|c| beta_s[c] / scale[c]).collect();
    let se: Vec<f64> = (0..p)
        .map(|c| covariance[(c, c)].max(0.0).sqrt() / scale[c])
        .collect();
    let rms = (residual.norm_squared() / n as f64).sqrt();
    Some((beta, se, rms))
}

/// Fewest rows a joint's fit needs (ticks): a second of motion.
const MIN_ROWS: usize = 1000;

/// Fits `arm`'s model over `rows` of a run of `plan`; the trace of each joint for the figure.
pub fn fit(
    rows: &[Row],
    plan: &Plan,
    arm: ArmRole,
    settings: &FitSettings,
) -> Result<(ArmFit, [JointTrace; 3]), FitError> {
    let a = arm_index(arm);
    // The residuals are correlated over the filter's memory: a few of its time constants.
    let lags = (3.0 / (settings.filter_hz * settings.period_s)).ceil() as u64;
    let mut joints = Vec::with_capacity(3);
    let mut traces: [JointTrace; 3] = Default::default();
    for j in 0..3 {
        let samples = samples(rows, plan, a, j, settings);
        let name = arm.name();
        if samples.len() < MIN_ROWS {
            return Err(FitError::TooFewRows {
                arm: name,
                joint: j + 1,
                rows: samples.len(),
            });
        }
        let p = if j == 0 { 3 } else { 4 };
        let (beta, se, rms) = least_squares(&samples, p, lags).ok_or(FitError::Singular {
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
        for s in samples.iter().step_by(5) {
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

    /// Rows of a joint that is exactly the model, moved along the plan's reference: the fit
    /// gives the model's parameters back.
    #[test]
    fn a_joint_that_is_the_model_is_fitted_back() {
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
        for tick in 0..plan.total_ticks() {
            seg = plan.segment_at(tick, seg).unwrap();
            // The torque applied over [tick-1, tick] is the model's at the middle of it.
            let mid = plan.reference(0, seg, tick.saturating_sub(1));
            let now = plan.reference(0, seg, tick);
            let applied: [f64; 3] =
                std::array::from_fn(|i| (torque(&mid)[i] + torque(&now)[i]) / 2.0);
            rows.push(Row {
                seq: tick,
                tick,
                angle: [now.angle, pose],
                applied: [applied, [0.0; 3]],
                segment: seg as u32,
                ..Row::default()
            });
        }
        let (fit, traces) = fit(&rows, &plan, ArmRole::Master, &FitSettings::of(&c)).unwrap();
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
