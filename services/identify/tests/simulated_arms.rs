//! Identification on simulated arms in virtual time: five seeds of both arms drawn apart from
//! the nominal model as the hard conditions draw them (inertia and gravity ±10 %, friction
//! ×0.5 to ×1.5, master and slave each their own), identified and compared with the
//! simulator's truth; teleoperation on those arms with the identified models against the
//! nominal one; the free-air check; and a run that cannot move safely.

use control::nominal_model::NominalModel;
use identify::excitation::{Status, StopReason};
use identify::plan::{ArmSet, PlanError, Program};
use identify::sim::{draw_arms, run, Spreads};
use identify::study::{
    accuracy_table, identify_both, study, teleop_table, with_identified, Demonstration,
};
use identify::verify::free_air;
use shared::config::{ArmRole, Config};

const DEMO: Demonstration = Demonstration {
    seed: 1,
    angle_deg: 30.0,
    seconds: 12.0,
};

#[test]
fn five_seeded_arms_are_identified_within_the_bounds_and_teleoperate_better() {
    let base = Config::default();
    let studies: Vec<_> = (1..=5)
        .map(|seed| study(&base, seed, &DEMO).expect("identified"))
        .collect();
    println!("{}", accuracy_table(&studies));
    println!("{}", teleop_table(&studies, &DEMO));
    for s in &studies {
        for (a, arm) in s.arms.iter().zip(ArmRole::BOTH) {
            for (j, e) in a.errors().iter().enumerate() {
                let [inertia, viscous, coulomb, gravity] = *e;
                let at = format!("seed {} {} joint {}", s.seed, arm.name(), j + 1);
                assert!(inertia.unwrap().abs() < 0.05, "{at}: inertia {inertia:?}");
                assert!(viscous.unwrap().abs() < 0.05, "{at}: viscous {viscous:?}");
                assert!(coulomb.unwrap().abs() < 0.10, "{at}: Coulomb {coulomb:?}");
                if j > 0 {
                    assert!(gravity.unwrap().abs() < 0.05, "{at}: gravity {gravity:?}");
                }
            }
            // The arms really were off the nominal model: the identification had work to do.
            let nominal = base.control.nominal(arm);
            let off = (0..3)
                .map(|j| (a.truth.coulomb_nm[j] / nominal.coulomb_nm[j] - 1.0).abs())
                .fold(0.0, f64::max);
            assert!(
                off > 0.05,
                "seed {} {}: truth near nominal",
                s.seed,
                arm.name()
            );
        }
        let (n, i) = (&s.nominal, &s.identified);
        assert!(
            i.observer_error_rms_nm < n.observer_error_rms_nm,
            "seed {}: observer error in contact {} -> {}",
            s.seed,
            n.observer_error_rms_nm,
            i.observer_error_rms_nm
        );
        assert!(
            i.free_residual_rms_nm < n.free_residual_rms_nm,
            "seed {}: observer error without contact {} -> {}",
            s.seed,
            n.free_residual_rms_nm,
            i.free_residual_rms_nm
        );
        assert!(
            i.action_reaction_rms_nm <= n.action_reaction_rms_nm,
            "seed {}: action-reaction error {} -> {}",
            s.seed,
            n.action_reaction_rms_nm,
            i.action_reaction_rms_nm
        );
        // The demonstration still draws its line.
        assert!(i.drawn_m >= 0.02, "seed {}: drew {} m", s.seed, i.drawn_m);
    }
}

#[test]
fn in_free_air_the_identified_models_estimate_less_force() {
    let mut config = Config::default();
    config.simulator = draw_arms(&config.simulator, &Spreads::HARD, 2);
    let (fits, _, _) = identify_both(&config).unwrap();
    let new = with_identified(&config, &fits);
    let r = run(&config, ArmSet::BOTH, Program::Verify).unwrap();
    assert_eq!(r.status, Status::Finished);
    let c = &config.control;
    for arm in ArmRole::BOTH {
        let replay = |cfg: &Config| {
            free_air(
                &r.rows,
                &r.plan,
                arm,
                NominalModel::for_arm(&cfg.control, arm),
                c.cutoff_rad_s,
                c.period_s,
            )
        };
        let (old, identified) = (replay(&config), replay(&new));
        assert!(identified.ticks > 5000, "{}", identified.ticks);
        assert!(
            identified.reaction.total_rms_nm() < 0.8 * old.reaction.total_rms_nm(),
            "{}: {old:?} -> {identified:?}",
            arm.name()
        );
        assert!(
            identified.disturbance_residual.total_rms_nm()
                < 0.8 * old.disturbance_residual.total_rms_nm(),
            "{}: {old:?} -> {identified:?}",
            arm.name()
        );
    }
}

#[test]
fn an_arm_that_cannot_move_safely_is_refused_or_stopped() {
    // Refused before moving: the sweeps would take the slave's pencil under the box's floor.
    let mut config = Config::default();
    config.identify.amplitude_rad[1] = 0.45;
    match run(&config, ArmSet::SLAVE, Program::Identify) {
        Err(PlanError::Unsafe { key, reason }) => {
            assert_eq!(key, "identify.amplitude_rad[1]");
            assert!(reason.contains("identify.tip_min_m[2]"), "{reason}");
        }
        other => panic!("not refused: {:?}", other.map(|r| r.status)),
    }
    // Stopped while moving: a slave far heavier than its model (gravity ×3) cannot follow
    // within the torque budget; the run stops and releases, and a fit would have too little.
    let mut config = Config::default();
    for g in &mut config.simulator.slave.gravity_nm {
        *g *= 3.0;
    }
    let r = run(&config, ArmSet::SLAVE, Program::Identify).unwrap();
    match &r.status {
        Status::Stopped(StopReason::Torque { arm, .. } | StopReason::Tracking { arm, .. }) => {
            assert_eq!(*arm, "slave")
        }
        other => panic!("not stopped: {other:?}"),
    }
    assert!(r.rows.len() < r.plan.total_ticks() as usize);
    let last = r.rows.last().unwrap();
    assert_eq!(last.command, [[0.0; 3]; 2], "released to zero");
}
