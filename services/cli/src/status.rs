//! `bilateral status`: the live health of every service under a prefix, read from the health
//! topic for a moment, and the real-time loops' set-up and tick parts from their profiles.

use shared::frames::{
    profile_part, realtime_bits, service_id, wait_kind, Health, LoopProfile, TimingStats,
};
use shared::health_state::{service_name, ServiceState};
use shared::ipc::{Ipc, IpcError, LOOP_PROFILE};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

fn us(s: &TimingStats) -> String {
    if s.max_ns == 0 {
        "-".into()
    } else {
        format!(
            "{:.0}/{:.0}",
            s.median_ns as f64 / 1e3,
            s.p99_ns as f64 / 1e3
        )
    }
}

/// Formats the table `bilateral status` prints.
pub fn table(frames: &BTreeMap<u32, Health>) -> String {
    let mut out = format!(
        "{:<10} {:<32} {:>9} {:>7} {:>7} {:>13} {:>13} {:>13} {:>13}\n",
        "service",
        "state",
        "ticks",
        "missed",
        "faults",
        "period us",
        "compute us",
        "lateness us",
        "round trip us"
    );
    out.push_str("           (timings: median/p99 over the last health window)\n");
    for h in frames.values() {
        out.push_str(&format!(
            "{:<10} {:<32} {:>9} {:>7} {:>7} {:>13} {:>13} {:>13} {:>13}\n",
            service_name(h.service),
            ServiceState::of_health(h),
            h.ticks,
            h.missed_ticks,
            h.faults,
            us(&h.period),
            us(&h.compute),
            us(&h.lateness),
            us(&h.round_trip)
        ));
    }
    out
}

/// The newest loop profile of each real-time loop under `prefix`, listened to for `window`.
pub fn collect_profiles(
    prefix: &str,
    window: Duration,
) -> Result<BTreeMap<u32, LoopProfile>, IpcError> {
    let ipc = Ipc::open(prefix, "status-profile")?;
    let sub = ipc.recording(LOOP_PROFILE)?;
    let start = Instant::now();
    let mut newest = BTreeMap::new();
    while start.elapsed() < window {
        while let Ok(Some(sample)) = sub.receive() {
            let p: LoopProfile = *sample.payload();
            newest.insert(p.service, p);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    Ok(newest)
}

/// What a loop holds of its real-time set-up, in words: "FIFO 40, memory locked,
/// cpu_dma_latency 0, stack prefaulted, CPU 1".
pub fn realtime_words(p: &LoopProfile) -> String {
    let mut words = Vec::new();
    let has = |bit| p.realtime & bit != 0;
    words.push(if has(realtime_bits::FIFO) {
        format!("FIFO {}", p.priority)
    } else {
        "normal scheduling".into()
    });
    for (bit, word) in [
        (realtime_bits::MEMORY_LOCKED, "memory locked"),
        (realtime_bits::DMA_LATENCY, "cpu_dma_latency 0"),
        (realtime_bits::STACK_PREFAULTED, "stack prefaulted"),
    ] {
        if has(bit) {
            words.push(word.into());
        }
    }
    words.push(if has(realtime_bits::PINNED) {
        format!("CPU {}", p.cpu)
    } else {
        "any CPU".into()
    });
    words.join(", ")
}

/// The loops' set-up and where their ticks go, part by part (`bilateral status`).
pub fn profile_table(profiles: &BTreeMap<u32, LoopProfile>) -> String {
    let mut out = String::new();
    for p in profiles.values() {
        let wait = if p.wait == wait_kind::SPIN {
            "fast path (spin)"
        } else {
            "event wake-ups"
        };
        out.push_str(&format!(
            "{}: {wait}; {}; ticks on the fast path {}, by event {}\n",
            service_name(p.service),
            realtime_words(p),
            p.fast_ticks,
            p.event_ticks
        ));
        let names = match p.service {
            service_id::DEVICE => profile_part::DEVICE,
            _ => profile_part::CONTROL,
        };
        for (name, stats) in names.iter().zip(&p.parts) {
            out.push_str(&format!("    {name:<26} {:>13} us\n", us(stats)));
        }
    }
    out
}

/// Arguments of `bilateral status`.
#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    /// How long to listen for health frames (s).
    #[arg(long, default_value_t = 0.5, value_parser = shared::arg_range::seconds_within(0.0, 60.0))]
    pub wait: f64,
}

/// Runs `bilateral status`: the newest health of every service under `prefix`, and the loops'
/// profiles; exit code 1 if no service reports.
pub fn run(args: &StatusArgs, prefix: &str) -> anyhow::Result<std::process::ExitCode> {
    let window = Duration::from_secs_f64(args.wait.clamp(0.05, 60.0));
    let frames = rig::health::collect(prefix, window, &[])?;
    if frames.is_empty() {
        println!("no service reports health under prefix {prefix}");
        return Ok(shared::exit::ExitClass::Failed.exit_code());
    }
    print!("{}", table(&frames));
    let profiles = collect_profiles(prefix, window.max(Duration::from_millis(300)))?;
    if !profiles.is_empty() {
        println!("real-time loops (tick parts: median/p99 over the last health window):");
        print!("{}", profile_table(&profiles));
    }
    Ok(std::process::ExitCode::SUCCESS)
}
