//! The control process's work in the service skeleton (`shared::service`): the mode and the loop.

use crate::service;
use anyhow::Context as _;
use shared::clock::MonotonicClock;
use shared::config::TeleopSide;
use shared::frames::ControlMode;
use shared::service::{Context, Failure};

/// A name that is no control mode.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown mode {0:?}: expected teleop, model1, model2, assist or hold")]
pub struct UnknownMode(pub String);

/// Parses a mode name as used on the command line.
pub fn parse_mode(name: &str) -> Result<ControlMode, UnknownMode> {
    ControlMode::from_arg(name).ok_or_else(|| UnknownMode(name.to_owned()))
}

/// Control's work in the service skeleton: the loop in `mode` until SIGTERM or SIGINT. Returns
/// the summary line.
pub fn run(ctx: &mut Context, mode: ControlMode) -> Result<String, Failure> {
    let side = ctx.config.control.remote.side;
    if side != TeleopSide::Both && mode != ControlMode::Teleoperation {
        return Err(Failure::Config(anyhow::anyhow!(
            "control.remote.side = {side:?} drives one arm of a split teleoperation: it runs only with --mode teleop, not {}",
            mode.name()
        )));
    }
    tracing::info!(
        "control: {} mode, prefix {}{}",
        mode.name(),
        ctx.prefix(),
        match side {
            TeleopSide::Both => String::new(),
            s => format!(
                ", the {s:?} side of a split teleoperation (compensation {:?})",
                ctx.config.control.remote.compensation
            ),
        }
    );
    let summary = service::run(ctx, mode, &MonotonicClock::new()).context("control loop failed")?;
    Ok(format!(
        "{} ticks, {} device ticks missed, {} device restarts, {} ticks not published for the observers{}",
        summary.ticks,
        summary.missed_ticks,
        summary.device_restarts,
        summary.observer_ticks_dropped,
        if side == TeleopSide::Both {
            String::new()
        } else {
            format!(", {} ticks with the link lost", summary.link_lost_ticks)
        }
    ))
}
