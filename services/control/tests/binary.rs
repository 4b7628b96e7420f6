//! The `bilateral-control` binary refuses bad input with exit code 2 and a message naming it.

use std::process::Command;

#[test]
fn an_unknown_mode_or_bad_config_is_refused() {
    let exe = env!("CARGO_BIN_EXE_bilateral-control");
    let out = Command::new(exe).args(["--mode", "fly"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown mode"));

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[control]\nkf = -1.0\n").unwrap();
    let out = Command::new(exe)
        .arg("--config")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("control.kf"));
}
