//! `bilateral bench join`: what a reader that starts or stops costs the loop's publishers.
//! iceoryx2 connects a new subscriber (and lets go of a gone one) inside the publisher's next
//! `send`, so a logger or viewer that (re)starts lengthens that send. The loop's own hops are
//! topics with one reader each (`SAMPLE_TO_CONTROL`, `COMMAND_TO_DEVICE`) and the observers
//! read copies sent after the tick's answer (`DEVICE_SAMPLE`, `TORQUE_COMMAND`); this bench
//! sends on both kinds at 1 kHz, side by side in one run, while an observer joins and leaves
//! the observers' topic, and prints each send's median / p99 / p99.9 / max. The sending thread
//! runs as the device's loop does: `runtime.realtime_priority`, on `runtime.device_cpu`.
//! Then the same for the real loop: the device and control processes with the given config,
//! in phases of 2 s, alternately quiet and with an observer joining and leaving the four
//! topics a logger reads every `--every-ms`, and the device's round trip and unanswered
//! samples of each kind of phase, side by side.

use anyhow::Context;
use clap::Args;
use rig::process::Service;
use rig::supervisor::{Env, RestartPolicy, Supervisor};
use rig::topology::{Plan, Topology};
use shared::frames::{DeviceSample, TorqueCommand};
use shared::ipc::{
    Ipc, COMMAND_TO_DEVICE, CONTROL_STATE, DEVICE_SAMPLE, SIM_TRUTH, TORQUE_COMMAND,
};
use shared::timing::{format_us_columns, Window};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Arguments of `bilateral bench join`.
#[derive(Debug, Args)]
pub struct JoinArgs {
    /// Seconds to send for.
    #[arg(long, default_value_t = 20.0, value_parser = shared::arg_range::seconds_within(1.0, 86_400.0))]
    pub seconds: f64,
    /// An observer joins, stays this long (ms), leaves, and waits as long again.
    #[arg(long, default_value_t = 100.0, value_parser = shared::arg_range::within(1.0, 10_000.0, "ms"))]
    pub every_ms: f64,
}

/// A send slower than this (ns) is counted.
const SLOW_NS: u64 = 100_000;

/// One topic's sends.
#[derive(Default)]
struct Sends {
    window: Window,
    slow: u64,
}

impl Sends {
    fn record(&mut self, nanos: u64) {
        self.window.record(nanos);
        if nanos > SLOW_NS {
            self.slow += 1;
        }
    }
}

/// Runs the bench under a prefix of its own below `prefix`, removed at the end (arguments
/// checked by `BenchCommand::check`).
pub fn run(args: &JoinArgs, config: &shared::Config, prefix: &str) -> anyhow::Result<()> {
    let prefix = format!("{prefix}bench_join_{}_", std::process::id());
    let result = measure(args, config, &prefix);
    shared::ipc::remove_prefix_files(&prefix);
    let (loop_hop, observers, joins) = result?;
    let looped = the_loop(args, config, &format!("{prefix}loop_"));
    shared::ipc::remove_prefix_files(&format!("{prefix}loop_"));
    let looped = looped?;
    println!(
        "bench join: {:.0} s of 1 kHz sends at real-time priority {} on CPU {}; an observer joined and left the observers' topic every {:.0} ms ({joins} joins)",
        args.seconds,
        config.runtime.realtime_priority,
        config
            .runtime
            .device_cpu
            .map_or_else(|| "any".to_owned(), |c| c.to_string()),
        2.0 * args.every_ms
    );
    for (name, s) in [
        ("loop hop (one steady reader):        ", &loop_hop),
        ("observers' topic (a reader joining):", &observers),
    ] {
        println!(
            "  send on the {name} {}; over {} us: {}",
            format_us_columns(&s.window.stats()),
            SLOW_NS / 1000,
            s.slow
        );
    }
    println!(
        "the loop (device and control processes, runtime.wait = \"{}\"), phases of {} s, alternately quiet and with an observer joining the topics a logger reads every {:.0} ms ({} joins):",
        config.runtime.wait.name(),
        PHASE.as_secs(),
        2.0 * args.every_ms,
        looped.joins
    );
    for (name, p) in [
        ("quiet phases:  ", &looped.quiet),
        ("joining phases:", &looped.joining),
    ] {
        println!(
            "  {name} round trip {}; unanswered {} of {} samples",
            format_us_columns(&p.round_trip.stats()),
            p.unanswered,
            p.samples
        );
    }
    Ok(())
}

/// Length of one phase of the loop's part.
const PHASE: Duration = Duration::from_secs(2);

/// The device's samples of one kind of phase.
#[derive(Default)]
struct Phase {
    round_trip: Window,
    unanswered: u64,
    samples: u64,
}

/// The loop's part: both kinds of phase and how often the observer joined.
struct Looped {
    quiet: Phase,
    joining: Phase,
    joins: u64,
}

/// The device and control processes with `config` under `prefix`, read from a steady recorder
/// of the device's samples while an observer joins and leaves in every other phase.
fn the_loop(args: &JoinArgs, config: &shared::Config, prefix: &str) -> anyhow::Result<Looped> {
    let dir = tempfile::tempdir().context("cannot create the bench's directory")?;
    let path = dir.path().join("bench.toml");
    std::fs::write(&path, config.to_toml()).context("cannot write the bench's configuration")?;
    let log = dir.path().join("services.log");
    // Control in teleoperation and the device; nobody else.
    let mut system = Supervisor::start(
        Topology::local(&Plan::default()).without(Service::Logger),
        Env::local(prefix, Some(&path), Some(&log)),
    )?
    .with_policy(RestartPolicy::Never);
    let result = (|| {
        let ipc = Ipc::open(prefix, "bench_join_recorder")?;
        let samples = ipc.recording(DEVICE_SAMPLE)?;
        let observer = Ipc::open(prefix, "bench_join_observer")?;
        std::thread::sleep(crate::loop_timing::WARM_UP);
        while let Ok(Some(_)) = samples.receive() {}
        let mut looped = Looped {
            quiet: Phase::default(),
            joining: Phase::default(),
            joins: 0,
        };
        let hold = Duration::from_secs_f64(args.every_ms / 1e3);
        let start = Instant::now();
        let mut k = 0u32;
        while start.elapsed().as_secs_f64() < args.seconds {
            let joining = k % 2 == 1;
            let phase_end = Instant::now() + PHASE;
            let mut next_flip = Instant::now();
            let mut joined = None;
            while Instant::now() < phase_end {
                if joining && Instant::now() >= next_flip {
                    joined = match joined.take() {
                        None => {
                            looped.joins += 1;
                            Some((
                                observer.recording(DEVICE_SAMPLE)?,
                                observer.recording(TORQUE_COMMAND)?,
                                observer.recording(CONTROL_STATE)?,
                                observer.recording(SIM_TRUTH)?,
                            ))
                        }
                        Some(_) => None,
                    };
                    next_flip += hold;
                }
                let phase = if joining {
                    &mut looped.joining
                } else {
                    &mut looped.quiet
                };
                while let Ok(Some(s)) = samples.receive() {
                    let s: DeviceSample = *s.payload();
                    phase.samples += 1;
                    if s.round_trip_ns > 0 {
                        phase.round_trip.record(s.round_trip_ns);
                    } else {
                        phase.unanswered += 1;
                    }
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            drop(joined);
            k += 1;
        }
        Ok::<_, anyhow::Error>(looped)
    })();
    system.stop();
    result
}

fn measure(
    args: &JoinArgs,
    config: &shared::Config,
    prefix: &str,
) -> anyhow::Result<(Sends, Sends, u64)> {
    let publisher = Ipc::open(prefix, "bench_join_publisher").context("opening iceoryx2")?;
    let to_device = publisher.publisher(COMMAND_TO_DEVICE)?;
    let observed = publisher.publisher(TORQUE_COMMAND)?;
    let reader = Ipc::open(prefix, "bench_join_reader")?;
    let steady = reader.newest(COMMAND_TO_DEVICE)?;

    let stop = Arc::new(AtomicBool::new(false));
    let joiner = {
        let stop = Arc::clone(&stop);
        let prefix = prefix.to_owned();
        let hold = Duration::from_secs_f64(args.every_ms / 1e3);
        std::thread::Builder::new()
            .name("bench-join-observer".into())
            .spawn(move || -> anyhow::Result<u64> {
                let node = Ipc::open(&prefix, "bench_join_observer")?;
                let mut joins = 0;
                while !stop.load(Ordering::Relaxed) {
                    let observer = node.recording(TORQUE_COMMAND)?;
                    joins += 1;
                    std::thread::sleep(hold);
                    drop(observer);
                    std::thread::sleep(hold);
                }
                Ok(joins)
            })?
    };

    // After the observer's thread started, so that only this one runs as the loop does.
    let setup =
        shared::realtime::prepare(config.runtime.realtime_priority, config.runtime.device_cpu);
    shared::realtime::report("bench join", &setup);
    let mut loop_hop = Sends::default();
    let mut observers = Sends::default();
    let start = Instant::now();
    let end = Duration::from_secs_f64(args.seconds);
    let mut next = start;
    let mut seq = 0u64;
    while start.elapsed() < end {
        next += Duration::from_millis(1);
        if let Some(d) = next.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        let command = TorqueCommand {
            sample_seq: seq,
            ..TorqueCommand::default()
        };
        let t0 = Instant::now();
        let _ = to_device.send_copy(command);
        let t1 = Instant::now();
        let _ = observed.send_copy(command);
        let t2 = Instant::now();
        loop_hop.record((t1 - t0).as_nanos() as u64);
        observers.record((t2 - t1).as_nanos() as u64);
        while let Ok(Some(_)) = steady.receive() {}
        seq += 1;
    }
    stop.store(true, Ordering::Relaxed);
    let joins = joiner
        .join()
        .map_err(|_| anyhow::anyhow!("the observer thread panicked"))??;
    Ok((loop_hop, observers, joins))
}
