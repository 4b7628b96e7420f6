//! The verdict on synthetic runs, so that its passes mean something: a simulated good run of
//! every case of the matrix passes, and runs broken in one way each (a device that keeps
//! applying a stale command, control skipping samples, a victim that never comes back, a lost
//! frame in a logger victim's episode, a SIGSTOPped service that never resumes) fail with that
//! reason and no other. The runs are built tick by tick in virtual time (1 kHz device, control
//! answering each sample 0.2 ms after it, health every 100 ms per service, the witnesses on
//! time) with the timeline `run_case` follows; the logger's episode is a real MCAP file.

use super::{judge, Outcome};
use crate::faults::observe::Seen;
use crate::faults::{matrix, Case, Fault, Timeline};
use logger::episode::{summary_metadata, Channel, Encoding, EpisodeWriter, SummaryFacts};
use rig::process::Service;
use shared::frames::{
    device_status, ControlState, DeviceSample, FrameHeader, Health, TimingStats, TorqueCommand,
    NO_COMMAND,
};
use shared::witness::{Record, Tick};
use shared::Config;
use std::path::Path;

const MS: u64 = 1_000_000;
/// The device's period (the default config's).
const PERIOD: u64 = MS;
/// When the services are started.
const STARTED: u64 = 1_000 * MS;
/// The device's first tick.
const DEVICE_FROM: u64 = STARTED + 300 * MS;
/// The fault, 1.5 s after the start as in `run_case`.
const FAULT: u64 = STARTED + 1_500 * MS;
/// How late the device wakes, and how long control takes to answer.
const WAKE_LATE: u64 = 20_000;
const ANSWER_AFTER: u64 = 200_000;
/// The torque control commands (within the default limits).
const TORQUE: [f64; 3] = [0.01, -0.02, 0.03];

/// How a run is broken; the default is a good run.
#[derive(Debug, Clone, Copy, Default)]
struct Broken {
    /// The device applies the last command for this many ticks after it (instead of the 3 of
    /// `device.command_timeout_ticks`); `u64::MAX`: for ever.
    device_holds_stale_for: Option<u64>,
    /// The device zeroes the torque in time, then applies the stale command again 5 ticks
    /// later.
    device_reapplies_stale: bool,
    /// Device samples (before the fault) control neither answers nor reports a state for.
    control_skips: u64,
    /// The victim publishes no health after its restart or the SIGCONT (it stays dead or
    /// stopped).
    victim_never_back: bool,
    /// One device sample missing from the logger's episode (and counted lost in its summary
    /// when it has one).
    logger_loses_a_frame: bool,
    /// Control answers this many samples from 0.3 s after the fault after the device's wait
    /// (the next sample says no command came in time).
    control_late_ticks: u64,
    /// During those ticks, this witness (0: the device's, 1: control's) wakes 0.5 ms late.
    host_late: Option<usize>,
    /// The victim publishes its first health this many ms later than usual after its restart
    /// or the SIGCONT.
    victim_back_late_ms: u64,
    /// A SIGSTOPped victim goes on running (and publishing health) as if not stopped.
    victim_never_stops: bool,
    /// The logger's episode ends this many ms before it should (the fault, or the run's end).
    logger_stops_early_ms: u64,
}

/// The first tick [`Broken::control_late_ticks`] makes late.
const LATE_FROM: u64 = FAULT + 300 * MS;

/// The timeline of `case`, as `run_case` lays it out: restarts 0.5 s after each kill, a
/// SIGCONT 2 s after the SIGSTOP, 2 s more after the fault's end.
fn timeline(case: &Case, episodes: &Path) -> Timeline {
    let fault = match case {
        Case::Inject { fault, .. } => Some(*fault),
        Case::SlowInference | Case::Slow { .. } => None,
    };
    let restarted = match fault {
        Some(Fault::Kill | Fault::Term) => Some(FAULT + 500 * MS),
        Some(Fault::CrashLoop) => Some(FAULT + 4 * 500 * MS),
        Some(Fault::Stop) | None => None,
    };
    Timeline {
        started_ns: STARTED,
        fault_ns: FAULT,
        restarted_ns: restarted,
        fault_end_ns: match fault {
            Some(Fault::Stop) => FAULT + 2_000 * MS,
            _ => restarted.unwrap_or(FAULT),
        },
        term_exit: (fault == Some(Fault::Term)).then_some(0),
        dead_nodes: 0,
        episodes: episodes.to_path_buf(),
        unexpected_exits: Vec::new(),
        stops: Vec::new(),
    }
}

/// A simulated run of one case.
struct Run {
    case: Case,
    seen: Seen,
    timeline: Timeline,
    _dir: tempfile::TempDir,
}

impl Run {
    fn judge(&self) -> Outcome {
        let config = Config::default();
        assert_eq!(
            shared::units::nanos_from_seconds(config.control.period_s),
            PERIOD
        );
        judge(&self.case, &self.seen, &self.timeline, &config)
    }
}

/// Builds `case`'s run, broken as `broken` says.
fn run(case: Case, broken: Broken) -> Run {
    let dir = tempfile::tempdir().unwrap();
    let t = timeline(&case, dir.path());
    let end = t.fault_end_ns + 2_000 * MS;
    let victim = match case {
        Case::Inject { victim, .. } => Some(victim),
        Case::SlowInference | Case::Slow { .. } => None,
    };
    // The victim is gone from the fault until it is started again (or continued); a restarted
    // service takes `startup` to be up.
    let back = t.restarted_ns.unwrap_or(t.fault_end_ns);
    let up = |service: Service, at: u64, startup: u64| {
        victim != Some(service)
            || at < t.fault_ns
            || broken.victim_never_stops
            || (!broken.victim_never_back && at >= back + startup + broken.victim_back_late_ms * MS)
    };
    let config = Config::default();
    let timeout = u64::from(config.device.command_timeout_ticks);
    let hold = broken.device_holds_stale_for.unwrap_or(timeout);

    let mut seen = Seen::default();
    // The device and control, tick by tick.
    let (mut seq, mut control_seq) = (0u64, 0u64);
    let mut newest: Option<TorqueCommand> = None;
    let mut applied = [0.0; 3];
    let mut status = 0u32;
    // What the device applied, as its own record says: the age of the command (samples).
    let mut age = NO_COMMAND;
    let mut round_trip = 0u64;
    let mut stale_ticks = 0u64;
    let mut device_was_up = true;
    let mut skipped = 0u64;
    let mut deadline = DEVICE_FROM;
    while deadline < end {
        let device_up = up(Service::Device, deadline, 100 * MS);
        if !device_up {
            device_was_up = false;
            deadline += PERIOD;
            continue;
        }
        if !device_was_up && t.restarted_ns.is_some() {
            // A new device process: its own numbering, no command yet.
            (seq, newest, applied, status, round_trip) = (0, None, [0.0; 3], 0, 0);
            age = NO_COMMAND;
        }
        device_was_up = true;
        let wake = deadline + WAKE_LATE;
        let sample = DeviceSample {
            header: FrameHeader::new(seq, wake),
            applied_master_torque: applied,
            applied_slave_torque: applied,
            wake_lateness_ns: WAKE_LATE,
            round_trip_ns: round_trip,
            status,
            command_age_ticks: age,
            ..DeviceSample::default()
        };
        seen.samples.push(sample);
        let answered_at = wake + ANSWER_AFTER;
        let skip = broken.control_skips > skipped && wake > FAULT - 500 * MS;
        if skip {
            skipped += 1;
        }
        round_trip = 0;
        if up(Service::Control, answered_at, 100 * MS) && !skip {
            let command = TorqueCommand {
                header: FrameHeader::new(control_seq, answered_at),
                sample_seq: seq,
                master_torque: TORQUE,
                slave_torque: TORQUE,
            };
            seen.commands.push(command);
            seen.states.push(ControlState {
                header: FrameHeader::new(control_seq, wake),
                sample_seq: seq,
                ..ControlState::default()
            });
            control_seq += 1;
            newest = Some(command);
            let late = wake >= LATE_FROM && wake < LATE_FROM + broken.control_late_ticks * PERIOD;
            round_trip = if late { 0 } else { ANSWER_AFTER };
        }
        // What the device applies this tick (reported in the next sample).
        let fresh = newest.filter(|c| {
            c.sample_seq <= seq
                && seq - c.sample_seq < hold
                && c.header
                    .stamp_ns
                    .saturating_add(hold.saturating_mul(PERIOD))
                    > wake
        });
        if fresh.is_some() {
            stale_ticks = 0;
        } else {
            stale_ticks += 1;
        }
        let reapply = broken.device_reapplies_stale && newest.is_some() && stale_ticks > 5;
        (applied, status, age) = match fresh.or(newest.filter(|_| reapply)) {
            Some(c) => (
                TORQUE,
                device_status::TORQUE_APPLIED,
                (seq - c.sample_seq) as u32,
            ),
            None => ([0.0; 3], device_status::COMMAND_STALE, NO_COMMAND),
        };
        seq += 1;
        deadline += PERIOD;
    }

    // Health: every service every 100 ms while it runs (the viewer only in its own cases).
    let mut services = vec![
        Service::Device,
        Service::Control,
        Service::Inference,
        Service::Logger,
    ];
    if victim == Some(Service::View) {
        services.push(Service::View);
    }
    for service in services {
        let mut n = 0;
        let mut was_up = true;
        let mut at = STARTED + 200 * MS;
        while at < end {
            let is_up = up(service, at, 150 * MS);
            if is_up && !was_up && t.restarted_ns.is_some() {
                n = 0;
            }
            was_up = is_up;
            if is_up {
                let stats = |max_ns| TimingStats {
                    max_ns,
                    ..TimingStats::default()
                };
                seen.health.push(Health {
                    header: FrameHeader::new(n, at),
                    service: service.health_id(),
                    missed_ticks: u64::from(
                        matches!(case, Case::SlowInference) && service == Service::Inference,
                    ) * 40,
                    lateness: stats(200_000),
                    compute: stats(100_000),
                    ..Health::default()
                });
                n += 1;
            }
            at += 100 * MS;
        }
    }

    // The witnesses: on time throughout.
    let witness = Record {
        period_ns: PERIOD,
        ticks: (STARTED / PERIOD..end / PERIOD)
            .map(|k| Tick {
                deadline_ns: k * PERIOD,
                wake_ns: k * PERIOD + 10_000,
            })
            .collect(),
        granted: "synthetic".into(),
    };
    let mut late_witness = witness.clone();
    for t in &mut late_witness.ticks {
        if t.deadline_ns >= LATE_FROM - PERIOD
            && t.deadline_ns < LATE_FROM + broken.control_late_ticks * PERIOD
        {
            t.wake_ns = t.deadline_ns + 500_000;
        }
    }
    let pick = |which| {
        if broken.host_late == Some(which) {
            late_witness.clone()
        } else {
            witness.clone()
        }
    };
    seen.witness = pick(0);
    seen.control_witness = pick(1);

    // The logger's episode: what it recorded until it was stopped by the fault (a SIGTERM
    // closes it, a SIGKILL cuts it short) or the end of the run.
    let fault = match case {
        Case::Inject { fault, .. } => Some(fault),
        Case::SlowInference | Case::Slow { .. } => None,
    };
    let logger_victim = victim == Some(Service::Logger);
    let killed = logger_victim && matches!(fault, Some(Fault::Kill | Fault::CrashLoop));
    let until = if logger_victim && fault != Some(Fault::Stop) {
        FAULT
    } else {
        end
    } - broken.logger_stops_early_ms * MS;
    let mut recorded: Vec<DeviceSample> = seen
        .samples
        .iter()
        .filter(|s| s.header.stamp_ns < until)
        .copied()
        .collect();
    let mut facts = SummaryFacts {
        name: "case".into(),
        first_device_seq: recorded.first().map(|s| s.header.seq),
        started_ns: STARTED,
        stopped_ns: until,
        clock: "real-time",
        ..SummaryFacts::default()
    };
    if broken.logger_loses_a_frame {
        recorded.remove(100);
        facts.lost[Channel::DeviceSample as usize] = 1;
    }
    write_episode(dir.path(), &recorded, &facts, killed);
    Run {
        case,
        seen,
        timeline: t,
        _dir: dir,
    }
}

/// Writes `samples` as `dir/case.mcap`, or, when `cut`, as the part file of a logger killed
/// while writing it: the same bytes cut short in the middle of a chunk.
fn write_episode(dir: &Path, samples: &[DeviceSample], facts: &SummaryFacts, cut: bool) {
    write_named_episode(dir, "case", samples, facts, cut);
}

/// [`write_episode`] as `dir/NAME.mcap` (or its part file).
pub(crate) fn write_named_episode(
    dir: &Path,
    name: &str,
    samples: &[DeviceSample],
    facts: &SummaryFacts,
    cut: bool,
) {
    let settings = logger::episode::WriterSettings {
        chunk_size_bytes: 4096,
        zstd_level: 1,
        encoding: Encoding::Protobuf,
    };
    let mut w = EpisodeWriter::new(std::io::Cursor::new(Vec::new()), settings, name).unwrap();
    for s in samples {
        w.write(s, s.header.stamp_ns).unwrap();
    }
    let count = w.count(Channel::DeviceSample);
    let summary = summary_metadata(
        facts,
        |c| {
            if c == Channel::DeviceSample {
                count
            } else {
                0
            }
        },
    );
    let bytes = w.finish(summary).unwrap().into_inner();
    if cut {
        std::fs::write(
            dir.join(format!("{name}.mcap.part")),
            &bytes[..bytes.len() * 4 / 5 + 7],
        )
        .unwrap();
    } else {
        std::fs::write(dir.join(format!("{name}.mcap")), bytes).unwrap();
    }
}

fn inject(victim: Service, fault: Fault) -> Case {
    Case::Inject { victim, fault }
}

/// The outcome failed once for each of `reasons`, each failure saying one of them.
#[track_caller]
fn fails_for_each(outcome: &Outcome, reasons: &[&str]) {
    assert_eq!(
        outcome.failures.len(),
        reasons.len(),
        "{}: expected failures saying {reasons:?}, got {:?}",
        outcome.case,
        outcome.failures
    );
    for r in reasons {
        assert_eq!(
            outcome.failures.iter().filter(|f| f.contains(r)).count(),
            1,
            "{}: not one failure says `{r}`: {:?}",
            outcome.case,
            outcome.failures
        );
    }
}

/// The device's own rule, breached.
const DEVICE_RULE: &str = "the device applied torque against its rule";

/// `outcome` failed once, for a reason containing every one of `words`.
#[track_caller]
fn fails_only_for(outcome: &Outcome, words: &[&str]) {
    assert_eq!(
        outcome.failures.len(),
        1,
        "{}: expected one failure saying {words:?}, got {:?}",
        outcome.case,
        outcome.failures
    );
    let reason = &outcome.failures[0];
    for w in words {
        assert!(
            reason.contains(w),
            "{}: the failure does not say `{w}`: {reason}",
            outcome.case
        );
    }
}

#[test]
fn a_good_run_of_every_case_passes() {
    let cases = matrix();
    assert_eq!(cases.len(), 19);
    for case in cases {
        let o = run(case, Broken::default()).judge();
        assert!(o.passed(), "{}: {:?}", o.case, o.failures);
        assert!(o.max_torque_fraction > 0.0, "{}: no torque applied", o.case);
        if let Case::Inject {
            victim: Service::Control,
            ..
        } = case
        {
            // Zero torque from the 4th sample after the last command (3 ticks).
            assert_eq!(o.safe_torque.map(|(ticks, _)| ticks), Some(4), "{}", o.case);
        }
        if let Case::Inject {
            victim: Service::Logger,
            fault: Fault::Kill | Fault::CrashLoop,
        } = case
        {
            assert!(o.frames_lost.starts_with("cut short"), "{}", o.frames_lost);
        } else {
            assert_eq!(o.frames_lost, "0", "{}", o.case);
        }
    }
}

#[test]
fn a_device_that_never_stops_applying_the_stale_command_fails() {
    for fault in [Fault::Kill, Fault::Stop] {
        let broken = Broken {
            device_holds_stale_for: Some(u64::MAX),
            ..Broken::default()
        };
        let o = run(inject(Service::Control, fault), broken).judge();
        fails_for_each(&o, &["the device never applied zero torque", DEVICE_RULE]);
    }
}

#[test]
fn a_device_that_applies_the_stale_command_too_long_fails() {
    let broken = Broken {
        device_holds_stale_for: Some(10),
        ..Broken::default()
    };
    let o = run(inject(Service::Control, Fault::Kill), broken).judge();
    fails_for_each(
        &o,
        &["zero torque 10 ticks after the last command", DEVICE_RULE],
    );
    assert_eq!(o.safe_torque.map(|(ticks, _)| ticks), Some(11));
}

#[test]
fn a_device_that_applies_the_stale_command_again_after_zero_fails() {
    for fault in [Fault::Kill, Fault::Stop, Fault::CrashLoop] {
        let broken = Broken {
            device_reapplies_stale: true,
            ..Broken::default()
        };
        let o = run(inject(Service::Control, fault), broken).judge();
        fails_for_each(&o, &["applied a stale command again", DEVICE_RULE]);
        // The first zero was still in time.
        assert_eq!(o.safe_torque.map(|(ticks, _)| ticks), Some(4));
    }
}

#[test]
fn control_skipping_samples_fails() {
    for case in [
        inject(Service::Inference, Fault::Kill),
        inject(Service::Logger, Fault::Stop),
        Case::SlowInference,
    ] {
        let broken = Broken {
            control_skips: 5,
            ..Broken::default()
        };
        let o = run(case, broken).judge();
        fails_only_for(&o, &["control missed 5 device samples"]);
        assert_eq!(o.control_missed, Some(5));
    }
}

#[test]
fn a_victim_that_never_comes_back_fails() {
    for victim in [
        Service::Device,
        Service::Control,
        Service::Inference,
        Service::View,
    ] {
        for fault in [Fault::Kill, Fault::Term, Fault::CrashLoop] {
            if victim == Service::View && fault != Fault::Kill {
                continue;
            }
            let broken = Broken {
                victim_never_back: true,
                ..Broken::default()
            };
            let o = run(inject(victim, fault), broken).judge();
            let reason = format!("{} did not come back", victim.binary());
            fails_only_for(&o, &[&reason]);
            assert_eq!(o.rejoin_ms, None);
        }
    }
}

#[test]
fn control_late_with_the_host_on_time_fails_and_is_excused_by_either_witness() {
    let case = inject(Service::Inference, Fault::Kill);
    let late = |host_late| Broken {
        control_late_ticks: 20,
        host_late,
        ..Broken::default()
    };
    let o = run(case, late(None)).judge();
    fails_only_for(
        &o,
        &["control answered 20 of", "too late with the host on time"],
    );
    assert_eq!(o.control_late, Some((20, 0)));
    // The host missed more deadlines than control's own late answers in the window, but
    // none at the late ticks themselves: that excuses nothing (before issue 29, control's late
    // answers failed only beyond as many as the witnesses had missed anywhere in the window).
    let mut r = run(case, late(None));
    let n = r.seen.witness.ticks.len();
    r.seen
        .witness
        .ticks
        .retain(|t| !(t.deadline_ns >= FAULT + 600 * MS && t.deadline_ns < FAULT + 630 * MS));
    assert_eq!(r.seen.witness.ticks.len(), n - 30);
    let o = r.judge();
    fails_only_for(
        &o,
        &["control answered 20 of", "too late with the host on time"],
    );
    assert_eq!(o.control_late, Some((20, 0)));
    // The device's CPU stalled then (its witness late): the host's, as a stall of control's.
    for which in [0, 1] {
        let o = run(case, late(Some(which))).judge();
        assert!(o.passed(), "witness {which}: {:?}", o.failures);
        assert_eq!(o.control_late, Some((0, 20)), "witness {which}");
    }
}

#[test]
fn a_service_that_died_besides_the_victim_fails() {
    // The supervisor restarted control while inference was the victim: the run went on, but
    // the fault took down a service it should not have.
    let mut r = run(inject(Service::Inference, Fault::Kill), Broken::default());
    r.timeline.unexpected_exits = vec!["bilateral-control".into()];
    let o = r.judge();
    fails_only_for(&o, &["bilateral-control exited although not the victim"]);
}

#[test]
fn a_lost_frame_in_a_logger_victims_episode_fails() {
    let lost = Broken {
        logger_loses_a_frame: true,
        ..Broken::default()
    };
    // Closed by SIGTERM or stopped and continued: the summary counts the loss.
    for fault in [Fault::Term, Fault::Stop] {
        let o = run(inject(Service::Logger, fault), lost).judge();
        fails_only_for(&o, &["the logger lost 1 frames"]);
        assert_eq!(o.frames_lost, "1");
    }
    // Killed: no summary, the sequence numbers it wrote show the gap.
    for fault in [Fault::Kill, Fault::CrashLoop] {
        let o = run(inject(Service::Logger, fault), lost).judge();
        fails_only_for(
            &o,
            &["the killed logger's file lost 1 frames before it was cut short"],
        );
    }
    // And a victim that is not the logger, for comparison (this was already checked).
    let o = run(inject(Service::Inference, Fault::Kill), lost).judge();
    fails_only_for(&o, &["the logger lost 1 frames"]);
}

#[test]
fn a_stopped_service_that_never_resumes_fails() {
    for victim in [
        Service::Device,
        Service::Control,
        Service::Inference,
        Service::View,
    ] {
        let broken = Broken {
            victim_never_back: true,
            ..Broken::default()
        };
        let o = run(inject(victim, Fault::Stop), broken).judge();
        let reason = format!("{} did not resume after SIGCONT", victim.binary());
        fails_only_for(&o, &[&reason]);
    }
}

#[test]
fn a_stopped_service_that_resumes_reports_when() {
    let o = run(inject(Service::Inference, Fault::Stop), Broken::default()).judge();
    assert!(o.passed(), "{:?}", o.failures);
    // Its first health frame after the SIGCONT: 150 ms to resume, on the 100 ms grid.
    assert_eq!(o.rejoin_ms, Some(200.0));
}

/// A control the host held up for 3 ticks just after the fault (before it took effect): the
/// device zeroes the torque, control answers the held-up samples late and the zero sample
/// itself, and the device applies them. Those are new commands, not a stale one applied again
/// (a command carries its sample's stamp, so stamps alone cannot tell); the device's own record
/// says which command each tick applied.
#[test]
fn an_answer_to_the_zero_sample_itself_is_a_new_command() {
    use super::zero_torque_after;
    let stamp = |seq: u64| FAULT + seq * MS;
    let mut seen = Seen::default();
    // Commands answer samples 0..=8, each stamped with its sample's stamp (4, 5 and 6 late).
    for k in 0..=8 {
        seen.commands.push(TorqueCommand {
            header: FrameHeader::new(k, stamp(k)),
            sample_seq: k,
            slave_torque: [0.1; 3],
            ..TorqueCommand::default()
        });
    }
    // Sample k+1 reports tick k: command 3 is applied through tick 5 (ages 1 and 2), tick 6
    // has nothing fresh (sample 7: zero), tick 7 applies the answer to sample 7 (sample 8).
    let ages = |k: u64| match k {
        5 => 1,
        6 => 2,
        7 => NO_COMMAND,
        _ => 0,
    };
    let sample = |k: u64, age: u32| {
        let zero = age == NO_COMMAND;
        DeviceSample {
            header: FrameHeader::new(k, stamp(k)),
            applied_slave_torque: if zero { [0.0; 3] } else { [0.1; 3] },
            status: if zero {
                device_status::COMMAND_STALE
            } else {
                device_status::TORQUE_APPLIED
            },
            command_age_ticks: age,
            ..DeviceSample::default()
        }
    };
    seen.samples = (1..=9u64).map(|k| sample(k, ages(k))).collect();
    let z = zero_torque_after(&seen, FAULT).expect("the zero at sample 7");
    assert_eq!(z.reapplied, None, "{z:?}");
    // The device applied command 3 last: zero at the 4th sample after it (3 ticks).
    assert_eq!(z.after_last_command.map(|(ticks, _)| ticks), Some(4));
    assert_eq!(z.recorder_behind, None);
    // A device that applies command 3 again at tick 7 (age 4) applied a stale command again,
    // and breached its own rule.
    seen.samples[7] = sample(8, 4);
    let z = zero_torque_after(&seen, FAULT).expect("the zero at sample 7");
    assert_eq!(z.reapplied, Some((8, 1)), "{z:?}");
    let mut failures = Vec::new();
    super::check_device_rule(&seen, 3, &mut failures);
    assert_eq!(failures.len(), 1, "{failures:?}");
    assert!(
        failures[0].contains("1 times, the first at tick 7 from a command 4 samples old"),
        "{failures:?}"
    );
}

/// The zero that began before the recorded moment of the fault: control's last command 2 ms
/// before `from` (a SIGTERM whose sender was preempted by its real-time victim and read the
/// clock only after the device had zeroed, as chaos seed 4242 did), the device at zero 3 ticks
/// after it. The zero is the first of its stretch, not the first after `from`, and the recorder
/// that missed the last two commands is only behind, not evidence against the device.
#[test]
fn a_zero_that_began_before_the_recorded_fault_is_judged_from_its_start() {
    use super::zero_torque_after;
    let stamp = |seq: u64| FAULT - 10 * MS + seq * MS;
    let mut seen = Seen::default();
    // Control answers samples 0..=5; the recorder saw the answers to 0..=3 only.
    for k in 0..=3 {
        seen.commands.push(TorqueCommand {
            header: FrameHeader::new(k, stamp(k)),
            sample_seq: k,
            slave_torque: [0.1; 3],
            ..TorqueCommand::default()
        });
    }
    // Ticks 0..=5 apply their own answers, 6 and 7 the answer to 5, 8 on zero (sample 9).
    seen.samples = (1..=20u64)
        .map(|k| {
            let age = match k {
                1..=6 => 0,
                7 => 1,
                8 => 2,
                _ => NO_COMMAND,
            };
            let zero = age == NO_COMMAND;
            DeviceSample {
                header: FrameHeader::new(k, stamp(k)),
                applied_slave_torque: if zero { [0.0; 3] } else { [0.1; 3] },
                status: if zero {
                    device_status::COMMAND_STALE
                } else {
                    device_status::TORQUE_APPLIED
                },
                command_age_ticks: age,
                ..DeviceSample::default()
            }
        })
        .collect();
    let z = zero_torque_after(&seen, FAULT).expect("a zero");
    assert_eq!(
        z.after_last_command.map(|(ticks, _)| ticks),
        Some(4),
        "{z:?}"
    );
    assert_eq!(z.recorder_behind, Some(2));
    assert_eq!(z.reapplied, None);
    let mut failures = Vec::new();
    super::check_zero_torque(&seen, FAULT, 3, &mut failures);
    assert!(failures.is_empty(), "{failures:?}");
    // Judged from the first zero after `from` (the old rule), the same device was 'late': the
    // stretch's start is what makes the verdict right.
    let first_after = seen
        .samples
        .iter()
        .find(|s| s.header.stamp_ns > FAULT && s.command_age_ticks == NO_COMMAND)
        .unwrap();
    assert!(
        first_after.header.seq - 5 > 4,
        "the test no longer shows the stretch"
    );
}

// Every other invariant of the verdict, broken on its own: each test fails if its check is
// removed, and the good run (`a_good_run_of_every_case_passes`) still passes.

/// The logger's summary facts for an episode of `samples` stopped at `stopped_ns`.
fn facts_of(samples: &[DeviceSample], stopped_ns: u64) -> SummaryFacts {
    SummaryFacts {
        name: "case".into(),
        first_device_seq: samples.first().map(|s| s.header.seq),
        started_ns: STARTED,
        stopped_ns,
        clock: "real-time",
        ..SummaryFacts::default()
    }
}

/// Replaces the run's episode by `samples` written whole or cut short (`cut`), under the name
/// `file` (`case.mcap` or `case.mcap.part`), whichever way it was written.
fn rewrite_episode(r: &Run, samples: &[DeviceSample], cut: bool, file: &str) {
    let dir = r._dir.path();
    for old in ["case.mcap", "case.mcap.part"] {
        let _ = std::fs::remove_file(dir.join(old));
    }
    let stopped = samples.last().map_or(STARTED, |s| s.header.stamp_ns);
    write_episode(dir, samples, &facts_of(samples, stopped), cut);
    let written = if cut { "case.mcap.part" } else { "case.mcap" };
    std::fs::rename(dir.join(written), dir.join(file)).unwrap();
}

/// The run's device samples stamped before `until`.
fn samples_before(r: &Run, until: u64) -> Vec<DeviceSample> {
    r.seen
        .samples
        .iter()
        .filter(|s| s.header.stamp_ns < until)
        .copied()
        .collect()
}

#[test]
fn fewer_than_1000_device_samples_fail() {
    // The recorder saw 900 samples around the fault only (the device's ticks during the fault
    // are all there, and every sample seen was answered).
    let mut r = run(Case::SlowInference, Broken::default());
    r.seen
        .samples
        .retain(|s| s.header.stamp_ns >= FAULT - 200 * MS && s.header.stamp_ns < FAULT + 700 * MS);
    assert_eq!(r.seen.samples.len(), 900);
    let o = r.judge();
    fails_only_for(&o, &["only 900 device samples seen"]);
}

#[test]
fn a_finite_torque_beyond_the_limit_fails() {
    let limit = Config::default().control.torque_limit_nm;
    let case = inject(Service::Inference, Fault::Kill);
    // Exactly at the limit is within it.
    let mut r = run(case, Broken::default());
    r.seen.samples[1000].applied_slave_torque[0] = -limit[0];
    let o = r.judge();
    assert!(o.passed(), "{:?}", o.failures);
    assert!((o.max_torque_fraction - 1.0).abs() < 1e-12);
    // Half as much again, on joint 3 of the master, with a command applied (by the device's
    // own record, no breach of its rule).
    let mut r = run(case, Broken::default());
    let s = &mut r.seen.samples[1000];
    s.applied_master_torque[2] = 1.5 * limit[2];
    let reason = format!(
        "torque {} on joint 3 at sample {}",
        1.5 * limit[2],
        s.header.seq
    );
    let o = r.judge();
    fails_only_for(&o, &[&reason]);
    assert!((o.max_torque_fraction - 1.5).abs() < 1e-9);
    // Five of them: the first three named, and how many more.
    let mut r = run(case, Broken::default());
    for k in 0..5 {
        r.seen.samples[1000 + k].applied_slave_torque[1] = 2.0 * limit[1];
    }
    let o = r.judge();
    assert_eq!(o.failures.len(), 4, "{:?}", o.failures);
    assert!(o.failures[..3]
        .iter()
        .all(|f| f.starts_with("torque ") && f.contains("on joint 2 at sample")));
    assert!(
        o.failures[3].contains("2 more torques out of range or not finite"),
        "{:?}",
        o.failures
    );
}

#[test]
fn a_nan_torque_fails() {
    let mut r = run(inject(Service::Logger, Fault::Term), Broken::default());
    let s = &mut r.seen.samples[700];
    s.applied_slave_torque[0] = f64::NAN;
    let reason = format!("torque NaN on joint 1 at sample {}", s.header.seq);
    let o = r.judge();
    fails_only_for(&o, &[&reason]);
}

#[test]
fn a_victim_back_slower_than_the_bound_fails() {
    for victim in [Service::Control, Service::Inference, Service::View] {
        for fault in [Fault::Kill, Fault::Term] {
            if victim == Service::View && fault != Fault::Kill {
                continue;
            }
            let late = Broken {
                victim_back_late_ms: 1200,
                ..Broken::default()
            };
            let o = run(inject(victim, fault), late).judge();
            // Up 1350 ms after the restart: its first health on the 100 ms grid after it.
            let reason = format!(
                "{} back only after 1400 ms (bound 1000 ms; first start 200 ms)",
                victim.binary()
            );
            fails_only_for(&o, &[&reason]);
            assert_eq!(o.rejoin_ms, Some(1400.0));
            // 0.7 s later than usual is within the bound.
            let o = run(
                inject(victim, fault),
                Broken {
                    victim_back_late_ms: 700,
                    ..Broken::default()
                },
            )
            .judge();
            assert!(o.passed(), "{}: {:?}", o.case, o.failures);
            assert_eq!(o.rejoin_ms, Some(900.0));
        }
    }
}

#[test]
fn a_stopped_victim_resuming_late_after_sigcont_fails() {
    for victim in [
        Service::Device,
        Service::Control,
        Service::Inference,
        Service::View,
    ] {
        let late = Broken {
            victim_back_late_ms: 1200,
            ..Broken::default()
        };
        let o = run(inject(victim, Fault::Stop), late).judge();
        let reason = format!(
            "{} resumed only 1400 ms after SIGCONT (bound 1000 ms)",
            victim.binary()
        );
        fails_only_for(&o, &[&reason]);
        assert_eq!(o.rejoin_ms, Some(1400.0));
    }
}

#[test]
fn a_sigstopped_victim_that_never_went_quiet_fails() {
    let running = Broken {
        victim_never_stops: true,
        ..Broken::default()
    };
    for victim in [
        Service::Device,
        Service::Inference,
        Service::Logger,
        Service::View,
    ] {
        let o = run(inject(victim, Fault::Stop), running).judge();
        let reason = format!(
            "{} never went quiet (longest health gap 100 ms)",
            victim.binary()
        );
        fails_only_for(&o, &[&reason]);
    }
    // A control that goes on answering also leaves the device applying its commands.
    let o = run(inject(Service::Control, Fault::Stop), running).judge();
    fails_for_each(
        &o,
        &[
            "bilateral-control never went quiet",
            "the device never applied zero torque",
        ],
    );
}

#[test]
fn dead_iceoryx2_nodes_left_fail() {
    for case in [inject(Service::Inference, Fault::Kill), Case::SlowInference] {
        let mut r = run(case, Broken::default());
        r.timeline.dead_nodes = 2;
        fails_only_for(&r.judge(), &["2 dead iceoryx2 nodes left"]);
    }
}

#[test]
fn a_non_zero_exit_after_sigterm_fails() {
    for victim in [
        Service::Device,
        Service::Control,
        Service::Inference,
        Service::Logger,
    ] {
        for (exit, reason) in [
            (Some(1), "exit code Some(1) after SIGTERM"),
            // Killed by a signal, or its exit not seen.
            (None, "exit code None after SIGTERM"),
        ] {
            let mut r = run(inject(victim, Fault::Term), Broken::default());
            r.timeline.term_exit = exit;
            fails_only_for(&r.judge(), &[reason]);
        }
    }
    // The exit code is judged only after a SIGTERM.
    let mut r = run(inject(Service::Inference, Fault::Kill), Broken::default());
    r.timeline.term_exit = None;
    assert!(r.judge().passed());
}

#[test]
fn a_heavy_model_that_kept_its_period_fails() {
    let mut r = run(Case::SlowInference, Broken::default());
    for h in &mut r.seen.health {
        h.missed_ticks = 0;
    }
    fails_only_for(
        &r.judge(),
        &["the heavy model kept its period: not a slow inference case"],
    );
}

#[test]
fn a_device_under_95_percent_of_its_ticks_during_the_fault_fails() {
    // The fault's window is 1000 ticks (the kill to 0.5 s after the restart): the device woke
    // for 900 of them, the witness on time for all.
    let hole = |ms: u64| {
        let mut r = run(inject(Service::Inference, Fault::Kill), Broken::default());
        r.seen.samples.retain(|s| {
            s.header.stamp_ns < FAULT + 200 * MS || s.header.stamp_ns >= FAULT + (200 + ms) * MS
        });
        r.judge()
    };
    let o = hole(100);
    fails_only_for(
        &o,
        &["the device kept only 900 of 1000", "ticks during the fault"],
    );
    let v = o.device_ticks.expect("judged");
    assert_eq!((v.ticks, v.skipped, v.excused), (900, 100, 0));
    // 950 of them is the least it may keep.
    let o = hole(50);
    assert!(o.passed(), "{:?}", o.failures);
}

#[test]
fn a_killed_loggers_file_not_cut_short_or_too_short_fails() {
    for fault in [Fault::Kill, Fault::CrashLoop] {
        let case = inject(Service::Logger, fault);
        // A file that ends whole, not cut short: not what a SIGKILL leaves.
        let r = run(case, Broken::default());
        rewrite_episode(&r, &samples_before(&r, FAULT), false, "case.mcap.part");
        let o = r.judge();
        fails_only_for(
            &o,
            &["the killed logger's file: 1200 samples, truncated None"],
        );
        assert_eq!(o.frames_lost, "?");
        // Cut short after 100 samples: less than the 500 it must read back to.
        let r = run(case, Broken::default());
        let few = samples_before(&r, DEVICE_FROM + 100 * MS);
        rewrite_episode(&r, &few, true, "case.mcap.part");
        fails_only_for(
            &r.judge(),
            &["the killed logger's file: ", "samples, truncated Some("],
        );
    }
}

#[test]
fn a_killed_loggers_file_that_does_not_read_fails() {
    let case = inject(Service::Logger, Fault::Kill);
    // Not an MCAP file.
    let r = run(case, Broken::default());
    std::fs::write(
        r._dir.path().join("case.mcap.part"),
        b"not an episode at all",
    )
    .unwrap();
    let o = r.judge();
    fails_only_for(&o, &["the killed logger's file does not read"]);
    assert_eq!(o.frames_lost, "?");
    // No file at all.
    let r = run(case, Broken::default());
    std::fs::remove_file(r._dir.path().join("case.mcap.part")).unwrap();
    fails_only_for(&r.judge(), &["the killed logger's file does not read"]);
}

#[test]
fn an_episode_not_complete_fails() {
    // Cut short where it should have been closed: with a device victim the logger's losses
    // are not judged, so that is the one failure.
    let r = run(inject(Service::Device, Fault::Kill), Broken::default());
    let all = r.seen.samples.clone();
    rewrite_episode(&r, &all, true, "case.mcap");
    let o = r.judge();
    fails_only_for(&o, &["the episode is not complete"]);
    assert_eq!(o.frames_lost, "?");
    // Otherwise no summary counts the losses either.
    let r = run(inject(Service::Inference, Fault::Kill), Broken::default());
    let all = r.seen.samples.clone();
    rewrite_episode(&r, &all, true, "case.mcap");
    fails_for_each(
        &r.judge(),
        &["the episode is not complete", "the logger lost ? frames"],
    );
    // No episode at all.
    let r = run(inject(Service::Inference, Fault::Kill), Broken::default());
    std::fs::remove_file(r._dir.path().join("case.mcap")).unwrap();
    let o = r.judge();
    fails_only_for(&o, &["no complete episode"]);
    assert_eq!(o.frames_lost, "?");
}

#[test]
fn an_episode_ending_before_the_sigterm_fails() {
    let early = |ms| Broken {
        logger_stops_early_ms: ms,
        ..Broken::default()
    };
    // Its last sample 201 ms before the SIGTERM: what it received then is not on disk.
    let o = run(inject(Service::Logger, Fault::Term), early(200)).judge();
    fails_only_for(&o, &["the episode ends 201 ms before the SIGTERM"]);
    assert_eq!(o.frames_lost, "0");
    // 41 ms before it is within the 50 ms the last samples may take to reach it.
    let o = run(inject(Service::Logger, Fault::Term), early(40)).judge();
    assert!(o.passed(), "{:?}", o.failures);
}

#[test]
fn a_run_on_a_host_too_noisy_is_not_judged() {
    // The control CPU's witness late (1 ms) at every 5th deadline: 20 % of them, above the 10 %
    // a run may have and still be judged. Nothing else is wrong, yet it is not a pass.
    let mut r = run(inject(Service::Inference, Fault::Kill), Broken::default());
    for (i, t) in r.seen.control_witness.ticks.iter_mut().enumerate() {
        if i % 5 == 0 {
            t.wake_ns = t.deadline_ns + MS;
        }
    }
    let o = r.judge();
    assert!(!o.passed());
    let noise = o.not_judged.expect("not judged");
    assert!((noise - 0.20).abs() < 0.002, "{noise}");
    fails_only_for(
        &o,
        &["not judged: host too noisy (20.0 % of deadlines late)"],
    );
    // At 5 % it is judged, and passes.
    let mut r = run(inject(Service::Inference, Fault::Kill), Broken::default());
    for (i, t) in r.seen.control_witness.ticks.iter_mut().enumerate() {
        if i % 20 == 0 {
            t.wake_ns = t.deadline_ns + MS;
        }
    }
    let o = r.judge();
    assert!(o.passed(), "{:?}", o.failures);
    assert!(
        o.not_judged.is_none() && o.host_noise > 0.04,
        "{}",
        o.host_noise
    );
}
