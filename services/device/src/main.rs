//! `bilateral-device`: the device process (simulated Touch pair by default).

use clap::Parser;
use device::app::Hands;
use shared::service::{CommonArgs, Spec};
use std::process::ExitCode;

/// The device process: owns the arms (the simulator by default) and the 1 kHz clock.
#[derive(Debug, Parser)]
#[command(name = "bilateral-device", version, about)]
struct Args {
    #[command(flatten)]
    common: CommonArgs,
    /// Seed of the virtual operator's demonstration; overrides `device.seed`.
    #[arg(long)]
    seed: Option<u64>,
    /// Ruler inclination (degrees); overrides `simulator.world.ruler_angle_deg`.
    #[arg(long)]
    angle: Option<f64>,
    /// Nobody holds the master: both arms start at point 1 (autonomous runs).
    #[arg(long, conflicts_with = "corrector")]
    nobody: bool,
    /// The virtual corrector holds the master: both arms start at point 1 (assisted runs).
    #[arg(long)]
    corrector: bool,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let hands = match (args.nobody, args.corrector) {
        (true, _) => Hands::Nobody,
        (_, true) => Hands::Corrector,
        _ => Hands::Operator,
    };
    shared::service::run(
        Spec::device(shared::health_state::DeviceStatus::describe),
        device::app::configure(&args.common, args.seed, args.angle),
        |ctx| device::app::run(ctx, hands),
    )
}
