//! `bilateral-inference`: the inference process.

use clap::Parser;
use shared::process::{self, EXIT_CONFIG, EXIT_RESOURCE};
use std::path::PathBuf;
use std::process::ExitCode;

/// The inference process: an ONNX LSTM policy stepped at its period on the control states.
#[derive(Debug, Parser)]
#[command(name = "bilateral-inference", version, about)]
struct Args {
    /// Configuration file (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
    /// iceoryx2 prefix; overrides `runtime.prefix`.
    #[arg(long)]
    prefix: Option<String>,
    /// ONNX model to start with; overrides `inference.model`.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Model kind the control mode expects (1 or 2); default: the starting model's.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=2))]
    kind: Option<u32>,
    /// Write the step-time statistics of the whole run here as JSON on exit.
    #[arg(long)]
    stats: Option<PathBuf>,
}

fn main() -> ExitCode {
    let _log = process::init_logging();
    let args = Args::parse();
    let config = match process::config_or_exit(args.config.as_deref(), args.prefix.as_deref()) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let policy = match inference::app::initial_model(&config, args.model.as_deref(), args.kind) {
        Ok(p) => p,
        Err(e) => {
            tracing::error!("{e:#}");
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    match inference::app::run(&config, policy) {
        Ok(summary) => match args.stats {
            Some(path) => match inference::app::write_stats(&path, &summary) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    tracing::error!("{e:#}");
                    ExitCode::from(EXIT_RESOURCE)
                }
            },
            None => ExitCode::SUCCESS,
        },
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::from(EXIT_RESOURCE)
        }
    }
}
