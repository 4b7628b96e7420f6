//! The policy on another machine, two machines on one: the lab's processes (logger, control,
//! the simulated device with nobody at the master) and its bridge, and the far side's bridge
//! and inference process in a network namespace of their own joined to the lab's by a veth
//! pair (or a user-space wire with delay and loss), under prefixes of their own, with a clock
//! of their own where a test says so (a time namespace).
//!
//! Every test judges, from the lab's episode, the age of the command control applied at each
//! tick (from the lab's stamp of the state it answers to the tick): it is always under
//! `bridge.command_max_age_s` (60 ms), whatever the network or the far clock did.

mod support;

use lab::netlab::WireSpec;
use lab::remote::{command_ages, summary_ms, CommandAges, RemoteLink, RemoteRig, Role};
use rig::model_client::ModelClient;
use rig::topology::Plan;
use shared::clock::{Clock, MonotonicClock};
use shared::frames::{control_flags, ControlMode, ControlState, Health};
use shared::ipc::{Ipc, CONTROL_STATE, HEALTH};
use shared::model_frames::model_result;
use shared::Config;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use support::rig::Rig;
use support::wait_for_file;

const MS: u64 = 1_000_000;
/// `bridge.command_max_age_s` and `inference.expiry_s` by default.
const MAX_AGE_NS: u64 = 60 * MS;

fn model2() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/model2.onnx")
}

/// A rig of its own running model 2 on the 15-degree ruler (see `support::rig`), with a timing
/// witness on each CPU one priority above the rig's loops (which are not pinned), so that a
/// skipped device sample can be told the host's or control's.
struct Remote(Rig, Vec<shared::witness::Witness>);

impl Remote {
    /// Starts model 2 on the 15-degree ruler, recording `ticks` device samples as `name`.
    fn start(name: &'static str, link: RemoteLink, ticks: u64) -> Self {
        let model = model2();
        Self(
            Rig::start("r", name, |config, episodes, dir, log| {
                let plan = Plan {
                    mode: ControlMode::AutonomousModel2,
                    seed: Some(1),
                    angle: Some(15.0),
                    out: Some(episodes),
                    episode: Some((name, ticks)),
                    model: Some(&model),
                    view: false,
                };
                RemoteRig::start(config, &plan, link, dir, Some(log))
            }),
            support::witnesses_on_both_cpus(120.0),
        )
    }

    fn rig(&mut self) -> &mut RemoteRig {
        self.0.rig()
    }

    fn log_text(&self) -> String {
        self.0.log_text()
    }

    /// Where the logger writes the episode.
    fn episode_path(&self) -> PathBuf {
        self.0.episode_path()
    }

    /// Waits for the recorded episode, stops everything and reads it; and whether control's
    /// no-skip verdict was judged ([`judged_no_skip`]).
    fn finish(mut self) -> (logger::reader::Episode, bool) {
        let path = self.0.stop_when_recorded(Duration::from_secs(60));
        let e = logger::reader::read_episode(&path).unwrap();
        assert!(e.truncated.is_none(), "{:?}", e.truncated);
        assert_eq!(e.lost_total(), Some("0"), "the lab's logger lost frames");
        let records: Vec<_> = self.1.into_iter().map(|w| w.finish()).collect();
        let judged = support::judged_no_skip(&e, &records);
        (e, judged)
    }
}

/// The ages of the applied commands, with the run's one safety verdict: none as old as the
/// maximum age.
fn ages(e: &logger::reader::Episode, what: &str) -> CommandAges {
    let a = command_ages(&e.control_states, &e.policy_commands);
    let (median, p99, max) = summary_ms(&a.applied);
    let (f_median, f_p99, f_max) = summary_ms(&a.first_use);
    eprintln!(
        "{what}: command age at control, every tick: median {median:.1} p99 {p99:.1} max {max:.1} ms \
         ({} ticks); first use: median {f_median:.1} p99 {f_p99:.1} max {f_max:.1} ms; {} ticks held, {} unmatched, {} answering a state not recorded, {} run over 5 ms late",
        a.applied.len(),
        a.held,
        a.unmatched,
        a.unknown_state,
        a.read_late
    );
    assert_eq!(a.unmatched, 0, "ticks whose command is not in the record");
    assert_eq!(
        a.unknown_state, 0,
        "ticks whose command answers a state not in the record"
    );
    if let Some(worst) = a.applied.iter().max() {
        assert!(
            *worst < MAX_AGE_NS,
            "{what}: a command {:.1} ms old was applied",
            *worst as f64 / 1e6
        );
    }
    a
}

/// The policy drove the slave through the bridges: from the first tick that used a policy
/// command to the end of the run, or to the safety envelope's stop if it ended the policy's
/// turn (model 2 can leave the ruler after its line, and the envelope then holds it: that is
/// the deployment's safety, not the link's fault), at least 3 s of ticks and at least 90 % of
/// them with a command from the far side.
fn assert_policy_drove(e: &logger::reader::Episode, what: &str) {
    let states = &e.control_states;
    let first = states
        .iter()
        .position(|s| s.policy_seq != u64::MAX)
        .unwrap_or_else(|| panic!("{what}: no tick used a policy command"));
    let end = states[first..]
        .iter()
        .position(|s| s.flags & control_flags::ENVELOPE_STOP != 0)
        .map_or(states.len(), |k| first + k);
    let span = &states[first..end];
    let used = span.iter().filter(|s| s.policy_seq != u64::MAX).count();
    eprintln!(
        "{what}: {used} of {} ticks used the policy{}",
        span.len(),
        if end < states.len() {
            " before the safety envelope stopped it"
        } else {
            ""
        }
    );
    assert!(
        span.len() >= 3000,
        "{what}: the policy drove only {} ticks",
        span.len()
    );
    assert!(
        used * 10 >= span.len() * 9,
        "{what}: {used} of {} ticks used the policy",
        span.len()
    );
}

fn drawn_mm(e: &logger::reader::Episode) -> f64 {
    let mut config = Config::default();
    config.simulator.world.ruler_angle_deg = 15.0;
    eval::episode_trace::outcome(&config, e, 1).drawn_m * 1e3
}

/// The far side's clock minus this one's, from its health frames (ns): each frame's stamp
/// against the local time it was read, the smallest difference of `n` frames.
fn far_clock_offset_ns(prefix: &str, n: usize) -> i64 {
    let ipc = Ipc::open(prefix, "offset-probe").unwrap();
    let sub = ipc.recording(HEALTH).unwrap();
    let clock = MonotonicClock::new();
    let start = Instant::now();
    let mut best = i64::MAX;
    let mut seen = 0;
    // Drop what is already waiting: only frames read as they arrive count.
    while let Ok(Some(_)) = sub.receive() {}
    while seen < n && start.elapsed() < Duration::from_secs(10) {
        while let Ok(Some(s)) = sub.receive() {
            let h: Health = *s.payload();
            let now = clock.now() as i64;
            best = best.min(now - h.header.stamp_ns as i64);
            seen += 1;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    assert!(seen >= n, "only {seen} health frames from the far side");
    // `best` is local minus far, plus the frame's delay: the offset is at least -best.
    -best
}

/// Watches the lab's control states until one uses a policy command, at most `timeout`.
fn wait_for_policy(prefix: &str, timeout: Duration) -> bool {
    let ipc = Ipc::open(prefix, "policy-watch").unwrap();
    let sub = ipc.recording(CONTROL_STATE).unwrap();
    let start = Instant::now();
    while start.elapsed() < timeout {
        while let Ok(Some(s)) = sub.receive() {
            let s: ControlState = *s.payload();
            if s.mode == ControlMode::AutonomousModel2 as u32
                && s.flags & control_flags::POLICY_STALE == 0
            {
                return true;
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    false
}

/// States stamped within `[from, to)` (lab clock).
fn between(e: &logger::reader::Episode, from: u64, to: u64) -> Vec<&ControlState> {
    e.control_states
        .iter()
        .filter(|s| (from..to).contains(&s.header.stamp_ns))
        .collect()
}

/// Control ran through a window of `span_ns`: its states cover at least half of it (ticks the
/// loaded host delayed are not counted against it; the window's verdict is on those recorded).
fn assert_ran_through(states: &[&ControlState], span_ns: u64, what: &str) {
    let expected = span_ns / MS;
    assert!(
        states.len() as u64 * 2 > expected,
        "{} control states in {expected} ms of {what}",
        states.len()
    );
}

fn assert_draws(e: &logger::reader::Episode, what: &str) {
    let mm = drawn_mm(e);
    eprintln!("{what}: drew {mm:.1} mm");
    assert!(mm >= 20.0, "{what}: drew {mm:.1} mm");
}

#[test]
fn model2_draws_along_a_15_degree_ruler_with_inference_in_the_other_namespace() {
    let _one = support::exclusive();
    support::until_judged(
        "model2_draws_along_a_15_degree_ruler_with_inference_in_the_other_namespace",
        |_| {
            let r = Remote::start(
                "e2e",
                RemoteLink::Namespaces {
                    wire: None,
                    clock_offset_ns: 0,
                },
                8000,
            );
            let (e, judged) = r.finish();
            if !judged {
                return None;
            }
            ages(&e, "veth");
            assert_policy_drove(&e, "veth");
            assert_draws(&e, "veth");
            Some(())
        },
    );
}

fn offset_run(name: &'static str, offset_ms: i64) {
    let _one = support::exclusive();
    support::until_judged(name, |_| {
        let mut r = Remote::start(
            name,
            RemoteLink::Namespaces {
                wire: None,
                clock_offset_ns: offset_ms * MS as i64,
            },
            8000,
        );
        // The far clock really is off by the offset (less the frames' few-ms delay).
        let far = r.rig().far_prefix.clone();
        let measured = far_clock_offset_ns(&far, 10);
        eprintln!(
            "{name}: far clock minus lab clock >= {:.2} ms",
            measured as f64 / 1e6
        );
        assert!(
            (measured - offset_ms * MS as i64).abs() < 10 * MS as i64,
            "measured offset {measured} ns"
        );
        let (e, judged) = r.finish();
        if !judged {
            return None;
        }
        ages(&e, name);
        assert_policy_drove(&e, name);
        assert_draws(&e, name);
        Some(())
    });
}

#[test]
fn a_far_clock_50_ms_ahead_makes_no_stale_command_look_fresh() {
    offset_run("ahead50", 50);
}

#[test]
fn a_far_clock_50_ms_behind_makes_no_fresh_command_look_stale() {
    offset_run("behind50", -50);
}

#[test]
fn a_5_ms_delay_with_2_ms_jitter_and_1_percent_loss_still_draws() {
    let _one = support::exclusive();
    support::until_judged(
        "a_5_ms_delay_with_2_ms_jitter_and_1_percent_loss_still_draws",
        |_| {
            let mut r = Remote::start(
                "delayed",
                RemoteLink::Namespaces {
                    wire: Some(WireSpec {
                        delay: Duration::from_millis(5),
                        jitter: Duration::from_millis(2),
                        loss: 0.01,
                        seed: 7,
                    }),
                    clock_offset_ns: 0,
                },
                8000,
            );
            // What the wire carried over the whole run, read before the rig stops.
            assert!(
                wait_for_file(&r.episode_path(), Duration::from_secs(60)),
                "no episode\n{}",
                r.log_text()
            );
            let counts = r.rig().netlab.as_ref().unwrap().wire_counts();
            let (e, judged) = r.finish();
            eprintln!("wire: {counts:?}");
            assert!(counts.delivered > 1000, "{counts:?}");
            if !judged {
                return None;
            }
            let a = ages(&e, "delayed");
            // Both legs' 5 ms: no command is used before it could have crossed them.
            let fastest = a.first_use.iter().min().copied().unwrap_or(0);
            assert!(
                fastest >= 6 * MS,
                "a command was used {fastest} ns after its state"
            );
            assert_draws(&e, "delayed");
            Some(())
        },
    );
}

#[test]
fn the_link_down_for_2_s_holds_within_the_expiry_and_resumes() {
    let _one = support::exclusive();
    support::until_judged(
        "the_link_down_for_2_s_holds_within_the_expiry_and_resumes",
        |_| {
            let mut r = Remote::start(
                "partition",
                RemoteLink::Namespaces {
                    wire: None,
                    clock_offset_ns: 0,
                },
                14000,
            );
            let prefix = r.rig().lab_prefix.clone();
            assert!(
                wait_for_policy(&prefix, Duration::from_secs(10)),
                "{}",
                r.log_text()
            );
            // Cut the link while the policy is drawing (model 2 reaches the envelope's side bound
            // after about 5 s of drawing, and the envelope's hold does not end by itself).
            std::thread::sleep(Duration::from_secs(1));
            let clock = MonotonicClock::new();
            let netlab = r.rig().netlab.as_ref().unwrap();
            // The link is surely down once `ip` has returned, and surely still down until it is
            // called again: the window between is the cut (a loaded host can take a second to run
            // `ip`; one run of 20 Dec measured its return 3.3 s after the cut, with the link already
            // carrying policy commands 0.2 s before that).
            netlab.set_link(false).unwrap();
            let down = clock.now();
            std::thread::sleep(Duration::from_secs(2));
            let up = clock.now();
            netlab.set_link(true).unwrap();
            let (e, judged) = r.finish();
            if !judged {
                return None;
            }
            ages(&e, "partition");
            // After the last command that crossed before the cut expired, control holds.
            let cut = between(&e, down + MAX_AGE_NS + MS, up);
            assert_ran_through(&cut, up - down - MAX_AGE_NS - MS, "the partition");
            // No policy command used, and control holding (for want of a fresh command, or because
            // the safety envelope stopped the slave).
            let holding = control_flags::POLICY_STALE | control_flags::ENVELOPE_STOP;
            if let Some(s) = cut
                .iter()
                .find(|s| s.policy_seq != u64::MAX || s.flags & holding == 0)
            {
                panic!(
                "a state {:.1} ms after the cut (the link restored from {:.1} ms on) used policy command {} with flags {:#x}",
                (s.header.stamp_ns - down) as f64 / 1e6,
                (up - down) as f64 / 1e6,
                s.policy_seq as i64,
                s.flags
            );
            }
            // And takes the policy again once the link is back (TCP retransmits within seconds).
            let resumed = e
                .control_states
                .iter()
                .find(|s| s.header.stamp_ns > up && s.policy_seq != u64::MAX)
                .map(|s| s.header.stamp_ns - up);
            let resumed = resumed.unwrap_or_else(|| panic!("the policy never resumed"));
            eprintln!(
                "partition: policy resumed {:.0} ms after the link was restored",
                resumed as f64 / 1e6
            );
            Some(())
        },
    );
}

fn bridge_kill(name: &'static str, victim: Role) {
    let _one = support::exclusive();
    support::until_judged(name, |_| {
        let mut r = Remote::start(
            name,
            RemoteLink::Namespaces {
                wire: None,
                clock_offset_ns: 0,
            },
            12000,
        );
        let prefix = r.rig().lab_prefix.clone();
        assert!(
            wait_for_policy(&prefix, Duration::from_secs(10)),
            "{}",
            r.log_text()
        );
        std::thread::sleep(Duration::from_secs(2));
        let clock = MonotonicClock::new();
        r.rig().kill(victim).unwrap();
        let killed = clock.now();
        std::thread::sleep(Duration::from_secs(1));
        r.rig().restart(victim).unwrap();
        let restarted = clock.now();
        let (e, judged) = r.finish();
        if !judged {
            return None;
        }
        ages(&e, name);
        let dead = between(&e, killed + MAX_AGE_NS + MS, restarted);
        assert_ran_through(
            &dead,
            restarted - killed - MAX_AGE_NS - MS,
            "the bridge's death",
        );
        assert!(
            dead.iter().all(|s| s.policy_seq == u64::MAX),
            "a policy command was used while the {victim:?} was dead"
        );
        let resumed = e
            .control_states
            .iter()
            .find(|s| s.header.stamp_ns > restarted && s.policy_seq != u64::MAX)
            .map(|s| s.header.stamp_ns - restarted)
            .unwrap_or_else(|| panic!("the policy never resumed after the {victim:?} restarted"));
        eprintln!(
            "{name}: policy resumed {:.0} ms after the restart",
            resumed as f64 / 1e6
        );
        Some(())
    });
}

#[test]
fn the_lab_bridge_sigkilled_holds_within_the_expiry_and_resumes_after_restart() {
    bridge_kill("labkill", Role::LabBridge);
}

#[test]
fn the_far_bridge_sigkilled_holds_within_the_expiry_and_resumes_after_restart() {
    bridge_kill("farkill", Role::FarBridge);
}

#[test]
fn model_show_and_load_work_from_either_side_of_the_bridges() {
    let _one = support::exclusive();
    support::until_judged(
        "model_show_and_load_work_from_either_side_of_the_bridges",
        |_| {
            let mut r = Remote::start(
                "models",
                RemoteLink::Namespaces {
                    wire: None,
                    clock_offset_ns: 0,
                },
                6000,
            );
            let model = model2();
            let sides = [
                ("lab", r.rig().lab_prefix.clone()),
                ("far", r.rig().far_prefix.clone()),
            ];
            for (side, prefix) in sides {
                let ipc = Ipc::open(&prefix, "model-client").unwrap();
                let client = ModelClient::open(&ipc).unwrap();
                // `model show`: the running model, from a client that started after it was loaded.
                let shown = client
                    .status(Duration::from_secs(5))
                    .unwrap_or_else(|| panic!("{side}: no model status\n{}", r.log_text()));
                assert!(
                    shown.path().ends_with("model2.onnx"),
                    "{side}: shows {:?}",
                    shown.path()
                );
                assert_ne!(shown.model_hash, 0, "{side}: no model identity");
                // `model load`: the request crosses to the far side (or stays there) and is answered.
                let loaded = client
                    .load(&model, Duration::from_secs(20))
                    .unwrap()
                    .unwrap_or_else(|| panic!("{side}: no answer to the load\n{}", r.log_text()));
                assert_eq!(
                    loaded.result,
                    model_result::LOADED,
                    "{side}: {}",
                    loaded.reason()
                );
                assert_eq!(loaded.model_hash, shown.model_hash, "{side}: another model");
            }
            let (e, judged) = r.finish();
            if !judged {
                return None;
            }
            ages(&e, "models");
            Some(())
        },
    );
}
