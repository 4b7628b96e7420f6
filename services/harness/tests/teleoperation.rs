//! The simulator and the 4-channel controller together, in virtual time: the checks of the
//! foundation issue (tracking, action and reaction, observers, the 15 demonstrations,
//! determinism).

use device::sim::Driver;
use harness::{Harness, Tick};
use shared::frames::ControlMode;
use shared::Config;

fn at_angle(angle_deg: f64) -> Config {
    let mut c = Config::default();
    c.simulator.world.ruler_angle_deg = angle_deg;
    c
}

#[test]
fn free_motion_tracking_is_within_5_mrad_per_joint() {
    // No pedestal: the operator performs its program in free air.
    let mut config = at_angle(30.0);
    config.simulator.world.pedestal = false;
    for seed in [1, 2, 3] {
        let r = harness::run(&config, seed, 10.0, |_| {});
        assert!(
            r.free_ticks > 4000,
            "seed {seed}: only {} free ticks",
            r.free_ticks
        );
        for (j, e) in r.free_tracking_rms_rad.iter().enumerate() {
            assert!(
                *e < 5e-3,
                "seed {seed}, joint {}: RMS {:.2} mrad",
                j + 1,
                e * 1e3
            );
            assert!(
                *e > 0.0,
                "seed {seed}: tracking error cannot be exactly zero"
            );
        }
    }
}

#[test]
fn law_of_action_and_reaction_holds_on_the_ruler() {
    for angle in [0.0, 30.0, 60.0] {
        let r = harness::run(&at_angle(angle), 1, 10.0, |_| {});
        assert!(
            r.edge_ticks > 1000,
            "{angle} deg: only {} ticks on the ruler",
            r.edge_ticks
        );
        assert!(
            r.action_reaction_ratio < 0.10,
            "{angle} deg: RMS(tau_m + tau_s) / RMS(tau_s) = {:.3}",
            r.action_reaction_ratio
        );
        // The slave really pushes: tens of mN·m on the loaded joints.
        assert!(
            r.slave_reaction_rms_nm[1] > 0.03,
            "{:?}",
            r.slave_reaction_rms_nm
        );
    }
}

#[test]
fn reaction_force_observer_matches_the_true_external_torque() {
    for angle in [0.0, 30.0, 60.0] {
        for seed in [1, 3] {
            let r = harness::run(&at_angle(angle), seed, 10.0, |_| {});
            assert!(
                r.observer_error_ratio < 0.10,
                "{angle} deg, seed {seed}: observer error {:.3} of the true torque",
                r.observer_error_ratio
            );
            assert!(
                r.external_torque_rms_nm[1] > 0.03,
                "contact must load joint 2"
            );
        }
    }
}

/// Holds a pose for 3 s in safe hold; returns the largest deviation of the last second (rad).
fn hold_deviation(config: &Config) -> f64 {
    let start = [0.1, 0.3, 0.4];
    let mut h = Harness::new(config, Driver::Nobody { start }, ControlMode::SafeHold);
    let mut worst: f64 = 0.0;
    for k in 0..3000 {
        let tick = h.step(None);
        if k >= 2000 {
            for i in 0..3 {
                worst = worst.max((tick.truth.slave_angle[i] - start[i]).abs());
                worst = worst.max((tick.truth.master_angle[i] - start[i]).abs());
            }
        }
    }
    worst
}

#[test]
fn disturbance_observer_holds_a_pose_against_gravity_without_the_gravity_model() {
    let mut config = Config::default();
    config.control.gravity_compensation = false;
    let with_observer = hold_deviation(&config);
    eprintln!(
        "hold deviation with the observer: {:.3} mrad",
        with_observer * 1e3
    );
    assert!(
        with_observer < 2e-3,
        "drifted {:.2} mrad",
        with_observer * 1e3
    );
    // The same hold without the observer sags: the observer is what holds it.
    config.control.disturbance_observer = false;
    let without = hold_deviation(&config);
    eprintln!(
        "hold deviation without the observer: {:.3} mrad",
        without * 1e3
    );
    assert!(
        without > 20e-3,
        "without the observer it sagged only {:.2} mrad",
        without * 1e3
    );
}

fn trace(config: &Config, seed: u64, seconds: f64) -> Vec<Tick> {
    let mut ticks = Vec::new();
    harness::run(config, seed, seconds, |t| ticks.push(*t));
    ticks
}

#[test]
fn fifteen_demonstrations_all_succeed_and_differ() {
    let mut lengths = Vec::new();
    let mut endpoints = Vec::new();
    for (k, angle) in [0.0, 30.0, 60.0].into_iter().enumerate() {
        for i in 0..5u64 {
            let seed = 100 + 10 * k as u64 + i;
            let ticks = trace(&at_angle(angle), seed, 10.0);
            let r = harness::run(&at_angle(angle), seed, 10.0, |_| {});
            assert!(
                r.success && r.drawn_length_m >= 0.02,
                "{angle} deg, seed {seed}: drew {:.1} mm",
                r.drawn_length_m * 1e3
            );
            lengths.push(r.drawn_length_m);
            endpoints.push(ticks.last().unwrap().truth.pencil_tip);
        }
    }
    for a in 0..endpoints.len() {
        for b in a + 1..endpoints.len() {
            assert_ne!(
                endpoints[a], endpoints[b],
                "demonstrations {a} and {b} end at the same point"
            );
        }
    }
    let spread = lengths.iter().cloned().fold(f64::MIN, f64::max)
        - lengths.iter().cloned().fold(f64::MAX, f64::min);
    assert!(
        spread > 0.002,
        "all 15 drew nearly the same length: {lengths:?}"
    );
}

#[test]
fn same_seed_same_trace_bit_for_bit_other_seed_other_trace() {
    let config = at_angle(30.0);
    let a = trace(&config, 7, 8.0);
    let b = trace(&config, 7, 8.0);
    assert_eq!(a.len(), 8000);
    let bits = |t: &[Tick]| -> Vec<u64> {
        t.iter()
            .flat_map(|k| {
                k.truth
                    .pencil_tip
                    .into_iter()
                    .chain(k.state.slave.motor_torque)
                    .chain(k.state.master.reaction_torque)
                    .map(f64::to_bits)
            })
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a, b);
    let c = trace(&config, 8, 8.0);
    assert_ne!(bits(&a), bits(&c));
}
