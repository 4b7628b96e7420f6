//! `bilateral-bridge`: the zenoh bridge process.

use clap::Parser;
use shared::process::{self, EXIT_RESOURCE};
use std::path::PathBuf;
use std::process::ExitCode;

/// The zenoh bridge: this machine's shared-memory topics to another machine's, per `[bridge]`.
#[derive(Debug, Parser)]
#[command(name = "bilateral-bridge", version)]
struct Args {
    /// Configuration file (TOML); its `[bridge]` section says what to forward and where.
    #[arg(long)]
    config: Option<PathBuf>,
    /// iceoryx2 prefix; overrides `runtime.prefix`.
    #[arg(long)]
    prefix: Option<String>,
}

fn main() -> ExitCode {
    let _log = process::init_logging();
    let args = Args::parse();
    let config = match process::config_or_exit(args.config.as_deref(), args.prefix.as_deref()) {
        Ok(c) => c,
        Err(code) => return code,
    };
    match bridge::app::run(&config) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::from(EXIT_RESOURCE)
        }
    }
}
