//! The operator's command-line tool, one module per command (its clap arguments, its
//! `check` of what clap cannot check, its `run`): `sim teleop` runs a demonstration in virtual
//! time on the in-process harness; `up` starts the service processes for a lab bench; `record`
//! records demonstrations through them in real time; `status` prints their live health;
//! `train`, `eval`, `model`, `episode`, `bench` and `faults` do what their help says. Errors and
//! exit codes are [`error`]'s.

mod args;
pub mod assist;
pub mod autonomous;
pub mod bench;
pub mod console;
pub mod doctor;
pub mod episode;
pub mod error;
pub mod eval;
pub mod eval_processes;
#[cfg(feature = "full")]
pub mod export;
#[cfg(feature = "full")]
pub mod faults_cmd;
pub mod identify;
pub mod model;
pub mod record;
pub mod rounds;
pub mod sim;
pub mod status;
#[cfg(feature = "full")]
pub mod train;
pub mod up;
#[cfg(feature = "full")]
pub mod view;

use clap::{Parser, Subcommand};
pub use error::CliError;
pub use shared::exit::{ExitClass, EXIT_CONFIG, EXIT_FAILURE, EXIT_RESOURCE};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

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
    Status(status::StatusArgs),
    /// Trains a policy on recorded episodes and exports it to ONNX.
    #[cfg(feature = "full")]
    Train(train::TrainArgs),
    /// Runs a policy autonomously at edge inclinations in virtual time; the success table.
    Eval(eval::EvalArgs),
    /// Runs a policy assisted in virtual time, the virtual corrector on the master; writes the
    /// runs it corrected as correction episodes (a correction round).
    Assist(assist::AssistArgs),
    /// The correction rounds' table and figure from their evaluation and assisted runs.
    Rounds(rounds::RoundsArgs),
    /// Swaps the running inference process's model, shows it, or checks a model file.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Writes recorded episodes in another tool's format (a LeRobot dataset).
    #[cfg(feature = "full")]
    #[command(subcommand)]
    Export(export::ExportCommand),
    /// Asks the running logger to start or stop an episode.
    #[command(subcommand)]
    Episode(episode::EpisodeCommand),
    /// Measures the runtime (see `bench ipc --help`).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Runs the process-level fault matrix and prints it as a table.
    #[cfg(feature = "full")]
    Faults(faults_cmd::FaultsArgs),
    /// Measures each arm's inertia, friction and gravity through the device process, writes
    /// them as a config fragment (with --verify, checks the observers in free air).
    Identify(identify::IdentifyArgs),
    /// Checks this PC for running the 1 kHz loops: pass / warn / fail with the fix.
    Doctor(doctor::DoctorArgs),
    /// Shows a recorded episode in Foxglove with the 3D scene (served, or exported to MCAP).
    #[cfg(feature = "full")]
    View(view::ViewArgs),
    /// Prints the effective configuration (defaults plus the file) as TOML.
    Config,
    /// A command this build leaves out (built without the feature `full`): refused, saying how
    /// to build it.
    #[cfg(not(feature = "full"))]
    #[command(external_subcommand)]
    Missing(Vec<String>),
}

impl Command {
    /// Refuses bad arguments before the command starts anything (exit code 2): input files
    /// that do not exist, names the services would refuse, combinations of options. What clap
    /// can check (types, choices, required options, lengths and counts out of range through
    /// `shared::arg_range` and its ranged integers) it already has; the rest is each command's
    /// `check`.
    pub fn check(&self) -> Result<(), CliError> {
        match self {
            Command::Sim(c) => c.check(),
            Command::Up(a) => a.check(),
            Command::Record(_) | Command::Status(_) => Ok(()),
            #[cfg(feature = "full")]
            Command::Train(a) => a.check(),
            Command::Eval(a) => a.check(),
            Command::Assist(a) => a.check(),
            Command::Rounds(a) => a.check(),
            Command::Model(c) => c.check(),
            #[cfg(feature = "full")]
            Command::Export(c) => c.check(),
            Command::Episode(c) => c.check(),
            Command::Bench(c) => c.check(),
            #[cfg(feature = "full")]
            Command::Faults(a) => a.check(),
            Command::Identify(a) => a.check(),
            Command::Doctor(a) => a.check(),
            #[cfg(feature = "full")]
            Command::View(a) => a.check(),
            Command::Config => Ok(()),
            #[cfg(not(feature = "full"))]
            Command::Missing(words) => Err(error::not_in_this_build(words)),
        }
    }
}

/// Runs a parsed command line and maps its outcome to an exit code.
pub fn main(cli: Cli) -> ExitCode {
    let config = match shared::process::load_config(cli.config.as_deref(), cli.prefix.as_deref()) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitClass::BadInput.exit_code();
        }
    };
    let prefix = config.runtime.prefix.clone();
    let result = cli
        .command
        .check()
        .map_err(anyhow::Error::from)
        .and_then(|()| run_command(cli.command, config, cli.config.as_deref()));
    // Every node this process opened is dropped by now; if none is left under the prefix, the
    // one file iceoryx2 leaves behind goes too.
    let _ = shared::shm::release_prefix(&prefix);
    result.unwrap_or_else(|e| {
        let class = error::exit_class(&e);
        eprintln!("error: {e:#}");
        if e.chain().any(|c| c.is::<shared::ipc::IpcError>()) {
            let dir = Path::new(shared::shm::SHM_DIR);
            if let Some(why) = shared::shm::wrong_user(dir, &prefix, shared::shm::current_uid()) {
                eprintln!("error: {why}");
            }
        }
        class.exit_code()
    })
}

fn run_command(
    command: Command,
    config: shared::Config,
    config_path: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    let prefix = config.runtime.prefix.clone();
    match command {
        Command::Sim(cmd) => sim::run(cmd, config),
        Command::Up(args) if args.autonomous || args.mode == up::ModeArg::Assist => {
            autonomous::run(&args, &config, config_path)
        }
        Command::Up(args) => up::run(&args, &config, config_path),
        Command::Record(args) => record::run(&args, &config, &prefix, config_path),
        Command::Status(args) => status::run(&args, &prefix),
        Command::Bench(cmd) => bench::run(cmd, &config, &prefix, config_path),
        #[cfg(feature = "full")]
        Command::Train(args) => train::run(&args, config),
        Command::Eval(args) => eval::run(&args, &config),
        Command::Assist(args) => assist::run(&args, &config),
        Command::Rounds(args) => rounds::run(&args),
        Command::Model(cmd) => model::run(cmd, &prefix, &config),
        #[cfg(feature = "full")]
        Command::Export(cmd) => export::run(&cmd, &config),
        Command::Episode(cmd) => episode::run(cmd, &prefix),
        #[cfg(feature = "full")]
        Command::Faults(args) => faults_cmd::run(&args, &config, config_path),
        Command::Doctor(args) => doctor::run(&args, &config),
        Command::Identify(args) => identify::run(&args, &config, config_path),
        #[cfg(feature = "full")]
        Command::View(args) => view::run(&args, &config),
        Command::Config => {
            print!("{}", config.to_toml());
            Ok(ExitCode::SUCCESS)
        }
        #[cfg(not(feature = "full"))]
        Command::Missing(words) => Err(error::not_in_this_build(&words).into()),
    }
}
