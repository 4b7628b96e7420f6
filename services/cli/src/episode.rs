//! `bilateral episode start NAME` / `bilateral episode stop`: asks the running logger to open or
//! close an episode, and waits until its health confirms it.

use clap::Subcommand;
use rig::health::collect;
use shared::clock::{Clock, MonotonicClock};
use shared::frames::{service_id, EpisodeRequest};
use shared::ipc::{Ipc, EPISODE_REQUEST};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Episode subcommands.
#[derive(Debug, Subcommand)]
pub enum EpisodeCommand {
    /// Opens episode NAME (the file NAME.mcap in the logger's directory).
    Start {
        /// Episode name: letters, digits, '-', '_', '.'.
        name: String,
        /// Device samples to record before it closes by itself (0: until stopped).
        #[arg(long, default_value_t = 0)]
        ticks: u64,
    },
    /// Closes the open episode.
    Stop,
}

/// How long to wait for the logger to confirm.
const CONFIRM_TIMEOUT: Duration = Duration::from_secs(3);

/// Sends the request and waits for the logger's health to show it.
pub fn run(cmd: EpisodeCommand, prefix: &str) -> anyhow::Result<ExitCode> {
    let clock = MonotonicClock::new();
    let (request, want_open) = match &cmd {
        EpisodeCommand::Start { name, ticks } => {
            (EpisodeRequest::start(0, clock.now(), name, *ticks)?, true)
        }
        EpisodeCommand::Stop => (EpisodeRequest::stop(0, clock.now()), false),
    };
    let ipc = Ipc::open(prefix, "episode-request")?;
    let publisher = ipc.publisher(EPISODE_REQUEST)?;
    publisher
        .send_copy(request)
        .map_err(|e| anyhow::anyhow!("cannot send the request: {e:?}"))?;
    let start = Instant::now();
    while start.elapsed() < CONFIRM_TIMEOUT {
        let health = collect(prefix, Duration::from_millis(150), &[service_id::LOGGER])?;
        if let Some(h) = health.get(&service_id::LOGGER) {
            if (h.state == 1) == want_open && h.header.stamp_ns > request.header.stamp_ns {
                println!(
                    "logger: episode {}",
                    if want_open { "recording" } else { "closed" }
                );
                return Ok(ExitCode::SUCCESS);
            }
        }
    }
    eprintln!(
        "error: the logger under prefix {prefix} did not confirm within {:.0} s (is it running?)",
        CONFIRM_TIMEOUT.as_secs_f64()
    );
    Ok(ExitCode::from(shared::exit::EXIT_FAILURE))
}

impl EpisodeCommand {
    /// Refuses an episode name the logger would not take (exit code 2).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        match self {
            EpisodeCommand::Start { name, .. } => crate::args::episode_name(name),
            EpisodeCommand::Stop => Ok(()),
        }
    }
}
