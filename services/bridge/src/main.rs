//! `bilateral-bridge`: the zenoh bridge process.

use clap::Parser;
use shared::frames::service_id;
use shared::service::{CommonArgs, Spec};
use std::process::ExitCode;

/// The zenoh bridge: this machine's shared-memory topics to another machine's, per `[bridge]`.
#[derive(Debug, Parser)]
#[command(name = "bilateral-bridge", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let spec = Spec {
        name: "bridge",
        id: service_id::BRIDGE,
        describe: shared::health_state::describe_bridge,
        realtime_cpu: None,
    };
    shared::service::run(spec, args.common.load(), bridge::app::run)
}
