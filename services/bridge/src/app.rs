//! The bridge process put together: configuration, signals, the health log and the loop.

use crate::service;
use anyhow::Context;
use shared::clock::MonotonicClock;
use shared::frames::service_id;
use shared::shutdown::Shutdown;
use shared::{health_log, Config};

/// Runs the bridge until SIGTERM or SIGINT.
pub fn run(config: &Config) -> anyhow::Result<()> {
    let shutdown = Shutdown::on_signals().context("cannot install signal handlers")?;
    let prefix = &config.runtime.prefix;
    let log = health_log::spawn(
        prefix,
        service_id::BRIDGE,
        "bridge",
        service::describe_state,
        shutdown.clone(),
    )?;
    let result = service::run(config, prefix, &MonotonicClock::new(), &shutdown);
    shutdown.request();
    let _ = log.join();
    let summary = result.context("bridge failed")?;
    tracing::info!(
        "bridge: stopped after exporting {} and importing {} frames ({} refused, {} dropped)",
        summary.exported,
        summary.imported,
        summary.refused,
        summary.dropped
    );
    Ok(())
}
