//! `bilateral bench ipc`: the sensor-to-actuation round trip of the real device and control
//! processes over iceoryx2, and the 1 kHz loop's period error and missed ticks; then, in the
//! same run, the same loop (simulator, controller, same frames, same blocking wake-ups) over a
//! Unix datagram socket as the baseline. Prints median / p99 / p99.9 / max of each.

use crate::supervise::{Launch, Service};
use crate::up::{start_bench, stop_bench};
use anyhow::Context;
use clap::{Args, Subcommand};
use control::Controller;
use device::sim::{Driver, Simulator};
use shared::clock::{Clock, MonotonicClock};
use shared::frames::{ControlMode, DeviceSample, FrameHeader, TimingStats, TorqueCommand};
use shared::ipc::{Ipc, DEVICE_SAMPLE};
use shared::shutdown::Shutdown;
use shared::timing::Window;
use shared::units::nanos_from_seconds;
use shared::Config;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Bench subcommands.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Round trip and loop timing over iceoryx2 and over a Unix datagram socket.
    Ipc(IpcArgs),
    /// Per-step latency of a policy through ONNX Runtime (one step with carried state).
    Policy {
        /// The ONNX model.
        #[arg(long)]
        model: PathBuf,
        /// Steps to time.
        #[arg(long, default_value_t = 20_000)]
        steps: usize,
        /// Pause between steps (ms), e.g. 20 for the policy period: caches go cold meanwhile,
        /// as in the inference process.
        #[arg(long, default_value_t = 0.0)]
        pause_ms: f64,
    },
    /// Policy step time inside the inference process and model swap time, in a real-time
    /// autonomous run.
    Inference(crate::bench_inference::InferenceArgs),
    /// Age of the policy command control applies, with inference local, over the zenoh
    /// bridge on loopback, between network namespaces and over a delayed, lossy link.
    Remote(crate::bench_remote::RemoteArgs),
    /// (internal) The control side of the socket baseline.
    #[command(hide = true)]
    UdsControl {
        /// Socket to receive samples on.
        #[arg(long)]
        socket: PathBuf,
        /// Socket to send commands to.
        #[arg(long)]
        reply: PathBuf,
    },
}

/// Arguments of `bilateral bench ipc`.
#[derive(Debug, Args)]
pub struct IpcArgs {
    /// Seconds to measure each transport.
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
}

/// Time each transport runs before it is measured (page faults, first connections).
const WARM_UP: Duration = Duration::from_secs(1);

/// Timing of one transport.
#[derive(Debug, Clone, Default)]
pub struct LoopTiming {
    /// Sensor read to command received (ns).
    pub round_trip: Window,
    /// |period - nominal| (ns).
    pub period_error: Window,
    /// Ticks measured.
    pub ticks: u64,
    /// Deadlines skipped (a wake-up later than a whole period).
    pub missed: u64,
    /// Ticks whose command did not arrive in time.
    pub unanswered: u64,
}

impl LoopTiming {
    fn add_period(&mut self, delta_ns: u64, period_ns: u64) {
        self.period_error.record(delta_ns.abs_diff(period_ns));
        if delta_ns >= period_ns + period_ns / 2 {
            self.missed += (delta_ns + period_ns / 2) / period_ns - 1;
        }
    }
}

/// Runs a bench subcommand.
pub fn run(
    cmd: BenchCommand,
    config: &Config,
    prefix: &str,
    config_path: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    match cmd {
        BenchCommand::Inference(args) => crate::bench_inference::run(&args, config, config_path),
        BenchCommand::Remote(args) => crate::bench_remote::run(&args, config),
        BenchCommand::Ipc(args) => {
            if !(args.seconds.is_finite() && args.seconds >= 1.0) {
                anyhow::bail!("--seconds must be at least 1, got {}", args.seconds);
            }
            let period = nanos_from_seconds(config.control.period_s);
            let iox = iceoryx2_loop(&format!("{prefix}bench_"), args.seconds, period)?;
            let uds = uds_loop(config, args.seconds)?;
            println!("bench ipc: {:.0} s per transport, 1 kHz, simulator + 4-channel controller, device and control in separate processes", args.seconds);
            print_timing("iceoryx2 (shared memory, event wake-ups)", &iox);
            print_timing("unix datagram socket (blocking recv)", &uds);
            let ratio = uds.round_trip.stats().median_ns as f64
                / iox.round_trip.stats().median_ns.max(1) as f64;
            println!("round-trip median, socket / iceoryx2: {ratio:.2}");
            Ok(ExitCode::SUCCESS)
        }
        BenchCommand::Policy {
            model,
            steps,
            pause_ms,
        } => {
            let pause = Duration::from_secs_f64(pause_ms.clamp(0.0, 1000.0) / 1e3);
            let mut policy = models::runtime::OrtPolicy::open(&model, None)?;
            let n_in = policy.metadata().inputs.len();
            let mut w = Window::new();
            let opened = Instant::now();
            policy.dry_run()?;
            for k in 0..steps + 1000 {
                let x: Vec<f32> = (0..n_in)
                    .map(|i| 0.5 + 0.3 * ((k * 7 + i) as f32 * 0.01).sin())
                    .collect();
                if !pause.is_zero() {
                    std::thread::sleep(pause);
                }
                let t = Instant::now();
                policy.step(&x)?;
                if k >= 1000 {
                    w.record(t.elapsed().as_nanos() as u64);
                }
            }
            println!(
                "policy step through ONNX Runtime ({}, {} steps after 1000 warm-up, {pause_ms} ms pause between steps, {:.1} s in all): {}",
                model.display(),
                steps,
                opened.elapsed().as_secs_f64(),
                shared::timing::format_us(&w.stats())
            );
            Ok(ExitCode::SUCCESS)
        }
        BenchCommand::UdsControl { socket, reply } => {
            uds_control(config, &socket, &reply)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn print_timing(name: &str, t: &LoopTiming) {
    let f = |s: TimingStats| {
        format!(
            "median {:>6.1}  p99 {:>6.1}  p99.9 {:>7.1}  max {:>7.1} us",
            s.median_ns as f64 / 1e3,
            s.p99_ns as f64 / 1e3,
            s.p999_ns as f64 / 1e3,
            s.max_ns as f64 / 1e3
        )
    };
    println!("{name}:");
    println!(
        "  round trip (sensor to actuation): {}",
        f(t.round_trip.stats())
    );
    println!(
        "  period error |T - 1 ms|:          {}",
        f(t.period_error.stats())
    );
    println!(
        "  ticks {}, missed deadlines {}, commands not in time {}",
        t.ticks, t.missed, t.unanswered
    );
}

/// The real device and control processes; timing read from the device's samples.
fn iceoryx2_loop(prefix: &str, seconds: f64, period: u64) -> anyhow::Result<LoopTiming> {
    let control = Launch::new(Service::Control, &["--mode", "teleop"]);
    let device = Launch::new(Service::Device, &[]);
    let log = std::env::temp_dir().join(format!("{prefix}services.log"));
    let mut running =
        start_bench(&[control, device], prefix, None, Some(&log)).map_err(anyhow::Error::msg)?;
    let result = (|| {
        let ipc = Ipc::open(prefix, "bench")?;
        let samples = ipc.recording(DEVICE_SAMPLE)?;
        std::thread::sleep(WARM_UP);
        while let Ok(Some(_)) = samples.receive() {}
        let mut t = LoopTiming::default();
        let mut last: Option<DeviceSample> = None;
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < seconds {
            while let Ok(Some(s)) = samples.receive() {
                let s: DeviceSample = *s.payload();
                if let Some(prev) = last {
                    t.add_period(s.header.stamp_ns - prev.header.stamp_ns, period);
                    if s.round_trip_ns > 0 {
                        t.round_trip.record(s.round_trip_ns);
                    } else {
                        t.unanswered += 1;
                    }
                    t.ticks += 1;
                }
                last = Some(s);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok::<_, anyhow::Error>(t)
    })();
    stop_bench(&mut running);
    let _ = std::fs::remove_file(&log);
    result
}

/// The same loop over Unix datagram sockets: this process is the device, a child the control.
fn uds_loop(config: &Config, seconds: f64) -> anyhow::Result<LoopTiming> {
    let dir = tempfile::tempdir().context("cannot create a socket directory")?;
    let device_path = dir.path().join("device.sock");
    let control_path = dir.path().join("control.sock");
    let socket = UnixDatagram::bind(&device_path).context("cannot bind the device socket")?;
    let exe = std::env::current_exe()?;
    let mut child = std::process::Command::new(exe)
        .args(["bench", "uds-control", "--socket"])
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
    let clock = MonotonicClock::new();
    let driver = Driver::Operator {
        config: config.operator.clone(),
        seed: config.device.seed,
    };
    let mut sim = Simulator::new(&config.simulator, config.control.period_s, driver);
    let mut t = LoopTiming::default();
    let mut buf = [0u8; std::mem::size_of::<TorqueCommand>()];
    let mut deadline = clock.now() + period;
    let mut last_wake = None;
    let warm_up = (WARM_UP.as_secs_f64() / config.control.period_s) as u64;
    let ticks = warm_up + (seconds / config.control.period_s) as u64;
    let mut command = TorqueCommand::default();
    for seq in 0..ticks {
        if seq == warm_up {
            t = LoopTiming::default();
        }
        clock.sleep_until(deadline);
        let wake = clock.now();
        if let Some(last) = last_wake {
            t.add_period(wake - last, period);
        }
        last_wake = Some(wake);
        let r = sim.read();
        let sample = DeviceSample {
            header: FrameHeader::new(seq, wake),
            master_angle: r.master_angle,
            slave_angle: r.slave_angle,
            ..DeviceSample::default()
        };
        socket
            .send_to(bytemuck::bytes_of(&sample), &control_path)
            .context("socket send")?;
        let answer_by = deadline + wait;
        let mut answered = false;
        loop {
            let now = clock.now();
            if now >= answer_by {
                break;
            }
            socket.set_read_timeout(Some(Duration::from_nanos(answer_by - now)))?;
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
        t.ticks += 1;
        deadline += period;
        let late = clock.now().saturating_sub(deadline);
        if late >= period {
            deadline += (late / period) * period;
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    Ok(t)
}

/// The control side of the socket baseline: blocking receive, one controller step, reply.
fn uds_control(config: &Config, socket: &Path, reply: &Path) -> anyhow::Result<()> {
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
