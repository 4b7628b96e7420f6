//! The operator's command-line tool: `sim teleop` runs a demonstration in virtual time on the
//! in-process harness; `up` starts the service processes for a lab bench; `record` records
//! demonstrations through them in real time; `status` prints their live health; `train`,
//! `eval`, `model`, `episode`, `bench` and `faults` do what their help says.
//!
//! Errors and exit codes ([`shared::exit`], the same for every binary): 0 success; 1 it ran but
//! did not succeed; 2 bad arguments or configuration (the message names the argument or key);
//! 3 a resource could not be set up or written. Commands return `anyhow` errors; [`exit_class`]
//! finds the class in the error's chain (a [`CliError`], a [`shared::ConfigError`], an
//! iceoryx2 or I/O error, ...), and [`check_arguments`] refuses bad arguments before anything
//! starts.

pub mod assist;
pub mod autonomous;
pub mod bench;
pub mod bench_episode;
pub mod bench_inference;
pub mod bench_join;
pub mod bench_remote;
pub mod bench_view;
pub mod console;
pub mod doctor;
pub mod episode;
pub mod eval;
pub mod eval_processes;
pub mod export;
pub mod faults_cmd;
pub mod identify;
pub mod model;
pub mod record;
pub mod rounds;
pub mod sim;
pub mod status;
pub mod train;
pub mod up;
pub mod view;

use clap::{Parser, Subcommand};
pub use shared::exit::{ExitClass, EXIT_CONFIG, EXIT_FAILURE, EXIT_RESOURCE};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// An error of the command line that knows its exit class.
#[derive(Debug, thiserror::Error)]
#[error("{message}")]
pub struct CliError {
    class: ExitClass,
    message: String,
}

impl CliError {
    /// A bad argument (exit code 2); `message` names it.
    pub fn bad_input(message: impl Into<String>) -> Self {
        Self {
            class: ExitClass::BadInput,
            message: message.into(),
        }
    }

    /// It ran and did not succeed (exit code 1); `message` says why.
    pub fn failed(message: impl Into<String>) -> Self {
        Self {
            class: ExitClass::Failed,
            message: message.into(),
        }
    }

    /// A resource that could not be set up or written (exit code 3).
    pub fn resource(message: impl Into<String>) -> Self {
        Self {
            class: ExitClass::Resource,
            message: message.into(),
        }
    }

    /// Its class.
    pub fn class(&self) -> ExitClass {
        self.class
    }
}

/// The exit class of a command's error: the first error in its chain that has one; an error
/// of none of these kinds ran and failed (1).
pub fn exit_class(error: &anyhow::Error) -> ExitClass {
    // Errors wrapped with `anyhow::Error::msg` are only reachable through the top level.
    if let Some(e) = error.downcast_ref::<rig::process::SuperviseError>() {
        return e.exit_class();
    }
    if error.downcast_ref::<shared::ipc::IpcError>().is_some() {
        return ExitClass::Resource;
    }
    for cause in error.chain() {
        if let Some(e) = cause.downcast_ref::<CliError>() {
            return e.class();
        }
        if cause.is::<shared::ConfigError>() {
            return ExitClass::BadInput;
        }
        if let Some(e) = cause.downcast_ref::<models::lerobot::LeRobotError>() {
            use models::lerobot::LeRobotError as L;
            match e {
                L::Exists(_) | L::Fps { .. } => return ExitClass::BadInput,
                L::Io { .. } => return ExitClass::Resource,
                _ => {}
            }
        }
        if cause.is::<shared::ipc::IpcError>()
            || cause.is::<std::io::Error>()
            || cause.is::<logger::episode::EpisodeError>()
            || cause.is::<csv::Error>()
        {
            return ExitClass::Resource;
        }
        if let Some(e) = cause.downcast_ref::<rig::process::SuperviseError>() {
            return e.exit_class();
        }
    }
    ExitClass::Failed
}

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
    /// Runs a policy assisted in virtual time, the virtual corrector on the master; writes the
    /// runs it corrected as correction episodes (a correction round).
    Assist(assist::AssistArgs),
    /// The correction rounds' table and figure from their evaluation and assisted runs.
    Rounds(rounds::RoundsArgs),
    /// Swaps the running inference process's model, shows it, or checks a model file.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Writes recorded episodes in another tool's format (a LeRobot dataset).
    #[command(subcommand)]
    Export(export::ExportCommand),
    /// Asks the running logger to start or stop an episode.
    #[command(subcommand)]
    Episode(episode::EpisodeCommand),
    /// Measures the runtime (see `bench ipc --help`).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Runs the process-level fault matrix and prints it as a table.
    Faults(faults_cmd::FaultsArgs),
    /// Measures each arm's inertia, friction and gravity through the device process, writes
    /// them as a config fragment (with --verify, checks the observers in free air).
    Identify(identify::IdentifyArgs),
    /// Checks this PC for running the 1 kHz loops: pass / warn / fail with the fix.
    Doctor(doctor::DoctorArgs),
    /// Shows a recorded episode in Foxglove with the 3D scene (served, or exported to MCAP).
    View(view::ViewArgs),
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
            eprintln!("error: {e}");
            return ExitClass::BadInput.exit_code();
        }
    };
    let prefix = config.runtime.prefix.clone();
    let result = check_arguments(&cli.command)
        .map_err(anyhow::Error::from)
        .and_then(|()| run_command(cli.command, config, cli.config.as_deref()));
    // Every node this process opened is dropped by now; if none is left under the prefix, the
    // one file iceoryx2 leaves behind goes too.
    let _ = shared::shm::release_prefix(&prefix);
    result.unwrap_or_else(|e| {
        let class = exit_class(&e);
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
        Command::Status(args) => status_command(&args, &prefix),
        Command::Bench(cmd) => bench::run(cmd, &config, &prefix, config_path),
        Command::Train(args) => train::run(&args, config),
        Command::Eval(args) => eval::run(&args, &config),
        Command::Assist(args) => assist::run(&args, &config),
        Command::Rounds(args) => rounds::run(&args),
        Command::Model(cmd) => model::run(cmd, &prefix, &config),
        Command::Export(cmd) => export::run(&cmd, &config),
        Command::Episode(cmd) => episode::run(cmd, &prefix),
        Command::Faults(args) => faults_cmd::run(&args, &config, config_path),
        Command::Doctor(args) => doctor::run(&args, &config),
        Command::Identify(args) => identify::run(&args, &config, config_path),
        Command::View(args) => view::run(&args, &config),
        Command::Config => {
            print!("{}", config.to_toml());
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn existing(what: &str, path: &Path) -> Result<(), CliError> {
    if path.exists() {
        Ok(())
    } else {
        Err(CliError::bad_input(format!(
            "{what} {}: no such file or directory",
            path.display()
        )))
    }
}

fn seconds(what: &str, value: f64, min: f64, max: f64) -> Result<(), CliError> {
    if value.is_finite() && value >= min && value <= max && value > 0.0 {
        Ok(())
    } else {
        Err(CliError::bad_input(format!(
            "{what} must be within {min}..={max} s and above 0, got {value}"
        )))
    }
}

fn at_least_one(what: &str, value: u64) -> Result<(), CliError> {
    if value >= 1 {
        Ok(())
    } else {
        Err(CliError::bad_input(format!(
            "{what} must be at least 1, got 0"
        )))
    }
}

/// Refuses bad arguments before a command starts anything (exit code 2): input files that do
/// not exist, lengths and counts out of range, names the services would refuse. What clap can
/// check (types, choices, required options) it already has.
pub fn check_arguments(command: &Command) -> Result<(), CliError> {
    const DAY: f64 = 86_400.0;
    match command {
        Command::Sim(sim::SimCommand::Teleop(a)) => {
            seconds("--seconds", a.seconds, 0.0, 3600.0)?;
            a.check_link()
                .map_err(|e| CliError::bad_input(format!("--delay-ms/--jitter-ms/--loss: {e}")))
        }
        Command::Sim(sim::SimCommand::DelayTable(a)) => {
            seconds("--seconds", a.seconds, 0.0, 3600.0)?;
            for d in &a.delays_ms {
                harness::remote::LinkSettings::delay(*d)
                    .validate()
                    .map_err(|e| CliError::bad_input(format!("--delays-ms: {e}")))?;
            }
            if a.delays_ms.is_empty() {
                return Err(CliError::bad_input("--delays-ms needs at least one delay"));
            }
            Ok(())
        }
        Command::Up(a) => {
            if let Some(s) = a.seconds {
                seconds("--seconds", s, 0.0, DAY)?;
            }
            let assist = a.mode == up::ModeArg::Assist;
            if let Some(m) = &a.model {
                existing("--model", m)?;
                if !a.autonomous && !assist {
                    return Err(CliError::bad_input(
                        "--model needs --autonomous or --mode assist (or give --mode model1/model2)",
                    ));
                }
            }
            if assist && (a.autonomous || a.remote.is_some()) {
                return Err(CliError::bad_input(
                    "--mode assist runs on one machine with the operator at the master: not with --autonomous or --remote",
                ));
            }
            if a.ticks > 0 && a.episode.is_none() {
                return Err(CliError::bad_input("--ticks needs --episode NAME"));
            }
            if let Some(name) = &a.episode {
                episode_name(name)?;
            }
            let link = up::link_of(a).map_err(|e| CliError::bad_input(e.to_string()))?;
            if link.is_some() && !a.autonomous {
                if a.mode != up::ModeArg::Teleop {
                    return Err(CliError::bad_input(
                        "--remote needs --autonomous, or --mode teleop for master and slave as two machines",
                    ));
                }
                if link == Some(lab::remote::RemoteLink::Peer) {
                    return Err(CliError::bad_input(
                        "--remote peer with --mode teleop: run `bilateral up --mode teleop` on each PC with control.remote.side = \"master\" or \"slave\" and its [bridge] (docs/remote-teleoperation.md)",
                    ));
                }
            }
            Ok(())
        }
        Command::Record(a) => {
            seconds("--seconds", a.seconds, 0.0, 600.0)?;
            at_least_one("--count", a.count.into())
        }
        Command::Status(a) => seconds("--wait", a.wait, 0.0, 60.0),
        Command::Train(a) => {
            existing("--data", &a.data)?;
            match &a.corrections {
                Some(c) => existing("--corrections", c),
                None => Ok(()),
            }
        }
        Command::Rounds(a) => {
            existing("--eval", &a.eval)?;
            for f in &a.assist {
                existing("--assist", f)?;
            }
            Ok(())
        }
        Command::Assist(a) => {
            existing("--model", &a.model)?;
            at_least_one("--runs", a.runs)?;
            seconds("--seconds", a.seconds, 0.0, 600.0)?;
            episode_name(&a.prefix)
        }
        Command::Export(export::ExportCommand::Lerobot(a)) => existing("--data", &a.data),
        Command::Eval(a) => {
            for m in &a.model {
                existing("--model", m)?;
            }
            at_least_one("--trials", a.trials)?;
            seconds("--seconds", a.seconds, 0.0, DAY)
        }
        Command::Model(model::ModelCommand::Load { file, timeout }) => {
            existing("FILE", file)?;
            seconds("--timeout", *timeout, 0.0, DAY)
        }
        Command::Model(model::ModelCommand::Show | model::ModelCommand::Check { .. })
        | Command::Config => Ok(()),
        Command::Episode(episode::EpisodeCommand::Start { name, .. }) => episode_name(name),
        Command::Episode(episode::EpisodeCommand::Stop) => Ok(()),
        Command::Bench(bench::BenchCommand::Ipc(a)) => seconds("--seconds", a.seconds, 1.0, DAY),
        Command::Bench(bench::BenchCommand::Policy { model, steps, .. }) => {
            existing("--model", model)?;
            at_least_one("--steps", *steps as u64)
        }
        Command::Bench(bench::BenchCommand::Inference(a)) => {
            existing("--model", &a.model)?;
            seconds("--seconds", a.seconds, 2.0, DAY)?;
            seconds("--swap-every", a.swap_every, 0.5, DAY)
        }
        Command::Bench(bench::BenchCommand::UdsControl { .. }) => Ok(()),
        Command::Bench(bench::BenchCommand::Episode(a)) => {
            seconds("--seconds", a.seconds, 1.0, 600.0)
        }
        Command::Bench(bench::BenchCommand::Remote(a)) => {
            existing("--model", &a.model)?;
            seconds("--seconds", a.seconds, 2.0, DAY)
        }
        Command::Bench(bench::BenchCommand::View(a)) => seconds("--seconds", a.seconds, 2.0, DAY),
        Command::Bench(bench::BenchCommand::Join(a)) => {
            seconds("--seconds", a.seconds, 1.0, DAY)?;
            if a.every_ms.is_finite() && (1.0..=10_000.0).contains(&a.every_ms) {
                Ok(())
            } else {
                Err(CliError::bad_input(format!(
                    "--every-ms must be within 1..=10000 ms, got {}",
                    a.every_ms
                )))
            }
        }
        Command::Faults(a) => {
            existing("--model", &a.model)?;
            if a.chaos {
                faults_cmd::chaos_schedule(a)?;
            }
            Ok(())
        }
        Command::View(a) => {
            existing("EPISODE", &a.episode)?;
            if !(a.speed.is_finite() && a.speed > 0.0 && a.speed <= 100.0) {
                return Err(CliError::bad_input(format!(
                    "--speed must be above 0 and at most 100, got {}",
                    a.speed
                )));
            }
            Ok(())
        }
        Command::Identify(a) => match &a.params {
            Some(p) => existing("--params", p),
            None => Ok(()),
        },
        Command::Sim(sim::SimCommand::Identify(a)) => {
            seconds("--seconds", a.seconds, 0.0, 3600.0)?;
            if a.seeds.is_empty() {
                return Err(CliError::bad_input("--seeds needs at least one seed"));
            }
            Ok(())
        }
        Command::Doctor(a) => {
            if a.witness_seconds != 0.0 {
                seconds("--witness-seconds", a.witness_seconds, 0.0, 600.0)?;
            }
            existing("--root", &a.root)
        }
    }
}

fn episode_name(name: &str) -> Result<(), CliError> {
    shared::frames::EpisodeRequest::start(0, 0, name, 0)
        .map(|_| ())
        .map_err(|e| CliError::bad_input(e.to_string()))
}

fn status_command(args: &StatusArgs, prefix: &str) -> anyhow::Result<ExitCode> {
    let window = std::time::Duration::from_secs_f64(args.wait.clamp(0.05, 60.0));
    let frames = rig::health::collect(prefix, window, &[])?;
    if frames.is_empty() {
        println!("no service reports health under prefix {prefix}");
        return Ok(ExitClass::Failed.exit_code());
    }
    print!("{}", status::table(&frames));
    let profiles =
        status::collect_profiles(prefix, window.max(std::time::Duration::from_millis(300)))?;
    if !profiles.is_empty() {
        println!("real-time loops (tick parts: median/p99 over the last health window):");
        print!("{}", status::profile_table(&profiles));
    }
    Ok(ExitCode::SUCCESS)
}
