//! The `bilateral-bridge` binary refuses bad input with exit code 2 and a message naming it.
//! (Being an integration test of this package also makes `cargo test --workspace` build the
//! binary, which `tests/remote.rs` starts.)

use std::process::Command;

#[test]
fn importing_motor_torques_or_an_unknown_option_is_refused() {
    let exe = env!("CARGO_BIN_EXE_bilateral-bridge");
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "[bridge]\nexport = [\"control_state\"]\nimport = [\"torque_command\"]\n",
    )
    .unwrap();
    let out = Command::new(exe)
        .arg("--config")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("bridge.import"), "{stderr}");
    assert!(stderr.contains("torque_command"), "{stderr}");

    let out = Command::new(exe).arg("--fly").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--fly"));
}
