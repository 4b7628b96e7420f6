//! `bilateral-control`: the control process.

use clap::Parser;
use shared::process::{self, EXIT_RESOURCE};
use std::path::PathBuf;
use std::process::ExitCode;

/// The control process: observers and the 4-channel law on every device sample.
#[derive(Debug, Parser)]
#[command(name = "bilateral-control", version, about)]
struct Args {
    /// Configuration file (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
    /// iceoryx2 prefix; overrides `runtime.prefix`.
    #[arg(long)]
    prefix: Option<String>,
    /// Mode: teleop, model1, model2 or hold.
    #[arg(long, default_value = "teleop", value_parser = control::app::parse_mode)]
    mode: shared::frames::ControlMode,
}

fn main() -> ExitCode {
    let _log = process::init_logging();
    let args = Args::parse();
    let config = match process::config_or_exit(args.config.as_deref(), args.prefix.as_deref()) {
        Ok(c) => c,
        Err(code) => return code,
    };
    match control::app::run(&config, args.mode) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::from(EXIT_RESOURCE)
        }
    }
}
