//! The `bilateral-device` binary refuses bad input with exit code 2 and a message naming it.

use std::process::Command;

fn device() -> Command {
    Command::new(env!("CARGO_BIN_EXE_bilateral-device"))
}

#[test]
fn a_bad_config_or_override_is_refused_naming_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[device]\ncommand_timeout_ticks = 0\n").unwrap();
    let out = device().arg("--config").arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("device.command_timeout_ticks"));

    let out = device().args(["--angle", "120"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("ruler_angle_deg"));

    let out = device().args(["--prefix", "no/slashes"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("runtime.prefix"));
}

#[test]
fn help_describes_the_process() {
    let out = device().arg("--help").output().unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("--seed"));
}
