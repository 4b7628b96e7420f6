//! The logger process's work in the service skeleton (`shared::service`): the episode directory
//! and the loop.

use crate::service::{self, EpisodePlan};
use anyhow::Context as _;
use shared::clock::MonotonicClock;
use shared::service::{Context, Failure};
use std::path::Path;

/// The logger's work in the service skeleton: episodes into `dir` until SIGTERM or SIGINT.
/// Returns the summary line.
pub fn run(ctx: &mut Context, dir: &Path, initial: Option<EpisodePlan>) -> Result<String, Failure> {
    tracing::info!(
        "logger: episodes in {}, prefix {}",
        dir.display(),
        ctx.prefix()
    );
    let summary =
        service::run(ctx, dir, initial, &MonotonicClock::new()).context("logger failed")?;
    let lost: u64 = summary.lost.iter().sum();
    Ok(format!(
        "{} episodes written, {lost} frames lost in all",
        summary.episodes.len()
    ))
}
