//! The operator's command-line tool: `sim teleop` runs a demonstration in virtual time on the
//! in-process harness; `up` starts the service processes for a lab bench; `record` records
//! demonstrations through them in real time; `status` prints their live health.
//!
//! Exit codes: 0 success; 1 the run completed but the demonstration drew less than the success
//! length; 2 bad arguments or configuration; 3 an I/O error (e.g. the CSV file).

pub mod autonomous;
pub mod bench;
pub mod bench_inference;
pub mod bench_remote;
pub mod episode;
pub mod eval;
pub mod faults;
pub mod faults_cmd;
pub mod model;
pub mod record;
pub mod remote;
pub mod sim;
pub mod status;
pub mod supervise;
pub mod train;
pub mod up;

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
    /// iceoryx2 prefix of the deployment; overrides `runtime.prefix`.
    #[arg(long, global = true)]
    pub prefix: Option<String>,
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
    /// Starts the service processes (with --autonomous, inference too); stops them on SIGTERM/Ctrl-C.
    Up(up::UpArgs),
    /// Records teleoperation demonstrations in real time through the processes.
    Record(record::RecordArgs),
    /// Prints the live health of every service.
    Status(StatusArgs),
    /// Trains a policy on recorded episodes and exports it to ONNX.
    Train(train::TrainArgs),
    /// Runs a policy autonomously at edge inclinations in virtual time; the success table.
    Eval(eval::EvalArgs),
    /// Swaps the running inference process's model, or shows it.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Asks the running logger to start or stop an episode.
    #[command(subcommand)]
    Episode(episode::EpisodeCommand),
    /// Measures the runtime (see `bench ipc --help`).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Runs the process-level fault matrix and prints it as a table.
    Faults(faults_cmd::FaultsArgs),
    /// Prints the effective configuration (defaults plus the file) as TOML.
    Config,
}

/// Arguments of `bilateral status`.
#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    /// How long to listen for health frames (s).
    #[arg(long, default_value_t = 0.5)]
    pub wait: f64,
}

/// Runs a parsed command line and maps its outcome to an exit code.
pub fn main(cli: Cli) -> ExitCode {
    let config = match shared::process::load_config(cli.config.as_deref(), cli.prefix.as_deref()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    let prefix = config.runtime.prefix.clone();
    let config_path = cli.config.as_deref();
    let result = match cli.command {
        Command::Sim(cmd) => sim::run(cmd, config),
        Command::Up(args) => up::run(&args, &config, config_path),
        Command::Record(args) => record::run(&args, &config, &prefix, config_path),
        Command::Status(args) => status_command(&args, &prefix),
        Command::Bench(cmd) => bench::run(cmd, &config, &prefix, config_path),
        Command::Train(args) => train::run(&args, config),
        Command::Eval(args) => eval::run(&args, &config),
        Command::Model(cmd) => model::run(cmd, &prefix),
        Command::Episode(cmd) => episode::run(cmd, &prefix),
        Command::Faults(args) => faults_cmd::run(&args, &config, config_path),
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

fn status_command(args: &StatusArgs, prefix: &str) -> anyhow::Result<ExitCode> {
    let window = std::time::Duration::from_secs_f64(args.wait.clamp(0.05, 60.0));
    let frames = status::collect(prefix, window, &[]).map_err(anyhow::Error::msg)?;
    if frames.is_empty() {
        println!("no service reports health under prefix {prefix}");
        return Ok(ExitCode::from(EXIT_UNSUCCESSFUL));
    }
    print!("{}", status::table(&frames));
    Ok(ExitCode::SUCCESS)
}
