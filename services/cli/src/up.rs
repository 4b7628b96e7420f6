//! `bilateral up`: starts the services as child processes under one prefix (logger, control,
//! then the device once both report health), and stops them all (device first, logger last) on
//! SIGTERM or Ctrl-C; in between it restarts a service that fails, as the systemd units do
//! ([`rig::restart`]), and stops them all when it gives up on one.

use crate::console::{free_log_name, LogPlace, Output, SupervisedRun};
use clap::Args;
use rig::topology::{Plan, RemoteLink, WireSpec};
use shared::frames::ControlMode;
use shared::shutdown::Shutdown;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// The control modes `up --mode` takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// 4-channel bilateral teleoperation: a person (or the simulator's operator) moves the master.
    Teleop,
    /// Autonomous, model 1 (a policy gives the slave's torque reference).
    Model1,
    /// Autonomous, model 2 (a policy gives master commands to the slave's bilateral law).
    Model2,
    /// Assisted autonomy with `--model` (model 2 or 3): teleoperation in which the policy pulls
    /// the master and the operator (in the simulator, the virtual corrector) corrects it; the
    /// run is recorded as a correction episode.
    Assist,
    /// Hold both arms where they are.
    Hold,
}

impl ModeArg {
    /// The control mode it names.
    pub fn mode(self) -> ControlMode {
        match self {
            ModeArg::Teleop => ControlMode::Teleoperation,
            ModeArg::Model1 => ControlMode::AutonomousModel1,
            ModeArg::Model2 => ControlMode::AutonomousModel2,
            ModeArg::Assist => ControlMode::Assist,
            ModeArg::Hold => ControlMode::SafeHold,
        }
    }
}

/// Arguments of `bilateral up`.
#[derive(Debug, Args)]
pub struct UpArgs {
    /// Control mode.
    #[arg(long, value_enum, default_value_t = ModeArg::Teleop)]
    pub mode: ModeArg,
    /// Seed of the simulated operator's demonstration.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Ruler inclination (degrees).
    #[arg(long)]
    pub angle: Option<f64>,
    /// Directory of the logger's episodes.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Start recording this episode at once.
    #[arg(long)]
    pub episode: Option<String>,
    /// With --episode: device samples to record (0: until stopped).
    #[arg(long, default_value_t = 0)]
    pub ticks: u64,
    /// Autonomous run: the inference process drives the slave with `--model` (or
    /// `inference.model`), nobody holds the master, the run is recorded, and at the end the
    /// length drawn is printed and drawn.
    #[arg(long)]
    pub autonomous: bool,
    /// The policy of an autonomous run (ONNX; the control mode follows its kind).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Stop after this many seconds (default: on SIGTERM or Ctrl-C).
    #[arg(long, value_parser = shared::arg_range::seconds_within(0.0, crate::args::DAY))]
    pub seconds: Option<f64>,
    /// With --autonomous, the policy on another machine through the zenoh bridge: `peer`
    /// (this PC's bridge as `[bridge]` says; the other machine runs its bridge and inference),
    /// or, for a bench on one machine, `loopback` (both sides here, bridges over 127.0.0.1)
    /// or `netns` (the far side in a network namespace of its own; needs root). With
    /// `--mode teleop` (no --autonomous), `loopback` or `netns` runs master and slave as two
    /// machines: the master's device and half of the law on the far side, the slave's here.
    #[arg(long)]
    pub remote: Option<String>,
    /// With --remote netns: one-way delay of the link (ms), through a user-space wire.
    #[arg(long, default_value_t = 0.0)]
    pub remote_delay_ms: f64,
    /// With --remote netns: jitter of that delay (ms, uniform within ± this).
    #[arg(long, default_value_t = 0.0)]
    pub remote_jitter_ms: f64,
    /// With --remote netns: probability that a packet is lost (0..1).
    #[arg(long, default_value_t = 0.0)]
    pub remote_loss: f64,
    /// With --remote loopback or netns: the far side's clock minus this one's (ms).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub remote_clock_offset_ms: f64,
    /// Also start the live viewer: every topic and a 3D scene served to Foxglove on
    /// `[view] address` (default ws://127.0.0.1:8765).
    #[arg(long)]
    pub view: bool,
    /// The services' own logs on the terminal, as they print them, instead of one live line
    /// per service and the logs in a file (`up-<unix time>.log` in --out, or beside the
    /// episode with --autonomous).
    #[arg(long)]
    pub verbose: bool,
}

/// `bilateral up --mode teleop --remote loopback|netns`: master and slave as two machines on
/// this one ([`lab::remote::RemoteRig::start_teleop`]).
#[cfg(feature = "full")]
fn split_teleop(
    args: &UpArgs,
    config: &shared::Config,
    plan: &Plan,
    link: RemoteLink,
    shutdown: &Shutdown,
) -> anyhow::Result<ExitCode> {
    let scratch = tempfile::tempdir()?;
    let mut rig = lab::remote::RemoteRig::start_teleop(config, plan, link, scratch.path(), None)?;
    tracing::info!(
        "up: the master on the far side ({link:?}, prefix {}), the slave here (prefix {}); SIGTERM or Ctrl-C stops them",
        rig.far_prefix,
        rig.lab_prefix
    );
    let deadline = args
        .seconds
        .map(|s| std::time::Instant::now() + Duration::from_secs_f64(s.max(0.0)));
    let failed = rig.supervise_until(shutdown, || {
        deadline.is_some_and(|d| std::time::Instant::now() >= d)
    });
    drop(rig);
    match failed {
        Some(reason) => {
            // The split rig does not restart its members (RemoteRig's own watch): a member
            // that ends stops the run, with the code of a service up could not keep running.
            tracing::error!("up: {reason}; stopped the others");
            Ok(ExitCode::from(shared::exit::EXIT_RESOURCE))
        }
        None => Ok(ExitCode::SUCCESS),
    }
}

/// Runs `bilateral up`.
pub fn run(
    args: &UpArgs,
    config: &shared::Config,
    config_path: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    let prefix = config.runtime.prefix.as_str();
    let full_config = config;
    let config = config_path;
    let shutdown = Shutdown::on_signals()?;
    let plan = Plan {
        mode: args.mode.mode(),
        seed: args.seed,
        angle: args.angle,
        out: args.out.as_deref(),
        episode: args.episode.as_deref().map(|e| (e, args.ticks)),
        model: None,
        view: args.view,
    };
    // Without the lab crate `UpArgs::check` refused `--remote` already.
    #[cfg(feature = "full")]
    if let Some(link) = crate::up::link_of(args)? {
        return split_teleop(args, full_config, &plan, link, &shutdown);
    }
    let output = Output::choose(args.verbose);
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(&full_config.logger.episode_dir));
    let unix = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let run = SupervisedRun::start(
        &plan,
        prefix,
        config,
        output,
        LogPlace {
            dir: &dir,
            name: &free_log_name(&dir, &format!("up-{unix}")),
            header: &format!("bilateral up --mode {}, prefix {prefix}", plan.mode.arg()),
            who: "up",
        },
    )?;
    tracing::info!("up: device, control and logger running under prefix {prefix}; SIGTERM or Ctrl-C stops them");
    let deadline = args
        .seconds
        .map(|s| std::time::Instant::now() + Duration::from_secs_f64(s.max(0.0)));
    let (failed, restarts) = run.run_until(&shutdown, || {
        deadline.is_some_and(|d| std::time::Instant::now() >= d)
    });
    if !restarts.is_empty() {
        println!("up: {restarts}");
    }
    match failed {
        Some(reason) => {
            eprintln!("up: {reason}; stopped the others (device first)");
            Ok(ExitCode::from(shared::exit::EXIT_RESOURCE))
        }
        None => Ok(ExitCode::SUCCESS),
    }
}

/// The link `bilateral up --autonomous --remote ...` asks for, if any.
pub fn link_of(args: &UpArgs) -> anyhow::Result<Option<RemoteLink>> {
    let offset = (args.remote_clock_offset_ms * 1e6).round() as i64;
    let Some(kind) = args.remote.as_deref() else {
        return Ok(None);
    };
    if !(args.remote_delay_ms >= 0.0
        && args.remote_jitter_ms >= 0.0
        && (0.0..1.0).contains(&args.remote_loss)
        && args.remote_clock_offset_ms.abs() <= 3.6e6)
    {
        anyhow::bail!(
            "--remote-delay-ms and --remote-jitter-ms must be at least 0, --remote-loss within 0..1, --remote-clock-offset-ms at most an hour"
        );
    }
    let wired = args.remote_delay_ms > 0.0 || args.remote_jitter_ms > 0.0 || args.remote_loss > 0.0;
    Ok(Some(match kind {
        "peer" => RemoteLink::Peer,
        "loopback" if !wired => RemoteLink::Loopback {
            clock_offset_ns: offset,
        },
        "loopback" => anyhow::bail!("delay and loss need --remote netns"),
        "netns" => RemoteLink::Namespaces {
            wire: wired.then(|| WireSpec {
                delay: Duration::from_secs_f64(args.remote_delay_ms / 1e3),
                jitter: Duration::from_secs_f64(args.remote_jitter_ms / 1e3),
                loss: args.remote_loss,
                seed: 1,
            }),
            clock_offset_ns: offset,
        },
        other => anyhow::bail!("--remote {other:?}: expected peer, loopback or netns"),
    }))
}

impl UpArgs {
    /// Refuses what `up` cannot run before anything starts (exit code 2): a missing model, a
    /// model without an autonomous or assisted mode, assist with a remote link, `--ticks`
    /// without an episode, a bad episode name or link, a remote teleoperation that is not
    /// `--mode teleop` on two sides here.
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        use crate::args::{episode_name, existing};
        use crate::error::CliError;
        let assist = self.mode == ModeArg::Assist;
        if let Some(m) = &self.model {
            existing("--model", m)?;
            if !self.autonomous && !assist {
                return Err(CliError::bad_input(
                    "--model needs --autonomous or --mode assist (or give --mode model1/model2)",
                ));
            }
        }
        if assist && (self.autonomous || self.remote.is_some()) {
            return Err(CliError::bad_input(
                "--mode assist runs on one machine with the operator at the master: not with --autonomous or --remote",
            ));
        }
        if self.ticks > 0 && self.episode.is_none() {
            return Err(CliError::bad_input("--ticks needs --episode NAME"));
        }
        if let Some(name) = &self.episode {
            episode_name(name)?;
        }
        let link = link_of(self).map_err(|e| CliError::bad_input(e.to_string()))?;
        #[cfg(not(feature = "full"))]
        if link.is_some() {
            return Err(CliError::bad_input(
                "--remote runs a rig of two machines, which this build leaves out: build the operator's command with `cargo build --release --features bilateral-cli/full`",
            ));
        }
        if link.is_some() && !self.autonomous {
            if self.mode != ModeArg::Teleop {
                return Err(CliError::bad_input(
                    "--remote needs --autonomous, or --mode teleop for master and slave as two machines",
                ));
            }
            if link == Some(RemoteLink::Peer) {
                return Err(CliError::bad_input(
                    "--remote peer with --mode teleop: run `bilateral up --mode teleop` on each PC with control.remote.side = \"master\" or \"slave\" and its [bridge] (docs/remote-teleoperation.md)",
                ));
            }
        }
        Ok(())
    }
}
