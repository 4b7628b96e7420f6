//! `bilateral-logger`: the logger process.

use clap::Parser;
use shared::process::{self, EXIT_CONFIG, EXIT_RESOURCE};
use std::path::PathBuf;
use std::process::ExitCode;

/// The logger process: records every frame of every topic into MCAP episodes.
#[derive(Debug, Parser)]
#[command(name = "bilateral-logger", version, about)]
struct Args {
    /// Configuration file (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
    /// iceoryx2 prefix; overrides `runtime.prefix`.
    #[arg(long)]
    prefix: Option<String>,
    /// Directory of the episodes; overrides `logger.episode_dir`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Starts an episode with this name at once.
    #[arg(long)]
    episode: Option<String>,
    /// With --episode: device samples to record before it closes (0: until stopped).
    #[arg(long, default_value_t = 0)]
    ticks: u64,
}

fn main() -> ExitCode {
    let _log = process::init_logging();
    let args = Args::parse();
    let config = match process::config_or_exit(args.config.as_deref(), args.prefix.as_deref()) {
        Ok(c) => c,
        Err(code) => return code,
    };
    let plan = match args.episode {
        Some(name) => match shared::frames::EpisodeRequest::start(0, 0, &name, args.ticks) {
            Ok(_) => Some(logger::service::EpisodePlan {
                name,
                ticks: args.ticks,
            }),
            Err(e) => {
                tracing::error!("--episode: {e}");
                return ExitCode::from(EXIT_CONFIG);
            }
        },
        None => None,
    };
    let dir = args
        .out
        .unwrap_or_else(|| PathBuf::from(&config.logger.episode_dir));
    match logger::app::run(&config, &dir, plan) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::from(EXIT_RESOURCE)
        }
    }
}
