//! The bridge process's work inside the service skeleton: the loop on the real clock, its
//! health frames also handed to the health-log thread, and the summary line for the log.

use crate::service;
use anyhow::Context as _;
use shared::clock::MonotonicClock;
use shared::service::{Context, Failure};

/// Runs the bridge until SIGTERM or SIGINT.
pub fn run(ctx: &mut Context) -> Result<String, Failure> {
    let mut log = ctx.health_log();
    let summary = service::run(
        &ctx.config,
        ctx.prefix(),
        &MonotonicClock::new(),
        &ctx.shutdown,
        log.as_mut(),
    )
    .context("bridge failed")?;
    Ok(format!(
        "exported {} and imported {} frames ({} refused, {} dropped)",
        summary.exported, summary.imported, summary.refused, summary.dropped
    ))
}
