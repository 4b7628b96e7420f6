//! The `bilateral-logger` binary refuses bad input with exit code 2 and a message naming it.

use std::process::Command;

#[test]
fn a_bad_episode_name_or_config_is_refused() {
    let exe = env!("CARGO_BIN_EXE_bilateral-logger");
    let out = Command::new(exe)
        .args(["--episode", "../escape"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("episode name"));

    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[logger]\nzstd_level = 40\n").unwrap();
    let out = Command::new(exe)
        .arg("--config")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("logger.zstd_level"));
}
