//! The `bilateral sim teleop` command as a user runs it: JSON metrics, CSV output, exit codes
//! and errors for bad input.

use std::process::Command;

fn bilateral() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bilateral"))
}

#[test]
fn json_output_has_the_drawn_length_and_success() {
    let out = bilateral()
        .args([
            "sim",
            "teleop",
            "--angle",
            "30",
            "--seed",
            "1",
            "--seconds",
            "10",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("one JSON object");
    let drawn = v["drawn_length_m"].as_f64().unwrap();
    assert!(drawn >= 0.02, "drew {drawn} m");
    assert_eq!(v["success"], serde_json::Value::Bool(true));
    assert_eq!(v["angle_deg"].as_f64(), Some(30.0));
    assert!(v["tracking_rms_rad"].as_array().unwrap().len() == 3);
}

#[test]
fn csv_has_one_row_per_tick() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.csv");
    let out = bilateral()
        .args(["sim", "teleop", "--seconds", "0.5", "--csv"])
        .arg(&path)
        .output()
        .unwrap();
    // Half a second is still step 1: nothing drawn, exit code 1 (ran, did not succeed).
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("t_s,phase,mode"));
    assert_eq!(lines.count(), 500);
}

#[test]
fn a_bad_config_is_refused_with_exit_code_2_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[control]\nkv = -20.0\n").unwrap();
    let out = bilateral()
        .arg("--config")
        .arg(&path)
        .args(["sim", "teleop"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("control.kv"), "{err}");
}

#[test]
fn bad_arguments_are_refused() {
    let out = bilateral()
        .args(["sim", "teleop", "--seconds=-1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--seconds"));
    let out = bilateral()
        .args(["sim", "teleop", "--angle=95"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("ruler_angle_deg"));
    let out = bilateral()
        .args(["sim", "teleop", "--csv", "/nonexistent-dir/x.csv"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
}
