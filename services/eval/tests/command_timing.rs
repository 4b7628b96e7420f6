//! When the evaluation's control uses a policy command: at its moment (the stamp of the state
//! the policy read plus the model's horizon, 20 ms for the committed models), or on arrival when
//! the emulated latency brings it later; never before. The processes must use it at the same
//! moment (`tests/autonomous.rs` checks them against this, on the same trials).

use eval::conditions::Conditions;
use eval::trial::{run_trial, Pilot, TrialSettings};
use inference::PolicyRunner;
use onnx_policy::OrtPolicy;
use shared::Config;
use std::path::Path;

fn runner(model: &str) -> PolicyRunner {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models")
        .join(model);
    let policy = OrtPolicy::open(&path, Config::default().inference.library()).unwrap();
    assert_eq!(policy.metadata().horizon_s, 0.02, "{model}");
    PolicyRunner::new(policy, 0.001, Conditions::PAPER.expiry_s)
}

/// When `r`'s commands were first used after their input in a 3 s trial at 15 degrees under
/// `conditions` (ms: fewest, median, most).
fn delays(r: &mut PolicyRunner, conditions: Conditions) -> [f64; 3] {
    let settings = TrialSettings {
        seconds: 3.0,
        conditions,
    };
    run_trial(&Config::default(), Pilot::Policy(r), 15.0, 1000, &settings)
        .unwrap()
        .command_delay_ms
        .expect("commands used")
}

#[test]
fn paper_latency_commands_are_used_exactly_their_horizon_after_their_input() {
    for model in ["model1.onnx", "model2.onnx"] {
        let mut r = runner(model);
        // The latency is 20 ms from the input, the horizon 20 ms: every command at 20 ms.
        assert_eq!(
            delays(&mut r, Conditions::PAPER),
            [20.0, 20.0, 20.0],
            "{model}"
        );
    }
}

#[test]
fn a_command_later_than_its_moment_is_used_on_arrival_and_none_is_used_early() {
    let mut r = runner("model2.onnx");
    // 25 ms late: used on arrival, 25 ms after its input.
    let late = Conditions {
        latency_s: 0.025,
        ..Conditions::PAPER
    };
    assert_eq!(delays(&mut r, late), [25.0, 25.0, 25.0]);
    // 1 ms, as fast as the processes: still used at its moment, not before.
    let fast = Conditions {
        latency_s: 0.001,
        ..Conditions::PAPER
    };
    assert_eq!(delays(&mut r, fast), [20.0, 20.0, 20.0]);
    // Hard conditions: 20 +- 5 ms of latency, never before the moment.
    let [min, _, max] = delays(&mut r, Conditions::HARD);
    assert!(min >= 20.0 && max <= 25.0, "{min} .. {max} ms");
}
