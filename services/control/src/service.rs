//! The control process's loop. It sleeps on the device's `SAMPLE_READY` event, then runs one
//! [`Controller::step`] on every device sample waiting, in order (normally one; after a late
//! wake-up a few, so the observers see every 1 ms sample as they assume), each with the newest
//! policy command (never waiting for it), publishing the torque command (and waking the device)
//! and then the full control state. It measures its period, compute time, lateness (sample stamp to command
//! published) and the device ticks it missed, and publishes them in health frames.

use crate::controller::Controller;
use shared::clock::Clock;
use shared::config::Config;
use shared::frames::{control_flags, service_id, ControlMode, FrameHeader, Health, PolicyCommand};
use shared::ipc::{
    self, Ipc, IpcError, COMMAND_READY, CONTROL_STATE, DEVICE_SAMPLE, HEALTH, POLICY_COMMAND,
    SAMPLE_READY, TORQUE_COMMAND,
};
use shared::shutdown::Shutdown;
use shared::timing::Window;
use shared::units::nanos_from_seconds;
use std::time::Duration;

/// Device samples control can fall behind by and still answer each in order.
const SAMPLE_BACKLOG: usize = 16;

/// Longest sleep on the sample event before the loop looks at its shutdown flag again.
const IDLE_WAIT: Duration = Duration::from_millis(20);

/// What a run of the loop did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Summary {
    /// Ticks computed (device samples answered).
    pub ticks: u64,
    /// Device samples never seen (gaps in their sequence numbers).
    pub missed_ticks: u64,
    /// Times the device restarted (its sequence numbers went back).
    pub device_restarts: u64,
    /// Ticks in autonomous mode without a usable policy command (held instead).
    pub policy_stale_ticks: u64,
}

/// Describes the control health state (the mode) for logs.
pub fn describe_mode(state: u32) -> String {
    ControlMode::from_u32(state)
        .map_or_else(|| format!("unknown mode {state}"), |m| m.name().to_owned())
}

/// Runs the control loop in `mode` under `prefix` until `shutdown` is raised.
pub fn run(
    config: &Config,
    mode: ControlMode,
    prefix: &str,
    clock: &dyn Clock,
    shutdown: &Shutdown,
) -> Result<Summary, IpcError> {
    let ipc = Ipc::open(prefix, "control")?;
    let samples = ipc.buffered(DEVICE_SAMPLE, SAMPLE_BACKLOG)?;
    let policies = ipc.newest(POLICY_COMMAND)?;
    let commands = ipc.publisher(TORQUE_COMMAND)?;
    let states = ipc.publisher(CONTROL_STATE)?;
    let health = ipc.publisher(HEALTH)?;
    let sample_ready = ipc.listener(SAMPLE_READY)?;
    let command_ready = ipc.notifier(COMMAND_READY)?;

    let mut controller = Controller::new(&config.control);
    controller.set_mode(mode);
    let health_every = nanos_from_seconds(config.runtime.health_period_s);
    let mut summary = Summary::default();
    let mut windows = [Window::new(), Window::new(), Window::new()];
    let [period_w, compute_w, lateness_w] = &mut windows;
    let mut health_seq = 0u64;
    let mut next_health = clock.now() + health_every;
    let mut last_seq: Option<u64> = None;
    let mut last_start: Option<u64> = None;
    let mut policy: Option<PolicyCommand> = None;
    let mut current_mode = ControlMode::SafeHold as u32;

    while !shutdown.requested() {
        ipc::wait_for_event(&sample_ready, IDLE_WAIT);
        while let Ok(Some(received)) = samples.receive() {
            let sample = *received.payload();
            drop(received);
            let seq = sample.header.seq;
            match last_seq {
                Some(last) if seq == last => continue,
                Some(last) if seq < last => {
                    // The device restarted: start the observers afresh.
                    summary.device_restarts += 1;
                    controller = Controller::new(&config.control);
                    controller.set_mode(mode);
                }
                Some(last) => summary.missed_ticks += seq - last - 1,
                None => {}
            }
            last_seq = Some(seq);
            let start = clock.now();
            if let Some(last) = last_start {
                period_w.record(start - last);
            }
            last_start = Some(start);
            if let Some(p) = ipc::take_newest(&policies) {
                policy = Some(p);
            }
            let out = controller.step(&sample, policy.as_ref(), start);
            let _ = commands.send_copy(out.command);
            let _ = command_ready.notify();
            let _ = states.send_copy(out.state);
            let end = clock.now();
            compute_w.record(end - start);
            lateness_w.record(end.saturating_sub(sample.header.stamp_ns));
            summary.ticks += 1;
            if out.state.flags & control_flags::POLICY_STALE != 0 {
                summary.policy_stale_ticks += 1;
            }
            current_mode = out.state.mode;
        }
        let now = clock.now();
        if now >= next_health {
            let frame = Health {
                header: FrameHeader::new(health_seq, now),
                service: service_id::CONTROL,
                state: current_mode,
                ticks: summary.ticks,
                missed_ticks: summary.missed_ticks,
                faults: summary.policy_stale_ticks,
                period: period_w.stats(),
                compute: compute_w.stats(),
                lateness: lateness_w.stats(),
                ..Health::default()
            };
            let _ = health.send_copy(frame);
            health_seq += 1;
            next_health = now + health_every;
            for w in [&mut *period_w, &mut *compute_w, &mut *lateness_w] {
                w.reset();
            }
        }
    }
    Ok(summary)
}
