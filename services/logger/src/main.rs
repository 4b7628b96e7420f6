//! `bilateral-logger`: the logger process.

use clap::Parser;
use shared::frames::service_id;
use shared::service::{CommonArgs, Failure, Spec};
use std::path::PathBuf;
use std::process::ExitCode;

/// The logger process: records every frame of every topic into MCAP episodes.
#[derive(Debug, Parser)]
#[command(name = "bilateral-logger", version, about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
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
    let args = Args::parse();
    let spec = Spec {
        name: "logger",
        id: service_id::LOGGER,
        describe: shared::health_state::LoggerState::describe,
        realtime_cpu: None,
    };
    shared::service::run(spec, args.common.load(), |ctx| {
        let plan = match args.episode {
            Some(name) => {
                shared::frames::EpisodeRequest::start(0, 0, &name, args.ticks)
                    .map_err(|e| Failure::Config(anyhow::anyhow!("--episode: {e}")))?;
                Some(logger::service::EpisodePlan {
                    name,
                    ticks: args.ticks,
                })
            }
            None => None,
        };
        let dir = args
            .out
            .clone()
            .unwrap_or_else(|| PathBuf::from(&ctx.config.logger.episode_dir));
        logger::app::run(ctx, &dir, plan)
    })
}
