//! The logger process put together: configuration, signals, the health log and the loop.

use crate::service::{self, EpisodePlan};
use anyhow::Context;
use shared::clock::MonotonicClock;
use shared::frames::service_id;
use shared::shutdown::Shutdown;
use shared::{health_log, Config};
use std::path::Path;

fn describe(state: u32) -> String {
    if state == 1 {
        "recording an episode".into()
    } else {
        "idle (no episode open)".into()
    }
}

/// Runs the logger until SIGTERM or SIGINT, writing episodes into `dir`.
pub fn run(config: &Config, dir: &Path, initial: Option<EpisodePlan>) -> anyhow::Result<()> {
    let shutdown = Shutdown::on_signals().context("cannot install signal handlers")?;
    let prefix = &config.runtime.prefix;
    let log = health_log::spawn(
        prefix,
        service_id::LOGGER,
        "logger",
        describe,
        shutdown.clone(),
    )?;
    tracing::info!("logger: episodes in {}, prefix {prefix}", dir.display());
    let summary = service::run(
        config,
        prefix,
        dir,
        initial,
        &MonotonicClock::new(),
        &shutdown,
    )
    .context("logger failed")?;
    shutdown.request();
    let _ = log.join();
    let lost: u64 = summary.lost.iter().sum();
    tracing::info!(
        "logger: stopped; {} episodes written, {lost} frames lost in all",
        summary.episodes.len()
    );
    Ok(())
}
