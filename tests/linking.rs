//! What the real-time processes link: `bilateral-inference` links neither the trainer (candle),
//! nor the plotting (plotters), nor the simulator (`bilateral-device`), the harness or the
//! evaluation; `bilateral-device` and `bilateral-control` do not link ONNX Runtime (`ort`).
//! Read from `cargo tree` over the workspace's normal (non-dev, non-build) dependencies, so it
//! holds after every change to a Cargo.toml.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;

/// The crates `package` links: names in `cargo tree -p PACKAGE -e normal`.
fn linked(package: &str) -> BTreeSet<String> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    let out = Command::new(env!("CARGO"))
        .args([
            "tree",
            "--offline",
            "--locked",
            "-e",
            "normal",
            "--prefix",
            "none",
            "-p",
        ])
        .arg(package)
        .arg("--manifest-path")
        .arg(&manifest)
        .output()
        .expect("running cargo tree");
    assert!(
        out.status.success(),
        "cargo tree -p {package} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let names: BTreeSet<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_owned))
        .collect();
    assert!(
        names.contains(package),
        "cargo tree -p {package} does not list {package} itself: {names:?}"
    );
    names
}

fn assert_links_none(package: &str, forbidden: &[&str]) -> BTreeSet<String> {
    let names = linked(package);
    let found: Vec<&&str> = forbidden.iter().filter(|f| names.contains(**f)).collect();
    assert!(
        found.is_empty(),
        "{package} links {found:?}; `cargo tree -p {package} -e normal -i CRATE` shows through what"
    );
    names
}

#[test]
fn the_inference_process_links_no_trainer_plotting_or_simulator() {
    let names = assert_links_none(
        "bilateral-inference",
        &[
            "candle-core",
            "candle-nn",
            "plotters",
            "bilateral-device",
            "bilateral-harness",
            "bilateral-control",
            "bilateral-models",
            "bilateral-eval",
            "bilateral-logger",
            "indicatif",
        ],
    );
    // It does run models: ONNX Runtime through the lean crate.
    for needed in ["ort", "bilateral-onnx-policy", "bilateral-shared"] {
        assert!(names.contains(needed), "bilateral-inference lacks {needed}");
    }
}

#[test]
fn the_device_and_control_processes_link_no_onnx_runtime() {
    for package in ["bilateral-device", "bilateral-control"] {
        assert_links_none(
            package,
            &[
                "ort",
                "ort-sys",
                "bilateral-onnx-policy",
                "candle-core",
                "plotters",
            ],
        );
    }
}

#[test]
fn the_trainer_shares_the_lean_runtime_crate() {
    let names = linked("bilateral-models");
    for needed in ["bilateral-onnx-policy", "candle-core", "ort"] {
        assert!(names.contains(needed), "bilateral-models lacks {needed}");
    }
}
