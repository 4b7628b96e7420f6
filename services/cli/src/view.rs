//! `bilateral view FILE.mcap`: a recorded episode in Foxglove with the live view's channels and
//! 3D scene, served over the WebSocket protocol at its recorded pace, or, with `--export`,
//! written to a new MCAP file that Foxglove opens. (Live runs: `bilateral up --view`.)

use clap::Args;
use shared::shutdown::Shutdown;
use shared::Config;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `bilateral view`.
#[derive(Debug, Args)]
pub struct ViewArgs {
    /// The recorded episode (an MCAP file the logger wrote).
    pub episode: PathBuf,
    /// Write the episode and its 3D scene to this new MCAP file instead of serving it.
    #[arg(long)]
    pub export: Option<PathBuf>,
    /// Playback speed when serving (1: as recorded).
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Ruler inclination drawn (degrees); overrides `simulator.world.ruler_angle_deg`.
    #[arg(long, allow_negative_numbers = true)]
    pub angle: Option<f64>,
}

/// Runs `bilateral view`.
pub fn run(args: &ViewArgs, config: &Config) -> anyhow::Result<ExitCode> {
    let mut config = config.clone();
    if let Some(a) = args.angle {
        config.simulator.world.ruler_angle_deg = a;
        config.validate()?;
    }
    if let Some(out) = &args.export {
        if out.exists() {
            anyhow::bail!(
                "--export {}: the file exists; give a new name",
                out.display()
            );
        }
        let done = view::replay::export(&config, &args.episode, out)?;
        println!(
            "view: wrote {} ({} frames, {} scene updates, trace of {} points); open it in Foxglove",
            out.display(),
            done.frames,
            done.scenes,
            done.trace_points
        );
        return Ok(ExitCode::SUCCESS);
    }
    let shutdown = Shutdown::on_signals()?;
    let addr = config.view.socket_address()?;
    let played = view::replay::serve(&config, &args.episode, addr, args.speed, &shutdown, |a| {
        println!(
            "view: serving {} on ws://{a}; in Foxglove: Open connection -> Foxglove WebSocket -> ws://{a} (Ctrl-C stops)",
            args.episode.display()
        );
    })?;
    println!("view: played {played} frames");
    Ok(ExitCode::SUCCESS)
}

impl ViewArgs {
    /// Refuses an episode that does not exist or a replay speed out of range (exit code 2).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        crate::args::existing("EPISODE", &self.episode)?;
        if !(self.speed.is_finite() && self.speed > 0.0 && self.speed <= 100.0) {
            return Err(crate::error::CliError::bad_input(format!(
                "--speed must be above 0 and at most 100, got {}",
                self.speed
            )));
        }
        Ok(())
    }
}
