//! `bilateral bench ipc`: the sensor-to-actuation round trip of the real device and control
//! processes over iceoryx2, with event wake-ups and with the time-triggered fast path
//! (`runtime.wait = "spin"`), and the same loop (simulator, controller, same frames) over a Unix
//! datagram socket as the baseline, in one run. Beside each, a timing witness (a bare loop on
//! absolute 1 ms deadlines at the device's priority and on its CPU) measures the platform's own
//! jitter, so the runtime's missed deadlines read as a ratio to the host's. Prints median / p99
//! / p99.9 / max of each.

use crate::supervise::{Launch, Service};
use crate::up::{start_bench, stop_bench};
use anyhow::Context;
use clap::{Args, Subcommand};
use control::Controller;
use device::sim::{Driver, Simulator};
use shared::clock::{Clock, MonotonicClock};
use shared::config::WaitStrategy;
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
    /// Size, write and read cost of an episode as protobuf and as JSON.
    Episode(crate::bench_episode::EpisodeArgs),
    /// Age of the policy command control applies, with inference local, over the zenoh
    /// bridge on loopback, between network namespaces and over a delayed, lossy link.
    Remote(crate::bench_remote::RemoteArgs),
    /// Control's timing without and with the live viewer, and the viewer's CPU time.
    View(crate::bench_view::ViewBenchArgs),
    /// (internal) The control side of the socket baseline.
    #[command(hide = true)]
    UdsControl {
        /// Socket to receive samples on.
        #[arg(long)]
        socket: PathBuf,
        /// Socket to send commands to.
        #[arg(long)]
        reply: PathBuf,
        /// SCHED_FIFO priority (0: normal scheduling).
        #[arg(long, default_value_t = 0)]
        priority: u8,
        /// CPU to run on.
        #[arg(long)]
        cpu: Option<usize>,
    },
}

/// Arguments of `bilateral bench ipc`.
#[derive(Debug, Args)]
pub struct IpcArgs {
    /// Seconds to measure each transport.
    #[arg(long, default_value_t = 20.0)]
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
    /// Wake-up after the deadline (ns).
    pub lateness: Window,
    /// Ticks measured.
    pub ticks: u64,
    /// Deadlines missed: woken more than [`shared::witness::LATE_NS`] late, or skipped.
    pub missed: u64,
    /// Ticks whose command did not arrive in time.
    pub unanswered: u64,
}

impl LoopTiming {
    fn add_tick(&mut self, previous_deadline: Option<u64>, deadline: u64, wake: u64, period: u64) {
        let late = wake.saturating_sub(deadline);
        self.lateness.record(late);
        if late > shared::witness::LATE_NS {
            self.missed += 1;
        }
        if let Some(p) = previous_deadline {
            self.missed += shared::witness::skipped_between(p, deadline, period);
            self.period_error
                .record((deadline - p + late).abs_diff(period));
        }
        self.ticks += 1;
    }
}

/// The witness's deadlines missed the same way as [`LoopTiming::missed`].
fn witness_missed(record: &shared::witness::Record) -> u64 {
    record.late(shared::witness::LATE_NS) as u64 + record.skipped()
}

/// One transport's figures with its witness.
struct Measured {
    name: String,
    timing: LoopTiming,
    witness: shared::witness::Record,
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
        BenchCommand::View(args) => crate::bench_view::run(&args, config, config_path),
        BenchCommand::Episode(args) => {
            crate::bench_episode::run(&args, config)?;
            Ok(ExitCode::SUCCESS)
        }
        BenchCommand::Ipc(args) => {
            if !(args.seconds.is_finite() && args.seconds >= 1.0) {
                anyhow::bail!("--seconds must be at least 1, got {}", args.seconds);
            }
            bench_ipc(config, prefix, args.seconds)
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
        BenchCommand::UdsControl {
            socket,
            reply,
            priority,
            cpu,
        } => {
            uds_control(config, &socket, &reply, priority, cpu)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// The three transports side by side, each with its witness.
fn bench_ipc(config: &Config, prefix: &str, seconds: f64) -> anyhow::Result<ExitCode> {
    let period = nanos_from_seconds(config.control.period_s);
    let priority = config.runtime.realtime_priority;
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    // The fast path needs device and control on two CPUs: the config's, else the last two.
    let (device_cpu, control_cpu) = match (config.runtime.device_cpu, config.runtime.control_cpu) {
        (Some(d), Some(c)) if d != c => (d, c),
        _ if cpus >= 2 => (cpus - 1, cpus - 2),
        _ => anyhow::bail!("the fast path needs two CPUs; this machine has {cpus}"),
    };
    let dir = tempfile::tempdir().context("cannot create the bench's directory")?;
    let mut runs = Vec::new();
    for (name, wait) in [
        ("iceoryx2, event wake-ups", WaitStrategy::Event),
        ("iceoryx2, fast path (spin)", WaitStrategy::Spin),
    ] {
        let mut c = config.clone();
        c.runtime.wait = wait;
        c.runtime.device_cpu = Some(device_cpu);
        c.runtime.control_cpu = Some(control_cpu);
        c.validate().context("the bench's configuration")?;
        let path = dir.path().join(format!("{}.toml", wait.name()));
        std::fs::write(&path, c.to_toml()).context("cannot write the bench's configuration")?;
        let witness = shared::witness::Witness::start(shared::witness::Settings::new(
            period,
            priority,
            Some(device_cpu),
            seconds + WARM_UP.as_secs_f64() + 30.0,
        ))?;
        let timing = iceoryx2_loop(&format!("{prefix}bench_{}_", wait.name()), seconds, &path);
        let witness = witness.finish();
        runs.push(Measured {
            name: name.into(),
            timing: timing?,
            witness,
        });
    }
    let witness = shared::witness::Witness::start(shared::witness::Settings::new(
        period,
        priority,
        Some(device_cpu),
        seconds + WARM_UP.as_secs_f64() + 30.0,
    ))?;
    let uds = uds_loop(config, seconds, priority, device_cpu, control_cpu);
    runs.push(Measured {
        name: "unix datagram socket (ppoll wake-ups)".into(),
        timing: uds?,
        witness: witness.finish(),
    });

    println!(
        "bench ipc: {seconds:.0} s per transport, 1 kHz, simulator + 4-channel controller, device and control in separate processes, device on CPU {device_cpu} and control on CPU {control_cpu}, real-time priority {priority}; witness: a bare loop on absolute 1 ms deadlines at the device's priority on its CPU, beside each transport"
    );
    for m in &runs {
        print_timing(m);
    }
    let [event, spin, socket] = &runs[..] else {
        unreachable!("three transports")
    };
    let ratio = |a: &Window, b: &Window, f: fn(&TimingStats) -> u64| {
        f(&a.stats()) as f64 / f(&b.stats()).max(1) as f64
    };
    println!(
        "round trip, fast path / socket: median {:.2}x, p99 {:.2}x; event / socket: median {:.2}x, p99 {:.2}x",
        ratio(&spin.timing.round_trip, &socket.timing.round_trip, |s| s.median_ns),
        ratio(&spin.timing.round_trip, &socket.timing.round_trip, |s| s.p99_ns),
        ratio(&event.timing.round_trip, &socket.timing.round_trip, |s| s.median_ns),
        ratio(&event.timing.round_trip, &socket.timing.round_trip, |s| s.p99_ns),
    );
    Ok(ExitCode::SUCCESS)
}

/// "3.1x" or, when the witness missed none, "n/a (witness 0)".
fn missed_ratio(runtime: u64, witness: u64) -> String {
    if witness == 0 {
        if runtime == 0 {
            "1.00x (both 0)".into()
        } else {
            format!("n/a (witness 0, runtime {runtime})")
        }
    } else {
        format!("{:.2}x", runtime as f64 / witness as f64)
    }
}

fn print_timing(m: &Measured) {
    let f = |s: TimingStats| {
        format!(
            "median {:>6.1}  p99 {:>6.1}  p99.9 {:>7.1}  max {:>7.1} us",
            s.median_ns as f64 / 1e3,
            s.p99_ns as f64 / 1e3,
            s.p999_ns as f64 / 1e3,
            s.max_ns as f64 / 1e3
        )
    };
    let t = &m.timing;
    let w_missed = witness_missed(&m.witness);
    println!("{}:", m.name);
    println!(
        "  round trip (sensor to actuation): {}",
        f(t.round_trip.stats())
    );
    println!(
        "  period error |T - 1 ms|:          {}",
        f(t.period_error.stats())
    );
    println!(
        "  wake-up lateness, device:         {}",
        f(t.lateness.stats())
    );
    println!(
        "  wake-up lateness, witness:        {}",
        f(m.witness.lateness())
    );
    println!(
        "  ticks {}, commands not in time {}, missed deadlines (> 300 us late or skipped) {} vs witness {} of {} ({}; {})",
        t.ticks,
        t.unanswered,
        t.missed,
        w_missed,
        m.witness.ticks.len(),
        missed_ratio(t.missed, w_missed),
        m.witness.granted
    );
}

/// The real device and control processes with the configuration at `config`; timing read from
/// the device's samples.
fn iceoryx2_loop(prefix: &str, seconds: f64, config: &Path) -> anyhow::Result<LoopTiming> {
    let control = Launch::new(Service::Control, &["--mode", "teleop"]);
    let device = Launch::new(Service::Device, &[]);
    let log = std::env::temp_dir().join(format!("{prefix}services.log"));
    let mut running = start_bench(&[control, device], prefix, Some(config), Some(&log))
        .map_err(anyhow::Error::msg)?;
    let result = (|| {
        let ipc = Ipc::open(prefix, "bench")?;
        let samples = ipc.recording(DEVICE_SAMPLE)?;
        std::thread::sleep(WARM_UP);
        while let Ok(Some(_)) = samples.receive() {}
        let mut t = LoopTiming::default();
        let mut last: Option<u64> = None;
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < seconds {
            while let Ok(Some(s)) = samples.receive() {
                let s: DeviceSample = *s.payload();
                let deadline = s.header.stamp_ns - s.wake_lateness_ns;
                t.add_tick(last, deadline, s.header.stamp_ns, PERIOD_NS);
                if s.round_trip_ns > 0 {
                    t.round_trip.record(s.round_trip_ns);
                } else {
                    t.unanswered += 1;
                }
                last = Some(deadline);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        Ok::<_, anyhow::Error>(t)
    })();
    stop_bench(&mut running);
    shared::ipc::remove_prefix_files(prefix);
    let _ = std::fs::remove_file(&log);
    result
}

/// The device's period the benches assume (the paper's 1 kHz).
const PERIOD_NS: u64 = 1_000_000;

/// The same loop over Unix datagram sockets: this process is the device, a child the control.
fn uds_loop(
    config: &Config,
    seconds: f64,
    priority: u8,
    device_cpu: usize,
    control_cpu: usize,
) -> anyhow::Result<LoopTiming> {
    let dir = tempfile::tempdir().context("cannot create a socket directory")?;
    let device_path = dir.path().join("device.sock");
    let control_path = dir.path().join("control.sock");
    let socket = UnixDatagram::bind(&device_path).context("cannot bind the device socket")?;
    // Waits are ppoll(2) with the rest of the answer window, as the device's on iceoryx2.
    socket.set_nonblocking(true)?;
    let exe = std::env::current_exe()?;
    let mut child = std::process::Command::new(exe)
        .args(["bench", "uds-control", "--socket"])
        .arg(&control_path)
        .arg("--reply")
        .arg(&device_path)
        .arg("--priority")
        .arg(priority.to_string())
        .arg("--cpu")
        .arg(control_cpu.to_string())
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
fn uds_control(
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
