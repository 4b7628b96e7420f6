//! The process-level fault matrix (`bilateral faults` runs the same cases): every service of an
//! autonomous run killed, stopped for 2 s, terminated and crash-looped, and an inference
//! process far too slow for its period; each case must pass every check of
//! `rig::faults::verdict` (torques in range, control on time unless it is the victim, zero
//! torque within 3 ticks when it is, restarts back within 1 s with no dead node left, episodes
//! complete or readably cut short). And a seeded chaos run: 20 faults drawn from one seed in
//! 60 s of one autonomous run, some overlapping, every invariant held (`bilateral faults
//! --chaos --seed 7` runs the same).

mod support;

use std::path::Path;

/// A scratch directory named `prefix...` with the matrix's config (`bilateral faults`'s:
/// SCHED_FIFO 40, device and control each pinned to its own CPU so that each loop's witness
/// runs on its CPU), and the set-up of model 2 in it (with the heavy model of the slow case if
/// `heavy`).
fn prepare(prefix: &str, heavy: bool) -> (tempfile::TempDir, rig::faults::Setup) {
    let work = tempfile::Builder::new().prefix(prefix).tempdir().unwrap();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/model2.onnx");
    let config_path = work.path().join("bench.toml");
    std::fs::write(&config_path, rig::faults::MATRIX_CONFIG).unwrap();
    let config = shared::Config::load(&config_path).unwrap();
    let setup = rig::faults::Setup::prepare(
        &model,
        Some(&config_path),
        &config,
        &work.path().join("cases"),
        heavy,
    )
    .unwrap();
    (work, setup)
}

#[test]
fn every_fault_case_passes() {
    let _one = support::exclusive();
    let (_work, setup) = prepare("bilateral-faults-", true);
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

/// The seed of the chaos run the README quotes.
const CHAOS_SEED: u64 = 7;

#[test]
fn a_seeded_chaos_run_of_20_faults_in_60_s_holds_every_invariant() {
    use rig::faults::chaos::{self, ChaosFault, Schedule};
    let _one = support::exclusive();
    let (work, setup) = prepare("bilateral-chaos-", false);
    let schedule = Schedule::draw(CHAOS_SEED, 20, 60.0).unwrap();
    println!("{}", schedule.describe());
    // What the run is made of: every kind of fault, on every service, some at the same time.
    assert_eq!(schedule.faults.len(), 20);
    assert!(!schedule.overlapping().is_empty());
    for kind in [ChaosFault::Kill, ChaosFault::Term] {
        assert!(schedule.faults.iter().any(|p| p.fault == kind), "{kind:?}");
    }
    assert!(schedule
        .faults
        .iter()
        .any(|p| matches!(p.fault, ChaosFault::Stop(_))));
    for victim in chaos::VICTIMS {
        assert!(
            schedule.faults.iter().any(|p| p.victim == victim),
            "{victim:?}"
        );
    }
    let outcome = chaos::run(&schedule, &setup, &work.path().join("run")).unwrap();
    let table = outcome.table();
    println!("{table}");
    assert_eq!(outcome.faults.len(), 20);
    assert!(
        outcome.passed(),
        "chaos seed {CHAOS_SEED} failed: {:?}\n{table}",
        outcome.all_failures()
    );
    // Every restarting fault was restarted by the supervisor, and said so.
    let restarting = schedule
        .faults
        .iter()
        .filter(|p| !matches!(p.fault, ChaosFault::Stop(_)))
        .count() as u32;
    let restarts: u32 = outcome.restarts.iter().map(|(_, n)| n).sum();
    assert_eq!(restarts, restarting, "{table}");
}
