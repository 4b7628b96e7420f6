//! The free-air check of `--verify`: the controller's observers ([`ArmObserver`], its own
//! code) replayed over a recorded free motion with one nominal model and another. The
//! observers are a pure function of the measured angles and the applied torques, so the replay
//! gives exactly what control would have estimated on that motion with either model. In free
//! air nothing touches the arm, so both numbers should be near zero:
//!
//! - the reaction force observer's estimate τ̂_res, the force the policies are given;
//! - the disturbance observer's residual, d̂ minus the modelled gravity and friction: the
//!   part of the disturbance the model does not explain. It is τ̂_res but for the low-pass on
//!   the modelled terms (the reaction observer filters them, this subtracts them as they are).
//!
//! No clock, no I/O.

use crate::excitation::{Row, NO_SEGMENT};
use crate::plan::{arm_index, Plan, SegmentKind};
use control::arm_observer::ArmObserver;
use control::nominal_model::NominalModel;
use serde::Serialize;
use shared::config::ArmRole;
use shared::Joint3;

/// RMS and largest magnitude per joint (N·m).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Spread {
    /// RMS per joint (N·m).
    pub rms_nm: Joint3,
    /// Largest magnitude per joint (N·m).
    pub max_nm: Joint3,
}

impl Spread {
    /// RMS over the three joints (N·m).
    pub fn total_rms_nm(&self) -> f64 {
        (self.rms_nm.iter().map(|x| x * x).sum::<f64>() / 3.0).sqrt()
    }
}

/// What the observers estimated in free air.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct FreeAir {
    /// The reaction force observer's estimate.
    pub reaction: Spread,
    /// The disturbance observer's residual.
    pub disturbance_residual: Spread,
    /// Ticks compared.
    pub ticks: usize,
}

/// Replays `rows` through observers of `model` for `arm` (cut-off `cutoff_rad_s`, period
/// `period_s`) and measures them over the rows of the plan's verification motion (all moving
/// rows of the plan if it has none).
pub fn free_air(
    rows: &[Row],
    plan: &Plan,
    arm: ArmRole,
    model: NominalModel,
    cutoff_rad_s: f64,
    period_s: f64,
) -> FreeAir {
    let a = arm_index(arm);
    let mut observer = ArmObserver::new(model, cutoff_rad_s, period_s);
    let has_verify = plan
        .segments()
        .iter()
        .any(|s| s.kind == SegmentKind::Verify);
    let (mut sq_r, mut sq_d) = ([0.0; 3], [0.0; 3]);
    let (mut max_r, mut max_d) = ([0.0f64; 3], [0.0f64; 3]);
    let mut n = 0usize;
    let mut last_seq = None;
    for row in rows {
        if last_seq.is_some_and(|s: u64| row.seq != s + 1) {
            // A gap: the observers cannot know what happened in it.
            observer.reset();
        }
        last_seq = Some(row.seq);
        // The torque applied over the period before this sample, then the sample.
        observer.set_motor_torque(row.applied[a]);
        let est = observer.step(&row.angle[a]);
        if row.segment == NO_SEGMENT {
            continue;
        }
        let seg = &plan.segments()[row.segment as usize];
        let counted = if has_verify {
            seg.kind == SegmentKind::Verify
        } else {
            seg.kind != SegmentKind::Move || seg.joint.is_some()
        };
        if !counted {
            continue;
        }
        for i in 0..3 {
            let known =
                model.gravity_torque(&est.angle, i) + model.friction_torque(est.velocity[i], i);
            let r = est.reaction[i];
            let d = est.disturbance[i] - known;
            sq_r[i] += r * r;
            sq_d[i] += d * d;
            max_r[i] = max_r[i].max(r.abs());
            max_d[i] = max_d[i].max(d.abs());
        }
        n += 1;
    }
    let rms = |sq: [f64; 3]| sq.map(|s| if n > 0 { (s / n as f64).sqrt() } else { 0.0 });
    FreeAir {
        reaction: Spread {
            rms_nm: rms(sq_r),
            max_nm: max_r,
        },
        disturbance_residual: Spread {
            rms_nm: rms(sq_d),
            max_nm: max_d,
        },
        ticks: n,
    }
}
