//! The inference process's work in the service skeleton (`shared::service`): the model to
//! start with and the loop.

use crate::loader::{check, Requirements};
use crate::service;
use anyhow::Context as _;
use onnx_policy::OrtPolicy;
use shared::clock::MonotonicClock;
use shared::service::{Context, Failure};
use shared::timing::format_us;
use shared::Config;
use std::path::Path;

/// Opens the model the process starts with: `model` if given, else `inference.model`, checked
/// like every later swap (commands of kind `kind` if given, else of its own; a policy period of
/// whole control periods; a dry run).
pub fn initial_model(
    config: &Config,
    model: Option<&Path>,
    kind: Option<u32>,
) -> anyhow::Result<OrtPolicy> {
    let path = match model {
        Some(p) => p.to_path_buf(),
        None if !config.inference.model.is_empty() => config.inference.model.clone().into(),
        None => anyhow::bail!(
            "no model to start with: give --model FILE or set inference.model in the config"
        ),
    };
    let library = config.inference.library();
    let policy = OrtPolicy::open(&path, library)
        .with_context(|| format!("cannot start with model {}", path.display()))?;
    let own = shared::frames::model_kind::commands_of(policy.metadata().model_kind);
    let required = Requirements {
        // An unknown kind is refused by the check, naming the kind.
        commands: kind.or(own).unwrap_or(u32::MAX),
        control_period_s: config.control.period_s,
    };
    check(policy, &required).with_context(|| format!("cannot start with model {}", path.display()))
}

/// The inference process's work in the service skeleton: the loop with `policy` until SIGTERM or
/// SIGINT; returns the loop's summary.
pub fn run(ctx: &mut Context, policy: OrtPolicy) -> Result<service::Summary, Failure> {
    let summary =
        service::run(ctx, policy, &MonotonicClock::new()).context("inference loop failed")?;
    Ok(summary)
}

/// The summary line of a run.
pub fn describe_summary(summary: &service::Summary) -> String {
    format!(
        "{} steps ({} failed, {} periods missed), {} swaps, {} refused; step time {}",
        summary.steps,
        summary.failed_steps,
        summary.missed_periods,
        summary.swaps,
        summary.rejected,
        format_us(&summary.step_time.stats()),
    )
}

/// The whole-run statistics `--stats` writes.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunStats {
    /// Commands published.
    pub steps: u64,
    /// Failed steps.
    pub failed_steps: u64,
    /// Missed policy periods.
    pub missed_periods: u64,
    /// Models swapped in.
    pub swaps: u64,
    /// Models refused.
    pub rejected: u64,
    /// Step time over the whole run (ns).
    pub step_time: shared::frames::TimingStats,
}

/// Writes `summary` to `path` as JSON.
pub fn write_stats(path: &Path, summary: &service::Summary) -> anyhow::Result<()> {
    let stats = RunStats {
        steps: summary.steps,
        failed_steps: summary.failed_steps,
        missed_periods: summary.missed_periods,
        swaps: summary.swaps,
        rejected: summary.rejected,
        step_time: summary.step_time.stats(),
    };
    let text = serde_json::to_string_pretty(&stats)?;
    std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))
}
