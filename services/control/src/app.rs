//! The control process put together: configuration, signals, the health log and the loop.

use crate::service;
use anyhow::Context;
use shared::clock::MonotonicClock;
use shared::frames::{service_id, ControlMode};
use shared::shutdown::Shutdown;
use shared::{health_log, Config};

/// Parses a mode name as used on the command line.
pub fn parse_mode(name: &str) -> Result<ControlMode, String> {
    match name {
        "teleop" | "teleoperation" => Ok(ControlMode::Teleoperation),
        "model1" => Ok(ControlMode::AutonomousModel1),
        "model2" => Ok(ControlMode::AutonomousModel2),
        "hold" | "safe-hold" => Ok(ControlMode::SafeHold),
        other => Err(format!(
            "unknown mode {other:?}: expected teleop, model1, model2 or hold"
        )),
    }
}

/// Runs the control process until SIGTERM or SIGINT.
pub fn run(config: &Config, mode: ControlMode) -> anyhow::Result<()> {
    let shutdown = Shutdown::on_signals().context("cannot install signal handlers")?;
    let prefix = &config.runtime.prefix;
    let log = health_log::spawn(
        prefix,
        service_id::CONTROL,
        "control",
        service::describe_mode,
        shutdown.clone(),
    )?;
    // After the health-log thread exists, so only the loop runs with real-time priority.
    let granted = shared::realtime::request(config.runtime.realtime_priority);
    shared::realtime::report("control", &granted);
    tracing::info!("control: {} mode, prefix {prefix}", mode.name());
    let summary = service::run(config, mode, prefix, &MonotonicClock::new(), &shutdown)
        .context("control loop failed")?;
    shutdown.request();
    let _ = log.join();
    tracing::info!(
        "control: stopped after {} ticks, {} device ticks missed, {} device restarts",
        summary.ticks,
        summary.missed_ticks,
        summary.device_restarts
    );
    Ok(())
}
