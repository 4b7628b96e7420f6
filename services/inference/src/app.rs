//! The inference process put together: the model to start with, signals, the health log and
//! the loop.

use crate::loader::{check, Requirements};
use crate::service;
use anyhow::Context;
use onnx_policy::OrtPolicy;
use shared::clock::MonotonicClock;
use shared::frames::service_id;
use shared::shutdown::Shutdown;
use shared::timing::format_us;
use shared::{health_log, Config};
use std::path::Path;

/// Opens the model the process starts with: `model` if given, else `inference.model`, checked
/// like every later swap (kind `kind` if given, the configured policy period, a dry run).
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
    let required = Requirements {
        model_kind: kind.unwrap_or(policy.metadata().model_kind),
        policy_period_s: config.training.policy_period_s,
    };
    check(policy, &required).with_context(|| format!("cannot start with model {}", path.display()))
}

/// Runs the inference process with `policy` until SIGTERM or SIGINT; returns the loop's summary.
pub fn run(config: &Config, policy: OrtPolicy) -> anyhow::Result<service::Summary> {
    let shutdown = Shutdown::on_signals().context("cannot install signal handlers")?;
    let prefix = &config.runtime.prefix;
    let log = health_log::spawn(
        prefix,
        service_id::INFERENCE,
        "inference",
        service::describe_state,
        shutdown.clone(),
    )?;
    let summary = service::run(config, policy, prefix, &MonotonicClock::new(), &shutdown)
        .context("inference loop failed")?;
    shutdown.request();
    let _ = log.join();
    tracing::info!(
        "inference: stopped after {} steps ({} failed, {} periods missed), {} swaps, {} refused; \
         step time {}",
        summary.steps,
        summary.failed_steps,
        summary.missed_periods,
        summary.swaps,
        summary.rejected,
        format_us(&summary.step_time.stats()),
    );
    Ok(summary)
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
