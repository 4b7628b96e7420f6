//! The safety envelope in virtual time: a policy that drives the slave out of the workspace on
//! purpose (a model-2 command swinging the base 0.8 rad sideways, or lifting the pencil 6 cm)
//! is stopped by control at the envelope's bounds, holds there, and without the envelope the
//! same command would have carried the arm far outside.

use device::sim::{start_pose, Driver};
use harness::Harness;
use shared::frames::{control_flags, model_kind, ControlMode, FrameHeader, PolicyCommand};
use shared::kinematics::tip;
use shared::{Config, Joint3};

/// What a run under a constant model-2 command did.
struct Run {
    /// Ticks flagged `ENVELOPE_STOP`, and the first of them.
    stopped_ticks: usize,
    first_stop: Option<usize>,
    /// The controller's count at the end.
    safety_stops: u64,
    /// Largest distance of the true tip outside the envelope's box over the run (m).
    worst_outside_m: f64,
    /// Distance outside the box at the end (m) and the slave's fastest joint then (rad/s).
    final_outside_m: f64,
    final_speed: f64,
}

fn outside(config: &Config, p: &[f64; 3]) -> f64 {
    let e = &config.control.envelope;
    (0..3)
        .map(|i| (e.tip_min_m[i] - p[i]).max(p[i] - e.tip_max_m[i]).max(0.0))
        .fold(0.0, f64::max)
}

/// Three seconds of model 2 commanding the master angle `target` (rest, no force).
fn run(config: &Config, target: Joint3) -> Run {
    let start = start_pose(&config.simulator, &config.operator, 1000);
    let mut h = Harness::new(
        config,
        Driver::Nobody { start },
        ControlMode::AutonomousModel2,
    );
    let command = PolicyCommand {
        header: FrameHeader::new(0, 0),
        expiry_ns: u64::MAX,
        model_kind: model_kind::MASTER_COMMAND,
        values: [
            target[0], target[1], target[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        ],
        ..PolicyCommand::default()
    };
    let links = config.control.envelope.link_lengths_m;
    let (mut stopped_ticks, mut first_stop, mut worst) = (0, None, 0.0f64);
    let mut last = None;
    for k in 0..3000 {
        let t = h.step(Some(&command));
        assert!(shared::units::all_finite(&t.command.slave_torque));
        if t.state.flags & control_flags::ENVELOPE_STOP != 0 {
            stopped_ticks += 1;
            first_stop.get_or_insert(k);
            assert_eq!(t.state.mode, ControlMode::SafeHold as u32);
        }
        worst = worst.max(outside(config, &t.truth.pencil_tip));
        last = Some(t);
    }
    let last = last.unwrap();
    let q = last.truth.slave_angle;
    assert!((tip(links, &q)[0] - last.truth.pencil_tip[0]).abs() < 1e-9);
    Run {
        stopped_ticks,
        first_stop,
        safety_stops: h.controller_mut().safety_stops(),
        worst_outside_m: worst,
        final_outside_m: outside(config, &last.truth.pencil_tip),
        final_speed: last
            .state
            .slave
            .velocity
            .iter()
            .fold(0.0, |a, v| a.max(v.abs())),
    }
}

/// Swings the base far to the left.
const SIDEWAYS: Joint3 = [0.8, 0.25, 0.3];
/// Lifts the pencil about 7 cm (2 cm above the box).
const UP: Joint3 = [0.0, 0.9, 0.2];

#[test]
fn without_the_envelope_the_runaway_commands_leave_the_workspace() {
    let mut config = Config::default();
    config.control.envelope.enabled = false;
    for target in [SIDEWAYS, UP] {
        let r = run(&config, target);
        assert_eq!((r.stopped_ticks, r.safety_stops), (0, 0));
        assert!(
            r.final_outside_m > 0.01,
            "{target:?}: ends only {:.1} mm outside",
            r.final_outside_m * 1e3
        );
    }
}

#[test]
fn the_workspace_bound_stops_the_arm_and_holds_it_at_the_bound() {
    // Speeds unbounded: only the box acts.
    let mut config = Config::default();
    config.control.envelope.joint_velocity_max_rad_s = [100.0; 3];
    for target in [SIDEWAYS, UP] {
        let r = run(&config, target);
        let first = r.first_stop.expect("stopped");
        assert_eq!(r.safety_stops, 1, "{target:?}");
        assert_eq!(
            r.stopped_ticks,
            3000 - first,
            "{target:?}: the hold is latched"
        );
        println!(
            "{target:?}: stopped at tick {first}, at most {:.1} mm outside, {:.1} mm at the end",
            r.worst_outside_m * 1e3,
            r.final_outside_m * 1e3
        );
        // Without a speed bound the arm crosses the bound fast and coasts on through the
        // blend into the hold (measured: 18 mm for the sideways swing); the speed bound is what
        // keeps that short (the next test). It ends held at the pose where it was stopped.
        assert!(
            r.worst_outside_m < 0.03,
            "{target:?}: {:.1} mm past the bound",
            r.worst_outside_m * 1e3
        );
        assert!(
            r.final_outside_m < 0.002 && r.final_speed < 0.05,
            "{target:?}: not held at the bound ({:.1} mm outside, {:.2} rad/s)",
            r.final_outside_m * 1e3,
            r.final_speed
        );
    }
}

#[test]
fn the_speed_bound_stops_a_fast_swing_before_the_box_does() {
    let config = Config::default();
    let r = run(&config, SIDEWAYS);
    let first = r.first_stop.expect("stopped");
    assert_eq!(r.safety_stops, 1);
    let mut box_only = config.clone();
    box_only.control.envelope.joint_velocity_max_rad_s = [100.0; 3];
    let later = run(&box_only, SIDEWAYS).first_stop.unwrap();
    println!("speed bound at tick {first}, box at tick {later}");
    assert!(first < later, "speed bound at {first}, box at {later}");
    assert!(r.worst_outside_m < 0.005 && r.final_speed < 0.05);
}
