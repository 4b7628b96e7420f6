//! The device process's loop. It owns the 1 kHz clock: it sleeps to absolute deadlines, reads
//! the backend, publishes the sample to control, wakes control, waits a bounded time for
//! control's command answering this sample (polling on the fast path, sleeping on control's
//! event otherwise; either way the wait ends at this loop's own deadline whatever control
//! does; a control silent for twice the command timeout is not waited for), applies the
//! newest fresh command, and then publishes the sample (and the
//! simulator's truth) for the observers, whose (re)start so costs only that copy. A command is fresh while it answers one of the last `command_timeout_ticks`
//! samples; without one the device applies zero torque and says so (status bit and health).
//! Every torque is saturated again here, so nothing non-finite or out of range reaches a motor
//! whatever control sends. Each sample records how old the command applied in the tick before
//! it was (`command_age_ticks`), so observers judge the rule on the device's own record.

use crate::Backend;
use shared::clock::Clock;
use shared::config::WaitStrategy;
use shared::frames::{device_status, DeviceSample, FrameHeader, TorqueCommand, NO_COMMAND};
use shared::ipc::{
    self, Ipc, IpcError, COMMAND_READY, COMMAND_TO_DEVICE, DEVICE_SAMPLE, SAMPLE_READY,
    SAMPLE_TO_CONTROL, SIM_TRUTH,
};
use shared::loop_report::Counters;
use shared::service::Context;
use shared::units::{nanos_from_seconds, saturate};
use shared::Joint3;
use std::time::Duration;

/// What a run of the loop did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    /// Ticks run.
    pub ticks: u64,
    /// Deadlines missed entirely (the loop woke more than a period late and skipped them).
    pub missed_ticks: u64,
    /// Ticks in which zero torque was applied for want of a fresh command.
    pub stale_ticks: u64,
    /// Ticks in which the backend reported an error.
    pub error_ticks: u64,
}

/// Runs the device loop on `backend` until the context's shutdown is raised.
pub fn run(
    ctx: &mut Context,
    backend: &mut dyn Backend,
    clock: &dyn Clock,
) -> Result<Summary, IpcError> {
    let ipc = Ipc::open(ctx.prefix(), "device")?;
    let config = &ctx.config.clone();
    // The loop's hops have one reader each; observers get the same frames once the torque
    // is applied, so one that (re)starts costs only that copy its connection (see `ipc`).
    let to_control = ipc.publisher(SAMPLE_TO_CONTROL)?;
    let samples = ipc.publisher(DEVICE_SAMPLE)?;
    let truths = ipc.publisher(SIM_TRUTH)?;
    let commands = ipc.newest(COMMAND_TO_DEVICE)?;
    let sample_ready = ipc.notifier(SAMPLE_READY)?;
    let command_ready = ipc.listener(COMMAND_READY)?;

    let period = nanos_from_seconds(config.control.period_s);
    let wait = (period as f64 * config.device.command_wait_fraction) as u64;
    let timeout_ticks = u64::from(config.device.command_timeout_ticks);
    let limit = config.control.torque_limit_nm;
    let strategy = config.runtime.wait;
    let health_every = ctx.health_every(period);
    let mut report = ctx.report(&ipc, health_every, clock.now())?.with_profile(
        &ipc,
        strategy.kind(),
        &ctx.setup,
    )?;
    let shutdown = ctx.shutdown.clone();

    let mut summary = Summary::default();
    let mut newest: Option<TorqueCommand> = None;
    let mut applied: (Joint3, Joint3) = ([0.0; 3], [0.0; 3]);
    let mut status = 0u32;
    let mut command_age = NO_COMMAND;
    let mut last_wake: Option<u64> = None;
    let mut last_round_trip = 0u64;
    let mut seq = 0u64;
    let mut deadline = clock.now() + period;

    while !shutdown.requested() {
        clock.sleep_until(deadline);
        let wake = clock.now();
        if wake < deadline {
            continue; // woken early by a signal: check the flag, sleep again
        }
        let late = wake - deadline;
        report.lateness.record(late);
        if let Some(last) = last_wake {
            report.period.record(wake - last);
        }
        last_wake = Some(wake);
        if late >= period {
            let skipped = late / period;
            summary.missed_ticks += skipped;
            deadline += skipped * period;
        }

        let reading = backend.read();
        let read_ok = reading.is_ok();
        if !read_ok {
            status |= device_status::DEVICE_ERROR;
            summary.error_ticks += 1;
        }
        let reading = reading.unwrap_or_default();
        let sample = DeviceSample {
            header: FrameHeader::new(seq, wake),
            master_angle: reading.master_angle,
            slave_angle: reading.slave_angle,
            applied_master_torque: applied.0,
            applied_slave_torque: applied.1,
            wake_lateness_ns: late,
            round_trip_ns: last_round_trip,
            status,
            command_age_ticks: command_age,
        };
        let _ = to_control.send_copy(sample);
        let published = clock.now();
        // On the fast path control polls for the sample and the notification is only its
        // fallback: while control answered the last tick by polling, the notification goes out
        // after the answer, off the sensor-to-actuation path; otherwise (event path, or control
        // fell back) at once.
        let notify_first = strategy == WaitStrategy::Event || last_round_trip == 0;
        if notify_first {
            let _ = sample_ready.notify();
        }
        let notified = clock.now();

        // Wait, bounded by this loop's own budget whatever control does, for control's answer
        // to this sample: polling on the fast path, sleeping on control's event otherwise.
        // A control silent for twice the command timeout (stopped, dead, not started yet) is
        // not waited for: the tick is stale whatever comes, and the wait's second timed wake-up
        // a tick would only add to the device's chances of being late for its own deadline.
        // Control coming back so costs one more stale tick: its answer is taken at the next.
        if let Some(c) = ipc::take_newest(&commands) {
            newest = Some(c);
        }
        let control_heard =
            newest.is_some_and(|c| c.sample_seq <= seq && seq - c.sample_seq < 2 * timeout_ticks);
        let answer_by = if control_heard { deadline + wait } else { 0 };
        last_round_trip = 0;
        loop {
            if let Some(c) = ipc::take_newest(&commands) {
                newest = Some(c);
            }
            let now = clock.now();
            if newest.is_some_and(|c| c.sample_seq == seq) {
                last_round_trip = now - wake;
                report.round_trip.record(last_round_trip);
                break;
            }
            if now >= answer_by {
                break;
            }
            match strategy {
                WaitStrategy::Spin => std::hint::spin_loop(),
                WaitStrategy::Event => {
                    ipc::wait_for_event(&command_ready, Duration::from_nanos(answer_by - now));
                }
            }
        }

        if !notify_first {
            let _ = sample_ready.notify();
        }
        let work_start = clock.now();
        let fresh = newest.filter(|c| {
            c.sample_seq <= seq
                && seq - c.sample_seq < timeout_ticks
                && c.header.stamp_ns + timeout_ticks * period > wake
        });
        status = 0;
        command_age = NO_COMMAND;
        applied = match fresh {
            Some(c) if read_ok => {
                status |= device_status::TORQUE_APPLIED;
                command_age = (seq - c.sample_seq) as u32;
                (
                    saturate(c.master_torque, limit),
                    saturate(c.slave_torque, limit),
                )
            }
            _ => {
                status |= device_status::COMMAND_STALE;
                summary.stale_ticks += 1;
                ([0.0; 3], [0.0; 3])
            }
        };
        if backend.write(applied.0, applied.1).is_err() {
            status |= device_status::DEVICE_ERROR;
            summary.error_ticks += 1;
        }
        let done = clock.now();
        // For the observers, off the sensor-to-actuation path: the sample control was sent
        // and the simulator's ground truth of this tick.
        let _ = samples.send_copy(sample);
        if let Some(truth) = backend.truth(seq, wake) {
            let _ = truths.send_copy(truth);
        }
        report.compute.record(done - work_start);
        report.parts[0].record(published - wake);
        report.parts[1].record(notified - published);
        report.parts[2].record(work_start - notified);
        report.parts[3].record(done - work_start);
        report.count_tick(last_round_trip != 0 && strategy == WaitStrategy::Spin);

        summary.ticks += 1;
        seq += 1;
        deadline += period;

        if report.due(wake) {
            report.publish(
                wake,
                Counters {
                    state: status | (backend.fault_code().min(0xffff) << 16),
                    ticks: summary.ticks,
                    missed_ticks: summary.missed_ticks,
                    faults: summary.stale_ticks,
                },
            );
        }
        report.parts[4].record(clock.now() - done);
    }
    // Leave the motors unpowered.
    let _ = backend.write([0.0; 3], [0.0; 3]);
    Ok(summary)
}
