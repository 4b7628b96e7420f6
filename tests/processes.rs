//! The real processes over iceoryx2: a recorded demonstration end to end, the device's command
//! watchdog when control is killed or stopped, the fast path and its fallback to events, and a
//! killed logger not disturbing the control loop. Every timing claim is judged against a
//! timing witness running beside the services (`shared::witness`).

mod support;

use nix::sys::signal::Signal;
use rig::process::Service;
use shared::frames::{device_status, service_id, DeviceSample, LoopProfile, TorqueCommand};
use shared::ipc::{COMMAND_TO_DEVICE, CONTROL_STATE, DEVICE_SAMPLE, LOOP_PROFILE};
use shared::Config;
use std::collections::{HashMap, HashSet};
use std::time::Duration;
use support::{drain_for, wait_for_file, Bench};

#[test]
fn a_recorded_teleoperation_episode_is_complete_and_draws_along_the_ruler() {
    let _one = support::exclusive();
    let e = support::until_judged("a recorded teleoperation episode", |_| {
        // Pinned, with a witness above each loop on its CPU: a sample control skipped is excused
        // only by a witness late by half as long around it (`support::judged_no_skip`).
        let mut bench = Bench::pinned("record");
        let witnesses = support::pinned_witnesses(60.0);
        let episodes = bench.episodes();
        let out = episodes.display().to_string();
        bench.start(
            Service::Logger,
            &["--out", &out, "--episode", "demo30", "--ticks", "10000"],
        );
        bench.start(Service::Control, &["--mode", "teleop"]);
        bench.wait_ready(&[service_id::LOGGER, service_id::CONTROL]);
        bench.start(Service::Device, &["--angle", "30", "--seed", "1"]);
        let path = episodes.join("demo30.mcap");
        assert!(
            wait_for_file(&path, Duration::from_secs(30)),
            "no episode\n{}",
            bench.log_text()
        );
        // Stop everything with SIGTERM; each must exit cleanly.
        for i in (0..3).rev() {
            assert!(
                bench.stop(i),
                "service {i} did not exit cleanly\n{}",
                bench.log_text()
            );
        }
        let e = logger::reader::read_episode(&path).unwrap();
        assert!(e.truncated.is_none(), "{:?}", e.truncated);
        assert_eq!(e.device_samples.len(), 10_000);
        let (device_cpu, control_cpu) = witnesses.finish();
        support::judged_no_skip(&e, &[device_cpu, control_cpu]).then_some(e)
    });
    // No sequence gap on any 1 kHz topic.
    for (name, seqs) in [
        (
            "device",
            e.device_samples
                .iter()
                .map(|f| f.header.seq)
                .collect::<Vec<_>>(),
        ),
        (
            "state",
            e.control_states.iter().map(|f| f.header.seq).collect(),
        ),
        (
            "command",
            e.torque_commands.iter().map(|f| f.header.seq).collect(),
        ),
        ("truth", e.sim_truth.iter().map(|f| f.header.seq).collect()),
    ] {
        assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "gap in {name}");
    }
    // Every control state answers a recorded sample, with the torque command of the same tick.
    let samples: HashMap<u64, &DeviceSample> =
        e.device_samples.iter().map(|s| (s.header.seq, s)).collect();
    let commands: HashMap<u64, &TorqueCommand> = e
        .torque_commands
        .iter()
        .map(|c| (c.header.seq, c))
        .collect();
    for s in &e.control_states {
        let sample = samples
            .get(&s.sample_seq)
            .expect("state answers a recorded sample");
        assert_eq!(s.master.angle, sample.master_angle);
        let c = commands
            .get(&s.header.seq)
            .expect("command of the same tick");
        assert_eq!(c.sample_seq, s.sample_seq);
        assert_eq!(c.slave_torque, s.slave.motor_torque);
    }
    let summary = e.summary.expect("summary");
    assert_eq!(summary["lost_total"], "0");
    // The pencil drew along the ruler.
    let mut world = Config::default().simulator.world;
    world.ruler_angle_deg = 30.0;
    let drawn = device::sim::edge::drawn_length(
        &world,
        e.sim_truth
            .iter()
            .map(|t| (t.pencil_tip, t.pencil_on_paper != 0)),
    );
    assert!(drawn >= 0.02, "drew {:.1} mm", drawn * 1e3);
}

#[test]
fn device_zeroes_torque_within_3_ticks_of_control_dying_and_resumes_after_restart() {
    let _one = support::exclusive();
    support::until_judged(
        "device_zeroes_torque_within_3_ticks_of_control_dying_and_resumes_after_restart",
        |_| control_kill_run(),
    );
}

/// One run of [`device_zeroes_torque_within_3_ticks_of_control_dying_and_resumes_after_restart`]: `None` when the witnesses saw a host too noisy to judge it.
fn control_kill_run() -> Option<()> {
    // Pinned, for witnesses on both loops' CPUs after the restart.
    let mut bench = Bench::pinned("control-kill");
    let control = bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::CONTROL]);
    bench.start(Service::Device, &["--angle", "30"]);
    bench.wait_ready(&[service_id::DEVICE]);
    let samples = bench.ipc.recording(DEVICE_SAMPLE).unwrap();
    // The commands as the device gets them (the loop's hop): the observers' copy goes out just
    // after, so a kill between the two sends would leave the last applied command unseen there.
    let commands = bench.ipc.recording(COMMAND_TO_DEVICE).unwrap();
    drain_for(&samples, Duration::from_millis(500));
    // Control's commands up to the kill: those drained just before it and those still queued
    // after (none may come between the drain and the signal when the host is slow).
    let before = drain_for(&commands, Duration::from_millis(1));

    bench.running[control].signal(Signal::SIGKILL).unwrap();
    bench.running[control]
        .wait_timeout(Duration::from_secs(5))
        .expect("control died");
    let after = drain_for(&samples, Duration::from_millis(500));
    let last_answered = before
        .iter()
        .chain(&drain_for(&commands, Duration::from_millis(1)))
        .map(|c| c.sample_seq)
        .max()
        .expect("control answered before it died");
    // Sample k+1 reports the torque applied during tick k: after the last answered tick k0
    // the device may apply that command for ticks k0+1 and k0+2, then must apply zero. A
    // stale command before k0 is a control the host held up before the kill, which answered
    // again (one quiet run of 20 Dec: zero torque for a while, then control's commands, then the
    // kill): the zero that counts is the first after the last answered sample.
    let stale_before = after
        .iter()
        .filter(|s| s.header.seq <= last_answered && s.status & device_status::COMMAND_STALE != 0)
        .count();
    let first_zero = after
        .iter()
        .find(|s| s.header.seq > last_answered && s.status & device_status::COMMAND_STALE != 0)
        .expect("the device noticed control is gone");
    println!(
        "last command for sample {last_answered}; zero torque from sample {} on; {stale_before} samples stale before the last command",
        first_zero.header.seq
    );
    assert!(
        first_zero.header.seq <= last_answered + 4,
        "zero torque only from tick {} after the last command for tick {last_answered}",
        first_zero.header.seq - 1
    );
    for s in after
        .iter()
        .filter(|s| s.header.seq >= first_zero.header.seq)
    {
        assert_eq!(
            s.applied_slave_torque, [0.0; 3],
            "tick {} (zero from {}, last command for {last_answered})",
            s.header.seq, first_zero.header.seq
        );
        assert_eq!(s.applied_master_torque, [0.0; 3]);
    }

    // Restart control: it cleans the dead node's resources and the device applies its
    // commands again.
    bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::CONTROL]);
    let witnesses = support::pinned_witnesses(2.0);
    let resumed = drain_for(&samples, Duration::from_millis(500));
    let (record, control_record) = witnesses.finish();
    if let Err(why) = support::host_quiet_overall(&[&record, &control_record]) {
        println!("{why}");
        return None;
    }
    // From control's first command on, every tick applies one. Judged against witnesses on
    // both loops' CPUs one priority above them (a sample crosses both): a tick without control's
    // command is the runtime's fault only if the host was on time around it on both (one
    // unpinned witness left 5 of 27 such ticks in 433 unexcused on a late host, 20 Dec).
    let first = resumed
        .iter()
        .position(|s| s.status & device_status::TORQUE_APPLIED != 0)
        .expect("the device applies the restarted control's commands");
    let answered = &resumed[first..];
    let (own, unapplied) = support::own_shortfalls(
        &[&record, &control_record],
        answered
            .iter()
            .filter(|s| s.status & device_status::TORQUE_APPLIED == 0)
            .map(|s| (s.header.stamp_ns - 2_000_000, s.header.stamp_ns)),
    );
    assert!(
        answered.len() >= 100,
        "{} samples after the restart",
        answered.len()
    );
    assert!(
        own * 100 <= answered.len(),
        "{unapplied} of {} ticks after control's first command without one, {own} of them while the witness was on time",
        answered.len()
    );
    assert!(
        shared::ipc::clean_dead_nodes(&bench.prefix).unwrap() == 0,
        "dead nodes left behind"
    );
    Some(())
}

#[test]
fn a_stopped_control_leaves_the_device_at_1_khz_with_zero_torque_and_resumes_after_sigcont() {
    let _one = support::exclusive();
    support::until_judged(
        "a_stopped_control_leaves_the_device_at_1_khz_with_zero_torque_and_resumes_after_sigcont",
        |_| control_stop_run(),
    );
}

/// One run of [`a_stopped_control_leaves_the_device_at_1_khz_with_zero_torque_and_resumes_after_sigcont`]: `None` when the witnesses saw a host too noisy to judge it.
fn control_stop_run() -> Option<()> {
    // Pinned, with a witness on each loop's CPU one priority above it (an unpinned witness on the
    // other CPU kept 3990 of 4001 deadlines where the device kept 3527, on a late host, 20 Dec).
    let mut bench = Bench::pinned("control-stop");
    let control = bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::CONTROL]);
    bench.start(Service::Device, &["--angle", "30"]);
    bench.wait_ready(&[service_id::DEVICE]);
    let samples = bench.ipc.recording(DEVICE_SAMPLE).unwrap();
    // As the device gets them (see the kill test).
    let commands = bench.ipc.recording(COMMAND_TO_DEVICE).unwrap();
    let profiles = bench.ipc.recording(LOOP_PROFILE).unwrap();
    let witnesses = support::pinned_witnesses(12.0);
    drain_for(&samples, Duration::from_millis(500));
    // Control's commands up to the stop: those drained just before it and those still queued
    // after.
    let before = drain_for(&commands, Duration::from_millis(1));

    let clock = shared::clock::MonotonicClock::new();
    use shared::clock::Clock;
    let stopped_at = clock.now();
    bench.running[control].signal(Signal::SIGSTOP).unwrap();
    drain_for(&profiles, Duration::from_millis(1));
    let during = drain_for(&samples, Duration::from_secs(4));
    let profiles_during = drain_for(&profiles, Duration::from_millis(1));
    let last_answered = before
        .iter()
        .chain(&drain_for(&commands, Duration::from_millis(1)))
        .map(|c| c.sample_seq)
        .max()
        .expect("control answered before it stopped");
    let continued_at = clock.now();
    bench.running[control].signal(Signal::SIGCONT).unwrap();
    let after = drain_for(&samples, Duration::from_millis(1500));
    let (record, control_record) = witnesses.finish();
    if let Err(why) = support::host_quiet_overall(&[&record, &control_record]) {
        println!("{why}");
        return None;
    }

    // The device kept its own clock throughout the stop: judged from its deadlines against the
    // witness loop one priority above it in the same run.
    let ticks = support::device_ticks(&during);
    let period = 1_000_000;
    let verdict =
        shared::witness::judge_loop(&record, &ticks, period, stopped_at, continued_at - period);
    println!(
        "device ticks during the 4 s stop: {}, {} skipped, {} of them excused by the witness ({}; witness lateness {}; control CPU's witness {})",
        verdict.describe(),
        verdict.skipped,
        verdict.excused,
        record.granted,
        shared::timing::format_us(&record.lateness()),
        shared::timing::format_us(&control_record.lateness())
    );
    assert!(
        verdict.kept(0.95),
        "the device slowed while control was stopped: {}",
        verdict.describe()
    );
    // A control silent that long is not waited for: the device's wait for the command (its
    // budget is 0.7 ms of each tick) is a single look once the stop is 0.5 s old.
    let settled = stopped_at + 500_000_000;
    let waits: Vec<u64> = profiles_during
        .iter()
        .filter(|p| p.service == service_id::DEVICE && p.header.stamp_ns > settled)
        .map(|p| p.parts[2].median_ns)
        .collect();
    println!("the device's median wait for the command during the stop, per report: {waits:?} ns");
    assert!(
        waits.len() >= 5,
        "{} device profiles during the stop",
        waits.len()
    );
    let waited = waits.iter().filter(|w| **w > 100_000).count();
    assert_eq!(
        waited, 0,
        "the device still waited for a stopped control: medians {waits:?} ns"
    );
    // Zero torque from the third tick after control's last command to the end of the stop.
    let stale_from = last_answered + 4;
    let held: Vec<_> = during
        .iter()
        .filter(|s| s.header.seq >= stale_from)
        .collect();
    assert!(
        held.len() > 3000,
        "{} samples after the last command",
        held.len()
    );
    for s in held {
        assert_eq!(s.applied_slave_torque, [0.0; 3], "tick {}", s.header.seq);
        assert_eq!(s.applied_master_torque, [0.0; 3], "tick {}", s.header.seq);
        assert!(s.status & device_status::COMMAND_STALE != 0);
    }
    // After SIGCONT control answers again and the device applies its commands.
    let applied = after
        .iter()
        .skip(500)
        .filter(|s| s.status & device_status::TORQUE_APPLIED != 0)
        .count();
    assert!(
        applied * 10 >= (after.len() - 500) * 9,
        "only {applied} of the last {} samples applied control's commands after SIGCONT",
        after.len() - 500
    );
    Some(())
}

#[test]
fn the_fast_path_answers_by_polling_and_falls_back_to_events_when_a_sample_is_late() {
    let _one = support::exclusive();
    support::until_judged("the fast path", |_| fast_path_run());
}

/// One run of [`the_fast_path_answers_by_polling_and_falls_back_to_events_when_a_sample_is_late`]:
/// `None` when the witnesses saw a host too noisy to judge it.
fn fast_path_run() -> Option<()> {
    use shared::clock::Clock;
    let mut bench =
        Bench::with_runtime("spin", "wait = \"spin\"\ndevice_cpu = 1\ncontrol_cpu = 0\n");
    let control = bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::CONTROL]);
    let device = bench.start(Service::Device, &["--angle", "30"]);
    bench.wait_ready(&[service_id::DEVICE]);
    let profiles = bench.ipc.recording(LOOP_PROFILE).unwrap();
    let samples = bench.ipc.recording(DEVICE_SAMPLE).unwrap();
    let newest_control = |frames: &[LoopProfile]| {
        *frames
            .iter()
            .rev()
            .find(|p| p.service == service_id::CONTROL)
            .expect("control publishes its loop profile")
    };
    // One second after the start-up, judged against witnesses on both loops' CPUs one priority
    // above the loops (so control's spin cannot delay them): control falls back to events when
    // the sample is not there in its poll window, which only a late host makes happen. Quiet,
    // control polled 1000-1007 ticks of that second and fell back 0-3 times (21 Dec); a host
    // late for more than 2 % of the witnesses' deadlines is not judged; otherwise the fallbacks
    // may exceed the witnesses' late wake-ups by at most 2 % of the ticks. (Before issue 29
    // any number of fallbacks passed while the witnesses were late as often, and one polled tick
    // was enough.)
    let start = newest_control(&drain_for(&profiles, Duration::from_millis(500)));
    let witnesses = support::pinned_witnesses(3.0);
    let from = shared::clock::MonotonicClock::new().now();
    let before = newest_control(&drain_for(&profiles, Duration::from_millis(1000)));
    let to = shared::clock::MonotonicClock::new().now();
    let (device_record, control_record) = witnesses.finish();
    drain_for(&samples, Duration::from_millis(1));
    assert_eq!(before.wait, shared::frames::wait_kind::SPIN);
    let polled = before.fast_ticks - start.fast_ticks;
    let evented = before.event_ticks - start.event_ticks;
    let host_late = device_record.late(shared::witness::LATE_NS)
        + control_record.late(shared::witness::LATE_NS);
    println!(
        "steady second: {polled} ticks polled, {evented} through events; witnesses late over 300 us: {host_late}"
    );
    if let Err(why) = support::host_quiet_enough(&[&device_record, &control_record], from, to) {
        println!("{why}");
        return None;
    }
    assert!(
        evented.saturating_sub(host_late as u64) * 50 <= polled + evented,
        "control answered {polled} ticks by polling, {evented} through events, while the witnesses woke {host_late} times more than 300 us late"
    );

    // The device stops for 100 ms: the sample control polls for does not come, it falls back
    // to the event path, is woken by the first sample after SIGCONT and polls again after it.
    bench.running[device].signal(Signal::SIGSTOP).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    bench.running[device].signal(Signal::SIGCONT).unwrap();
    // Witnesses on the loops' CPUs (the loops are pinned; an unpinned witness excused 44 of
    // 636 unanswered samples too few on a late host, 20 Dec).
    let witnesses = support::pinned_witnesses(3.0);
    let from = shared::clock::MonotonicClock::new().now();
    let after = newest_control(&drain_for(&profiles, Duration::from_millis(1500)));
    let to = shared::clock::MonotonicClock::new().now();
    let resumed = drain_for(&samples, Duration::from_millis(1));
    let (device_after, control_after) = witnesses.finish();
    if let Err(why) = support::host_quiet_enough(&[&device_after, &control_after], from, to) {
        println!("{why}");
        return None;
    }
    let fell_back = after.event_ticks - before.event_ticks;
    let polled = after.fast_ticks - before.fast_ticks;
    println!("after the stop: {fell_back} ticks through events, {polled} by polling");
    assert!(
        fell_back >= 1,
        "control did not fall back to the event path"
    );
    // A control stuck on the event path would poll none; on a late host every sample that
    // comes after control's poll window falls back once more, so more polled than fell back is
    // what shows the return (on a quiet host it is over 100 to 1).
    assert!(
        polled > fell_back,
        "control did not return to the fast path: {polled} ticks polled, {fell_back} through events"
    );
    // Every sample after the fallback is answered in time, but those a witness excuses and a
    // few of control's own. Sample k+1 says whether the answer to sample k came within the
    // device's wait: the shortfall spans that wait from sample k's stamp, as the fault matrix
    // judges it (`lab::faults::verdict`), so a witness late by half the wait excuses it. (Until
    // 23 Dec this test took the 2 ms before sample k+1, which only a witness 1 ms late could
    // excuse: a 0.4-1 ms stall of the host failed it, 8 of 1499 samples with 1.13 % of the
    // witnesses' deadlines late.)
    let first = resumed
        .iter()
        .position(|s| s.round_trip_ns > 0)
        .expect("control answers after SIGCONT");
    let wait = (1_000_000.0 * shared::config::DeviceConfig::default().command_wait_fraction) as u64;
    let (own, unanswered) = support::own_shortfalls(
        &[&device_after, &control_after],
        resumed[first..]
            .windows(2)
            .filter(|w| w[1].header.seq == w[0].header.seq + 1 && w[1].round_trip_ns == 0)
            .map(|w| (w[0].header.stamp_ns, w[0].header.stamp_ns + wait)),
    );
    println!(
        "after the fallback: {unanswered} of {} samples answered late, {own} of them with the witnesses on time",
        resumed.len()
    );
    // At most 5 per 1000 of control's own, as the fault matrix allows it (quiet runs here
    // leave 0-1 of about 1500).
    assert!(
        own * 1000 <= resumed.len() * lab::faults::verdict::CONTROL_LATE_PER_MILLE as usize,
        "{unanswered} of {} samples unanswered after the fallback, {own} not excused by the witnesses",
        resumed.len()
    );
    assert!(bench.stop(device) && bench.stop(control));
    Some(())
}

#[test]
fn killing_the_logger_neither_blocks_nor_slows_the_control_loop() {
    let _one = support::exclusive();
    support::until_judged(
        "killing_the_logger_neither_blocks_nor_slows_the_control_loop",
        |_| logger_kill_run(),
    );
}

/// One run of [`killing_the_logger_neither_blocks_nor_slows_the_control_loop`]: `None` when the witnesses saw a host too noisy to judge it.
fn logger_kill_run() -> Option<()> {
    // Pinned, with a witness on each loop's CPU: a stale tick crosses both CPUs.
    let mut bench = Bench::pinned("logger-kill");
    let out = bench.episodes().display().to_string();
    let logger = bench.start(Service::Logger, &["--out", &out, "--episode", "long"]);
    bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::LOGGER, service_id::CONTROL]);
    bench.start(Service::Device, &["--angle", "30"]);
    bench.wait_ready(&[service_id::DEVICE]);
    let states = bench.ipc.recording(CONTROL_STATE).unwrap();
    let samples = bench.ipc.recording(DEVICE_SAMPLE).unwrap();
    let witnesses = support::pinned_witnesses(8.0);
    drain_for(&states, Duration::from_millis(300));
    drain_for(&samples, Duration::from_millis(1));

    let clock = shared::clock::MonotonicClock::new();
    use shared::clock::Clock;
    let killed_at = clock.now();
    bench.running[logger].signal(Signal::SIGKILL).unwrap();
    bench.running[logger]
        .wait_timeout(Duration::from_secs(5))
        .expect("logger died");
    let after_states = drain_for(&states, Duration::from_secs(3));
    let after_samples = drain_for(&samples, Duration::from_millis(1));
    let until = clock.now();
    let (record, control_record) = witnesses.finish();
    if let Err(why) = support::host_quiet_overall(&[&record, &control_record]) {
        println!("{why}");
        return None;
    }
    let period = 1_000_000;

    // Every timing claim is judged against the witness of this run: a shortfall the witness
    // also saw (the host was late) is excused, one it did not see is the runtime's.
    // The device kept its clock ...
    assert!(after_samples
        .windows(2)
        .all(|w| w[1].header.seq == w[0].header.seq + 1));
    let ticks = support::device_ticks(&after_samples);
    let verdict = shared::witness::judge_loop(&record, &ticks, period, killed_at, until - period);
    assert!(
        verdict.kept(0.95),
        "the device slowed after the logger died: {}",
        verdict.describe()
    );
    // ... and control answered every sample in time ...
    let answered: HashSet<u64> = after_states.iter().map(|s| s.sample_seq).collect();
    let (own, all) = support::own_shortfalls(
        &[&record, &control_record],
        after_samples
            .iter()
            .filter(|s| !answered.contains(&s.header.seq))
            .map(|s| (s.header.stamp_ns, s.header.stamp_ns + period)),
    );
    let (own_stale, stale) = support::own_shortfalls(
        &[&record, &control_record],
        after_samples
            .iter()
            .filter(|s| s.status & device_status::COMMAND_STALE != 0)
            .map(|s| (s.header.stamp_ns - 2 * period, s.header.stamp_ns)),
    );
    println!(
        "after the logger died: device {}, control missed {all} samples ({own} its own), {stale} stale ticks ({own_stale} its own); witness {}",
        verdict.describe(),
        shared::timing::format_us(&record.lateness())
    );
    assert!(
        own * 200 <= after_samples.len(),
        "control missed {own} of {} samples while the witness was on time",
        after_samples.len()
    );
    assert!(
        own_stale <= 3,
        "{own_stale} ticks without a fresh command while the witness was on time"
    );
    // ... and was never blocked: no pause of 20 ms between consecutive control states that
    // the witness does not share.
    let (own_pauses, pauses) = support::own_shortfalls(
        &[&record, &control_record],
        after_states
            .windows(2)
            .filter(|w| w[1].header.stamp_ns - w[0].header.stamp_ns >= 20_000_000)
            .map(|w| (w[0].header.stamp_ns, w[1].header.stamp_ns)),
    );
    assert_eq!(
        own_pauses, 0,
        "control paused 20 ms or more {pauses} times, {own_pauses} of them while the witness was on time"
    );
    // The episode cut short reads back to its last complete chunk.
    let part = bench.episodes().join("long.mcap.part");
    let e = logger::reader::read_episode(&part).unwrap();
    assert!(e.truncated.is_some() || e.summary.is_none());
    assert!(!e.control_states.is_empty());
    Some(())
}

#[test]
fn episodes_start_and_stop_on_request_and_sigterm_closes_the_open_one_with_every_frame() {
    let _one = support::exclusive();
    let mut bench = Bench::new("episodes");
    let out = bench.episodes().display().to_string();
    let logger = bench.start(Service::Logger, &["--out", &out]);
    bench.start(Service::Control, &["--mode", "teleop"]);
    bench.wait_ready(&[service_id::LOGGER, service_id::CONTROL]);
    let device = bench.start(Service::Device, &["--angle", "0"]);
    bench.wait_ready(&[service_id::DEVICE]);
    let samples = bench.ipc.recording(DEVICE_SAMPLE).unwrap();

    let start = |name: &str| cli::episode::EpisodeCommand::Start {
        name: name.into(),
        ticks: 0,
    };
    let clock = shared::clock::MonotonicClock::new();
    use shared::clock::Clock;
    assert_eq!(
        cli::episode::run(start("first"), &bench.prefix).unwrap(),
        std::process::ExitCode::SUCCESS
    );
    // `episode start` and `stop` return once the logger's health confirms them.
    let recording_from = clock.now();
    std::thread::sleep(Duration::from_millis(800));
    let recording_to = clock.now();
    assert_eq!(
        cli::episode::run(cli::episode::EpisodeCommand::Stop, &bench.prefix).unwrap(),
        std::process::ExitCode::SUCCESS
    );
    let stopped = clock.now();
    assert_eq!(
        cli::episode::run(start("second"), &bench.prefix).unwrap(),
        std::process::ExitCode::SUCCESS
    );
    std::thread::sleep(Duration::from_millis(500));
    // Stop the device first: the last sample it published must be in the episode.
    assert!(bench.stop(device));
    let published = drain_for(&samples, Duration::from_millis(100));
    let last_published = published.last().expect("samples were published").header.seq;
    std::thread::sleep(Duration::from_millis(100));
    assert!(bench.stop(logger), "logger did not exit cleanly on SIGTERM");

    let first = logger::reader::read_episode(&bench.episodes().join("first.mcap")).unwrap();
    // Every sample the device published while the episode was confirmed open is in it, in
    // order without a gap, and nothing published after the stop was confirmed.
    let first_seqs: Vec<u64> = first.device_samples.iter().map(|s| s.header.seq).collect();
    assert!(
        first_seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "gap in the first episode"
    );
    let must: Vec<u64> = published
        .iter()
        .filter(|s| s.header.stamp_ns >= recording_from && s.header.stamp_ns < recording_to)
        .map(|s| s.header.seq)
        .collect();
    assert!(
        !must.is_empty(),
        "the device published nothing while recording"
    );
    assert!(
        must.iter().all(|q| first_seqs.binary_search(q).is_ok()),
        "the first episode ({} samples, {:?}..{:?}) lacks samples {:?}..{:?} published while it was open",
        first_seqs.len(),
        first_seqs.first(),
        first_seqs.last(),
        must.first(),
        must.last()
    );
    assert!(
        first
            .device_samples
            .iter()
            .all(|s| s.header.stamp_ns < stopped),
        "the first episode holds samples from after its stop"
    );
    assert_eq!(first.summary.as_ref().unwrap()["lost_total"], "0");
    let second = logger::reader::read_episode(&bench.episodes().join("second.mcap")).unwrap();
    assert!(
        second.truncated.is_none() && second.summary.is_some(),
        "SIGTERM must finish the file"
    );
    assert_eq!(
        second.device_samples.last().unwrap().header.seq,
        last_published
    );
    let seqs: Vec<u64> = second.device_samples.iter().map(|s| s.header.seq).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "gap in the second episode"
    );
    // The two episodes do not overlap and nothing between them was recorded twice.
    assert!(first.device_samples.last().unwrap().header.seq < second.device_samples[0].header.seq);
    // No .part file is left: both were finished.
    let parts = std::fs::read_dir(bench.episodes())
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "part")
        })
        .count();
    assert_eq!(parts, 0);
}

#[test]
fn record_writes_one_complete_episode_per_demonstration() {
    let _one = support::exclusive();
    let bench = Bench::new("record-cmd");
    let args = cli::record::RecordArgs {
        angles: vec![45.0],
        seconds: 1.5,
        out: bench.episodes(),
        seed: 7,
        count: 2,
        fast: false,
        verbose: false,
    };
    let code = cli::record::run(&args, &Config::default(), &bench.prefix, None).unwrap();
    // 1.5 s is still step 1 of the demonstration: nothing drawn, so record reports failure.
    assert_eq!(code, std::process::ExitCode::from(cli::EXIT_FAILURE));
    for seed in [7, 8] {
        let path = bench.episodes().join(format!("demo_45deg_seed{seed}.mcap"));
        let e = logger::reader::read_episode(&path).unwrap_or_else(|err| panic!("{err}"));
        assert_eq!(e.device_samples.len(), 1500, "{}", path.display());
        assert_eq!(
            e.device_samples[0].header.seq, 0,
            "the episode starts with the demonstration"
        );
        // Control answered the demonstration (a generous bound: the exact "no sample skipped"
        // claim is judged against witnesses in
        // `a_recorded_teleoperation_episode_is_complete_and_draws_along_the_ruler`).
        assert!(
            e.control_states.len() >= 1350,
            "{} control states for 1500 samples",
            e.control_states.len()
        );
        // The services' logs beside it.
        let log = std::fs::read_to_string(path.with_extension("log")).unwrap();
        assert!(log.contains("device: ticks "), "{log}");
    }
    // A second run into the same directory refuses to overwrite.
    assert!(cli::record::run(&args, &Config::default(), &bench.prefix, None).is_err());
}
