//! `bilateral-inference`: the inference process.

use clap::Parser;
use shared::frames::service_id;
use shared::service::{CommonArgs, Failure, Spec};
use std::path::PathBuf;
use std::process::ExitCode;

/// The inference process: an ONNX LSTM policy stepped at its period on the control states.
#[derive(Debug, Parser)]
#[command(name = "bilateral-inference", version, about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// ONNX model to start with; overrides `inference.model`.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Model kind the control mode expects (1 or 2); default: the starting model's.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=2))]
    kind: Option<u32>,
    /// Write the step-time statistics of the whole run here as JSON on exit.
    #[arg(long)]
    stats: Option<PathBuf>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let spec = Spec {
        name: "inference",
        id: service_id::INFERENCE,
        describe: shared::health_state::InferenceState::describe,
        realtime_cpu: None,
    };
    shared::service::run(spec, args.common.load(), |ctx| {
        let policy = inference::app::initial_model(&ctx.config, args.model.as_deref(), args.kind)
            .map_err(Failure::Config)?;
        let summary = inference::app::run(ctx, policy)?;
        if let Some(path) = &args.stats {
            inference::app::write_stats(path, &summary)?;
        }
        Ok(inference::app::describe_summary(&summary))
    })
}
