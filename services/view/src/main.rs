//! `bilateral-view`: the live viewer process.

use clap::Parser;
use shared::frames::service_id;
use shared::service::{CommonArgs, Spec};
use std::process::ExitCode;

/// The live viewer: every topic and a 3D scene of both arms, served to Foxglove over its
/// WebSocket protocol on `[view] address`.
#[derive(Debug, Parser)]
#[command(name = "bilateral-view", version)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Ruler inclination drawn (degrees); overrides `simulator.world.ruler_angle_deg`, as the
    /// device's `--angle` does.
    #[arg(long, allow_negative_numbers = true)]
    angle: Option<f64>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let spec = Spec {
        name: "view",
        id: service_id::VIEW,
        describe: shared::health_state::describe_view,
        realtime_cpu: None,
    };
    let config = args.common.load().and_then(|mut c| {
        if let Some(a) = args.angle {
            c.simulator.world.ruler_angle_deg = a;
            c.validate()?;
        }
        Ok(c)
    });
    shared::service::run(spec, config, view::app::run)
}
