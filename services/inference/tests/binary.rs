//! The `bilateral-inference` binary refuses to start without a usable model, with exit code 2
//! and a message naming what to fix.

use std::process::Command;

#[test]
fn a_missing_model_is_refused_at_start() {
    let exe = env!("CARGO_BIN_EXE_bilateral-inference");
    let out = Command::new(exe)
        .args(["--prefix", "inference_binary_test"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no model to start with"));

    let out = Command::new(exe)
        .args([
            "--prefix",
            "inference_binary_test",
            "--model",
            "/nonexistent/m.onnx",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/m.onnx does not exist"));
}
