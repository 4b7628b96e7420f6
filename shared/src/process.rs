//! What every service binary does the same way: its exit codes, loading the configuration, and
//! logging through tracing to stderr via a non-blocking writer (a slow terminal or journal
//! never stalls a loop; lines are dropped instead and counted by tracing-appender).

use crate::config::{Config, ConfigError};
use std::path::Path;

pub use crate::exit::{EXIT_CONFIG, EXIT_FAILURE, EXIT_OK, EXIT_RESOURCE};

/// Loads the config file, or the defaults when none is given, and applies a prefix override.
pub fn load_config(path: Option<&Path>, prefix: Option<&str>) -> Result<Config, ConfigError> {
    let mut config = match path {
        Some(p) => Config::load(p)?,
        None => Config::default(),
    };
    if let Some(prefix) = prefix {
        config.runtime.prefix = prefix.to_owned();
        config.validate()?;
    }
    Ok(config)
}

/// [`load_config`] for a service's `main`: on error, logs it and gives the exit code to return
/// ([`EXIT_CONFIG`]).
pub fn config_or_exit(
    path: Option<&Path>,
    prefix: Option<&str>,
) -> Result<Config, std::process::ExitCode> {
    load_config(path, prefix).map_err(|e| {
        tracing::error!("{e}");
        std::process::ExitCode::from(EXIT_CONFIG)
    })
}

/// Starts logging to stderr (level from `RUST_LOG`, default `info`). Keep the returned guard
/// alive until the process ends: dropping it flushes the log.
pub fn init_logging() -> tracing_appender::non_blocking::WorkerGuard {
    let (writer, guard) = tracing_appender::non_blocking(std::io::stderr());
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(writer)
        // Colour only on a terminal: under systemd stderr goes to the journal.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
    guard
}
