//! The `bilateral-view` binary refuses bad input with exit code 2 and a message naming it, and
//! a port already taken with exit code 3 (a resource, not the configuration).

use std::process::Command;

#[test]
fn a_bad_address_is_refused_naming_the_key() {
    let exe = env!("CARGO_BIN_EXE_bilateral-view");
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, "[view]\naddress = \"localhost\"\n").unwrap();
    let out = Command::new(exe)
        .arg("--config")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("view.address"), "{stderr}");
    let out = Command::new(exe).args(["--angle", "200"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("ruler_angle_deg"));
}

#[test]
fn a_port_in_use_is_a_resource_failure() {
    let exe = env!("CARGO_BIN_EXE_bilateral-view");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("view.toml");
    std::fs::write(
        &config,
        format!(
            "[runtime]\nprefix = \"vt{}_\"\n[view]\naddress = \"127.0.0.1:{port}\"\n",
            std::process::id()
        ),
    )
    .unwrap();
    let out = Command::new(exe)
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains(&port.to_string()));
}
