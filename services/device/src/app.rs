//! The device process's work in the service skeleton (`shared::service`): the configuration
//! with the command line's overrides, the backend (the simulator with its virtual operator, or
//! the Touch arms), and the loop.

use crate::service;
use crate::sim::{Driver, Simulator};
use crate::touch::TouchBackend;
use anyhow::Context as _;
use shared::clock::MonotonicClock;
use shared::config::DeviceBackend;
use shared::service::{CommonArgs, Context, Failure};
use shared::Config;

/// The configuration of a device process: the file (or defaults) named by `common`, with
/// the command line's overrides applied and validated.
pub fn configure(
    common: &CommonArgs,
    seed: Option<u64>,
    angle: Option<f64>,
) -> anyhow::Result<Config> {
    let mut config = common.load()?;
    if let Some(seed) = seed {
        config.device.seed = seed;
    }
    if let Some(angle) = angle {
        config.simulator.world.ruler_angle_deg = angle;
    }
    config.validate()?;
    Ok(config)
}

/// Who holds the simulated master.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hands {
    /// The virtual operator performs the demonstration `device.seed` draws.
    Operator,
    /// Nobody: both arms start at point 1 of that demonstration (autonomous runs).
    Nobody,
    /// The virtual corrector (assisted runs): both arms start at point 1 of that
    /// demonstration, and the corrector holds the master, taking over where the pencil goes
    /// wrong (`sim::corrector`).
    Corrector,
}

/// The simulator with the master held by `hands`.
fn simulator(config: &Config, hands: Hands) -> Simulator {
    let seed = config.device.seed;
    let driver = match hands {
        Hands::Operator => Driver::Operator {
            config: config.operator.clone(),
            seed,
        },
        Hands::Nobody => Driver::Nobody {
            start: crate::sim::start_pose(&config.simulator, &config.operator, seed),
        },
        Hands::Corrector => Driver::Corrector {
            config: config.operator.clone(),
            seed,
            start: crate::sim::start_pose(&config.simulator, &config.operator, seed),
        },
    };
    tracing::info!(
        "device: simulator, ruler at {} deg, {} seed {seed}, prefix {}",
        config.simulator.world.ruler_angle_deg,
        match hands {
            Hands::Operator => "operator holding the master, demonstration",
            Hands::Nobody => "nobody holding the master, start point of",
            Hands::Corrector => "the corrector holding the master, start point of",
        },
        config.runtime.prefix
    );
    Simulator::new(&config.simulator, config.control.period_s, driver)
}

/// The device's work in the service skeleton: the backend (the simulator or the Touch arms, as
/// configured) and the loop, until SIGTERM or SIGINT. Returns the summary line.
pub fn run(ctx: &mut Context, hands: Hands) -> Result<String, Failure> {
    let clock = MonotonicClock::new();
    let summary = match ctx.config.device.backend {
        DeviceBackend::Simulator => {
            let mut sim = simulator(&ctx.config, hands);
            let summary = service::run(ctx, &mut sim, &clock).context("device loop failed")?;
            tracing::info!("device: drew {:.1} mm", sim.drawn_length_m() * 1e3);
            summary
        }
        DeviceBackend::Touch => {
            let t = ctx.config.device.touch.clone();
            let mut touch = TouchBackend::open(&t).context("cannot start the Touch backend")?;
            tracing::info!(
                "device: Touch arms {:?} (master) and {:?} (slave) through {}, prefix {}",
                t.master,
                t.slave,
                t.library,
                ctx.prefix()
            );
            service::run(ctx, &mut touch, &clock).context("device loop failed")?
        }
    };
    Ok(format!(
        "{} ticks, {} missed, {} without a fresh command",
        summary.ticks, summary.missed_ticks, summary.stale_ticks,
    ))
}
