//! Exit codes of `bilateral`: 2 for bad arguments and configuration in every subcommand that
//! takes arguments (refused before anything starts), 1 for a command that ran and did not
//! succeed, 3 for a resource that could not be written; a wrong-typed config value names its
//! dotted key.
//!
//! Needs the full operator's command (`--features full`, as the test command builds it).
#![cfg(feature = "full")]

use std::path::Path;
use std::process::{Command, Output};

fn bilateral(args: &[&str]) -> Output {
    // A prefix of its own, so nothing here can touch a deployment or another test.
    let prefix = format!("exitcodes{}_", std::process::id());
    Command::new(env!("CARGO_BIN_EXE_bilateral"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."))
        .arg("--prefix")
        .arg(&prefix)
        .args(args)
        .stdin(std::process::Stdio::null())
        .output()
        .expect("bilateral runs")
}

fn code(args: &[&str]) -> (i32, String) {
    let out = bilateral(args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    (out.status.code().expect("exited, not killed"), stderr)
}

#[test]
fn bad_arguments_exit_2_in_every_subcommand_that_takes_them() {
    let nothing = "/nonexistent/nothing.onnx";
    let cases: &[(&[&str], &str)] = &[
        (&["up", "--mode", "foo"], "foo"),
        (&["up", "--autonomous"], "--model"),
        (&["up", "--autonomous", "--model", nothing], nothing),
        (&["up", "--seconds=-1"], "--seconds"),
        (&["up", "--ticks", "5"], "--episode"),
        (&["up", "--episode", "../x"], "episode name"),
        (&["sim", "teleop", "--edge", "spiral"], "spiral"),
        (&["sim", "teleop", "--seconds", "0"], "--seconds"),
        (&["sim", "teleop", "--angle", "120"], "ruler_angle_deg"),
        (&["record"], "--out"),
        (
            &["record", "--out", "/tmp/x", "--seconds", "0"],
            "--seconds",
        ),
        (&["record", "--out", "/tmp/x", "--count", "0"], "--count"),
        (&["status", "--wait", "soon"], "soon"),
        (&["view", "/nonexistent/run.mcap"], "/nonexistent/run.mcap"),
        (&["view", "Cargo.toml", "--speed", "0"], "--speed"),
        (&["bench", "view", "--seconds", "1"], "--seconds"),
        (&["bench", "join", "--seconds", "0.5"], "--seconds"),
        (&["bench", "join", "--every-ms", "0"], "--every-ms"),
        (&["doctor", "--witness-seconds=-1"], "--witness-seconds"),
        (&["identify", "--arm", "elbow"], "elbow"),
        (&["identify", "--params", "x.toml"], "--verify"),
        (
            &[
                "identify",
                "--verify",
                "--params",
                "/nonexistent/identified.toml",
            ],
            "/nonexistent/identified.toml",
        ),
        (&["sim", "identify", "--seconds", "0"], "--seconds"),
        (&["doctor", "--root", "/nonexistent/root"], "--root"),
        (&["status", "--wait=-1"], "--wait"),
        (
            &["train", "--model", "4", "--data", "d", "--out", "o.onnx"],
            "4",
        ),
        (
            &[
                "train",
                "--model",
                "2",
                "--data",
                "/nonexistent/data",
                "--out",
                "o.onnx",
            ],
            "--data",
        ),
        (&["eval", "--model", nothing], nothing),
        (
            &["eval", "--model", "models/model2.onnx", "--trials", "0"],
            "--trials",
        ),
        (
            &["eval", "--model", "models/model2.onnx", "--edge", "spiral"],
            "spiral",
        ),
        (&["model", "load", nothing], nothing),
        (&["model", "load"], "FILE"),
        (&["episode", "start", "../escape"], "episode name"),
        (&["episode", "start"], "NAME"),
        (&["bench", "ipc", "--seconds", "0"], "--seconds"),
        (&["bench", "policy", "--model", nothing], nothing),
        (&["bench", "inference", "--model", nothing], nothing),
        (
            &[
                "bench",
                "inference",
                "--model",
                "models/model2.onnx",
                "--seconds",
                "1",
            ],
            "--seconds",
        ),
        (&["bench", "remote", "--model", nothing], nothing),
        (
            &["up", "--autonomous", "--remote", "nowhere"],
            "expected peer, loopback or netns",
        ),
        (&["faults", "--model", nothing], nothing),
        (&["no-such-command"], "no-such-command"),
    ];
    for (args, named) in cases {
        let (code, stderr) = code(args);
        assert_eq!(
            code,
            2,
            "bilateral {}: exit {code}, stderr: {stderr}",
            args.join(" ")
        );
        assert!(
            stderr.contains(named),
            "bilateral {}: the error does not name {named:?}: {stderr}",
            args.join(" ")
        );
    }
}

#[test]
fn a_wrong_typed_config_value_exits_2_naming_its_key() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("lab.toml");
    std::fs::write(&file, "[control]\nkp = \"high\"\n").unwrap();
    let file = file.display().to_string();
    for args in [
        vec!["--config", &file, "config"],
        vec!["--config", &file, "sim", "teleop"],
        vec!["--config", &file, "status"],
    ] {
        let (code, stderr) = code(&args);
        assert_eq!(code, 2, "{args:?}: {stderr}");
        assert!(stderr.contains("`control.kp`"), "{args:?}: {stderr}");
        assert!(stderr.contains("lab.toml"), "{args:?}: {stderr}");
    }
    let (code, stderr) = code(&["--config", "/nonexistent/lab.toml", "config"]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("/nonexistent/lab.toml"), "{stderr}");
}

#[test]
fn a_command_that_ran_and_did_not_succeed_exits_1() {
    // Nobody runs under this test's own prefix: status hears no health.
    let (code, stderr) = code(&["status", "--wait", "0.1"]);
    assert_eq!(code, 1, "{stderr}");
}

#[test]
fn an_output_that_cannot_be_written_exits_3() {
    let (code, stderr) = code(&[
        "sim",
        "teleop",
        "--seconds",
        "0.05",
        "--csv",
        "/nonexistent/dir/ticks.csv",
    ]);
    assert_eq!(code, 3, "{stderr}");
    assert!(stderr.contains("/nonexistent/dir/ticks.csv"), "{stderr}");
}

#[test]
fn help_and_version_exit_0() {
    assert_eq!(code(&["--help"]).0, 0);
    assert_eq!(code(&["--version"]).0, 0);
    assert_eq!(code(&["up", "--help"]).0, 0);
}
