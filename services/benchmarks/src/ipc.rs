//! `bilateral bench ipc`: the sensor-to-actuation round trip of the real device and control
//! processes over iceoryx2, with event wake-ups and with the time-triggered fast path
//! (`runtime.wait = "spin"`), and the same loop (simulator, controller, same frames) over a Unix
//! datagram socket as the baseline, in one run. Beside each, a timing witness (a bare loop on
//! absolute 1 ms deadlines at the device's priority and on its CPU) measures the platform's own
//! jitter, so the runtime's missed deadlines read as a ratio to the host's. Prints median / p99
//! / p99.9 / max of each. Also `bilateral bench policy`: one policy's step time through ONNX
//! Runtime.

use crate::loop_timing::{LoopTiming, WARM_UP};
use anyhow::Context;
use clap::Args;
use rig::process::Service;
use rig::supervisor::{Env, RestartPolicy, Supervisor};
use rig::topology::{Plan, Topology};
use shared::config::WaitStrategy;
use shared::frames::{DeviceSample, TimingStats};
use shared::ipc::{Ipc, DEVICE_SAMPLE};
use shared::timing::Window;
use shared::units::nanos_from_seconds;
use shared::Config;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Arguments of `bilateral bench ipc`.
#[derive(Debug, Args)]
pub struct IpcArgs {
    /// Seconds to measure each transport.
    #[arg(long, default_value_t = 20.0, value_parser = shared::arg_range::seconds_within(1.0, 86_400.0))]
    pub seconds: f64,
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

/// Runs `bilateral bench ipc` under `prefix`.
pub fn run(args: &IpcArgs, config: &Config, prefix: &str) -> anyhow::Result<ExitCode> {
    if !(args.seconds.is_finite() && args.seconds >= 1.0) {
        anyhow::bail!("--seconds must be at least 1, got {}", args.seconds);
    }
    bench_ipc(config, prefix, args.seconds)
}

/// Runs `bilateral bench policy`: `steps` steps of the policy at `model` through ONNX Runtime
/// after 1000 to warm up, `pause_ms` apart; prints the step time's order statistics.
pub fn policy(model: &Path, steps: usize, pause_ms: f64) -> anyhow::Result<ExitCode> {
    let model = model.to_path_buf();
    let pause = Duration::from_secs_f64(pause_ms.clamp(0.0, 1000.0) / 1e3);
    let mut policy = onnx_policy::runtime::OrtPolicy::open(&model, None)?;
    let n_in = policy.input_len();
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
    let mut control = std::process::Command::new(std::env::current_exe()?);
    control.args([
        "bench",
        "uds-control",
        "--priority",
        &priority.to_string(),
        "--cpu",
        &control_cpu.to_string(),
    ]);
    let uds = crate::socket_baseline::device_side(config, seconds, priority, device_cpu, control);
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
    let f = |s: TimingStats| shared::timing::format_us_columns(&s);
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
    let log = std::env::temp_dir().join(format!("{prefix}services.log"));
    // Control in teleoperation and the device; nobody else.
    let mut system = Supervisor::start(
        Topology::local(&Plan::default()).without(Service::Logger),
        Env::local(prefix, Some(config), Some(&log)),
    )?
    .with_policy(RestartPolicy::Never);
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
    system.stop();
    shared::ipc::remove_prefix_files(prefix);
    let _ = std::fs::remove_file(&log);
    result
}

/// The device's period the benches assume (the paper's 1 kHz).
const PERIOD_NS: u64 = 1_000_000;
