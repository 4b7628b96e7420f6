//! The process-level fault matrix (`bilateral faults` runs the same cases): every service of an
//! autonomous run killed, stopped for 2 s, terminated and crash-looped, and an inference
//! process far too slow for its period; each case must pass every check of
//! `lab::faults::verdict` (torques in range, control on time unless it is the victim, zero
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
fn prepare(prefix: &str, heavy: bool) -> (tempfile::TempDir, lab::faults::Setup) {
    let work = tempfile::Builder::new().prefix(prefix).tempdir().unwrap();
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/model2.onnx");
    let config_path = work.path().join("bench.toml");
    std::fs::write(&config_path, lab::faults::MATRIX_CONFIG).unwrap();
    let config = shared::Config::load(&config_path).unwrap();
    let setup = lab::faults::Setup::prepare(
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
    for (i, case) in lab::faults::matrix().iter().enumerate() {
        outcomes.push(lab::faults::run_judged(case, &setup, i));
    }
    let table = lab::faults::table(&outcomes);
    println!("{table}");
    for o in &outcomes {
        println!("{}: host noise {:.2} %", o.case, o.host_noise * 100.0);
    }
    assert_eq!(outcomes.len(), 19);
    let failed: Vec<_> = outcomes.iter().filter(|o| !o.passed()).collect();
    assert!(failed.is_empty(), "failed cases:\n{table}");
}

/// The seed of the chaos run the README quotes.
const CHAOS_SEED: u64 = 7;

#[test]
fn a_seeded_chaos_run_of_20_faults_in_60_s_holds_every_invariant() {
    use lab::faults::chaos::{self, ChaosFault, Schedule};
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
    let outcome = chaos::run_judged(&schedule, &setup, &work.path().join("run")).unwrap();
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

/// Issue 27's sequence, fixed instead of drawn: control terminated 0.4 s after the device
/// resumed from a 1.5 s SIGSTOP, and 0.6 s after the device was killed and restarted, and once
/// with the device untouched, each by a sender on control's own CPU. Control runs at SCHED_FIFO
/// there and preempts the sender as soon as the signal is delivered: it answers no more, exits,
/// and the device zeroes its torque 3 ticks after control's last command, all before `kill`
/// returns to the sender (3-6 ms later, seen in chaos seed 4242). The fault's time is the moment
/// before the signal, and the zero is judged on the device's own record of what it applied, so
/// the run must pass with zero torque at the 4th sample after control's last command; before,
/// the time was read after `kill` returned, the first zero after it was a later sample of the
/// same stretch, and the verdict blamed the device for 4-6 ticks.
#[test]
fn control_terminated_after_a_device_resume_and_restart_zeroes_within_3_ticks() {
    use lab::faults::chaos::{self, ChaosFault, Planned, Schedule};
    use rig::process::Service;
    use std::time::Duration;
    let _one = support::exclusive();
    let (work, setup) = prepare("bilateral-chaos-fixed-", false);
    let cpu = setup
        .limits
        .runtime
        .control_cpu
        .expect("the matrix's config pins control");
    let at = |s: f64| Duration::from_secs_f64(s);
    let fault = |s, victim, fault| Planned {
        at: at(s),
        victim,
        fault,
    };
    let schedule = Schedule {
        seed: 0,
        seconds: 16.0,
        faults: vec![
            fault(3.0, Service::Device, ChaosFault::Stop(at(1.5))),
            fault(4.9, Service::Control, ChaosFault::Term),
            fault(8.0, Service::Device, ChaosFault::Kill),
            fault(8.75, Service::Control, ChaosFault::Term),
            fault(12.5, Service::Control, ChaosFault::Term),
        ],
        hidden: None,
    };
    // The sender on control's CPU, as when the fault was seen: its signal is acted on at once.
    shared::realtime::set_affinity(cpu).unwrap();
    let outcome = chaos::run_judged(&schedule, &setup, &work.path().join("run")).unwrap();
    let table = outcome.table();
    println!("{table}");
    for (i, f) in outcome.faults.iter().enumerate() {
        println!(
            "#{}: the signal took {:.2} ms to send; zero torque {}",
            i + 1,
            f.send_took_ms,
            match (f.safe_torque_ticks, f.zero_after_ms) {
                (Some(n), Some(ms)) => {
                    format!("at sample {n} after the last command, {ms:.2} ms after the signal")
                }
                _ => "not judged".into(),
            }
        );
    }
    assert!(outcome.passed(), "{:?}\n{table}", outcome.all_failures());
    for i in [1, 3, 4] {
        let f = &outcome.faults[i];
        assert!(
            f.effect.starts_with("exited with code 0"),
            "#{}: {}",
            i + 1,
            f.effect
        );
        // Not excused as "the device was taken too": the device was back before each.
        assert!(
            matches!(f.safe_torque_ticks, Some(1..=4)),
            "#{}\n{table}",
            i + 1
        );
        // The fault's recorded moment precedes its effect: control answered up to the signal
        // and the device held its last command for its 3 ticks, so the zero came at least 2 ms
        // after it (read after `kill` returned, the moment came 2.5-4 ms late here, after the
        // zero itself).
        let zero = f.zero_after_ms.expect("a zero torque");
        assert!(
            zero >= 2.0,
            "#{}: zero torque {zero:.2} ms after the signal",
            i + 1
        );
    }
}

/// The negative controls (issue 29): control made slow through the real processes, with
/// nothing telling the verdict, beside witnesses one priority above the loops. SIGSTOP bursts
/// of 3-5 ms every 50-100 ms for 2 s must fail the late-answer check (control answered too late
/// with the host on time), a single 300 ms stall the unanswered-samples check; and neither may
/// be excused by the host, which the witnesses show was on time. Before issue 29 any witness
/// hiccup near a loss excused all of it, and the matrix's late answers failed only beyond as
/// many as the witnesses had missed.
#[test]
fn a_slowed_control_fails_the_matrix_verdict_with_the_host_on_time() {
    let _one = support::exclusive();
    let (_work, setup) = prepare("bilateral-slow-", false);
    let cases = lab::faults::negative_controls();
    assert_eq!(cases.len(), 2);
    for (i, case) in cases.iter().enumerate() {
        let outcome = lab::faults::run_judged(case, &setup, 100 + i);
        let table = lab::faults::table(std::slice::from_ref(&outcome));
        println!("{table}host noise {:.2} %", outcome.host_noise * 100.0);
        assert!(
            outcome.not_judged.is_none(),
            "{}: the host never allowed a verdict: {:?}",
            outcome.case,
            outcome.failures
        );
        assert!(!outcome.passed(), "{} passed:\n{table}", outcome.case);
        let expected = match case {
            lab::faults::Case::Slow {
                slowness: lab::faults::slowness::Slowness::Bursts { .. },
                ..
            } => "control answered",
            _ => "control missed",
        };
        assert!(
            outcome.failures.iter().any(|f| f.starts_with(expected)),
            "{}: expected a failure starting {expected:?}, got {:?}",
            outcome.case,
            outcome.failures
        );
    }
}

/// The negative controls in chaos (issue 29): a short chaos run (the logger killed at 3 s) in
/// which control is made slow at 5 s without the judge being told: SIGSTOP bursts of 3-5 ms
/// every 50-100 ms for 2 s must fail it for late answers, a 300 ms stall for unanswered
/// samples, with the host on time.
#[test]
fn a_slowed_control_fails_a_chaos_run_with_the_host_on_time() {
    use lab::faults::chaos::{self, ChaosFault, Hidden, Planned, Schedule};
    use lab::faults::slowness::Slowness;
    use rig::process::Service;
    use std::time::Duration;
    let _one = support::exclusive();
    let (work, setup) = prepare("bilateral-chaos-slow-", false);
    for (slowness, expected) in [
        (Slowness::BURSTS, "control answered"),
        (Slowness::STALL, "control left"),
    ] {
        let schedule = Schedule {
            seed: 0,
            seconds: 10.0,
            faults: vec![Planned {
                at: Duration::from_secs(3),
                victim: Service::Logger,
                fault: ChaosFault::Kill,
            }],
            hidden: Some(Hidden {
                at: Duration::from_secs(5),
                victim: Service::Control,
                slowness,
            }),
        };
        println!("{}", schedule.describe());
        let dir = work
            .path()
            .join(format!("{:?}", std::mem::discriminant(&slowness)));
        let outcome = chaos::run_judged(&schedule, &setup, &dir).unwrap();
        let table = outcome.table();
        println!("{table}");
        assert!(
            outcome.not_judged.is_none(),
            "the host never allowed a verdict: {:?}",
            outcome.failures
        );
        assert!(!outcome.passed(), "{} passed:\n{table}", slowness.name());
        assert!(
            outcome.failures.iter().any(|f| f.starts_with(expected)),
            "{}: expected a failure starting {expected:?}, got {:?}",
            slowness.name(),
            outcome.failures
        );
        // The logger's kill itself passed: the failure is the slowness's alone.
        assert!(outcome.faults[0].failures.is_empty(), "{table}");
    }
}
