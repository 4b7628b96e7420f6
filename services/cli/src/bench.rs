//! `bilateral bench`: the benchmarks' commands, their checks and their dispatch. The drivers
//! are the `benchmarks` crate's (the transports, a reader joining, episodes, a policy's step)
//! and, in the full build, the lab's (inference, the bridge, the viewer).

use clap::Subcommand;
use shared::Config;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Bench subcommands.
#[derive(Debug, Subcommand)]
pub enum BenchCommand {
    /// Round trip and loop timing over iceoryx2 and over a Unix datagram socket.
    Ipc(benchmarks::ipc::IpcArgs),
    /// Per-step latency of a policy through ONNX Runtime (one step with carried state; model 3:
    /// a whole window in, a chunk out).
    Policy {
        /// The ONNX model.
        #[arg(long)]
        model: PathBuf,
        /// Steps to time.
        #[arg(long, default_value_t = 20_000, value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..))]
        steps: usize,
        /// Pause between steps (ms), e.g. 20 for the policy period: caches go cold meanwhile,
        /// as in the inference process.
        #[arg(long, default_value_t = 0.0)]
        pause_ms: f64,
    },
    /// Policy step time inside the inference process and model swap time, in a real-time
    /// autonomous run.
    #[cfg(feature = "full")]
    Inference(lab::bench::inference::InferenceArgs),
    /// Size, write and read cost of an episode as protobuf and as JSON.
    Episode(benchmarks::episode::EpisodeArgs),
    /// Age of the policy command control applies, with inference local, over the zenoh
    /// bridge on loopback, between network namespaces and over a delayed, lossy link.
    #[cfg(feature = "full")]
    Remote(lab::bench::remote::RemoteArgs),
    /// Control's timing without and with the live viewer, and the viewer's CPU time.
    #[cfg(feature = "full")]
    View(lab::bench::view::ViewBenchArgs),
    /// What an observer that joins or leaves costs a publisher's send: the loop's own hop
    /// against the observers' topic, side by side.
    Join(benchmarks::join::JoinArgs),
    /// A benchmark this build leaves out (built without the feature `full`).
    #[cfg(not(feature = "full"))]
    #[command(external_subcommand)]
    Missing(Vec<String>),
    /// (internal) The control side of the socket baseline.
    #[command(hide = true)]
    UdsControl {
        /// Socket to receive samples on.
        #[arg(long)]
        socket: PathBuf,
        /// Socket to send commands to.
        #[arg(long)]
        reply: PathBuf,
        /// SCHED_FIFO priority (0: normal scheduling).
        #[arg(long, default_value_t = 0)]
        priority: u8,
        /// CPU to run on.
        #[arg(long)]
        cpu: Option<usize>,
    },
}

/// Runs a bench subcommand.
pub fn run(
    cmd: BenchCommand,
    config: &Config,
    prefix: &str,
    config_path: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    // Only the full build's benchmarks start services from a config file of their own.
    #[cfg(not(feature = "full"))]
    let _ = config_path;
    match cmd {
        #[cfg(feature = "full")]
        BenchCommand::Inference(args) => {
            let (_, mode) = crate::autonomous::model_and_mode_of(&args.model)?;
            lab::bench::inference::run(&args, mode, config, config_path)
        }
        #[cfg(feature = "full")]
        BenchCommand::Remote(args) => {
            let (_, mode) = crate::autonomous::model_and_mode_of(&args.model)?;
            lab::bench::remote::run(&args, mode, config)
        }
        #[cfg(feature = "full")]
        BenchCommand::View(args) => lab::bench::view::run(&args, config, config_path),
        #[cfg(not(feature = "full"))]
        BenchCommand::Missing(words) => Err(crate::error::not_in_this_build(
            &[&["bench".to_owned()], words.as_slice()].concat(),
        )
        .into()),
        BenchCommand::Join(args) => {
            benchmarks::join::run(&args, config, prefix)?;
            Ok(ExitCode::SUCCESS)
        }
        BenchCommand::Episode(args) => {
            benchmarks::episode::run(&args, config)?;
            Ok(ExitCode::SUCCESS)
        }
        BenchCommand::Ipc(args) => benchmarks::ipc::run(&args, config, prefix),
        BenchCommand::Policy {
            model,
            steps,
            pause_ms,
        } => benchmarks::ipc::policy(&model, steps, pause_ms),
        BenchCommand::UdsControl {
            socket,
            reply,
            priority,
            cpu,
        } => {
            benchmarks::socket_baseline::control_side(config, &socket, &reply, priority, cpu)?;
            Ok(ExitCode::SUCCESS)
        }
    }
}

impl BenchCommand {
    /// Refuses a missing model (exit code 2; clap refuses lengths, counts and periods out of
    /// range).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        use crate::args::existing;
        match self {
            BenchCommand::Ipc(_) | BenchCommand::Episode(_) | BenchCommand::Join(_) => Ok(()),
            BenchCommand::Policy { model, .. } => existing("--model", model),
            #[cfg(feature = "full")]
            BenchCommand::Inference(a) => existing("--model", &a.model),
            BenchCommand::UdsControl { .. } => Ok(()),
            #[cfg(not(feature = "full"))]
            BenchCommand::Missing(words) => Err(crate::error::not_in_this_build(
                &[&["bench".to_owned()], words.as_slice()].concat(),
            )),
            #[cfg(feature = "full")]
            BenchCommand::Remote(a) => existing("--model", &a.model),
            #[cfg(feature = "full")]
            BenchCommand::View(_) => Ok(()),
        }
    }
}
