//! The committed evaluation results (`models/eval/*.json`) are what `bilateral eval` gives now
//! for the committed models: for each file, the same command (its models, baselines,
//! conditions, edge, trial length and first seed, read from the JSON) is run again on a small
//! slice (the first two trials at the first and last angle) and every trial of every policy
//! must draw the same length and reach the same verdict, with the same model files.

use serde_json::Value;
use std::path::Path;
use std::process::Command;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// Trials rerun per angle and file.
const SLICE: u64 = 2;

/// Runs `bilateral eval ARGS --json` and returns the JSON it prints.
fn eval(args: &[String]) -> Value {
    let out_dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_bilateral"))
        .current_dir(repo())
        .arg("eval")
        .args(args)
        .args(["--json", "--out"])
        .arg(out_dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "bilateral eval {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

/// The arguments that rerun `report`'s first `SLICE` trials at `angles`.
fn slice_args(report: &Value, angles: &[f64]) -> Vec<String> {
    let mut args = Vec::new();
    let mut baselines = false;
    for p in report["policies"].as_array().unwrap() {
        if p["kind"] == "model" {
            for f in p["files"].as_array().unwrap() {
                args.push("--model".into());
                args.push(f["path"].as_str().unwrap().into());
            }
        } else {
            baselines = true;
        }
    }
    if baselines {
        args.push("--baselines".into());
    }
    let s = |v: &Value| match v {
        Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    args.extend([
        "--conditions".into(),
        s(&report["conditions"]["name"]),
        "--edge".into(),
        s(&report["edge"]),
        "--seconds".into(),
        s(&report["seconds"]),
        "--seed".into(),
        s(&report["first_seed"]),
        "--trials".into(),
        SLICE.to_string(),
    ]);
    if report["edge"] == "ruler" {
        let list: Vec<String> = angles.iter().map(|a| a.to_string()).collect();
        args.push(format!("--angles={}", list.join(",")));
    }
    args
}

/// (policy, angle, file, seed) -> (drawn m, success) for every trial of `report`.
fn trials(report: &Value) -> Vec<(String, Option<f64>, u64, u64, f64, bool)> {
    let mut out = Vec::new();
    for p in report["policies"].as_array().unwrap() {
        let label = p["label"].as_str().unwrap().to_owned();
        for row in p["rows"].as_array().unwrap() {
            for f in row["per_file"].as_array().unwrap() {
                for t in f["trials"].as_array().unwrap() {
                    out.push((
                        label.clone(),
                        row["angle_deg"].as_f64(),
                        f["file"].as_u64().unwrap(),
                        t["seed"].as_u64().unwrap(),
                        t["drawn_m"].as_f64().unwrap(),
                        t["success"].as_bool().unwrap(),
                    ));
                }
            }
        }
    }
    out
}

fn hashes(report: &Value) -> Vec<Value> {
    report["policies"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|p| p["files"].as_array().unwrap().clone())
        .collect()
}

#[test]
fn a_slice_of_every_committed_result_is_reproduced() {
    let dir = repo().join("models/eval");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    files.sort();
    assert!(files.len() >= 4, "committed results: {files:?}");
    for path in files {
        let committed: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap())
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let rows = committed["policies"][0]["rows"].as_array().unwrap();
        let angles: Vec<f64> = rows
            .iter()
            .filter_map(|r| r["angle_deg"].as_f64())
            .collect();
        let chosen: Vec<f64> = match angles.as_slice() {
            [] => Vec::new(),
            [one] => vec![*one],
            [first, .., last] => vec![*first, *last],
        };
        let now = eval(&slice_args(&committed, &chosen));
        assert_eq!(
            hashes(&now),
            hashes(&committed),
            "{}: other model files",
            path.display()
        );
        let want: Vec<_> = trials(&committed)
            .into_iter()
            .filter(|t| t.3 < committed["first_seed"].as_u64().unwrap() + SLICE)
            .filter(|t| t.1.is_none_or(|a| chosen.contains(&a)))
            .collect();
        let got = trials(&now);
        assert_eq!(got.len(), want.len(), "{}", path.display());
        for (g, w) in got.iter().zip(&want) {
            assert_eq!(
                (&g.0, g.1, g.2, g.3, g.5),
                (&w.0, w.1, w.2, w.3, w.5),
                "{}",
                path.display()
            );
            assert!(
                (g.4 - w.4).abs() < 1e-9,
                "{}: {} at {:?} file {} seed {}: drew {} m, committed {} m",
                path.display(),
                g.0,
                g.1,
                g.2,
                g.3,
                g.4,
                w.4
            );
        }
        eprintln!("{}: {} trials reproduced", path.display(), got.len());
    }
}
