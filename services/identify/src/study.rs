//! The study of `bilateral sim identify`: for a seed, both simulated arms drawn apart from the
//! nominal model ([`crate::sim::draw_arms`]), identified in virtual time, the fit compared with
//! the simulator's truth, and the same teleoperation demonstration run twice on those arms,
//! with the nominal model and with the identified one: the reaction force observer's error in
//! sustained contact, its error with nothing touching the pencil (both arms: the hold at point
//! 1 and the approach) and the action-reaction error.

use crate::excitation::Status;
use crate::fit::{fit, ArmFit, FitError, FitSettings};
use crate::plan::{ArmSet, PlanError, Program};
use crate::sim::{draw_arms, run, truth, Spreads};
use harness::Report;
use serde::Serialize;
use shared::config::{ArmNominal, ArmNominalConfig, ArmRole, Config};

/// Why a seed's study could not be made.
#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    /// The excitation was refused.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The excitation stopped.
    #[error("the excitation stopped: {0:?}")]
    Stopped(Status),
    /// A fit failed.
    #[error(transparent)]
    Fit(#[from] FitError),
}

/// One arm: its truth and its fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ArmOutcome {
    /// The simulator's truth in the controller's terms.
    pub truth: ArmNominal,
    /// The fit.
    pub fit: ArmFit,
}

impl ArmOutcome {
    /// Relative errors of the fit per joint: inertia, viscous, Coulomb, gravity (joint 1 has
    /// none: `None`).
    pub fn errors(&self) -> [[Option<f64>; 4]; 3] {
        let n = self.fit.nominal();
        let t = &self.truth;
        let rel = |a: f64, b: f64| Some((a - b) / b);
        std::array::from_fn(|j| {
            [
                rel(n.inertia_kg_m2[j], t.inertia_kg_m2[j]),
                rel(n.viscous_nms_per_rad[j], t.viscous_nms_per_rad[j]),
                rel(n.coulomb_nm[j], t.coulomb_nm[j]),
                if j == 0 {
                    None
                } else {
                    rel(n.gravity_nm[j], t.gravity_nm[j])
                },
            ]
        })
    }
}

/// What a teleoperation demonstration measured of the observers and the law (N·m, RMS over
/// the joints).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TeleopFigures {
    /// The slave's reaction force observer against the true external torque, in sustained
    /// contact.
    pub observer_error_rms_nm: f64,
    /// That error over the true torque.
    pub observer_error_ratio: f64,
    /// Both arms' reaction force observer errors with nothing touching the pencil (the hold
    /// at point 1 and the approach; the operator's torque on the master taken out).
    pub free_residual_rms_nm: f64,
    /// The true external torques' sum τ_ext_m + τ_ext_s while the pencil touches the edge: the
    /// action-reaction error of the arms.
    pub action_reaction_rms_nm: f64,
    /// That over |τ_ext_s|.
    pub action_reaction_ratio: f64,
    /// The estimates' sum τ̂_res_m + τ̂_res_s over the same ticks, what the force loop drives
    /// to zero (it scales with the nominal inertias, not with the observers' accuracy).
    pub estimated_action_reaction_rms_nm: f64,
    /// Length drawn along the edge (m).
    pub drawn_m: f64,
}

fn total(v: [f64; 3]) -> f64 {
    (v.iter().map(|x| x * x).sum::<f64>() / 3.0).sqrt()
}

impl TeleopFigures {
    /// The figures of a run's report.
    pub fn of(r: &Report) -> Self {
        let free = (total(r.free_residual_master_rms_nm).powi(2)
            + total(r.free_residual_slave_rms_nm).powi(2))
            / 2.0;
        Self {
            observer_error_rms_nm: total(r.observer_error_rms_nm),
            observer_error_ratio: r.observer_error_ratio,
            free_residual_rms_nm: free.sqrt(),
            action_reaction_rms_nm: total(r.true_force_sum_rms_nm),
            action_reaction_ratio: r.true_action_reaction_ratio,
            estimated_action_reaction_rms_nm: total(r.force_sum_rms_nm),
            drawn_m: r.drawn_length_m,
        }
    }
}

/// The demonstration the comparison runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Demonstration {
    /// Seed of the virtual operator's demonstration.
    pub seed: u64,
    /// Ruler inclination (deg).
    pub angle_deg: f64,
    /// Virtual seconds.
    pub seconds: f64,
}

/// One seed's study.
#[derive(Debug, Clone, Serialize)]
pub struct SeedStudy {
    /// The seed of the arms.
    pub seed: u64,
    /// Master and slave.
    pub arms: [ArmOutcome; 2],
    /// Teleoperation with the nominal model.
    pub nominal: TeleopFigures,
    /// Teleoperation with the identified models.
    pub identified: TeleopFigures,
    /// Virtual seconds the identification took.
    pub identify_seconds: f64,
    /// How the excitation went ([`crate::report::run_summary`]).
    pub run: String,
}

/// `base` with each arm's identified model in its own table.
pub fn with_identified(base: &Config, fits: &[ArmFit]) -> Config {
    let mut c = base.clone();
    for f in fits {
        *c.control.arm_table_mut(f.arm) = ArmNominalConfig::from_nominal(&f.nominal());
    }
    c
}

/// Identifies both arms of `base` with its simulator as they are: the fits, the excitation's
/// length (s) and [`crate::report::run_summary`] of the run.
pub fn identify_both(config: &Config) -> Result<([ArmFit; 2], f64, String), StudyError> {
    let r = run(config, ArmSet::BOTH, Program::Identify)?;
    if r.status != Status::Finished {
        return Err(StudyError::Stopped(r.status));
    }
    let settings = FitSettings::of(config);
    let (m, _) = fit(&r.rows, &r.plan, ArmRole::Master, &settings)?;
    let (s, _) = fit(&r.rows, &r.plan, ArmRole::Slave, &settings)?;
    Ok((
        [m, s],
        r.plan.seconds(),
        crate::report::run_summary(&r, config),
    ))
}

/// The study of `seed`'s arms on `base` (its own nominal model in `[control]`).
pub fn study(base: &Config, seed: u64, demo: &Demonstration) -> Result<SeedStudy, StudyError> {
    let mut config = base.clone();
    config.simulator = draw_arms(&base.simulator, &Spreads::HARD, seed);
    let (fits, identify_seconds, summary) = identify_both(&config)?;
    let sim = &config.simulator;
    let pose = &config.identify.pose_rad;
    let arms = [
        ArmOutcome {
            truth: truth(&sim.master, &sim.kinematics, pose),
            fit: fits[0],
        },
        ArmOutcome {
            truth: truth(&sim.slave, &sim.kinematics, pose),
            fit: fits[1],
        },
    ];
    let mut teleop = config.clone();
    teleop.simulator.world.ruler_angle_deg = demo.angle_deg;
    let nominal = harness::run(&teleop, demo.seed, demo.seconds, |_| {});
    let identified = harness::run(
        &with_identified(&teleop, &fits),
        demo.seed,
        demo.seconds,
        |_| {},
    );
    Ok(SeedStudy {
        seed,
        arms,
        nominal: TeleopFigures::of(&nominal),
        identified: TeleopFigures::of(&identified),
        identify_seconds,
        run: summary,
    })
}

/// The accuracy table of a study: each arm and joint's error per parameter, one row per seed.
pub fn accuracy_table(studies: &[SeedStudy]) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "| seed | arm | J1 | J2 | J3 | D1 | D2 | D3 | C1 | C2 | C3 | G2 | G3 |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    for s in studies {
        for (a, arm) in s.arms.iter().zip(ArmRole::BOTH) {
            let e = a.errors();
            let cell = |j: usize, p: usize| {
                e[j][p].map_or("-".to_owned(), |v| format!("{:+.2} %", 100.0 * v))
            };
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                s.seed,
                arm.name(),
                cell(0, 0),
                cell(1, 0),
                cell(2, 0),
                cell(0, 1),
                cell(1, 1),
                cell(2, 1),
                cell(0, 2),
                cell(1, 2),
                cell(2, 2),
                cell(1, 3),
                cell(2, 3),
            );
        }
    }
    let worst = |p: usize| {
        studies
            .iter()
            .flat_map(|s| s.arms.iter())
            .flat_map(|a| a.errors().into_iter().filter_map(move |e| e[p]))
            .fold(0.0f64, |m, v| m.max(v.abs()))
    };
    let _ = writeln!(
        out,
        "largest |error|: inertia {:.2} %, viscous {:.2} %, Coulomb {:.2} %, gravity {:.2} % (bounds 5, 5, 10, 5 %)",
        100.0 * worst(0),
        100.0 * worst(1),
        100.0 * worst(2),
        100.0 * worst(3)
    );
    out
}

/// The teleoperation table of a study: nominal against identified, one row per seed.
pub fn teleop_table(studies: &[SeedStudy], demo: &Demonstration) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "teleoperation, demonstration {} along a {} degree ruler, {} s; mN m RMS over joints, nominal -> identified",
        demo.seed, demo.angle_deg, demo.seconds
    );
    let _ = writeln!(
        out,
        "| seed | RFOB error in sustained contact | RFOB error without contact | action-reaction error (true) | τ̂m + τ̂s (the loop's own) | drawn (mm) |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|");
    for s in studies {
        let (n, i) = (&s.nominal, &s.identified);
        let _ = writeln!(
            out,
            "| {} | {:.2} ({:.1} %) -> {:.2} ({:.1} %) | {:.2} -> {:.2} | {:.2} ({:.1} %) -> {:.2} ({:.1} %) | {:.2} -> {:.2} | {:.1} -> {:.1} |",
            s.seed,
            n.observer_error_rms_nm * 1e3,
            100.0 * n.observer_error_ratio,
            i.observer_error_rms_nm * 1e3,
            100.0 * i.observer_error_ratio,
            n.free_residual_rms_nm * 1e3,
            i.free_residual_rms_nm * 1e3,
            n.action_reaction_rms_nm * 1e3,
            100.0 * n.action_reaction_ratio,
            i.action_reaction_rms_nm * 1e3,
            100.0 * i.action_reaction_ratio,
            n.estimated_action_reaction_rms_nm * 1e3,
            i.estimated_action_reaction_rms_nm * 1e3,
            n.drawn_m * 1e3,
            i.drawn_m * 1e3,
        );
    }
    out
}
