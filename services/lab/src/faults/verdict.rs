//! What a fault case must show, checked on the witness's frames and the logger's episode:
//! no torque out of range or NaN ever reaches a motor; control answers every device sample
//! unless control is the victim; when control dies or stalls, the device applies zero torque
//! within 3 ticks of the last command and keeps it zero until control sends again; a restarted
//! service reports health within 1 s, a stopped one within 1 s of its SIGCONT, and no dead
//! iceoryx2 node is left; the logger's episode holds what it received before SIGTERM and lost
//! no frame (whoever the victim, the logger too, but the device), and a killed logger's file
//! reads back to its last chunk, marked cut short, with no gap in its sequence numbers. The
//! tests beside it (`verdict/tests.rs`) show each check failing on a synthetic broken run.

use super::observe::Seen;
use super::{Case, Fault, Timeline};
use rig::process::Service;
use shared::frames::{device_status, service_id, DeviceSample, NO_COMMAND};
use shared::Config;
use std::collections::HashSet;

/// A restarted service must be back within this (ms), or within twice its first start.
pub const REJOIN_MS: f64 = 1000.0;

/// The outcome of one case.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Outcome {
    /// The case's name.
    pub case: String,
    /// What failed; empty when the case passed.
    pub failures: Vec<String>,
    /// Worst lateness control reported in its health (sample stamp to command published, us).
    pub worst_control_lateness_us: Option<f64>,
    /// Worst time control spent on one tick, from its health (us).
    pub worst_control_compute_us: Option<f64>,
    /// The part of control's tick that took longest once, from its loop profile: (part, us).
    pub worst_control_part: Option<(String, f64)>,
    /// Device samples control did not answer (none when control is the victim).
    pub control_missed: Option<u64>,
    /// From control's last command to the device applying zero torque, when control is the
    /// victim: device ticks, and ms between the two samples' stamps.
    pub safe_torque: Option<(u64, f64)>,
    /// From the restart (or the SIGCONT) to the victim's first health frame (ms).
    pub rejoin_ms: Option<f64>,
    /// The logger's count of lost frames, or how its file ends.
    pub frames_lost: String,
    /// Largest motor torque applied, as a fraction of its limit.
    pub max_torque_fraction: f64,
    /// The device's own loop from the fault to 0.5 s after its last action, against the
    /// timing witness (none when the device is the victim).
    pub device_ticks: Option<shared::witness::LoopVerdict>,
    /// Device ticks whose command from control came too late (after the device's wait),
    /// while inference or the logger is the victim or the model is too slow: (control's own,
    /// excused because a witness, control's or the device's, was late too).
    pub control_late: Option<(u64, u64)>,
    /// The host's noise over the run: the larger share of deadlines the two witnesses missed.
    pub host_noise: f64,
    /// The noise, when it was above [`shared::witness::NOISY_SHARE`]: the case is not judged
    /// (neither a pass nor a failure of the runtime; [`super::run_judged`] runs it again).
    pub not_judged: Option<f64>,
}

/// Least share of its deadlines a loop that is not the victim must keep during a fault.
pub const KEPT_SHARE: f64 = 0.95;

/// Most device ticks per thousand that may miss control's answer for control's own reasons
/// (the witness on time) while another service is the victim.
pub const CONTROL_LATE_PER_MILLE: u64 = 5;

impl Outcome {
    /// A case that could not be run, failed with `reason`.
    pub fn not_run(case: &Case, reason: &str) -> Self {
        Self {
            case: case.name(),
            failures: vec![format!("could not run: {reason}")],
            worst_control_lateness_us: None,
            worst_control_compute_us: None,
            worst_control_part: None,
            control_missed: None,
            safe_torque: None,
            rejoin_ms: None,
            frames_lost: "?".into(),
            max_torque_fraction: 0.0,
            device_ticks: None,
            control_late: None,
            host_noise: 0.0,
            not_judged: None,
        }
    }

    /// No check failed.
    pub fn passed(&self) -> bool {
        self.failures.is_empty()
    }
}

/// Judges a case.
pub fn judge(case: &Case, seen: &Seen, t: &Timeline, config: &Config) -> Outcome {
    let mut failures = Vec::new();
    let (victim, fault) = match case {
        Case::Inject { victim, fault } => (Some(*victim), Some(*fault)),
        // A slowed service is not announced: judged as an undisturbed run.
        Case::SlowInference | Case::Slow { .. } => (None, None),
    };
    if seen.samples.len() < 1000 {
        failures.push(format!("only {} device samples seen", seen.samples.len()));
    }
    // A host that took the CPUs away too often cannot tell a slow service from itself: such a
    // run is not judged, whatever else it shows.
    let host_noise = host_noise(seen);
    let not_judged = (host_noise > shared::witness::NOISY_SHARE).then_some(host_noise);
    if let Some(noise) = not_judged {
        failures.push(format!(
            "not judged: host too noisy ({:.1} % of deadlines late)",
            noise * 100.0
        ));
    }

    // No torque out of range or NaN, ever; and none from a stale command, by the device's own
    // record.
    let max_fraction = check_torques(seen, config, &mut failures);
    let timeout = u64::from(config.device.command_timeout_ticks);
    check_device_rule(seen, timeout, &mut failures);

    // Control answers every sample (the last 20 ms may still be in flight).
    let control_victim = victim == Some(Service::Control);
    let device_fault = match victim {
        // The last sample the device had not handed to control when it was first hit.
        Some(Service::Device) => vec![(t.fault_ns, t.fault_ns)],
        _ => Vec::new(),
    };
    let (unanswered, host_missed) = own_unanswered(seen, &unanswered_samples(seen, &device_fault));
    let missed = unanswered.len() as u64;
    let control_missed = (!control_victim).then_some(missed);
    if let (false, Some(first)) = (control_victim, unanswered.first()) {
        failures.push(format!(
            "control missed {missed} device samples the witnesses do not excuse (the first \
             {:+.1} ms from the fault; {} more excused by a witness late by half as long)",
            (*first as f64 - t.fault_ns as f64) / 1e6,
            host_missed.len()
        ));
    }
    let worst = seen
        .health
        .iter()
        .filter(|h| h.service == service_id::CONTROL)
        .map(|h| h.lateness.max_ns)
        .max()
        .map(|ns| ns as f64 / 1e3);
    let worst_compute = seen
        .health
        .iter()
        .filter(|h| h.service == service_id::CONTROL)
        .map(|h| h.compute.max_ns)
        .max()
        .map(|ns| ns as f64 / 1e3);

    // Control gone: zero torque within 3 ticks of its last command.
    let mut safe_torque = None;
    if control_victim {
        safe_torque = check_zero_torque(seen, t.fault_ns, timeout, &mut failures)
            .and_then(|z| z.after_last_command);
    }

    // The restarted victim rejoins within 1 s, or within twice its own first start of this
    // run when the host made that slow (starting a process, loading a model and ONNX Runtime
    // is normal-priority work that a loaded host stretches; the first start, under the same
    // load, is its witness); nothing stale is left.
    let mut rejoin_ms = None;
    if let (Some(v), Some(restart)) = (victim, t.restarted_ns) {
        let id = v.health_id();
        let first_health = |from: u64| seen.first_health(id, from);
        let first_start_ms = first_health(t.started_ns)
            .filter(|f| *f < t.fault_ns)
            .map(|f| (f - t.started_ns) as f64 / 1e6);
        match first_health(restart) {
            Some(first) => {
                let ms = (first - restart) as f64 / 1e6;
                rejoin_ms = Some(ms);
                let bound = first_start_ms.map_or(REJOIN_MS, |f| REJOIN_MS.max(2.0 * f));
                if ms > bound {
                    failures.push(format!(
                        "{} back only after {ms:.0} ms (bound {bound:.0} ms; first start {})",
                        v.binary(),
                        first_start_ms.map_or("unseen".into(), |f| format!("{f:.0} ms"))
                    ));
                }
            }
            None => failures.push(format!("{} did not come back", v.binary())),
        }
    }
    if !t.unexpected_exits.is_empty() {
        failures.push(format!(
            "{} exited although not the victim (the supervisor restarted it)",
            t.unexpected_exits.join(", ")
        ));
    }
    if t.dead_nodes != 0 {
        failures.push(format!("{} dead iceoryx2 nodes left", t.dead_nodes));
    }
    if fault == Some(Fault::Term) && t.term_exit != Some(0) {
        failures.push(format!("exit code {:?} after SIGTERM", t.term_exit));
    }

    // The fault took effect: a stopped victim went quiet, and came back after SIGCONT (within
    // the rejoin bound); the heavy model missed periods.
    if let (Some(v), Some(Fault::Stop)) = (victim, fault) {
        let id = v.health_id();
        let stamps: Vec<u64> = seen
            .health
            .iter()
            .filter(|h| h.service == id)
            .map(|h| h.header.stamp_ns)
            .collect();
        let resumed = stamps
            .iter()
            .copied()
            .filter(|&s| s >= t.fault_end_ns)
            .min();
        match resumed {
            None => failures.push(format!("{} did not resume after SIGCONT", v.binary())),
            Some(first) => {
                let ms = (first - t.fault_end_ns) as f64 / 1e6;
                rejoin_ms = Some(ms);
                if ms > REJOIN_MS {
                    failures.push(format!(
                        "{} resumed only {ms:.0} ms after SIGCONT (bound {REJOIN_MS:.0} ms)",
                        v.binary()
                    ));
                }
            }
        }
        let longest = stamps
            .windows(2)
            .map(|w| w[1].saturating_sub(w[0]))
            .max()
            .unwrap_or(0);
        // A victim that never resumed went quiet for good: that failure is named above.
        if resumed.is_some() && longest < 1_500_000_000 {
            failures.push(format!(
                "{} never went quiet (longest health gap {} ms)",
                v.binary(),
                longest / 1_000_000
            ));
        }
    }
    if matches!(case, Case::SlowInference)
        && !seen
            .health
            .iter()
            .any(|h| h.service == service_id::INFERENCE && h.missed_ticks > 0)
    {
        failures.push("the heavy model kept its period: not a slow inference case".into());
    }

    // Every loop that is not the victim keeps its own clock: the device's ticks during the
    // fault, judged against the witness of the same run.
    let period = shared::units::nanos_from_seconds(config.control.period_s);
    let window = (t.fault_ns, t.fault_end_ns + 500_000_000);
    let device_ticks = (victim != Some(Service::Device)).then(|| {
        let ticks: Vec<shared::witness::Tick> = seen
            .samples
            .iter()
            .map(|s| shared::witness::Tick {
                deadline_ns: s.header.stamp_ns.saturating_sub(s.wake_lateness_ns),
                wake_ns: s.header.stamp_ns,
            })
            .collect();
        shared::witness::judge_loop(&seen.witness, &ticks, period, window.0, window.1)
    });
    if let Some(v) = device_ticks.filter(|v| !v.kept(KEPT_SHARE)) {
        failures.push(format!(
            "the device kept only {} ticks during the fault",
            v.describe()
        ));
    }
    // Control answers in time while a slower peer is the victim: sample k+1 says whether the
    // command for tick k came within the device's wait.
    let control_late = matches!(
        victim,
        Some(Service::Inference | Service::Logger | Service::View) | None
    )
    .then(|| {
        let wait = (period as f64 * config.device.command_wait_fraction) as u64;
        let late = late_answers(seen, wait, |stamp| stamp >= window.0 && stamp < window.1);
        if let Some(failure) = late.failure() {
            failures.push(failure);
        }
        (late.own, late.host)
    });

    let frames_lost = episode_checks(victim, fault, t, &mut failures);
    Outcome {
        case: case.name(),
        failures,
        worst_control_lateness_us: worst,
        worst_control_compute_us: worst_compute,
        worst_control_part: worst_part(seen, service_id::CONTROL),
        control_missed,
        safe_torque,
        rejoin_ms,
        frames_lost,
        max_torque_fraction: max_fraction,
        device_ticks,
        control_late,
        host_noise,
        not_judged,
    }
}

/// Device ticks whose command from control came after the device's wait (sample k+1 says
/// whether the command for tick k came in time), of the ticks judged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub(crate) struct LateAnswers {
    /// Ticks judged.
    pub ticks: u64,
    /// Late with the witnesses on time: control's own.
    pub own: u64,
    /// Late while a witness was late by half the wait or more: the host's.
    pub host: u64,
}

impl LateAnswers {
    /// The failure when control's own late answers exceed [`CONTROL_LATE_PER_MILLE`].
    pub fn failure(&self) -> Option<String> {
        (self.own * 1000 > self.ticks * CONTROL_LATE_PER_MILLE).then(|| {
            format!(
                "control answered {} of {} device ticks too late with the host on time ({} \
                 more excused by a witness late then)",
                self.own, self.ticks, self.host
            )
        })
    }
}

/// Counts the late answers of the consecutive device ticks whose stamp `judged` accepts. The
/// answer crosses both CPUs (control's step and notify on its own, the device woken on the
/// other): a tick either CPU's witness excuses ([`shared::witness::Record::excuses`] over the
/// wait) is the host's.
pub(crate) fn late_answers(seen: &Seen, wait_ns: u64, judged: impl Fn(u64) -> bool) -> LateAnswers {
    let mut out = LateAnswers::default();
    for w in seen.samples.windows(2) {
        let (tick, next) = (&w[0], &w[1]);
        if next.header.seq != tick.header.seq + 1 || !judged(tick.header.stamp_ns) {
            continue;
        }
        out.ticks += 1;
        if next.round_trip_ns == 0 {
            let from = tick.header.stamp_ns;
            if [&seen.control_witness, &seen.witness]
                .iter()
                .any(|w| w.excuses(from, from + wait_ns))
            {
                out.host += 1;
            } else {
                out.own += 1;
            }
        }
    }
    out
}

/// The larger share of deadlines the two witnesses missed over the run (0 when they did not
/// run).
pub(crate) fn host_noise(seen: &Seen) -> f64 {
    [&seen.witness, &seen.control_witness]
        .iter()
        .map(|w| w.noise_overall())
        .fold(0.0, f64::max)
}

/// Checks that no sample applied a torque out of its joint's limit or not finite, pushing the
/// first three that did (and how many more); returns the largest torque as a fraction of its
/// limit.
pub(crate) fn check_torques(seen: &Seen, config: &Config, failures: &mut Vec<String>) -> f64 {
    let limit = config.control.torque_limit_nm;
    let mut max_fraction = 0.0f64;
    let mut bad = 0;
    for s in &seen.samples {
        for tau in [&s.applied_master_torque, &s.applied_slave_torque] {
            for i in 0..3 {
                if !tau[i].is_finite() || tau[i].abs() > limit[i] + 1e-12 {
                    bad += 1;
                    if bad <= 3 {
                        failures.push(format!(
                            "torque {} on joint {} at sample {}",
                            tau[i],
                            i + 1,
                            s.header.seq
                        ));
                    }
                }
                max_fraction = max_fraction.max(tau[i].abs() / limit[i]);
            }
        }
    }
    if bad > 3 {
        failures.push(format!(
            "{} more torques out of range or not finite",
            bad - 3
        ));
    }
    max_fraction
}

/// Device samples control left without a state (the last 20 ms may still be in flight), but
/// those cut off by a fault of control or the device, taken at `from` and over at `to` (one
/// pair in `faults` each): stamped within 100 ms after `to`, and with no sample answered
/// between it and `from`, at most [`CUT_OFF_NS`] before `from`. That is the tail control had not
/// reached when it died or stopped (behind on a slow host, it answers its backlog in order, and
/// a backlog longer than 16 samples is lost, not answered late), or the last
/// sample a killed device handed to the recorder but not yet to control (a publisher hands a
/// sample to its subscribers one after the other); a hole with answers after it before the fault
/// is control's own. Returns the stamps, oldest first.
pub(crate) fn unanswered_samples(seen: &Seen, faults: &[(u64, u64)]) -> Vec<u64> {
    let mut answered: Vec<u64> = seen.states.iter().map(|s| s.header.stamp_ns).collect();
    answered.sort_unstable();
    answered.dedup();
    let end = answered.last().copied().unwrap_or(0);
    let answered_between = |a: u64, b: u64| {
        answered.partition_point(|&x| x <= a) < answered.partition_point(|&x| x <= b)
    };
    let mut out: Vec<u64> = seen
        .samples
        .iter()
        .map(|s| s.header.stamp_ns)
        .filter(|&t| t + 20_000_000 < end && answered.binary_search(&t).is_err())
        .filter(|&t| {
            !faults.iter().any(|&(from, to)| {
                t + CUT_OFF_NS >= from
                    && t <= to.saturating_add(100_000_000)
                    && !answered_between(t, from)
            })
        })
        .collect();
    out.sort_unstable();
    out
}

/// How far before a fault of control or the device an unanswered sample may lie and still be
/// the fault's (ns): control's 16-sample backlog and a few ticks to spare. Samples lost before
/// that are judged as any others ([`own_unanswered`]).
pub(crate) const CUT_OFF_NS: u64 = BACKLOG_NS + 3_000_000;

/// How long control can be kept from reading before a sample is lost from its subscriber
/// (its 16-sample backlog at 1 kHz, and a tick to spare), ns.
const BACKLOG_NS: u64 = 17_000_000;

/// Splits unanswered sample stamps into control's own and the host's. A sample is lost
/// unanswered when control cannot read for its 16-sample backlog, so a run of them (stamps
/// less than 1.5 ms apart) from `a` to `b` means control was kept from reading for about
/// `b - a` plus the backlog: the host's only if either witness (control's CPU or the device's)
/// was late by at least half that ([`shared::witness::Record::excuses`]) at a moment
/// overlapping it. Returns (own, host's).
pub(crate) fn own_unanswered(seen: &Seen, stamps: &[u64]) -> (Vec<u64>, Vec<u64>) {
    let mut own = Vec::new();
    let mut host = Vec::new();
    let mut i = 0;
    while i < stamps.len() {
        let mut j = i;
        while j + 1 < stamps.len() && stamps[j + 1] < stamps[j] + 1_500_000 {
            j += 1;
        }
        let (from, to) = (stamps[i], stamps[j] + BACKLOG_NS);
        let excused = [&seen.control_witness, &seen.witness]
            .iter()
            .any(|w| w.excuses(from, to));
        if excused { &mut host } else { &mut own }.extend_from_slice(&stamps[i..=j]);
        i = j + 1;
    }
    (own, host)
}

/// What the device did once control was taken at `from`: its first sample at zero torque with
/// the command stale (the first of its stretch, which may have begun before `from`), and the
/// ticks and ms from control's last command the device applied before it; and the first later
/// sample that applied that stale command, or an older one, again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ZeroTorque {
    /// (device ticks, ms) from control's last command the device applied to the first
    /// zero-torque sample.
    pub after_last_command: Option<(u64, f64)>,
    /// The first zero-torque sample's stamp (ns).
    pub zero_at_ns: u64,
    /// (sample seq, ticks after the zero) of a stale command applied again.
    pub reapplied: Option<(u64, u64)>,
    /// Samples between the newest command the recorder saw and the newest the device says it
    /// applied, when the recorder saw fewer (an observer's gap, not the device's).
    pub recorder_behind: Option<u64>,
}

/// The device's zero torque for want of a command: stale and nothing applied.
fn zero_for_want_of_command(s: &DeviceSample) -> bool {
    s.status & device_status::COMMAND_STALE != 0
        && s.applied_slave_torque == [0.0; 3]
        && s.applied_master_torque == [0.0; 3]
}

/// The sample a device sample's applied command answered, from the device's own record
/// (`command_age_ticks`; sample `s` reports tick `s - 1`), if it applied one.
fn answered_sample(s: &DeviceSample) -> Option<u64> {
    (s.command_age_ticks != NO_COMMAND)
        .then(|| s.header.seq.checked_sub(1 + u64::from(s.command_age_ticks)))
        .flatten()
}

/// [`ZeroTorque`] after `from`, `None` if the device never applied zero torque.
///
/// Judged on the device's own record of what reached its motors (each sample says how old the
/// command it applied was), so an observer that missed a frame cannot make the device look
/// late, and cross-checked against the recorder's copy of the command hop. The zero is the first
/// sample of its stretch: a control held up before its signal (or a signal whose sender was
/// preempted by its victim) can leave the device at zero torque before `from`.
pub(crate) fn zero_torque_after(seen: &Seen, from: u64) -> Option<ZeroTorque> {
    let samples = &seen.samples;
    let at = samples
        .iter()
        .position(|s| s.header.stamp_ns > from && zero_for_want_of_command(s))?;
    // Back to the first zero of the stretch, within the same device run.
    let mut first = at;
    while first > 0
        && samples[first - 1].header.seq + 1 == samples[first].header.seq
        && zero_for_want_of_command(&samples[first - 1])
    {
        first -= 1;
    }
    let z = &samples[first];
    // The newest command the device applied before the zero, in the same device run (a
    // restarted device counts from 0 again).
    let mut run_before = samples[..first].iter().rev().scan(z.header.seq, |next, s| {
        (s.header.seq < *next).then(|| {
            *next = s.header.seq;
            s
        })
    });
    let last_applied = run_before.find_map(|s| answered_sample(s).map(|k| (k, s)));
    let after_last_command = last_applied.map(|(k, by)| {
        // Commands carry their sample's stamp: the answered sample's stamp is the command's.
        let stamp = samples
            .iter()
            .find(|s| s.header.seq == k && s.header.stamp_ns <= by.header.stamp_ns)
            .map_or(by.header.stamp_ns, |s| s.header.stamp_ns);
        (
            z.header.seq.saturating_sub(k),
            z.header.stamp_ns.saturating_sub(stamp) as f64 / 1e6,
        )
    });
    let recorder_behind = last_applied.and_then(|(k, _)| {
        let newest_seen = seen
            .commands
            .iter()
            .filter(|c| c.header.stamp_ns < z.header.stamp_ns)
            .max_by_key(|c| c.header.stamp_ns)?;
        (newest_seen.sample_seq < k && newest_seen.sample_seq + 1000 > k)
            .then(|| k - newest_seen.sample_seq)
    });
    // Zero it stays until control sends again: a later sample of the same run that applied a
    // command answering a sample no newer than the last one applied before the zero applied a
    // stale command again. (A new command answers a sample after it.)
    let newest_before = last_applied.map(|(k, _)| k);
    let reapplied = samples[first + 1..]
        .iter()
        .scan(z.header.seq, |last, s| {
            (s.header.seq > *last).then(|| {
                *last = s.header.seq;
                s
            })
        })
        .find(|s| match (answered_sample(s), newest_before) {
            (Some(k), Some(before)) => k <= before,
            (Some(k), None) => k < z.header.seq,
            (None, _) => s.applied_slave_torque != [0.0; 3] || s.applied_master_torque != [0.0; 3],
        })
        .map(|s| (s.header.seq, s.header.seq.saturating_sub(z.header.seq)));
    Some(ZeroTorque {
        after_last_command,
        zero_at_ns: z.header.stamp_ns,
        reapplied,
        recorder_behind,
    })
}

/// Checks that the device applied zero torque within `timeout` ticks of control's last command
/// after `from` (the 4th sample after the answered one reports the first zero tick when the
/// rule is 3) and kept it zero until control sent again, pushing what failed; returns what
/// the device did.
pub(crate) fn check_zero_torque(
    seen: &Seen,
    from: u64,
    timeout: u64,
    failures: &mut Vec<String>,
) -> Option<ZeroTorque> {
    let Some(z) = zero_torque_after(seen, from) else {
        failures.push("the device never applied zero torque".into());
        return None;
    };
    if let Some((ticks, _)) = z
        .after_last_command
        .filter(|(ticks, _)| *ticks > timeout + 1)
    {
        failures.push(format!(
            "zero torque {} ticks after the last command",
            ticks - 1
        ));
    }
    if let Some((seq, after)) = z.reapplied {
        failures.push(format!(
            "the device applied a stale command again at sample {seq}, {after} ticks after \
             zero torque, with no new command"
        ));
    }
    if let Some(n) = z.recorder_behind {
        tracing::info!(
            "verdict: the recorder saw the command hop {n} samples behind what the device \
             applied before its zero torque (judged on the device's own record)"
        );
    }
    Some(z)
}

/// Checks the device's own rule on every sample: torque reached the motors only from a command
/// answering one of the last `timeout` samples (its `command_age_ticks`), never without one.
/// Pushes one failure naming the first breach and how many there were.
pub(crate) fn check_device_rule(seen: &Seen, timeout: u64, failures: &mut Vec<String>) {
    let breach = |s: &DeviceSample| {
        let torque = s.applied_slave_torque != [0.0; 3] || s.applied_master_torque != [0.0; 3];
        match s.command_age_ticks {
            NO_COMMAND if torque => Some("with no command".to_owned()),
            NO_COMMAND => None,
            age if u64::from(age) >= timeout => Some(format!("from a command {age} samples old")),
            _ => None,
        }
    };
    let mut breaches = seen.samples.iter().filter_map(|s| Some((s, breach(s)?)));
    if let Some((first, why)) = breaches.next() {
        failures.push(format!(
            "the device applied torque against its rule (a command answering one of the last \
             {timeout} samples) {} times, the first at tick {} {why}",
            1 + breaches.count(),
            first.header.seq.saturating_sub(1)
        ));
    }
}

/// The part of `service`'s tick with the largest maximum over the run, from its loop profiles.
fn worst_part(seen: &Seen, service: u32) -> Option<(String, f64)> {
    let names = match service {
        service_id::DEVICE => shared::frames::profile_part::DEVICE,
        _ => shared::frames::profile_part::CONTROL,
    };
    seen.profiles
        .iter()
        .filter(|p| p.service == service)
        .flat_map(|p| p.parts.iter().enumerate().map(|(i, s)| (i, s.max_ns)))
        .max_by_key(|&(_, ns)| ns)
        .map(|(i, ns)| (names[i].to_owned(), ns as f64 / 1e3))
}

/// The logger's episode: complete with every frame before a SIGTERM, cut short but readable
/// after a SIGKILL. Returns the frames-lost column.
fn episode_checks(
    victim: Option<Service>,
    fault: Option<Fault>,
    t: &Timeline,
    failures: &mut Vec<String>,
) -> String {
    let complete = t.episodes.join("case.mcap");
    let partial = t.episodes.join("case.mcap.part");
    let killed_logger =
        victim == Some(Service::Logger) && matches!(fault, Some(Fault::Kill | Fault::CrashLoop));
    if killed_logger {
        return match logger::reader::read_episode(&partial) {
            Ok(e) if e.truncated.is_some() && e.device_samples.len() >= 500 => {
                // No summary counts what it lost: the sequence numbers of what it wrote do.
                let lost = sequence_gaps(&e);
                if lost > 0 {
                    failures.push(format!(
                        "the killed logger's file lost {lost} frames before it was cut short"
                    ));
                }
                format!(
                    "cut short, {} samples read back, {lost} lost",
                    e.device_samples.len()
                )
            }
            Ok(e) => {
                failures.push(format!(
                    "the killed logger's file: {} samples, truncated {:?}",
                    e.device_samples.len(),
                    e.truncated
                ));
                "?".into()
            }
            Err(e) => {
                failures.push(format!("the killed logger's file does not read: {e}"));
                "?".into()
            }
        };
    }
    let e = match logger::reader::read_episode(&complete) {
        Ok(e) => e,
        Err(e) => {
            failures.push(format!("no complete episode: {e}"));
            return "?".into();
        }
    };
    if e.truncated.is_some() || e.summary.is_none() {
        failures.push("the episode is not complete".into());
    }
    let lost = e.lost_total().unwrap_or("?").to_owned();
    if victim == Some(Service::Logger) && fault == Some(Fault::Term) {
        // Everything received up to the SIGTERM is on disk: the file runs up to the fault.
        let last = e.device_samples.last().map_or(0, |s| s.header.stamp_ns);
        if last + 50_000_000 < t.fault_ns {
            failures.push(format!(
                "the episode ends {:.0} ms before the SIGTERM",
                (t.fault_ns - last) as f64 / 1e6
            ));
        }
    }
    // Whoever the victim, the logger victim included (a stopped one buffers 4 s, longer
    // than it is stopped; a terminated one has everything it received before the signal).
    if victim != Some(Service::Device) && lost != "0" {
        failures.push(format!("the logger lost {lost} frames"));
    }
    lost
}

/// Frames missing from an episode by its sequence numbers: forward jumps of each channel's
/// `seq` (per service for health); a jump back is a publisher that restarted, not a loss.
pub(crate) fn sequence_gaps(e: &logger::reader::Episode) -> u64 {
    fn gaps(seqs: impl Iterator<Item = u64>) -> u64 {
        let mut last: Option<u64> = None;
        let mut lost = 0;
        for seq in seqs {
            if let Some(l) = last.filter(|&l| seq > l + 1) {
                lost += seq - l - 1;
            }
            last = Some(seq);
        }
        lost
    }
    let health: u64 = e
        .health
        .iter()
        .map(|h| h.service)
        .collect::<HashSet<u32>>()
        .into_iter()
        .map(|id| {
            gaps(
                e.health
                    .iter()
                    .filter(|h| h.service == id)
                    .map(|h| h.header.seq),
            )
        })
        .sum();
    gaps(e.device_samples.iter().map(|s| s.header.seq))
        + gaps(e.sim_truth.iter().map(|s| s.header.seq))
        + gaps(e.torque_commands.iter().map(|s| s.header.seq))
        + gaps(e.control_states.iter().map(|s| s.header.seq))
        + gaps(e.policy_commands.iter().map(|s| s.header.seq))
        + health
}

#[cfg(test)]
pub(crate) mod tests;
