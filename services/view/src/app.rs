//! The viewer process's work inside the service skeleton: the loop on the real clock and the
//! summary line for the log.

use crate::service;
use anyhow::Context as _;
use shared::clock::MonotonicClock;
use shared::service::{Context, Failure};

/// Runs the viewer until SIGTERM or SIGINT.
pub fn run(ctx: &mut Context) -> Result<String, Failure> {
    let summary = service::run(ctx, &MonotonicClock::new(), |_| {}).context("viewer failed")?;
    Ok(format!(
        "{} frames taken, {} forwarded, {} scene updates",
        summary.received, summary.forwarded, summary.scenes
    ))
}
