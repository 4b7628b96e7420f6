//! The committed success tables (`models/eval/*.json`) are what `bilateral eval` gives now for
//! the committed models, run as the README says, and they reach the paper's rates.

use std::path::Path;
use std::process::Command;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

/// Runs `bilateral eval ARGS --json` and returns the JSON it prints.
fn eval(args: &[&str]) -> serde_json::Value {
    let out_dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_bilateral"))
        .current_dir(repo())
        .arg("eval")
        .args(args)
        .args(["--trials", "20", "--json", "--out"])
        .arg(out_dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

fn committed(name: &str) -> serde_json::Value {
    let text = std::fs::read_to_string(repo().join("models/eval").join(name)).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn successes(v: &serde_json::Value) -> Vec<(Option<f64>, u64)> {
    v["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| (r["angle_deg"].as_f64(), r["successes"].as_u64().unwrap()))
        .collect()
}

#[test]
fn the_committed_success_tables_are_reproduced_and_reach_the_papers_rates() {
    for model in ["model1", "model2"] {
        let path = format!("models/{model}.onnx");
        let now = eval(&["--model", &path, "--angles", "15,45"]);
        let table = committed(&format!("{model}.json"));
        assert_eq!(
            successes(&now),
            successes(&table),
            "{model}: rerun differs from the committed table"
        );
        assert_eq!(
            now["model_hash"], table["model_hash"],
            "{model}: the table is for another file"
        );
        for row in now["results"].as_array().unwrap() {
            let paper = row["paper_success_rate"].as_f64().unwrap();
            let rate = row["success_rate"].as_f64().unwrap();
            assert!(
                rate >= paper,
                "{model} at {}: {rate} below the paper's {paper}",
                row["angle_deg"]
            );
        }
    }
    let now = eval(&["--model", "models/model2.onnx", "--edge", "protractor"]);
    assert_eq!(
        successes(&now),
        successes(&committed("model2-protractor.json"))
    );
}
