//! Master and slave on two machines, two machines on one: the master's device and the master's
//! half of the 4-channel law in a network namespace of their own under their own prefix, the
//! slave's device, half and the logger in the lab's, the two halves exchanging their arms'
//! states through the zenoh bridges over a user-space wire that delays every packet.
//!
//! The demonstration is recorded by the slave side's logger in the usual episode format, and
//! the learning pipeline's reader takes it for both models unchanged.

mod support;

use lab::netlab::WireSpec;
use lab::remote::{RemoteLink, RemoteRig, Role};
use models::dataset::{checked_states, sequence, ModelKind};
use rig::topology::Plan;
use shared::frames::{control_flags, ControlMode, ControlState};
use shared::Config;
use std::time::Duration;
use support::rig::Rig;
use support::wait_for_file;

const ANGLE_DEG: f64 = 30.0;
const TICKS: u64 = 12_000;

/// A split teleoperation of its own (see `support::rig`), the slave side recording `ticks`
/// device samples as `name` at 30 degrees.
fn split(name: &'static str, ticks: u64, link: RemoteLink) -> Rig {
    Rig::start("t", name, |config, episodes, dir, log| {
        let plan = Plan {
            mode: ControlMode::Teleoperation,
            seed: Some(1),
            angle: Some(ANGLE_DEG),
            out: Some(episodes),
            episode: Some((name, ticks)),
            model: None,
            view: false,
        };
        RemoteRig::start_teleop(config, &plan, link, dir, Some(log))
    })
}

/// The kernel's network counters of both namespaces, every 200 ms while the run lasts (bounded
/// at 150 s), stamped on `CLOCK_MONOTONIC` as the episode is: whether the transport lost or
/// retransmitted a packet where the link was lost (issue 29: the losses with the host on time).
struct TransportSampler {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    thread: std::thread::JoinHandle<Vec<(u64, Counters)>>,
}

type Counters = std::collections::BTreeMap<String, u64>;

/// The counters that tell a transport's own loss: retransmissions, loss probes, timeouts,
/// recoveries, drops and discards anywhere in the stack.
fn telling(name: &str) -> bool {
    [
        "Retrans", "Loss", "Drop", "Timeout", "Discard", "Recovery", "Reorder", "Probe", "Undo",
        "Prune", "Collapse", "Overflow", "Dsack", "DSACK", "Errors", "Window", "Delayed", "Quick",
    ]
    .iter()
    .any(|w| name.contains(w))
}

impl TransportSampler {
    fn start(namespaces: [String; 2]) -> Self {
        use shared::clock::Clock;
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = std::sync::Arc::clone(&stop);
        let thread = std::thread::spawn(move || {
            let clock = shared::clock::MonotonicClock::new();
            let mut samples = Vec::new();
            for _ in 0..750 {
                if flag.load(std::sync::atomic::Ordering::Relaxed) {
                    break;
                }
                let t = clock.now();
                let mut all = Counters::new();
                for (side, ns) in ["lab", "far"].iter().zip(&namespaces) {
                    // Each connection's congestion window and segments not yet acknowledged.
                    if let Ok(text) = lab::netlab::tcp_sockets(ns) {
                        for (i, sock) in
                            text.split("\n").filter(|l| l.contains("cwnd:")).enumerate()
                        {
                            for key in ["cwnd:", "unacked:"] {
                                if let Some(v) = sock
                                    .split_whitespace()
                                    .find_map(|w| w.strip_prefix(key))
                                    .and_then(|v| v.parse::<u64>().ok())
                                {
                                    all.insert(
                                        format!("{side}.sock{i}.{}", key.trim_end_matches(':')),
                                        v,
                                    );
                                }
                            }
                        }
                    }
                    if let Ok(c) = lab::netlab::kernel_counters(ns) {
                        all.extend(
                            c.into_iter()
                                .filter(|(n, _)| telling(n))
                                .map(|(n, v)| (format!("{side}.{n}"), v)),
                        );
                    }
                }
                samples.push((t, all));
                std::thread::sleep(Duration::from_millis(200));
            }
            samples
        });
        Self { stop, thread }
    }

    fn finish(self) -> Vec<(u64, Counters)> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.thread.join().unwrap_or_default()
    }
}

/// What changed between two samples: name → increase.
fn increases(before: &Counters, after: &Counters) -> Vec<(String, u64)> {
    after
        .iter()
        .filter_map(|(n, v)| {
            let d = v.saturating_sub(*before.get(n).unwrap_or(&0));
            (d > 0).then(|| (n.clone(), d))
        })
        .collect()
}

/// The counters' increases over the whole run and, for each loss (its first tick's stamp), over
/// the 200 ms samples around it (from the sample before it to the second after it).
fn transport_report(samples: &[(u64, Counters)], losses: &[(u64, &str)]) -> String {
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return "transport: no sample".into();
    };
    let mut out = format!(
        "transport over the run ({} samples): {:?}",
        samples.len(),
        increases(&first.1, &last.1)
    );
    let windows = |c: &Counters| -> Vec<(String, u64)> {
        c.iter()
            .filter(|(n, _)| n.contains(".sock"))
            .map(|(n, v)| (n.clone(), *v))
            .collect()
    };
    for (t0, whose) in losses {
        let i = samples.iter().rposition(|(t, _)| t <= t0).unwrap_or(0);
        let j = (i + 2).min(samples.len() - 1);
        out.push_str(&format!(
            "\n  loss at {:.3} s ({whose}): {:?}; windows before {:?}, after {:?}",
            (*t0 - first.0) as f64 / 1e9,
            increases(&samples[i].1, &samples[j].1)
                .into_iter()
                .filter(|(n, _)| !n.contains(".sock"))
                .collect::<Vec<_>>(),
            windows(&samples[i].1),
            windows(&samples[j].1)
        ));
    }
    // The connections' windows over the run, every second.
    for (t, c) in samples.iter().step_by(5) {
        out.push_str(&format!(
            "\n  {:.1} s: {:?}",
            (*t - first.0) as f64 / 1e9,
            windows(c)
        ));
    }
    out
}

/// Ticks from `from` (exclusive) to `to` in which no new report of the master arrived at the
/// slave: the master's values the slave's state carries (the last report's angle, velocity and
/// reaction, floats that change every report) did not change. Returns the longest such run.
fn master_silence(states: &[ControlState], from: usize, to: usize) -> usize {
    let same = |a: &ControlState, b: &ControlState| {
        a.master.angle == b.master.angle
            && a.master.velocity == b.master.velocity
            && a.master.reaction_torque == b.master.reaction_torque
    };
    let (mut longest, mut run) = (0, 0);
    for k in from.max(1)..to.min(states.len()) {
        run = if same(&states[k], &states[k - 1]) {
            run + 1
        } else {
            0
        };
        longest = longest.max(run);
    }
    longest
}

/// The wire's one-way delay and jitter in the demonstration.
const WIRE_DELAY: Duration = Duration::from_millis(10);
const WIRE_JITTER: Duration = Duration::from_millis(1);

/// The wire and the bridges are normal-priority processes: two witnesses at their priority, one
/// on each CPU, tell a stall of the host from a loss of the link's own.
fn link_witnesses() -> Vec<shared::witness::Witness> {
    support::witnesses_on_both_cpus_at(0, 150.0)
}

/// One loss of the link after first contact, as the slave side recorded it.
#[derive(Debug, Clone, Copy)]
struct Loss {
    /// Its first tick in the episode.
    tick: usize,
    /// Ticks it held.
    held: usize,
    /// Whether a witness shows the host stalled long enough to make it.
    host: bool,
}

impl Loss {
    fn whose(&self) -> &'static str {
        if self.host {
            "host"
        } else {
            "own"
        }
    }
}

/// The losses of the link from tick `first` on. A loss is the host's only when a witness was
/// late by half the stall it needs, at a moment where that stall must have been: the side went
/// safe after hearing nothing new for the 10 ms timeout and stayed safe `held` ticks, so frames
/// were `timeout + held` ms apart, of which the wire's jitter accounts for `2 × jitter`; the stall
/// lies between one wire delay (and the timeout) before the loss began and its end.
fn link_losses(
    states: &[ControlState],
    first: usize,
    records: &[shared::witness::Record],
    one_way: Duration,
) -> Vec<Loss> {
    const MS: u64 = 1_000_000;
    let timeout_ms = Config::default().control.remote.link_timeout_ms as u64;
    let jitter_ms = WIRE_JITTER.as_millis() as u64;
    let mut losses: Vec<Loss> = Vec::new();
    for (i, s) in states.iter().enumerate().skip(first) {
        if s.flags & control_flags::LINK_LOST == 0 {
            continue;
        }
        match losses.last_mut() {
            Some(last) if last.tick + last.held == i => last.held += 1,
            _ => losses.push(Loss {
                tick: i,
                held: 1,
                host: false,
            }),
        }
    }
    for l in &mut losses {
        let t0 = states[l.tick].header.stamp_ns;
        let stall = (timeout_ms + l.held as u64).saturating_sub(2 * jitter_ms) * MS;
        let from = t0.saturating_sub(one_way.as_nanos() as u64 + (timeout_ms + 2 * jitter_ms) * MS);
        let to = t0 + l.held as u64 * MS;
        l.host = records
            .iter()
            .any(|r| r.worst_lateness_during(from, to) >= stall / 2);
    }
    losses
}

/// The link's verdict over ticks `first..end` (first contact to the episode's end): no loss with
/// the host on time (the causes of the ones seen before, BBR's RTT probe and the initial window,
/// are gone with a loss-based congestion control and a larger initial window: `lab::netlab`),
/// and the host's own stalls, which a pass allows, cost at most 1 % of the ticks and end within
/// 100 ticks (a loss the episode's end cut off counts as ended).
fn losses_verdict(losses: &[Loss], first: usize, end: usize) -> Result<String, String> {
    const LONGEST_LOSS: usize = 100;
    let after = end - first;
    let held: usize = losses.iter().map(|l| l.held).sum();
    let own: Vec<(usize, usize)> = losses
        .iter()
        .filter(|l| !l.host)
        .map(|l| (l.tick, l.held))
        .collect();
    let host = losses.len() - own.len();
    let summary = format!(
        "link lost after it came up: {held} of {after} ticks, in {host} losses of the host's and {} \
         with the host on time; losses (tick, ticks held, whose): {:?}",
        own.len(),
        losses
            .iter()
            .map(|l| (l.tick, l.held, l.whose()))
            .collect::<Vec<_>>()
    );
    let mut failures = Vec::new();
    if !own.is_empty() {
        failures.push(format!(
            "the link was lost with the host on time (tick, ticks held): {own:?}"
        ));
    }
    if held * 100 > after {
        failures.push(format!("the link was lost for {held} of {after} ticks"));
    }
    for l in losses.iter().filter(|l| l.held > LONGEST_LOSS) {
        failures.push(format!(
            "the link, lost at tick {} ({}), stayed lost for {} ticks{}",
            l.tick,
            l.whose(),
            l.held,
            if l.tick + l.held == end {
                ", to the end of the run"
            } else {
                ""
            }
        ));
    }
    if failures.is_empty() {
        Ok(summary)
    } else {
        Err(format!("{}; {summary}", failures.join("; ")))
    }
}

/// For each loss (first tick, ticks held, whose): which way the link failed, and what the slave
/// side's bridge counted around it. A loss whose master reports stopped arriving at the slave for
/// longer than the timeout is the master-to-slave direction's; one through which they kept
/// arriving was the master saying it no longer heard the slave (the other direction). The
/// bridge's health (every 0.1 s) counts its sequence gaps (frames lost between the machines)
/// and its drops.
fn direction_report(
    states: &[ControlState],
    e: &logger::reader::Episode,
    losses: &[Loss],
) -> String {
    use shared::frames::service_id;
    let bridge: Vec<&shared::frames::Health> = e
        .health
        .iter()
        .filter(|h| h.service == service_id::BRIDGE)
        .collect();
    let at = |t: u64| {
        bridge
            .iter()
            .rev()
            .find(|h| h.header.stamp_ns <= t)
            .map(|h| (h.ticks, h.missed_ticks, h.faults))
    };
    let mut out = format!("directions of {} losses:", losses.len());
    for l in losses {
        let (tick, held, whose) = (l.tick, l.held, l.whose());
        let silent = master_silence(states, tick.saturating_sub(30), tick + held);
        let t0 = states[tick].header.stamp_ns;
        let t1 = states[(tick + held).min(states.len() - 1)].header.stamp_ns;
        out.push_str(&format!(
            "\n  tick {tick} (+{held}, {whose}): master reports silent at the slave for up to {silent} \
             ticks ({}); slave bridge (frames, gaps, drops) before {:?}, 0.2 s after {:?}",
            if silent >= 10 {
                "master to slave"
            } else {
                "slave to master: the master stopped hearing"
            },
            at(t0.saturating_sub(1)),
            at(t1 + 200_000_000)
        ));
    }
    out
}

/// Waits for the episode, stops both sides and returns the pipeline reader's states, once
/// control's no-skip verdict has been judged against `witnesses` with no hole
/// (`support::judged_whole`; none when the host was too noisy to judge or made a hole, and the
/// test runs again): a gap the host made is not the runtime's, and the pipeline's reader
/// refuses any gap.
fn finish(
    split: &mut Rig,
    witnesses: Vec<shared::witness::Witness>,
) -> (Option<Vec<ControlState>>, Vec<shared::witness::Record>) {
    let path = split.stop_when_recorded(Duration::from_secs(90));
    let records: Vec<_> = witnesses.into_iter().map(|w| w.finish()).collect();
    let e = logger::reader::read_episode(&path).unwrap();
    // Shown when the verdict fails: what each side's control and device said of their ticks.
    for line in split
        .log_text()
        .lines()
        .filter(|l| l.contains("control") || l.contains("device"))
    {
        println!("{line}");
    }
    // A hole the host made, which the verdict excuses, the pipeline's reader rightly refuses:
    // such a run is recorded again.
    if !support::judged_whole(&e, &records) {
        return (None, records);
    }
    let states = checked_states(&path).unwrap_or_else(|e| panic!("{e}\n{}", split.log_text()));
    (Some(states), records)
}

#[test]
fn a_demonstration_at_30_degrees_recorded_over_a_10_ms_link_draws_and_trains() {
    let _one = support::exclusive();
    support::until_judged(
        "a_demonstration_at_30_degrees_recorded_over_a_10_ms_link_draws_and_trains",
        |_| {
            let link = RemoteLink::Namespaces {
                wire: Some(WireSpec {
                    delay: WIRE_DELAY,
                    jitter: WIRE_JITTER,
                    loss: 0.0,
                    seed: 3,
                }),
                clock_offset_ns: 0,
            };
            let witnesses = link_witnesses();
            let control_witnesses = support::witnesses_on_both_cpus(150.0);
            let mut split = split("split", TICKS, link);
            let sampler = {
                let lab = split.rig().netlab.as_ref().unwrap();
                use lab::netlab::Side;
                eprintln!(
                    "TCP congestion control: lab {:?}, far {:?}",
                    lab.tcp_congestion(Side::Lab),
                    lab.tcp_congestion(Side::Far)
                );
                TransportSampler::start([lab.lab.clone(), lab.far.clone()])
            };
            let path = split.episode_path();
            assert!(
                wait_for_file(&path, Duration::from_secs(90)),
                "no episode\n{}",
                split.log_text()
            );
            let counts = split.rig().netlab.as_ref().unwrap().wire_counts();
            assert!(
                split.rig().running(Role::FarControl).is_some(),
                "the master side's control is gone"
            );
            let (states, control_records) = finish(&mut split, control_witnesses);
            let transport = sampler.finish();
            for line in split.log_text().lines().filter(|l| l.contains("frames (")) {
                eprintln!("{line}");
            }
            let states = states?;
            eprintln!("wire: {counts:?}");
            assert!(
                counts.delivered > 10_000,
                "the wire carried the run: {counts:?}"
            );

            // The pipeline's own reader: complete, no gap, nothing lost; sequences for both models.
            let config = Config::default();
            assert_eq!(states.len() as u64, TICKS);
            for kind in [ModelKind::TorqueReference, ModelKind::MasterCommand] {
                let s = sequence("split", &states, kind, &config, &path).unwrap();
                assert!(!s.inputs.is_empty(), "{kind:?}: no training steps");
            }

            // The two halves ran coupled: after the first contact, every tick in teleoperation.
            let first = states
                .iter()
                .position(|s| s.mode == ControlMode::Teleoperation as u32)
                .expect("the slave never heard the master");
            // Every witness of the host counts: the link's, and control's above the loops.
            let mut records: Vec<_> = witnesses.into_iter().map(|w| w.finish()).collect();
            records.extend(control_records);
            let losses = link_losses(&states, first, &records, WIRE_DELAY);
            let starts: Vec<(u64, &str)> = losses
                .iter()
                .map(|l| (states[l.tick].header.stamp_ns, l.whose()))
                .collect();
            eprintln!("{}", transport_report(&transport, &starts));
            let e = logger::reader::read_episode(&path).unwrap();
            eprintln!("{}", direction_report(&states, &e, &losses));
            match losses_verdict(&losses, first, states.len()) {
                Ok(summary) => eprintln!("{summary}"),
                Err(why) => panic!("{why}"),
            }
            // The master's angles the slave side recorded are the master's moving arm, not a copy of
            // the slave: they lead it.
            let lead = states[first..]
                .iter()
                .map(|s| (s.master.angle[1] - s.slave.angle[1]).abs())
                .fold(0.0f64, f64::max);
            assert!(
                lead > 1e-3,
                "the master's angle never differs from the slave's"
            );

            let mut world = Config::default();
            world.simulator.world.ruler_angle_deg = ANGLE_DEG;
            let drawn_mm = eval::episode_trace::outcome(&world, &e, 1).drawn_m * 1e3;
            eprintln!("drawn {drawn_mm:.1} mm over the split link");
            assert!(
                drawn_mm >= 20.0,
                "drew {drawn_mm:.1} mm\n{}",
                split.log_text()
            );
            Some(())
        },
    );
}

/// The link between the two sides cut for 1 s (the master side's bridge SIGSTOPped): both
/// sides go safe soon after (the slave in the lab's episode, the master in its own control
/// states), the slave's torque changes smoothly at both switches, and the coupling resumes.
#[test]
fn a_stopped_bridge_makes_both_sides_safe_and_the_link_resumes_without_a_jump() {
    use control::service::LINK_LOST_STATE;
    use nix::sys::signal::Signal;
    use shared::clock::{Clock, MonotonicClock};
    use shared::frames::{service_id, Health};
    use shared::ipc::{take_newest, Ipc, CONTROL_STATE, HEALTH};

    let _one = support::exclusive();
    support::until_judged(
        "a_stopped_bridge_makes_both_sides_safe_and_the_link_resumes_without_a_jump",
        |_| {
            let link = RemoteLink::Namespaces {
                wire: None,
                clock_offset_ns: 0,
            };
            let control_witnesses = support::witnesses_on_both_cpus(150.0);
            let witnesses = link_witnesses();
            let mut split = split("cut", 9000, link);
            let rig = split.rig();
            let clock = MonotonicClock::new();
            let far = Ipc::open(&rig.far_prefix, "cut-watch").unwrap();
            let far_states = far.newest(CONTROL_STATE).unwrap();
            let far_health = far.recording(HEALTH).unwrap();
            let mut named_in_health = false;
            std::thread::sleep(Duration::from_secs(4));
            let stopped_at = clock.now();
            rig.signal(Role::FarBridge, Signal::SIGSTOP).unwrap();
            let mut master_safe_at = None;
            while clock.now() < stopped_at + 1_000_000_000 {
                while let Ok(Some(h)) = far_health.receive() {
                    let h: Health = *h.payload();
                    named_in_health |=
                        h.service == service_id::CONTROL && h.state == LINK_LOST_STATE;
                }
                if let Some(s) = take_newest(&far_states) {
                    if s.flags & control_flags::LINK_LOST != 0 && master_safe_at.is_none() {
                        master_safe_at = Some(s.header.stamp_ns);
                    }
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            let resumed_at = clock.now();
            rig.signal(Role::FarBridge, Signal::SIGCONT).unwrap();
            assert!(
                named_in_health,
                "the master side's control never said in its health that the link was lost"
            );
            assert_eq!(
                control::service::describe_mode(LINK_LOST_STATE),
                "link lost (slave holds, master floats)"
            );
            drop(far_health);
            drop(far_states);
            drop(far);
            let (states, control_records) = finish(&mut split, control_witnesses);
            let states = states?;

            const MS: u64 = 1_000_000;
            let lost = |s: &shared::frames::ControlState| s.flags & control_flags::LINK_LOST != 0;
            let slave_safe_at = states
                .iter()
                .find(|s| s.header.stamp_ns >= stopped_at && lost(s))
                .map(|s| s.header.stamp_ns)
                .expect("the slave side never went safe");
            let master_safe_at = master_safe_at.expect("the master side never went safe");
            eprintln!(
                "safe after the stop: slave {:.1} ms, master {:.1} ms",
                (slave_safe_at - stopped_at) as f64 / 1e6,
                master_safe_at.saturating_sub(stopped_at) as f64 / 1e6
            );
            // The timeout is 10 ms; a generous bound for the host's scheduling of three processes.
            assert!(slave_safe_at - stopped_at < 200 * MS);
            assert!(master_safe_at.saturating_sub(stopped_at) < 200 * MS);
            let back = states
                .iter()
                .find(|s| s.header.stamp_ns > resumed_at && !lost(s))
                .map(|s| s.header.stamp_ns)
                .expect("the slave side never resumed");
            assert!(
                back - resumed_at < 1000 * MS,
                "resumed after {} ms",
                (back - resumed_at) / MS
            );
            // Smooth: the slave's motor torque steps at the switches no more than twice the largest
            // step of the coupled run before the cut.
            let step = |w: &[shared::frames::ControlState]| {
                (0..3)
                    .map(|j| (w[1].slave.motor_torque[j] - w[0].slave.motor_torque[j]).abs())
                    .fold(0.0f64, f64::max)
            };
            let first = states
                .iter()
                .position(|s| s.mode == ControlMode::Teleoperation as u32)
                .unwrap();
            // The negative control of the link's verdict: a bridge stopped by hand, the host on
            // time, is a loss of the link's own, and the verdict fails naming it.
            let mut records: Vec<_> = witnesses.into_iter().map(|w| w.finish()).collect();
            records.extend(control_records);
            let losses = link_losses(&states, first, &records, Duration::ZERO);
            let at_stop = losses
                .iter()
                .find(|l| states[l.tick].header.stamp_ns >= stopped_at)
                .expect("a loss at the stop");
            assert!(
                !at_stop.host && at_stop.held >= 900,
                "the stop is the link's own loss of about 1 s: {at_stop:?}"
            );
            let why = losses_verdict(&losses, first, states.len())
                .expect_err("the link's verdict fails on a stopped bridge");
            assert!(
                why.starts_with("the link was lost with the host on time")
                    && why.contains(&format!("({}, {})", at_stop.tick, at_stop.held)),
                "{why}"
            );
            eprintln!("the link's verdict on the stopped bridge: {why}");
            let coupled = states[first + 200..]
                .windows(2)
                .filter(|w| w[1].header.stamp_ns < stopped_at)
                .map(step)
                .fold(0.0f64, f64::max);
            let switching = states
                .windows(2)
                .filter(|w| {
                    let t = w[1].header.stamp_ns;
                    (stopped_at..stopped_at + 300 * MS).contains(&t)
                        || (resumed_at..resumed_at + 1300 * MS).contains(&t)
                })
                .map(step)
                .fold(0.0f64, f64::max);
            eprintln!(
            "largest slave torque step: {switching:.4} N·m at the switches, {coupled:.4} coupled"
        );
            assert!(switching <= 2.0 * coupled.max(1e-3));
            Some(())
        },
    );
}
