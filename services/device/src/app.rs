//! The device process put together: configuration with the command line's overrides, signals,
//! the backend (the simulator with its virtual operator, or the Touch arms), the health log,
//! and the loop.

use crate::service;
use crate::sim::{Driver, Simulator};
use crate::touch::TouchBackend;
use anyhow::Context;
use shared::clock::MonotonicClock;
use shared::config::DeviceBackend;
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

/// The simulator with the master held by `hands`.
fn simulator(config: &Config, hands: Hands) -> Simulator {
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
    tracing::info!(
        "device: simulator, ruler at {} deg, {} seed {seed}, prefix {}",
        config.simulator.world.ruler_angle_deg,
        match hands {
            Hands::Operator => "operator holding the master, demonstration",
            Hands::Nobody => "nobody holding the master, start point of",
        },
        config.runtime.prefix
    );
    Simulator::new(&config.simulator, config.control.period_s, driver)
}

/// Runs the device (the simulator or the Touch arms, as configured) until SIGTERM or SIGINT.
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
    let summary = match config.device.backend {
        DeviceBackend::Simulator => {
            let mut sim = simulator(config, hands);
            let summary = service::run(config, &mut sim, prefix, &MonotonicClock::new(), &shutdown)
                .context("device loop failed")?;
            tracing::info!("device: drew {:.1} mm", sim.drawn_length_m() * 1e3);
            summary
        }
        DeviceBackend::Touch => {
            let t = &config.device.touch;
            let mut touch = TouchBackend::open(t).context("cannot start the Touch backend")?;
            tracing::info!(
                "device: Touch arms {:?} (master) and {:?} (slave) through {}, prefix {prefix}",
                t.master,
                t.slave,
                t.library
            );
            service::run(
                config,
                &mut touch,
                prefix,
                &MonotonicClock::new(),
                &shutdown,
            )
            .context("device loop failed")?
        }
    };
    shutdown.request();
    let _ = log.join();
    tracing::info!(
        "device: stopped after {} ticks, {} missed, {} without a fresh command",
        summary.ticks,
        summary.missed_ticks,
        summary.stale_ticks,
    );
    Ok(())
}
