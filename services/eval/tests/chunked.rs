//! Model 3 (the committed `models/model3.onnx`) in the evaluation's virtual time: its chunks,
//! arriving 20 ms after their input, are blended into the command control applies every tick,
//! and the trial draws along the ruler; the blended command's input is never older than the
//! expiry allows.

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
    PolicyRunner::new(policy, 0.001, Conditions::PAPER.expiry_s)
}

#[test]
fn model_3_draws_along_the_ruler_from_blended_chunks() {
    let mut r = runner("model3.onnx");
    assert!(r.chunked());
    assert_eq!(r.step_every(), 10, "100 Hz");
    let settings = TrialSettings {
        seconds: 12.0,
        conditions: Conditions::PAPER,
    };
    for angle in [15.0, 45.0] {
        let o = run_trial(
            &Config::default(),
            Pilot::Policy(&mut r),
            angle,
            1000,
            &settings,
        )
        .unwrap();
        println!(
            "model 3 at {angle} deg: drew {:.1} mm, clean {}, safety stops {}, stale ticks {}, delays {:?} ms",
            o.drawn_m * 1e3, o.clean, o.safety_stops, o.stale_ticks, o.command_delay_ms
        );
        assert!(
            o.success,
            "model 3 drew {:.1} mm at {angle} deg",
            o.drawn_m * 1e3
        );
        // Every tick after the first chunk had a live one: none stale but the first 29 (the
        // first chunk, made on state 9, arrives 20 ms later).
        assert!(o.stale_ticks <= 40, "{} stale ticks", o.stale_ticks);
        let [_, median, most] = o.command_delay_ms.unwrap();
        assert!(
            most <= 60.0,
            "a command {most} ms after its input was used (expiry 60 ms)"
        );
        assert!(
            median >= 20.0,
            "a chunk was used before it arrived ({median} ms)"
        );
    }
}
