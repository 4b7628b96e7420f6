//! The baseline the shared-memory transport is measured against: the same 1 kHz loop
//! (simulator, 4-channel controller, the same frames) between two processes over Unix datagram
//! sockets, the device's waits as ppoll(2) with the rest of the answer window.

use crate::loop_timing::{LoopTiming, WARM_UP};
use anyhow::Context;
use control::Controller;
use device::sim::{Driver, Simulator};
use shared::clock::{Clock, MonotonicClock};
use shared::frames::{ControlMode, DeviceSample, FrameHeader, TorqueCommand};
use shared::shutdown::Shutdown;
use shared::units::nanos_from_seconds;
use shared::Config;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::time::{Duration, Instant};

/// The device's side of the loop over Unix datagram sockets, in this thread (pinned to
/// `device_cpu` at `priority` while it runs): `control` is the command that starts the control
/// side ([`control_side`] in a process of its own); `--socket PATH --reply PATH` are added to it.
pub fn device_side(
    config: &Config,
    seconds: f64,
    priority: u8,
    device_cpu: usize,
    mut control: std::process::Command,
) -> anyhow::Result<LoopTiming> {
    let dir = tempfile::tempdir().context("cannot create a socket directory")?;
    let device_path = dir.path().join("device.sock");
    let control_path = dir.path().join("control.sock");
    let socket = UnixDatagram::bind(&device_path).context("cannot bind the device socket")?;
    // Waits are ppoll(2) with the rest of the answer window, as the device's on iceoryx2.
    socket.set_nonblocking(true)?;
    let mut child = control
        .arg("--socket")
        .arg(&control_path)
        .arg("--reply")
        .arg(&device_path)
        .spawn()
        .context("cannot start the socket baseline's control process")?;
    let ready = Instant::now();
    while !control_path.exists() && ready.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(10));
    }
    let period = nanos_from_seconds(config.control.period_s);
    let wait = (period as f64 * config.device.command_wait_fraction) as u64;
    // This thread is the socket baseline's device: the device's priority and CPU.
    let granted = shared::realtime::pin_this_thread(priority, Some(device_cpu));
    tracing::debug!("socket baseline device thread: {granted}");
    let clock = MonotonicClock::new();
    let driver = Driver::Operator {
        config: config.operator.clone(),
        seed: config.device.seed,
    };
    let mut sim = Simulator::new(&config.simulator, config.control.period_s, driver);
    let mut t = LoopTiming::default();
    let mut buf = [0u8; std::mem::size_of::<TorqueCommand>()];
    let mut deadline = clock.now() + period;
    let mut last_deadline = None;
    let warm_up = (WARM_UP.as_secs_f64() / config.control.period_s) as u64;
    let ticks = warm_up + (seconds / config.control.period_s) as u64;
    let mut command = TorqueCommand::default();
    for seq in 0..ticks {
        if seq == warm_up {
            t = LoopTiming::default();
        }
        clock.sleep_until(deadline);
        let wake = clock.now();
        t.add_tick(last_deadline, deadline, wake, period);
        last_deadline = Some(deadline);
        let r = sim.read();
        let sample = DeviceSample {
            header: FrameHeader::new(seq, wake),
            master_angle: r.master_angle,
            slave_angle: r.slave_angle,
            ..DeviceSample::default()
        };
        match socket.send_to(bytemuck::bytes_of(&sample), &control_path) {
            // A full queue at a late control loses this sample, as a full iceoryx2 buffer would.
            Err(e) if e.kind() != std::io::ErrorKind::WouldBlock => {
                return Err(e).context("socket send")
            }
            _ => {}
        }
        let answer_by = deadline + wait;
        let mut answered = false;
        loop {
            let now = clock.now();
            if now >= answer_by {
                break;
            }
            if !shared::ipc::wait_readable(&socket, Duration::from_nanos(answer_by - now)) {
                continue;
            }
            match socket.recv(&mut buf) {
                Ok(n) if n == buf.len() => {
                    command = bytemuck::pod_read_unaligned(&buf);
                    if command.sample_seq == seq {
                        t.round_trip.record(clock.now() - wake);
                        answered = true;
                        break;
                    }
                }
                _ => {}
            }
        }
        if !answered {
            t.unanswered += 1;
        }
        sim.write(command.master_torque, command.slave_torque);
        deadline += period;
        let late = clock.now().saturating_sub(deadline);
        if late >= period {
            deadline += (late / period) * period;
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    let _ = shared::realtime::pin_this_thread(0, None);
    Ok(t)
}

/// The control side of the socket baseline: blocking receive, one controller step, reply.
pub fn control_side(
    config: &Config,
    socket: &Path,
    reply: &Path,
    priority: u8,
    cpu: Option<usize>,
) -> anyhow::Result<()> {
    let _ = shared::realtime::pin_this_thread(priority, cpu);
    let s = UnixDatagram::bind(socket).context("cannot bind the control socket")?;
    let shutdown = Shutdown::on_signals()?;
    s.set_read_timeout(Some(Duration::from_millis(100)))?;
    let clock = MonotonicClock::new();
    let mut controller = Controller::new(&config.control);
    controller.set_mode(ControlMode::Teleoperation);
    let mut buf = [0u8; std::mem::size_of::<DeviceSample>()];
    while !shutdown.requested() {
        match s.recv(&mut buf) {
            Ok(n) if n == buf.len() => {
                let sample: DeviceSample = bytemuck::pod_read_unaligned(&buf);
                let out = controller.step(&sample, None, clock.now());
                let _ = s.send_to(bytemuck::bytes_of(&out.command), reply);
            }
            _ => {}
        }
    }
    Ok(())
}
