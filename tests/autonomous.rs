//! The trained policy through the real processes (logger, control, inference, the simulated
//! device with nobody at the master): model 2 draws along a 15-degree ruler it never saw; a
//! model swap in the middle of a run misses no control tick and changes the identity the
//! commands carry; a stalled inference process (SIGSTOP) leaves control on time and in safe
//! hold within the command expiry, and control resumes the policy after SIGCONT; every kind of
//! bad model is refused with its own reason while the running model stays in charge; a policy
//! that drives the arm out of the workspace on purpose (a fixture model) is stopped by
//! control's safety envelope and the arm held at its bounds.

mod support;

use cli::model::ModelClient;
use cli::supervise::Service;
use nix::sys::signal::Signal;
use shared::frames::{control_flags, service_id, ControlMode};
use shared::model_frames::{model_result, ModelStatus};
use shared::Config;
use std::path::{Path, PathBuf};
use std::time::Duration;
use support::{wait_for_file, Bench};

fn model2() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/model2.onnx")
}

/// Starts logger (recording `ticks` samples as `name`, if given), control in model 2's mode,
/// inference on `model`, then the device with nobody at the master; returns the inference
/// process's index.
fn start(bench: &mut Bench, model: &Path, episode: Option<(&str, u64)>, angle: &str) -> usize {
    let out = bench.episodes().display().to_string();
    let mut ids = vec![service_id::CONTROL, service_id::INFERENCE];
    if let Some((name, ticks)) = episode {
        let ticks = ticks.to_string();
        bench.start(
            Service::Logger,
            &["--out", &out, "--episode", name, "--ticks", &ticks],
        );
        ids.push(service_id::LOGGER);
    }
    bench.start(Service::Control, &["--mode", "model2"]);
    let model = model.display().to_string();
    let inference = bench.start(Service::Inference, &["--model", &model]);
    bench.wait_ready(&ids);
    bench.start(
        Service::Device,
        &["--nobody", "--angle", angle, "--seed", "1"],
    );
    bench.wait_ready(&[service_id::DEVICE]);
    inference
}

fn read(bench: &Bench, name: &str) -> logger::reader::Episode {
    let path = bench.episodes().join(format!("{name}.mcap"));
    assert!(
        wait_for_file(&path, Duration::from_secs(40)),
        "no episode {name}\n{}",
        bench.log_text()
    );
    let e = logger::reader::read_episode(&path).unwrap();
    assert!(e.truncated.is_none(), "{:?}", e.truncated);
    assert_eq!(e.summary.as_ref().expect("summary")["lost_total"], "0");
    e
}

/// Every device sample is answered by a control state, in order.
fn assert_no_control_tick_missed(e: &logger::reader::Episode) {
    let states = &e.control_states;
    assert!(
        states
            .windows(2)
            .all(|w| w[1].sample_seq == w[0].sample_seq + 1),
        "control skipped a device sample"
    );
    let n = e.device_samples.len() as i64;
    assert!(
        (states.len() as i64 - n).abs() <= 2,
        "{} states for {n} samples",
        states.len()
    );
}

/// Asks the inference process to load `path` and waits for its answer.
fn load(bench: &Bench, path: &Path) -> ModelStatus {
    let client = ModelClient::open(&bench.ipc).unwrap();
    client
        .load(path, Duration::from_secs(20))
        .unwrap()
        .unwrap_or_else(|| {
            panic!(
                "no answer to loading {}\n{}",
                path.display(),
                bench.log_text()
            )
        })
}

#[test]
fn model2_draws_along_a_15_degree_ruler_through_the_processes() {
    let _one = support::exclusive();
    let mut bench = Bench::new("autonomous");
    start(&mut bench, &model2(), Some(("auto15", 8000)), "15");
    let e = read(&bench, "auto15");
    assert_no_control_tick_missed(&e);
    assert!(
        e.policy_commands.len() > 300,
        "{} policy commands",
        e.policy_commands.len()
    );
    let mut config = Config::default();
    config.simulator.world.ruler_angle_deg = 15.0;
    let outcome = eval::episode_trace::outcome(&config, &e, 1);
    assert!(
        outcome.drawn_m >= 0.02,
        "drew {:.1} mm",
        outcome.drawn_m * 1e3
    );
}

#[test]
fn a_swap_mid_run_misses_no_tick_and_changes_the_identity_in_the_log() {
    let _one = support::exclusive();
    let mut bench = Bench::new("swap");
    let variant = bench.dir.path().join("variant.onnx");
    models::fixtures::variant(&model2(), &variant).unwrap();
    start(&mut bench, &model2(), Some(("swap", 6000)), "15");
    std::thread::sleep(Duration::from_secs(2));
    let status = load(&bench, &variant);
    assert_eq!(status.result, model_result::LOADED, "{}", status.reason());
    let e = read(&bench, "swap");
    assert_no_control_tick_missed(&e);

    let hashes: Vec<u64> = e.policy_commands.iter().map(|p| p.model_hash).collect();
    let (first, last) = (hashes[0], *hashes.last().unwrap());
    assert_ne!(first, last, "the identity did not change");
    assert_eq!(last, status.model_hash);
    let changes = hashes.windows(2).filter(|w| w[0] != w[1]).count();
    assert_eq!(changes, 1, "identity changed {changes} times");
    // Once the policy runs, control never lacks a usable command, swap or not.
    let running = e
        .control_states
        .iter()
        .position(|s| s.mode == ControlMode::AutonomousModel2 as u32)
        .expect("the policy took over");
    let stale = e.control_states[running..]
        .iter()
        .filter(|s| s.flags & control_flags::POLICY_STALE != 0)
        .count();
    assert_eq!(stale, 0, "{stale} ticks without a usable command");
}

#[test]
fn a_stalled_inference_process_leaves_control_on_time_and_in_safe_hold() {
    let _one = support::exclusive();
    let mut bench = Bench::new("stall");
    let inference = start(&mut bench, &model2(), Some(("stall", 7000)), "15");
    std::thread::sleep(Duration::from_secs(2));
    bench.running[inference].signal(Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_secs(1));
    bench.running[inference].signal(Signal::SIGCONT).unwrap();
    let e = read(&bench, "stall");
    assert_no_control_tick_missed(&e);

    // The stall: the longest pause between policy commands.
    let (i, gap) = e
        .policy_commands
        .windows(2)
        .enumerate()
        .map(|(i, w)| (i, w[1].header.stamp_ns - w[0].header.stamp_ns))
        .max_by_key(|(_, g)| *g)
        .unwrap();
    assert!(
        gap > 500_000_000,
        "no stall in the commands (longest gap {gap} ns)"
    );
    let last = &e.policy_commands[i];
    let resumed = &e.policy_commands[i + 1];
    let during: Vec<_> = e
        .control_states
        .iter()
        .filter(|s| {
            s.header.stamp_ns > last.header.stamp_ns && s.header.stamp_ns < resumed.header.stamp_ns
        })
        .collect();
    let first_hold = during
        .iter()
        .find(|s| s.flags & control_flags::POLICY_STALE != 0)
        .expect("control went to safe hold");
    // Safe hold from the first tick at or after the expiry (one tick of slack for the stamp).
    assert!(
        first_hold.header.stamp_ns <= last.expiry_ns + 2_000_000,
        "safe hold {} ms after the expiry",
        (first_hold.header.stamp_ns as f64 - last.expiry_ns as f64) / 1e6
    );
    // A state is stamped with its device sample; control judges freshness when it runs, a
    // little later, so the last states before the resumed command's stamp may already use it.
    // Every other state after the expiry holds.
    for s in during
        .iter()
        .filter(|s| s.header.stamp_ns >= last.expiry_ns + 1_000_000)
    {
        assert!(
            s.mode == ControlMode::SafeHold as u32 || s.policy_seq >= resumed.header.seq,
            "not holding during the stall: state {} (stamp {} ns) in mode {} used command {}; \
             the last command before the stall was {} (expiry {} ns), the first after it {}",
            s.header.seq,
            s.header.stamp_ns,
            s.mode,
            s.policy_seq,
            last.header.seq,
            last.expiry_ns,
            resumed.header.seq
        );
    }
    // The safety property itself, over the whole run: no state used an expired command.
    for s in e
        .control_states
        .iter()
        .filter(|s| s.mode == ControlMode::AutonomousModel2 as u32)
    {
        let Some(used) = e
            .policy_commands
            .iter()
            .find(|c| c.header.seq == s.policy_seq)
        else {
            // Only a command sent before the logger subscribed may be missing from the log.
            assert!(
                s.policy_seq < e.policy_commands[0].header.seq,
                "state {} used command {} that the log lacks",
                s.header.seq,
                s.policy_seq
            );
            continue;
        };
        assert!(
            s.header.stamp_ns < used.expiry_ns,
            "state {} used command {} {} ns after its expiry",
            s.header.seq,
            used.header.seq,
            s.header.stamp_ns - used.expiry_ns
        );
    }
    // After SIGCONT control runs the policy again.
    assert!(
        e.control_states
            .iter()
            .any(|s| s.header.stamp_ns > resumed.header.stamp_ns
                && s.mode == ControlMode::AutonomousModel2 as u32
                && s.policy_seq >= resumed.header.seq),
        "control did not resume the policy"
    );
}

#[test]
fn every_kind_of_bad_model_is_refused_and_the_running_one_stays() {
    let _one = support::exclusive();
    let mut bench = Bench::new("reject");
    let bad = models::fixtures::bad_models(&model2(), bench.dir.path()).unwrap();
    start(&mut bench, &model2(), None, "15");
    let mut running = None;
    for b in &bad {
        let status = load(&bench, &b.path);
        assert_eq!(
            status.result,
            model_result::REJECTED,
            "{} was loaded",
            b.case
        );
        assert!(
            status.reason().contains(b.expect),
            "{}: the reason does not say `{}`: {}",
            b.case,
            b.expect,
            status.reason()
        );
        assert_eq!(status.path(), model2().display().to_string(), "{}", b.case);
        assert_eq!(
            *running.get_or_insert(status.model_hash),
            status.model_hash,
            "{}",
            b.case
        );
        println!("{}: {}", b.case, status.reason());
    }
    assert_eq!(bad.len(), 10);
}

#[test]
fn a_policy_driving_the_arm_out_is_stopped_at_the_envelope_through_the_processes() {
    let _one = support::exclusive();
    let mut bench = Bench::new("envelope");
    // Swings the base 0.8 rad to the left, far beyond the workspace.
    let runaway = bench.dir.path().join("runaway.onnx");
    models::fixtures::runaway(&model2(), &runaway, [0.8, 0.25, 0.3]).unwrap();
    start(&mut bench, &runaway, Some(("envelope", 4000)), "15");
    let e = read(&bench, "envelope");
    assert_no_control_tick_missed(&e);
    let stop = control_flags::ENVELOPE_STOP;
    let first = e
        .control_states
        .iter()
        .position(|s| s.flags & stop != 0)
        .unwrap_or_else(|| {
            panic!(
                "control never stopped the runaway policy\n{}",
                bench.log_text()
            )
        });
    let ran = e.control_states[..first]
        .iter()
        .any(|s| s.mode == ControlMode::AutonomousModel2 as u32);
    assert!(ran, "the policy never ran before the stop");
    for s in &e.control_states[first..] {
        assert_ne!(s.flags & stop, 0, "the stop is latched");
        assert_eq!(s.mode, ControlMode::SafeHold as u32);
        assert!(shared::units::all_finite(&s.slave.motor_torque));
    }
    // The tip (simulator's truth) never far past the box, and held still at the end.
    let envelope = Config::default().control.envelope;
    let outside = |p: &[f64; 3]| {
        (0..3)
            .map(|i| {
                (envelope.tip_min_m[i] - p[i])
                    .max(p[i] - envelope.tip_max_m[i])
                    .max(0.0)
            })
            .fold(0.0, f64::max)
    };
    let worst = e
        .sim_truth
        .iter()
        .map(|t| outside(&t.pencil_tip))
        .fold(0.0, f64::max);
    assert!(worst < 0.01, "{:.1} mm past the bound", worst * 1e3);
    let tips: Vec<[f64; 3]> = e.sim_truth.iter().map(|t| t.pencil_tip).collect();
    let last = tips[tips.len() - 1];
    let moved = tips[tips.len() - 500..]
        .iter()
        .map(|p| (0..3).map(|i| (p[i] - last[i]).powi(2)).sum::<f64>().sqrt())
        .fold(0.0, f64::max);
    assert!(
        moved < 0.001,
        "the arm moved {:.2} mm in the last 0.5 s",
        moved * 1e3
    );
    println!(
        "stopped at control tick {first} of {}, at most {:.1} mm outside the box, still to {:.3} mm at the end",
        e.control_states.len(),
        worst * 1e3,
        moved * 1e3
    );
}
