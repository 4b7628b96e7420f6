//! The device process put together: configuration with the command line's overrides, signals,
//! the simulated backend with its virtual operator, the health log, and the loop.

use crate::service;
use crate::sim::{Driver, Simulator};
use anyhow::Context;
use shared::clock::MonotonicClock;
use shared::frames::service_id;
use shared::shutdown::Shutdown;
use shared::{health_log, process, Config};
use std::path::Path;

/// The configuration of a device process: the file (or defaults) with the overrides applied
/// and validated.
pub fn configure(
    file: Option<&Path>,
    prefix: Option<&str>,
    seed: Option<u64>,
    angle: Option<f64>,
) -> anyhow::Result<Config> {
    let mut config = process::load_config(file, prefix)?;
    if let Some(seed) = seed {
        config.device.seed = seed;
    }
    if let Some(angle) = angle {
        config.simulator.world.ruler_angle_deg = angle;
    }
    config.validate()?;
    Ok(config)
}

/// Who holds the simulated master.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hands {
    /// The virtual operator performs the demonstration `device.seed` draws.
    Operator,
    /// Nobody: both arms start at point 1 of that demonstration (autonomous runs).
    Nobody,
}

/// Runs the simulated device until SIGTERM or SIGINT.
pub fn run(config: &Config, hands: Hands) -> anyhow::Result<()> {
    let shutdown = Shutdown::on_signals().context("cannot install signal handlers")?;
    let prefix = &config.runtime.prefix;
    let log = health_log::spawn(
        prefix,
        service_id::DEVICE,
        "device",
        service::describe_status,
        shutdown.clone(),
    )?;
    // After the health-log thread exists, so only the loop runs with real-time priority.
    let granted = shared::realtime::request(config.runtime.realtime_priority);
    shared::realtime::report("device", &granted);
    let seed = config.device.seed;
    let driver = match hands {
        Hands::Operator => Driver::Operator {
            config: config.operator.clone(),
            seed,
        },
        Hands::Nobody => Driver::Nobody {
            start: crate::sim::start_pose(&config.simulator, &config.operator, seed),
        },
    };
    let mut sim = Simulator::new(&config.simulator, config.control.period_s, driver);
    tracing::info!(
        "device: simulator, ruler at {} deg, {} seed {seed}, prefix {prefix}",
        config.simulator.world.ruler_angle_deg,
        match hands {
            Hands::Operator => "operator holding the master, demonstration",
            Hands::Nobody => "nobody holding the master, start point of",
        }
    );
    let summary = service::run(config, &mut sim, prefix, &MonotonicClock::new(), &shutdown)
        .context("device loop failed")?;
    shutdown.request();
    let _ = log.join();
    tracing::info!(
        "device: stopped after {} ticks, {} missed, {} without a fresh command, drew {:.1} mm",
        summary.ticks,
        summary.missed_ticks,
        summary.stale_ticks,
        sim.drawn_length_m() * 1e3
    );
    Ok(())
}
