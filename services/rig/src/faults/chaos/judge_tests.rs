//! The chaos verdict on synthetic runs, so that its passes mean something: a good run of three
//! faults (control killed, the device stopped for 1 s, inference terminated) passes, and runs
//! broken in one way each (a NaN torque, a device holding control's stale command too long or
//! for ever, control skipping a sample while it is not a victim, a service exiting with no
//! fault, a victim that never comes back, a stop that did nothing, a supervisor that gave up,
//! a hole in control's answers just before its fault) fail with that reason; samples a fault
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
    /// Control's witness wakes 2 ms late 5 ms after the sample control skips.
    host_late_at_skip: bool,
    logger_exits_on_its_own: bool,
    inference_never_back: bool,
    device_reports_while_stopped: bool,
    gave_up: bool,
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
    }
}

/// When each service is down (absolute ns, from its signal to it being up again).
fn down(service: Service, at: u64, broken: &Broken) -> bool {
    let s = |secs: f64| ORIGIN + (secs * 1e3) as u64 * MS;
    match service {
        Service::Control => at >= s(3.0) && at < s(3.6),
        Service::Device => at >= s(6.0) && at < s(7.0),
        Service::Inference => at >= s(8.0) && (broken.inference_never_back || at < s(8.65)),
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
            ..DeviceSample::default()
        };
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
    for service in VICTIMS {
        let mut at = STARTED + 200 * MS;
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
                let late = broken.host_late_at_skip && k * MS == ORIGIN + 5_005 * MS;
                shared::witness::Tick {
                    deadline_ns: k * MS,
                    wake_ns: k * MS + if late { 2 * MS } else { 10_000 },
                }
            })
            .collect(),
        granted: "synthetic".into(),
    };
    let s = |secs: f64| ORIGIN + (secs * 1e3) as u64 * MS;
    let exited = |service, secs, code, signal| Event {
        at_ns: s(secs),
        service,
        kind: EventKind::Exited { code, signal },
    };
    let restarted = |service, secs| Event {
        at_ns: s(secs),
        service,
        kind: EventKind::Restarted { pid: 1 },
    };
    let mut events = vec![
        exited(Service::Control, 3.002, None, Some(9)),
        restarted(Service::Control, 3.502),
        exited(Service::Inference, 8.005, Some(0), None),
        restarted(Service::Inference, 8.505),
    ];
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
        Done {
            sent_ns: Some(s(8.0)),
            ..Done::default()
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
    write_named_episode(dir.path(), EPISODE, &seen.samples, &facts, false);
    let run = Run {
        schedule: &schedule,
        done: &done,
        events: &events,
        started_ns: STARTED,
        gave_up: broken
            .gave_up
            .then(|| "bilateral-control failed 6 times".into()),
        down_at_end: if broken.inference_never_back {
            vec![Service::Inference]
        } else {
            vec![]
        },
        dead_nodes: 0,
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
    let o = run(Broken {
        control_skips_a_sample: true,
        host_late_at_skip: true,
        ..Broken::default()
    })
    .outcome;
    assert!(o.passed(), "{:?}", o.all_failures());
    assert_eq!((o.unanswered, o.unanswered_host), (0, 1));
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
            "control left 1 device samples unanswered while it was not a victim and the host \
             on time (the first -50.0 ms from fault #1; 0 more while a witness was late)",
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
