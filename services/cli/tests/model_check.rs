//! `bilateral model check FILE` on the policy contract (docs/policies.md): the committed models
//! pass with their contract fields printed, and every bad model of `lab::fixtures` fails for
//! its own reason with a fix, naming it, except the model of the other kind, which is a valid
//! model 1 (the kind is the running mode's to require, not the contract's).
//!
//! Needs the full operator's command (`--features full`, as the test command builds it).
#![cfg(feature = "full")]

use std::path::Path;
use std::process::{Command, Output};

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

fn check(file: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_bilateral"))
        .current_dir(repo())
        .args(["model", "check"])
        .arg(file)
        .output()
        .unwrap()
}

#[test]
fn the_committed_models_pass_and_print_their_contract() {
    for (name, kind, outputs) in [
        ("model1.onnx", 1, "slave.torque_reference[2]"),
        ("model2.onnx", 2, "master.reaction_torque[2]"),
        ("model2-position-only.onnx", 2, "master.angle[0]"),
    ] {
        let out = check(&repo().join("models").join(name));
        let text = String::from_utf8_lossy(&out.stdout);
        assert_eq!(out.status.code(), Some(0), "{name}:\n{text}");
        for field in [
            ": pass\n".to_string(),
            format!("model_kind: {kind}"),
            "policy_period_s: 0.02".into(),
            "LSTM state: 2 layer(s) of 100 units".into(),
            outputs.into(),
            "graph inputs: ".into(),
            "sha256: ".into(),
        ] {
            assert!(text.contains(&field), "{name}: no '{field}' in\n{text}");
        }
    }
}

#[test]
fn every_bad_model_fails_for_its_own_reason_with_a_fix() {
    let dir = tempfile::tempdir().unwrap();
    let good = repo().join("models/model2.onnx");
    let bad = lab::fixtures::bad_models(&good, dir.path()).unwrap();
    let cases: Vec<&str> = bad.iter().map(|b| b.case).collect();
    for needed in [
        "missing metadata",
        "wrong input name",
        "wrong input shape",
        "wrong unit",
        "outputs NaN",
    ] {
        assert!(cases.contains(&needed), "no fixture '{needed}': {cases:?}");
    }
    for b in &bad {
        let out = check(&b.path);
        let text = String::from_utf8_lossy(&out.stdout);
        if b.case == "wrong kind for the mode" {
            assert_eq!(out.status.code(), Some(0), "{}:\n{text}", b.case);
            assert!(text.contains("model_kind: 1"), "{text}");
            continue;
        }
        assert_eq!(out.status.code(), Some(1), "{}:\n{text}", b.case);
        assert!(
            text.contains("FAIL, 1 problem(s)"),
            "{}: not one problem:\n{text}",
            b.case
        );
        assert!(
            text.contains(b.expect),
            "{}: no '{}' in\n{text}",
            b.case,
            b.expect
        );
        assert!(text.contains("    fix: "), "{}: no fix in\n{text}", b.case);
    }
}

#[test]
fn a_file_with_several_problems_lists_each() {
    // The wrong-unit fixture's record with the outputs out of order and a zero period too.
    let dir = tempfile::tempdir().unwrap();
    let good = repo().join("models/model2.onnx");
    let bytes = std::fs::read(&good).unwrap();
    let mut model = models::onnx::read_model(&bytes).unwrap();
    let mut meta = models::onnx::policy_metadata(&model).unwrap();
    meta.inputs[1].unit = "deg".into();
    meta.outputs.swap(0, 8);
    meta.horizon_s = -0.02;
    for p in &mut model.metadata_props {
        if p.key.as_deref() == Some(models::policy::METADATA_KEY) {
            p.value = Some(serde_json::to_string(&meta).unwrap());
        }
    }
    let path = dir.path().join("three.onnx");
    use prost::Message;
    std::fs::write(&path, model.encode_to_vec()).unwrap();
    let out = check(&path);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{text}");
    assert!(text.contains("FAIL, 3 problem(s)"), "{text}");
    for what in [
        "input 'slave.angle[1]' is in 'deg'",
        "a model 2 outputs",
        "horizon_s is -0.02 s",
    ] {
        assert!(text.contains(what), "no '{what}' in\n{text}");
    }
}
