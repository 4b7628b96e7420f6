//! `bilateral record`: teleoperation demonstrations in real time through the real processes.
//! For each demonstration a fresh bench starts (the logger already recording an episode of
//! exactly `seconds` of device ticks, control in teleoperation, then the device with the
//! virtual operator and its seed); when the logger has closed the episode the bench stops.
//! One `.mcap` file per demonstration. With `--fast` the same demonstrations run in virtual
//! time on the in-process harness and are written in exactly the same episode format.

use crate::console::{LogPlace, Output, SupervisedRun};
use anyhow::Context;
use clap::Args;
use device::sim::edge::drawn_length;
use rig::topology::Plan;
use shared::Config;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Arguments of `bilateral record`.
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// Ruler inclinations (degrees), comma-separated: `--count` demonstrations at each.
    #[arg(
        long = "angle",
        alias = "angles",
        value_delimiter = ',',
        default_value = "30"
    )]
    pub angles: Vec<f64>,
    /// Length of each demonstration (s). 18 s: after the 5 s of synchronisation the approach
    /// and the line take 3-6 s, and the hand then holds still at the line's end, pressing, for
    /// the rest (a policy learns from it to stop there).
    #[arg(long, default_value_t = 18.0, value_parser = shared::arg_range::seconds_within(0.0, 600.0))]
    pub seconds: f64,
    /// Directory for the episodes.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed of the first demonstration; the next ones count up.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Demonstrations per inclination.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub count: u32,
    /// Record in virtual time on the in-process harness instead of through the processes.
    #[arg(long)]
    pub fast: bool,
    /// The services' own logs on the terminal, as they print them, instead of one live line
    /// per service and the logs in a file beside each episode (`DIR/NAME.log`).
    #[arg(long)]
    pub verbose: bool,
}

/// The episode name of a demonstration.
pub fn episode_name(angle: f64, seed: u64) -> String {
    let a = if angle.fract() == 0.0 {
        format!("{angle:.0}")
    } else {
        format!("{angle}").replace('.', "p")
    };
    format!("demo_{a}deg_seed{seed}")
}

/// Runs `bilateral record`.
pub fn run(
    args: &RecordArgs,
    config: &Config,
    prefix: &str,
    config_path: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 600.0) {
        return Err(crate::error::CliError::bad_input(format!(
            "--seconds must be in (0, 600], got {}",
            args.seconds
        ))
        .into());
    }
    let ticks = (args.seconds / config.control.period_s).round() as u64;
    // As before, a signal ends `record` itself (its children follow it, PR_SET_PDEATHSIG).
    let shutdown = shared::shutdown::Shutdown::new();
    let output = Output::choose(args.verbose);
    let mut all_ok = true;
    let mut seed = args.seed;
    for &angle in &args.angles {
        let mut config = config.clone();
        config.simulator.world.ruler_angle_deg = angle;
        config.validate()?;
        let world = &config.simulator.world;
        for _ in 0..args.count {
            let name = episode_name(angle, seed);
            let mut restarts = String::new();
            let path = args.out.join(format!("{name}.mcap"));
            if path.exists() {
                return Err(crate::error::CliError::bad_input(format!(
                    "{} exists already: choose another --out or --seed",
                    path.display()
                ))
                .into());
            }
            if args.fast {
                harness::record::record_episode(&config, seed, args.seconds, &args.out, &name)
                    .with_context(|| format!("cannot write episode {name}"))?;
            } else {
                let plan = Plan {
                    mode: shared::frames::ControlMode::Teleoperation,
                    seed: Some(seed),
                    angle: Some(angle),
                    out: Some(&args.out),
                    episode: Some((&name, ticks)),
                    model: None,
                    view: false,
                };
                let run = SupervisedRun::start(
                    &plan,
                    prefix,
                    config_path,
                    output,
                    LogPlace {
                        dir: &args.out,
                        name: &format!("{name}.log"),
                        header: &format!("bilateral record, episode {name}, prefix {prefix}"),
                        who: "record",
                    },
                )?;
                let deadline = Instant::now() + Duration::from_secs_f64(args.seconds + 15.0);
                let (failed, text) =
                    run.run_until(&shutdown, || path.exists() || Instant::now() >= deadline);
                restarts = text;
                if let Some(reason) = failed {
                    eprintln!("record: {reason}; stopped the others (device first)");
                    return Ok(ExitCode::from(shared::exit::EXIT_RESOURCE));
                }
            }
            seed += 1;
            let episode = logger::reader::read_episode(&path)
                .with_context(|| format!("episode {name} was not written"))?;
            let trace = episode
                .sim_truth
                .iter()
                .map(|t| (t.pencil_tip, t.pencil_on_paper != 0));
            let drawn = drawn_length(world, trace);
            let lost = episode.lost_total().unwrap_or("?");
            let ok = drawn >= world.success_length_m && lost == "0";
            all_ok &= ok;
            let restarts = if restarts.is_empty() {
                String::new()
            } else {
                format!(" ({restarts})")
            };
            println!(
                "{}: {} device samples, {} control states, {lost} frames lost{restarts}, drew {:.1} mm along the ruler -> {}",
                path.display(),
                episode.device_samples.len(),
                episode.control_states.len(),
                drawn * 1e3,
                if ok { "ok" } else { "FAILED" }
            );
        }
    }
    Ok(if all_ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(shared::exit::EXIT_FAILURE)
    })
}
