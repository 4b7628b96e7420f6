//! A policy made in Python runs here: the Python package's own tests (python/tests), then a
//! PyTorch LSTM exported with `torch.onnx.export` (python/tests/make_policy.py, PyTorch 2.5.1 in
//! the interop environment) that `bilateral model check` refuses as exported and passes once
//! `bilateral_policy.conform` made it conforming, driving the slave through the real device,
//! control and inference processes; its logged commands replayed offline through the inference
//! process's own core, and through Python's onnxruntime on the same inputs, are the same.

mod support;

use inference::PolicyRunner;
use rig::process::Service;
use shared::frames::{service_id, ControlMode};
use shared::Config;
use std::process::Output;
use std::time::Duration;
use support::{wait_for_file, Bench};

fn python(args: &[&str]) -> Output {
    support::interop_python(args)
}

fn bilateral(args: &[&str]) -> Output {
    support::bilateral(args, Duration::from_secs(60))
}

#[test]
fn the_python_packages_own_tests_pass() {
    let out = python(&["-m", "unittest", "discover", "-s", "python/tests", "-v"]);
    let report = String::from_utf8_lossy(&out.stderr);
    println!("{report}");
    assert!(report.contains("OK"), "{report}");
}

#[test]
fn a_pytorch_policy_conformed_in_python_drives_the_slave_and_computes_what_onnxruntime_does() {
    let _one = support::exclusive();
    let dir = tempfile::tempdir().unwrap();
    let made = python(&["python/tests/make_policy.py", dir.path().to_str().unwrap()]);
    let made: serde_json::Value = serde_json::from_slice(&made.stdout).unwrap();
    let target: Vec<f64> = serde_json::from_value(made["target_rad"].clone()).unwrap();
    let (raw, policy) = (dir.path().join("raw.onnx"), dir.path().join("policy.onnx"));

    // As torch.onnx.export wrote it: refused, saying what is wrong and how to fix it.
    let out = bilateral(&["model", "check", raw.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(
        text.contains("FAIL") && text.contains("no metadata_props entry 'bilateral.policy'"),
        "{text}"
    );
    assert!(text.contains("fix: add metadata_props"), "{text}");
    // Conformed: passes, with its contract fields.
    let out = bilateral(&["model", "check", policy.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}");
    assert_eq!(out.status.code(), Some(0), "{text}");
    for field in [
        ": pass",
        "model_kind: 2",
        "LSTM state: 2 layer(s) of 16 units",
        "master.reaction_torque[2]",
        "graph inputs: x: float32 [1, 1, 9], initial_h: float32 [2, 1, 16]",
    ] {
        assert!(text.contains(field), "no '{field}' in:\n{text}");
    }

    // Through the processes: 3 s with nobody at the master, logged at full precision.
    let mut bench = Bench::pinned_full_precision("python-policy");
    let out = bench.episodes().display().to_string();
    bench.start(
        Service::Logger,
        &["--out", &out, "--episode", "torch", "--ticks", "3000"],
    );
    bench.start(Service::Control, &["--mode", "model2"]);
    bench.start(Service::Inference, &["--model", policy.to_str().unwrap()]);
    bench.wait_ready(&[
        service_id::CONTROL,
        service_id::INFERENCE,
        service_id::LOGGER,
    ]);
    bench.start(
        Service::Device,
        &["--nobody", "--angle", "15", "--seed", "1"],
    );
    let path = bench.episodes().join("torch.mcap");
    assert!(
        wait_for_file(&path, Duration::from_secs(40)),
        "no episode\n{}",
        bench.log_text()
    );
    let e = logger::reader::read_episode(&path).unwrap();
    let policy_states = e
        .control_states
        .iter()
        .filter(|s| s.mode == ControlMode::AutonomousModel2 as u32)
        .count();
    assert!(
        policy_states > 2000,
        "{policy_states} of {} control states under the policy",
        e.control_states.len()
    );

    // The slave went where the policy's commands took the master: from the start pose 0.1 rad
    // or more from the commanded angle (joint 1 swings along the paper) to within 30 mrad of
    // it on every joint.
    let first = e.control_states[0].slave.angle;
    let last = e.control_states.last().unwrap().slave.angle;
    let moved = (0..3)
        .map(|j| (first[j] - target[j]).abs())
        .fold(0.0, f64::max);
    let left = (0..3)
        .map(|j| (last[j] - target[j]).abs())
        .fold(0.0, f64::max);
    println!("slave from {first:.3?} to {last:.3?} rad, commanded {target:.3?}");
    assert!(
        moved > 0.1,
        "the start pose {first:?} is near the target already"
    );
    assert!(
        left < 0.03,
        "the slave ended {left:.3} rad from the command"
    );

    // Replayed through the inference process's core on the logged states: the same commands;
    // its network inputs, stepped through Python's onnxruntime: the same outputs.
    let config = Config::default();
    let open = || models::runtime::OrtPolicy::open(&policy, None).unwrap();
    let mut replay = PolicyRunner::new(open(), config.control.period_s, config.inference.expiry_s);
    let meta = open().metadata().clone();
    let (mut next, mut xs, mut logged) = (0, Vec::new(), Vec::new());
    let last_state = e.control_states.last().unwrap().header.seq;
    for c in e
        .policy_commands
        .iter()
        .filter(|c| c.state_seq <= last_state)
    {
        while next < e.control_states.len() && e.control_states[next].header.seq <= c.state_seq {
            replay.observe(&e.control_states[next]);
            next += 1;
        }
        let mine = replay.step(c.header.stamp_ns).unwrap();
        let worst = (0..9)
            .map(|i| (mine.values[i] - c.values[i]).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-9,
            "command {} replays {worst:e} apart",
            c.header.seq
        );
        xs.push(replay.last_input().to_vec());
        logged.push(c.values);
    }
    assert!(logged.len() > 100, "{} commands", logged.len());
    let inputs = dir.path().join("inputs.json");
    std::fs::write(&inputs, serde_json::json!({ "x": xs }).to_string()).unwrap();
    let out = python(&[
        "python/tests/replay_onnxruntime.py",
        policy.to_str().unwrap(),
        inputs.to_str().unwrap(),
    ]);
    let py: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ys: Vec<Vec<f64>> = serde_json::from_value(py["y"].clone()).unwrap();
    assert_eq!(ys.len(), logged.len());
    let mut worst = 0.0f64;
    for (y, values) in ys.iter().zip(&logged) {
        for (i, s) in meta.outputs.iter().enumerate() {
            worst = worst.max((s.denormalise(y[i]) - values[i]).abs());
        }
    }
    let spread = logged
        .iter()
        .map(|v| (v[0] - logged[0][0]).abs())
        .fold(0.0, f64::max);
    println!(
        "{} commands: Python's onnxruntime {} within {worst:e} of the processes'; the command moved {spread:.2e} rad over the run",
        logged.len(),
        py["onnxruntime"]
    );
    assert!(worst < 1e-6, "Python's onnxruntime differs by {worst:e}");
    assert!(spread > 1e-5, "the commands never changed: {spread:e}");
}
