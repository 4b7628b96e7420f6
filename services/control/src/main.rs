//! `bilateral-control`: the control process.

use clap::Parser;
use shared::service::{CommonArgs, Spec};
use std::process::ExitCode;

/// The control process: observers and the 4-channel law on every device sample.
#[derive(Debug, Parser)]
#[command(name = "bilateral-control", version, about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Mode: teleop, model1, model2 or hold.
    #[arg(long, default_value = "teleop", value_parser = control::app::parse_mode)]
    mode: shared::frames::ControlMode,
}

fn main() -> ExitCode {
    let args = Args::parse();
    shared::service::run(
        Spec::control(control::service::describe_mode),
        args.common.load(),
        |ctx| control::app::run(ctx, args.mode),
    )
}
