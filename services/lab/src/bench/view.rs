//! `bilateral bench view`: what the live viewer costs. Two teleoperation runs of the real
//! processes back to back in one command, the first without the viewer, the second with it and
//! a Foxglove protocol client subscribed to every channel; for each, control's timing as the
//! device saw it on every tick (sample-to-command round trip, the device's wake-up lateness,
//! ticks without a fresh command) and control's own compute time from its health, and for the
//! second the viewer's CPU time and the messages the client received.

use clap::Args;
use rig::process::Service;
use rig::supervisor::{Env, RestartPolicy, Supervisor};
use rig::topology::{Plan, Topology};
use shared::frames::{device_status, service_id, DeviceSample, Health};
use shared::ipc::{self, Ipc};
use shared::timing::{format_us, Window};
use shared::Config;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Arguments of `bilateral bench view`.
#[derive(Debug, Args)]
pub struct ViewBenchArgs {
    /// Seconds each run is measured.
    #[arg(long, default_value_t = 20.0, value_parser = shared::arg_range::seconds_within(2.0, 86_400.0))]
    pub seconds: f64,
}

/// What one run measured.
#[derive(Debug, Default)]
struct Run {
    round_trip: Window,
    lateness: Window,
    ticks: u64,
    stale: u64,
    control_compute_median_ns: Vec<u64>,
    control_compute_p99_ns: u64,
    viewer_cpu_s: Option<f64>,
    messages: Option<u64>,
}

/// CPU time (user + system) of process `pid` so far (s).
fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name, which is in parentheses and may hold spaces.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = fields.get(11)?.parse().ok()?;
    let stime: f64 = fields.get(12)?.parse().ok()?;
    let hz = nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK).ok()??;
    Some((utime + stime) / hz as f64)
}

fn measure(
    config: &Config,
    config_path: Option<&Path>,
    seconds: f64,
    with_view: bool,
    index: usize,
) -> anyhow::Result<Run> {
    let prefix = format!(
        "{}bench_view{index}_{}_",
        config.runtime.prefix,
        std::process::id()
    );
    let plan = Plan {
        mode: shared::frames::ControlMode::Teleoperation,
        seed: Some(config.device.seed),
        angle: Some(30.0),
        view: with_view,
        ..Plan::default()
    };
    let topology = Topology::local(&plan).without(Service::Logger);
    let node = Ipc::open(&prefix, "bench-view")?;
    let samples = node.recording(ipc::DEVICE_SAMPLE)?;
    let healths = node.recording(ipc::HEALTH)?;
    // Up once the device reports its health.
    let mut system = Supervisor::start(topology, Env::local(&prefix, config_path, None))?
        .with_policy(RestartPolicy::Never);
    let result = (|| {
        let client = if with_view {
            let addr = config.view.socket_address()?;
            let mut c = view::client::Client::connect(addr, Duration::from_secs(10))?;
            let topics: Vec<String> = {
                c.wait_for_channels(&[view::feed::SCENE_TOPIC], Duration::from_secs(10))?;
                c.channels.values().map(|a| a.topic.clone()).collect()
            };
            let refs: Vec<&str> = topics.iter().map(String::as_str).collect();
            c.subscribe(&refs)?;
            Some(c)
        } else {
            None
        };
        let viewer_pid = system.running("view").map(|r| r.child.id());
        let cpu_before = viewer_pid.and_then(cpu_seconds);
        // Frames before the measurement starts are dropped.
        while let Ok(Some(_)) = samples.receive() {}
        while let Ok(Some(_)) = healths.receive() {}
        let mut run = Run::default();
        let end = Instant::now() + Duration::from_secs_f64(seconds);
        let mut client = client;
        let mut messages = 0u64;
        while Instant::now() < end {
            let slice = (Instant::now() + Duration::from_millis(50)).min(end);
            match client.as_mut() {
                Some(c) => {
                    while let Some(_m) = c.next_message(slice)? {
                        messages += 1;
                    }
                }
                None => std::thread::sleep(slice.saturating_duration_since(Instant::now())),
            }
            while let Ok(Some(s)) = samples.receive() {
                let s: DeviceSample = *s.payload();
                run.ticks += 1;
                run.lateness.record(s.wake_lateness_ns);
                if s.status & device_status::COMMAND_STALE != 0 {
                    run.stale += 1;
                } else {
                    run.round_trip.record(s.round_trip_ns);
                }
            }
            while let Ok(Some(h)) = healths.receive() {
                let h: Health = *h.payload();
                if h.service == service_id::CONTROL {
                    run.control_compute_median_ns.push(h.compute.median_ns);
                    run.control_compute_p99_ns = run.control_compute_p99_ns.max(h.compute.p99_ns);
                }
            }
        }
        run.viewer_cpu_s = match (viewer_pid.and_then(cpu_seconds), cpu_before) {
            (Some(after), Some(before)) => Some(after - before),
            _ => None,
        };
        run.messages = client.as_ref().map(|_| messages);
        if let Some(c) = client {
            c.close();
        }
        Ok(run)
    })();
    system.stop();
    shared::ipc::remove_prefix_files(&prefix);
    result
}

/// Runs the bench.
pub fn run(
    args: &ViewBenchArgs,
    config: &Config,
    config_path: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    if !(args.seconds.is_finite() && args.seconds >= 2.0) {
        anyhow::bail!("--seconds must be at least 2");
    }
    let without = measure(config, config_path, args.seconds, false, 0)?;
    let with = measure(config, config_path, args.seconds, true, 1)?;
    println!(
        "bench view: teleoperation at 30 deg, {:.0} s each, without and with the viewer (and a client subscribed to every channel)",
        args.seconds
    );
    for (name, r) in [("without viewer", &without), ("with viewer", &with)] {
        let mut medians = r.control_compute_median_ns.clone();
        medians.sort_unstable();
        let compute = medians.get(medians.len() / 2).copied().unwrap_or(0);
        println!(
            "  {name}: {} device ticks, {} without a fresh command",
            r.ticks, r.stale
        );
        println!(
            "    round trip sample->command: {}",
            format_us(&r.round_trip.stats())
        );
        println!(
            "    device wake-up lateness:    {}",
            format_us(&r.lateness.stats())
        );
        println!(
            "    control compute: median of the health windows' medians {:.1} us, worst p99 {:.1} us",
            compute as f64 / 1e3,
            r.control_compute_p99_ns as f64 / 1e3
        );
        if let Some(cpu) = r.viewer_cpu_s {
            println!(
                "    viewer CPU: {:.2} s in {:.0} s = {:.1} % of one core",
                cpu,
                args.seconds,
                100.0 * cpu / args.seconds
            );
        }
        if let Some(m) = r.messages {
            println!(
                "    client received {m} messages ({:.0}/s)",
                m as f64 / args.seconds
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
