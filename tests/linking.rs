//! What the real-time processes link: `bilateral-inference` links neither the trainer (candle),
//! nor the plotting (plotters), nor the simulator (`bilateral-device`), the harness or the
//! evaluation; `bilateral-device` and `bilateral-control` do not link ONNX Runtime (`ort`);
//! `bilateral-rig` and the loops link neither zenoh, foxglove, tokio nor candle.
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

/// The crates of the network, the viewer and the trainer.
const HEAVY: [&str; 5] = ["zenoh", "foxglove", "tokio", "candle-core", "candle-nn"];

/// `rig` (what starts and supervises the processes), the real-time loops and the operator's
/// command as the README's first command builds it (`bilateral-cli` without its feature
/// `full`) link none of the network (zenoh), the viewer (foxglove and its tokio) or the trainer
/// (candle): printing a service's state comes from `shared`, the figures' font from
/// `bilateral-plot`, and the lab's machinery (the fault matrix, the network lab, the
/// two-machine rigs) lives in `bilateral-lab`.
#[test]
fn the_supervisor_the_loops_and_the_first_command_link_no_network_viewer_or_trainer() {
    for package in [
        "bilateral-rig",
        "bilateral-device",
        "bilateral-control",
        "bilateral-cli",
    ] {
        let names = assert_links_none(package, &HEAVY);
        if matches!(package, "bilateral-rig" | "bilateral-cli") {
            for lab in [
                "bilateral-lab",
                "bilateral-bridge",
                "bilateral-view",
                "bilateral-models",
                "parquet",
            ] {
                assert!(!names.contains(lab), "{package} links {lab}");
            }
        }
    }
}

#[test]
fn the_trainer_shares_the_lean_runtime_crate() {
    let names = linked("bilateral-models");
    for needed in ["bilateral-onnx-policy", "candle-core", "ort"] {
        assert!(names.contains(needed), "bilateral-models lacks {needed}");
    }
}

/// `cargo test --workspace` builds a package's binaries only for that package's own
/// integration tests; the end-to-end tests here start them from the target directory. So
/// every service binary needs an integration test of its package that runs it (a clean CI
/// clone once failed every remote test because `bilateral-bridge` had none).
#[test]
fn every_service_binary_is_built_by_the_test_command() {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR")).join("../Cargo.toml");
    let out = Command::new(env!("CARGO"))
        .args([
            "metadata",
            "--offline",
            "--locked",
            "--no-deps",
            "--format-version",
            "1",
        ])
        .arg("--manifest-path")
        .arg(&manifest)
        .output()
        .expect("running cargo metadata");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let mut binaries = 0;
    let mut missing = Vec::new();
    for package in meta["packages"].as_array().unwrap() {
        let dir = Path::new(package["manifest_path"].as_str().unwrap())
            .parent()
            .unwrap()
            .to_path_buf();
        for target in package["targets"].as_array().unwrap() {
            if !target["kind"]
                .as_array()
                .unwrap()
                .iter()
                .any(|k| k == "bin")
            {
                continue;
            }
            binaries += 1;
            let name = target["name"].as_str().unwrap();
            let needle = format!("CARGO_BIN_EXE_{name}\"");
            let runs_it = std::fs::read_dir(dir.join("tests"))
                .into_iter()
                .flatten()
                .flatten()
                .filter(|e| e.path().extension().is_some_and(|x| x == "rs"))
                .any(|e| {
                    std::fs::read_to_string(e.path()).is_ok_and(|text| text.contains(&needle))
                });
            if !runs_it {
                missing.push(format!("{name} (in {})", dir.display()));
            }
        }
    }
    assert!(
        binaries >= 6,
        "found only {binaries} binaries in the workspace"
    );
    assert!(
        missing.is_empty(),
        "no integration test runs these binaries, so the test command does not build them: {}",
        missing.join(", ")
    );
}
