//! The process-level fault matrix (`bilateral faults` runs the same cases): every service of an
//! autonomous run killed, stopped for 2 s, terminated and crash-looped, and an inference
//! process far too slow for its period; each case must pass every check of
//! `rig::faults::verdict` (torques in range, control on time unless it is the victim, zero
//! torque within 3 ticks when it is, restarts back within 1 s with no dead node left, episodes
//! complete or readably cut short).

mod support;

use std::path::Path;

#[test]
fn every_fault_case_passes() {
    let _one = support::exclusive();
    let work = tempfile::Builder::new()
        .prefix("bilateral-faults-")
        .tempdir()
        .unwrap();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/model2.onnx");
    std::fs::write(work.path().join("bench.toml"), support::BENCH_CONFIG).unwrap();
    let config_path = work.path().join("bench.toml");
    let config = shared::Config::load(&config_path).unwrap();
    let setup = cli::faults_cmd::setup(
        &model,
        Some(&config_path),
        &config,
        &work.path().join("cases"),
    )
    .unwrap();
    let mut outcomes = Vec::new();
    for (i, case) in rig::faults::matrix().iter().enumerate() {
        outcomes.push(rig::faults::run_case(case, &setup, i));
    }
    let table = rig::faults::table(&outcomes);
    println!("{table}");
    assert_eq!(outcomes.len(), 19);
    let failed: Vec<_> = outcomes.iter().filter(|o| !o.passed()).collect();
    assert!(failed.is_empty(), "failed cases:\n{table}");
}
