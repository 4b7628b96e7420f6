//! The operator's command-line tool. `bilateral sim teleop` runs one teleoperation
//! demonstration in virtual time on the in-process harness and prints its metrics.
//!
//! Exit codes: 0 success; 1 the run completed but the demonstration drew less than the success
//! length; 2 bad arguments or configuration; 3 an I/O error (e.g. the CSV file).

pub mod sim;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Exit code: bad arguments or configuration.
pub const EXIT_CONFIG: u8 = 2;
/// Exit code: an output could not be written.
pub const EXIT_IO: u8 = 3;
/// Exit code: the run completed but did not succeed.
pub const EXIT_UNSUCCESSFUL: u8 = 1;

/// The bilateral-control imitation-learning runtime.
#[derive(Debug, Parser)]
#[command(name = "bilateral", version, about)]
pub struct Cli {
    /// Configuration file (TOML); defaults are the paper's tables and the simulated lab.
    #[arg(long, global = true)]
    pub config: Option<PathBuf>,
    /// What to do.
    #[command(subcommand)]
    pub command: Command,
}

/// Subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Runs on the in-process simulator in virtual time.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// Prints the effective configuration (defaults plus the file) as TOML.
    Config,
}

/// Runs a parsed command line and maps its outcome to an exit code.
pub fn main(cli: Cli) -> ExitCode {
    let config = match load_config(cli.config.as_deref()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    let result = match cli.command {
        Command::Sim(cmd) => sim::run(cmd, config),
        Command::Config => {
            print!("{}", config.to_toml());
            Ok(ExitCode::SUCCESS)
        }
    };
    result.unwrap_or_else(|e| {
        eprintln!("error: {e:#}");
        ExitCode::from(EXIT_IO)
    })
}

/// Loads the configuration file, or the defaults when none is given.
pub fn load_config(path: Option<&std::path::Path>) -> anyhow::Result<shared::Config> {
    match path {
        Some(p) => Ok(shared::Config::load(p)?),
        None => Ok(shared::Config::default()),
    }
}

/// Logs to stderr through tracing; `RUST_LOG` sets the level (default `info`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .try_init();
}
