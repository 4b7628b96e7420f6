//! `bilateral-device`: the device process (simulated Touch pair by default).

use clap::Parser;
use shared::process::{self, EXIT_CONFIG, EXIT_RESOURCE};
use std::path::PathBuf;
use std::process::ExitCode;

/// The device process: owns the arms (the simulator by default) and the 1 kHz clock.
#[derive(Debug, Parser)]
#[command(name = "bilateral-device", version, about)]
struct Args {
    /// Configuration file (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
    /// iceoryx2 prefix; overrides `runtime.prefix`.
    #[arg(long)]
    prefix: Option<String>,
    /// Seed of the virtual operator's demonstration; overrides `device.seed`.
    #[arg(long)]
    seed: Option<u64>,
    /// Ruler inclination (degrees); overrides `simulator.world.ruler_angle_deg`.
    #[arg(long)]
    angle: Option<f64>,
    /// Nobody holds the master: both arms start at point 1 (autonomous runs).
    #[arg(long)]
    nobody: bool,
}

fn main() -> ExitCode {
    let _log = process::init_logging();
    let args = Args::parse();
    let config = match device::app::configure(
        args.config.as_deref(),
        args.prefix.as_deref(),
        args.seed,
        args.angle,
    ) {
        Ok(c) => c,
        Err(e) => {
            tracing::error!("{e:#}");
            return ExitCode::from(EXIT_CONFIG);
        }
    };
    let hands = if args.nobody {
        device::app::Hands::Nobody
    } else {
        device::app::Hands::Operator
    };
    match device::app::run(&config, hands) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::from(EXIT_RESOURCE)
        }
    }
}
