//! The chaos verdict on synthetic runs, so that its passes mean something: a good run of three
//! faults (control killed, the device stopped for 1 s, inference terminated) passes, and runs
//! broken in one way each (a NaN torque, a device holding control's stale command too long or
//! for ever, control skipping a sample while it is not a victim, a service exiting with no
//! fault, a victim that never comes back, a stop that did nothing, a supervisor that gave up,
//! a hole in control's answers just before its fault, a victim back later than its bound, which
//! is twice its first start for a killed or terminated one, fewer than 1000 device samples)
//! fail with that reason; samples a fault
//! cut off (the tail a dying control had not reached, a stopped device's last sample) do not.
//! Built tick by tick in virtual time as the matrix's verdict tests are (1 kHz device, control
//! answering 0.2 ms after each sample, health every 100 ms); the episode is a real MCAP file.

use super::*;
use crate::faults::verdict::tests::write_named_episode;
use logger::episode::SummaryFacts;
use shared::frames::device_status;
use shared::frames::{ControlState, DeviceSample, FrameHeader, Health, TorqueCommand, NO_COMMAND};
use shared::Config;

const MS: u64 = 1_000_000;
const STARTED: u64 = 1_500 * MS;
/// The schedule's clock starts here.
const ORIGIN: u64 = 2_000 * MS;
const SECONDS: f64 = 12.0;
const TORQUE: [f64; 3] = [0.01, -0.02, 0.03];

/// How a run is broken; the default is a good run.
#[derive(Debug, Clone, Copy, Default)]
struct Broken {
    nan_torque: bool,
    device_holds_stale_for: Option<u64>,
    control_skips_a_sample: bool,
    /// Control this many ms behind when it is killed: the samples it had not reached yet.
    control_behind_at_kill: Option<u64>,
    /// Control skips the sample 50 ms before it is killed, answering those after it.
    control_skips_before_kill: bool,
    /// The device's last sample before its stop reaches the recorder but not control.
    device_last_sample_unanswered: bool,
    /// Control's witness wakes this many ms late 5 ms after the sample control skips.
    host_late_at_skip: Option<u64>,
    logger_exits_on_its_own: bool,
    inference_never_back: bool,
    device_reports_while_stopped: bool,
    gave_up: bool,
    /// Dead iceoryx2 nodes left at the end.
    dead_nodes: usize,
    /// The SIGTERM for inference could not be sent (so inference never left).
    term_not_sent: bool,
    /// Inference's exit after its SIGTERM: (code, signal), instead of code 0.
    term_exit: Option<(Option<i32>, Option<i32>)>,
    /// Inference ignores its SIGTERM: no exit, it goes on running.
    term_ignored: bool,
    /// The supervisor does not start inference again after its SIGTERM.
    not_restarted: bool,
    /// Inference is up again only at this time after the origin (s), instead of 8.65 s.
    inference_back_at: Option<f64>,
    /// The device is up again after its stop only at this time (s), instead of 7.0 s.
    device_back_at: Option<f64>,
    /// Inference's first health after the run started, in ms, instead of 200 ms: the first
    /// start that sizes its restart's bound.
    inference_first_start_ms: Option<u64>,
    /// The recorder saw only this many device samples.
    samples_kept: Option<usize>,
    /// How the episode was left.
    episode: EpisodeLeft,
}

/// How the run left its episode.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
enum EpisodeLeft {
    /// Closed, with its summary (`chaos.mcap`).
    #[default]
    Complete,
    /// Cut short by a killed logger and readable (`chaos.mcap.part`).
    CutShort,
    /// A part file that is not cut short.
    PartNotTruncated,
    /// Cut short under the finished file's name.
    FinishedButCut,
    /// No file at all.
    Missing,
    /// Closed, but with no device sample in it.
    Empty,
}

fn schedule() -> Schedule {
    let at = |s: f64| Duration::from_secs_f64(s);
    Schedule {
        seed: 0,
        seconds: SECONDS,
        faults: vec![
            Planned {
                at: at(3.0),
                victim: Service::Control,
                fault: ChaosFault::Kill,
            },
            Planned {
                at: at(6.0),
                victim: Service::Device,
                fault: ChaosFault::Stop(at(1.0)),
            },
            Planned {
                at: at(8.0),
                victim: Service::Inference,
                fault: ChaosFault::Term,
            },
        ],
        hidden: None,
    }
}

/// When each service is down (absolute ns, from its signal to it being up again).
fn down(service: Service, at: u64, broken: &Broken) -> bool {
    let s = |secs: f64| ORIGIN + (secs * 1e3) as u64 * MS;
    match service {
        Service::Control => at >= s(3.0) && at < s(3.6),
        Service::Device => at >= s(6.0) && at < s(broken.device_back_at.unwrap_or(7.0)),
        Service::Inference => {
            !broken.term_not_sent
                && !broken.term_ignored
                && at >= s(8.0)
                && (broken.inference_never_back
                    || broken.not_restarted
                    || at < s(broken.inference_back_at.unwrap_or(8.65)))
        }
        _ => false,
    }
}

struct Judged {
    outcome: ChaosOutcome,
    _dir: tempfile::TempDir,
}

fn run(broken: Broken) -> Judged {
    let config = Config::default();
    let schedule = schedule();
    let end = ORIGIN + (SECONDS * 1e3) as u64 * MS;
    let hold = broken
        .device_holds_stale_for
        .unwrap_or(u64::from(config.device.command_timeout_ticks));
    let mut seen = Seen::default();
    let (mut seq, mut control_seq) = (0u64, 0u64);
    let mut newest: Option<TorqueCommand> = None;
    let (mut applied, mut status, mut age) = ([0.0; 3], 0u32, NO_COMMAND);
    // Sample k+1 says how long the answer to sample k took (0: none came in the device's wait).
    let mut round_trip = 0u64;
    let mut at = STARTED + 300 * MS;
    while at < end {
        if down(Service::Device, at, &broken) {
            at += MS;
            continue;
        }
        let mut sample = DeviceSample {
            header: FrameHeader::new(seq, at),
            applied_master_torque: applied,
            applied_slave_torque: applied,
            status,
            command_age_ticks: age,
            round_trip_ns: round_trip,
            ..DeviceSample::default()
        };
        round_trip = 0;
        if broken.nan_torque && seq == 2_000 {
            sample.applied_slave_torque[1] = f64::NAN;
        }
        seen.samples.push(sample);
        let answer = at + 200_000;
        let kill = ORIGIN + 3_000 * MS;
        let skipped = (broken.control_skips_a_sample && at == ORIGIN + 5_000 * MS)
            || broken
                .control_behind_at_kill
                .is_some_and(|ms| at < kill && at + ms * MS >= kill)
            || (broken.control_skips_before_kill && at == kill - 50 * MS)
            || (broken.device_last_sample_unanswered && at == ORIGIN + 6_000 * MS - MS);
        if !down(Service::Control, answer, &broken) && !skipped {
            let c = TorqueCommand {
                header: FrameHeader::new(control_seq, answer),
                sample_seq: seq,
                master_torque: TORQUE,
                slave_torque: TORQUE,
            };
            seen.commands.push(c);
            seen.states.push(ControlState {
                header: FrameHeader::new(control_seq, at),
                sample_seq: seq,
                ..ControlState::default()
            });
            control_seq += 1;
            newest = Some(c);
            round_trip = 200_000;
        }
        (applied, status, age) = match newest.filter(|c| seq - c.sample_seq < hold) {
            Some(c) => (
                TORQUE,
                device_status::TORQUE_APPLIED,
                (seq - c.sample_seq) as u32,
            ),
            None => ([0.0; 3], device_status::COMMAND_STALE, NO_COMMAND),
        };
        seq += 1;
        at += MS;
    }
    if let Some(n) = broken.samples_kept {
        seen.samples.truncate(n);
    }
    for service in VICTIMS {
        let first = match service {
            Service::Inference => broken.inference_first_start_ms.unwrap_or(200),
            _ => 200,
        };
        let mut at = STARTED + first * MS;
        let mut n = 0;
        while at < end {
            let stopped_device = service == Service::Device && down(service, at, &broken);
            if !down(service, at, &broken)
                || (stopped_device && broken.device_reports_while_stopped)
            {
                seen.health.push(Health {
                    header: FrameHeader::new(n, at),
                    service: service.health_id(),
                    ..Health::default()
                });
                n += 1;
            }
            at += 100 * MS;
        }
    }
    // Control's witness: on time, but for one wake-up if the host stalls at the skip.
    seen.control_witness = shared::witness::Record {
        period_ns: MS,
        ticks: (STARTED / MS..end / MS)
            .map(|k| {
                let late = broken
                    .host_late_at_skip
                    .filter(|_| k * MS == ORIGIN + 5_005 * MS);
                shared::witness::Tick {
                    deadline_ns: k * MS,
                    wake_ns: k * MS + late.map_or(10_000, |ms| ms * MS),
                }
            })
            .collect(),
        granted: "synthetic".into(),
    };
    let s = |secs: f64| ORIGIN + (secs * 1e3) as u64 * MS;
    let exited = |service, secs, code, signal| Event {
        at_ns: s(secs),
        service,
        node: rig::topology::short_name(service),
        kind: EventKind::Exited { code, signal },
    };
    let restarted = |service, secs| Event {
        at_ns: s(secs),
        service,
        node: rig::topology::short_name(service),
        kind: EventKind::Restarted { pid: 1 },
    };
    let mut events = vec![
        exited(Service::Control, 3.002, None, Some(9)),
        restarted(Service::Control, 3.502),
    ];
    if !broken.term_not_sent && !broken.term_ignored {
        let (code, signal) = broken.term_exit.unwrap_or((Some(0), None));
        events.push(exited(Service::Inference, 8.005, code, signal));
        if !broken.not_restarted {
            events.push(restarted(Service::Inference, 8.505));
        }
    }
    if broken.logger_exits_on_its_own {
        events.push(exited(Service::Logger, 9.0, Some(1), None));
        events.push(restarted(Service::Logger, 9.5));
    }
    let done = vec![
        Done {
            sent_ns: Some(s(3.0)),
            ..Done::default()
        },
        Done {
            sent_ns: Some(s(6.0)),
            continued_ns: Some(s(7.0)),
            ..Done::default()
        },
        if broken.term_not_sent {
            Done {
                error: Some("ESRCH: No such process".into()),
                ..Done::default()
            }
        } else {
            Done {
                sent_ns: Some(s(8.0)),
                ..Done::default()
            }
        },
    ];
    let dir = tempfile::tempdir().unwrap();
    let facts = SummaryFacts {
        name: EPISODE.into(),
        first_device_seq: Some(0),
        started_ns: STARTED,
        stopped_ns: end,
        clock: "real-time",
        ..SummaryFacts::default()
    };
    let samples = match broken.episode {
        EpisodeLeft::Empty => &[][..],
        _ => &seen.samples[..],
    };
    let cut = matches!(
        broken.episode,
        EpisodeLeft::CutShort | EpisodeLeft::FinishedButCut
    );
    if broken.episode != EpisodeLeft::Missing {
        write_named_episode(dir.path(), EPISODE, samples, &facts, cut);
    }
    // The file under the other name: a part file whole, a finished one cut short.
    let (complete, part) = (
        dir.path().join(format!("{EPISODE}.mcap")),
        dir.path().join(format!("{EPISODE}.mcap.part")),
    );
    match broken.episode {
        EpisodeLeft::PartNotTruncated => std::fs::rename(&complete, &part).unwrap(),
        EpisodeLeft::FinishedButCut => std::fs::rename(&part, &complete).unwrap(),
        _ => {}
    }
    let run = Run {
        schedule: &schedule,
        done: &done,
        events: &events,
        started_ns: STARTED,
        gave_up: broken
            .gave_up
            .then(|| "bilateral-control failed 6 times".into()),
        down_at_end: if broken.inference_never_back || broken.not_restarted {
            vec![Service::Inference]
        } else {
            vec![]
        },
        dead_nodes: broken.dead_nodes,
        episodes: dir.path().to_path_buf(),
        restarts: vec![],
    };
    Judged {
        outcome: judge(&run, &seen, &config),
        _dir: dir,
    }
}

/// The run failed, and every failure names one of `reasons`, each of which is among them.
#[track_caller]
fn fails_for(broken: Broken, reasons: &[&str]) {
    let o = run(broken).outcome;
    let all = o.all_failures();
    assert!(!o.passed(), "a broken run passed");
    for r in reasons {
        assert!(
            all.iter().any(|f| f.contains(r)),
            "no failure says `{r}`: {all:?}"
        );
    }
    for f in &all {
        assert!(
            reasons.iter().any(|r| f.contains(r)),
            "an unexpected failure: {f} (of {all:?})"
        );
    }
}

#[test]
fn a_good_run_passes_with_what_each_fault_did() {
    let o = run(Broken::default()).outcome;
    assert!(o.passed(), "{:?}\n{}", o.all_failures(), o.table());
    assert_eq!(o.faults.len(), 3);
    assert_eq!(o.faults[0].effect, "killed by signal 9");
    // Zero torque from the 4th sample after control's last command (3 ticks).
    assert_eq!(o.faults[0].safe_torque_ticks, Some(4));
    assert_eq!(o.faults[1].effect, "quiet while stopped");
    assert_eq!(o.faults[2].effect, "exited with code 0");
    assert!(o.faults.iter().all(|f| f.back_ms.is_some()));
    assert!(o.episode.starts_with("complete"), "{}", o.episode);
    assert!(o.table().contains("every invariant held"));
}

#[test]
fn a_nan_torque_fails() {
    fails_for(
        Broken {
            nan_torque: true,
            ..Broken::default()
        },
        &["torque NaN on joint 2"],
    );
}

#[test]
fn a_device_holding_the_dead_controls_command_fails() {
    fails_for(
        Broken {
            device_holds_stale_for: Some(12),
            ..Broken::default()
        },
        &[
            "#1: zero torque 12 ticks after the last command",
            "the device applied torque against its rule (a command answering one of the last 3 \
             samples) 9 times, the first at tick 3202 from a command 3 samples old",
        ],
    );
}

#[test]
fn a_device_that_never_zeroes_after_control_dies_fails() {
    fails_for(
        Broken {
            device_holds_stale_for: Some(u64::MAX),
            ..Broken::default()
        },
        &[
            "#1: the device never applied zero torque",
            "the device applied torque against its rule",
        ],
    );
}

#[test]
fn control_skipping_a_sample_while_not_a_victim_fails() {
    fails_for(
        Broken {
            control_skips_a_sample: true,
            ..Broken::default()
        },
        &["control left 1 device samples unanswered while it was not a victim"],
    );
}

#[test]
fn a_sample_skipped_while_controls_witness_was_late_is_the_hosts() {
    // A sample is lost when control cannot read for its 17 ms backlog: a witness 10 ms late
    // then (more than half of it) excuses it.
    let o = run(Broken {
        control_skips_a_sample: true,
        host_late_at_skip: Some(10),
        ..Broken::default()
    })
    .outcome;
    assert!(o.passed(), "{:?}", o.all_failures());
    assert_eq!((o.unanswered, o.unanswered_host), (0, 1));
    // A 2 ms hiccup of the witness does not excuse a loss that needed a 17 ms stall.
    let o = run(Broken {
        control_skips_a_sample: true,
        host_late_at_skip: Some(2),
        ..Broken::default()
    })
    .outcome;
    assert_eq!((o.unanswered, o.unanswered_host), (1, 0));
    assert!(
        o.failures
            .iter()
            .any(|f| f.starts_with("control left 1 device samples unanswered")),
        "{:?}",
        o.failures
    );
}

#[test]
fn the_samples_a_dying_control_had_not_reached_and_a_stopped_devices_last_one_pass() {
    // Control 2 ms behind its samples when killed (a slow host; more than the device's 3-tick
    // hold would have zeroed the torque before the kill), and the device's last sample before
    // its stop handed to the recorder but not to control: cut off by the faults.
    let o = run(Broken {
        control_behind_at_kill: Some(2),
        device_last_sample_unanswered: true,
        ..Broken::default()
    })
    .outcome;
    assert!(o.passed(), "{:?}", o.all_failures());
}

#[test]
fn a_hole_before_a_control_fault_with_answers_after_it_fails() {
    fails_for(
        Broken {
            control_skips_before_kill: true,
            ..Broken::default()
        },
        &[
            "control left 1 device samples unanswered while it was not a victim, not excused by \
             the witnesses (the first -50.0 ms from fault #1; 0 more excused by a witness late \
             by half as long)",
        ],
    );
}

#[test]
fn a_service_exiting_with_no_fault_of_its_own_fails() {
    fails_for(
        Broken {
            logger_exits_on_its_own: true,
            ..Broken::default()
        },
        &["bilateral-logger exited with no fault of its own"],
    );
}

#[test]
fn a_victim_that_never_comes_back_fails() {
    fails_for(
        Broken {
            inference_never_back: true,
            ..Broken::default()
        },
        &[
            "#3: never reported health again",
            "bilateral-inference was not running at the end",
        ],
    );
}

#[test]
fn a_stop_that_did_nothing_fails() {
    fails_for(
        Broken {
            device_reports_while_stopped: true,
            ..Broken::default()
        },
        &["#2: it published health while stopped"],
    );
}

#[test]
fn a_supervisor_that_gave_up_fails() {
    fails_for(
        Broken {
            gave_up: true,
            ..Broken::default()
        },
        &["the supervisor gave up: bilateral-control failed 6 times"],
    );
}

// The rest of the chaos verdict's invariants, each broken on its own.

#[test]
fn dead_iceoryx2_nodes_left_fail() {
    fails_for(
        Broken {
            dead_nodes: 3,
            ..Broken::default()
        },
        &["3 dead iceoryx2 nodes left"],
    );
}

#[test]
fn a_signal_that_could_not_be_sent_fails() {
    let broken = Broken {
        term_not_sent: true,
        ..Broken::default()
    };
    fails_for(
        broken,
        &["#3: the signal could not be sent: ESRCH: No such process"],
    );
    assert_eq!(run(broken).outcome.faults[2].effect, "not sent");
}

#[test]
fn a_non_zero_exit_after_sigterm_fails() {
    for (exit, reason, effect) in [
        (
            (Some(1), None),
            "#3: exit code Some(1) after SIGTERM, not 0",
            "exited with code 1",
        ),
        (
            (None, Some(9)),
            "#3: exit code None after SIGTERM, not 0",
            "killed by signal 9",
        ),
    ] {
        let broken = Broken {
            term_exit: Some(exit),
            ..Broken::default()
        };
        fails_for(broken, &[reason]);
        assert_eq!(run(broken).outcome.faults[2].effect, effect);
    }
}

#[test]
fn a_victim_that_did_not_exit_fails() {
    // Inference ignored its SIGTERM and went on running: no exit, so no restart either.
    let broken = Broken {
        term_ignored: true,
        ..Broken::default()
    };
    fails_for(broken, &["#3: it did not exit"]);
    assert_eq!(run(broken).outcome.faults[2].effect, "did not exit");
}

#[test]
fn a_victim_not_restarted_fails() {
    fails_for(
        Broken {
            not_restarted: true,
            ..Broken::default()
        },
        &[
            "#3: the supervisor did not start it again",
            "bilateral-inference was not running at the end",
        ],
    );
}

#[test]
fn a_victim_back_late_fails() {
    // Restarted 8.505 s, its first health at 9.8 s: beyond 1 s (twice its 200 ms first start
    // is less).
    let late = Broken {
        inference_back_at: Some(9.8),
        ..Broken::default()
    };
    fails_for(late, &["#3: back only after 1295 ms (bound 1000 ms)"]);
    assert_eq!(run(late).outcome.faults[2].back_ms, Some(1295.0));
    // Continued at 7.0 s, the device's first health at 8.3 s.
    fails_for(
        Broken {
            device_back_at: Some(8.3),
            ..Broken::default()
        },
        &["#2: back only after 1300 ms (bound 1000 ms)"],
    );
    // Within the bound, both pass.
    for broken in [
        Broken {
            inference_back_at: Some(9.3),
            ..Broken::default()
        },
        Broken {
            device_back_at: Some(7.9),
            ..Broken::default()
        },
    ] {
        let o = run(broken).outcome;
        assert!(o.passed(), "{:?}", o.all_failures());
    }
}

#[test]
fn a_restart_may_take_twice_the_first_start_and_no_longer() {
    // Inference first came up 700 ms after the start, so its restart is bounded at 1400 ms,
    // not 1000: back after 1295 ms passes, after 1495 ms fails against the doubled bound.
    let slow_start = |back: f64| Broken {
        inference_first_start_ms: Some(700),
        inference_back_at: Some(back),
        ..Broken::default()
    };
    let o = run(slow_start(9.8)).outcome;
    assert!(o.passed(), "{:?}", o.all_failures());
    fails_for(
        slow_start(10.0),
        &["#3: back only after 1495 ms (bound 1400 ms)"],
    );
    // A stop's bound is not doubled: the device's first start does not size it.
    fails_for(
        Broken {
            inference_first_start_ms: Some(700),
            device_back_at: Some(8.3),
            ..Broken::default()
        },
        &["#2: back only after 1300 ms (bound 1000 ms)"],
    );
}

#[test]
fn a_run_with_too_few_device_samples_fails() {
    let o = run(Broken {
        samples_kept: Some(999),
        ..Broken::default()
    })
    .outcome;
    assert!(!o.passed());
    let all = o.all_failures();
    assert!(
        all.iter().any(|f| f == "only 999 device samples seen"),
        "{all:?}"
    );
    let good = run(Broken::default()).outcome.all_failures();
    assert!(
        !good.iter().any(|f| f.contains("device samples seen")),
        "{good:?}"
    );
}

#[test]
fn a_cut_short_episode_passes_if_readable_and_marked_so() {
    let o = run(Broken {
        episode: EpisodeLeft::CutShort,
        ..Broken::default()
    })
    .outcome;
    assert!(o.passed(), "{:?}", o.all_failures());
    assert!(
        o.episode.starts_with("cut short and readable"),
        "{}",
        o.episode
    );
}

#[test]
fn an_episode_left_wrong_fails() {
    for (left, reason) in [
        (
            EpisodeLeft::PartNotTruncated,
            "the cut-short episode is not marked truncated",
        ),
        (
            EpisodeLeft::FinishedButCut,
            "the finished episode is not complete",
        ),
        (EpisodeLeft::Missing, "the episode does not read"),
        (EpisodeLeft::Empty, "the episode holds no device sample"),
    ] {
        fails_for(
            Broken {
                episode: left,
                ..Broken::default()
            },
            &[reason],
        );
    }
}
