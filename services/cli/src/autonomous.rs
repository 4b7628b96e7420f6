//! `bilateral up --autonomous --model FILE`: the trained policy drives the slave through the
//! real processes (logger, control in the model's mode, inference, the device with nobody at
//! the master), the run is recorded as an episode, and at the end the length drawn along the
//! edge is printed and the trajectory drawn beside the episode. `bilateral up --mode assist
//! --model FILE` runs the same bench in assisted autonomy (the device's virtual corrector at the
//! master) and prints the operator's interventions too.

use crate::console::{LogPlace, Output, SupervisedRun};
use crate::up::UpArgs;
use anyhow::Context;
use onnx_policy::onnx::{policy_metadata, read_model};
use rig::topology::Plan;
use shared::frames::ControlMode;
use shared::shutdown::Shutdown;
use shared::Config;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// The model of an autonomous run and the control mode its kind needs.
pub fn model_and_mode(args: &UpArgs, config: &Config) -> anyhow::Result<(PathBuf, ControlMode)> {
    let model = match (&args.model, config.inference.model.as_str()) {
        (Some(m), _) => m.clone(),
        (None, m) if !m.is_empty() => PathBuf::from(m),
        _ => {
            return Err(crate::error::CliError::bad_input(
                "--autonomous needs --model FILE (or inference.model in the config)",
            )
            .into())
        }
    };
    model_and_mode_of(&model)
}

/// The kind of the policy at `model` (`bilateral.policy`'s `model_kind`).
pub fn model_kind_of(model: &Path) -> anyhow::Result<u32> {
    let bytes = std::fs::read(model).with_context(|| format!("cannot read {}", model.display()))?;
    let meta = read_model(&bytes)
        .map_err(anyhow::Error::from)
        .and_then(|m| policy_metadata(&m).map_err(anyhow::Error::from))
        .with_context(|| format!("{} is not a policy", model.display()))?;
    Ok(meta.model_kind)
}

/// The absolute path of `model` and the control mode its kind needs.
pub fn model_and_mode_of(model: &Path) -> anyhow::Result<(PathBuf, ControlMode)> {
    let mode = match model_kind_of(model)? {
        1 => ControlMode::AutonomousModel1,
        // Model 3's chunks are blended into model 2's master commands.
        2 | 3 => ControlMode::AutonomousModel2,
        k => anyhow::bail!("{}: unknown model kind {k}", model.display()),
    };
    Ok((std::path::absolute(model)?, mode))
}

/// The spread of a model's evaluation at one angle.
#[derive(Debug, Clone, Copy)]
struct Spread {
    trials: u64,
    range_mm: [f64; 2],
    median_mm: f64,
    clean: usize,
}

/// `model`'s trials at `angle` (paper conditions, the development seeds, `seconds` each) in
/// virtual time: fewest, median and most drawn, and the clean successes.
fn evaluation_spread(
    model: &Path,
    angle: f64,
    seconds: f64,
    config: &Config,
) -> anyhow::Result<Spread> {
    use eval::suite;
    let library = config.inference.library();
    let plan = suite::Plan {
        policies: suite::policies(&[model.to_path_buf()], false, library)?,
        angles: vec![angle],
        trials: 20,
        first_seed: suite::DEV_FIRST_SEED,
        settings: eval::trial::TrialSettings {
            seconds,
            conditions: eval::conditions::Conditions::PAPER,
        },
    };
    let report = suite::run(config, &plan, library, None, |_, _, _, _| {})?;
    let row = &report.policies[0].rows[0].per_file[0];
    let mut drawn: Vec<f64> = row.trials.iter().map(|t| t.drawn_m * 1e3).collect();
    drawn.sort_by(f64::total_cmp);
    Ok(Spread {
        trials: plan.trials,
        range_mm: [drawn[0], drawn[drawn.len() - 1]],
        median_mm: 0.5 * (drawn[drawn.len() / 2 - 1] + drawn[drawn.len() / 2]),
        clean: row.clean,
    })
}

/// Runs the autonomous bench.
pub fn run(args: &UpArgs, config: &Config, config_path: Option<&Path>) -> anyhow::Result<ExitCode> {
    let (model, mode) = model_and_mode(args, config)?;
    let kind = model_kind_of(&model)?;
    let assist = args.mode == crate::up::ModeArg::Assist;
    if assist && kind == 1 {
        return Err(crate::error::CliError::bad_input(format!(
            "--mode assist needs a policy of the master's commands (model 2 or 3); {} is model 1",
            model.display()
        ))
        .into());
    }
    let mode = if assist { ControlMode::Assist } else { mode };
    // What the run is called: the mode's model, or model 3 (which runs in model 2's mode).
    let label = match (assist, kind) {
        (true, 3) => "assist-model3",
        (true, _) => "assist-model2",
        (false, 3) => "model3",
        _ => mode.arg(),
    };
    let mut run_config = config.clone();
    if let Some(a) = args.angle {
        run_config.simulator.world.ruler_angle_deg = a;
    }
    let seed = args.seed.unwrap_or(config.device.seed);
    let angle = run_config.simulator.world.ruler_angle_deg;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(&config.logger.episode_dir));
    // A named episode is never overwritten; the default name takes the first free number.
    let name = args.episode.clone().unwrap_or_else(|| {
        let base = format!("autonomous-{label}-{angle}deg-seed{seed}");
        (1..)
            .map(|n| format!("{base}-run{n}"))
            .find(|n| !out.join(format!("{n}.mcap")).exists())
            .expect("a free name")
    });
    let path = out.join(format!("{name}.mcap"));
    if path.exists() {
        anyhow::bail!(
            "{} exists already: choose another --episode or --out",
            path.display()
        );
    }
    let ticks = args
        .seconds
        .map_or(0, |s| (s / config.control.period_s).round() as u64);
    let plan = Plan {
        mode,
        seed: Some(seed),
        angle: Some(angle),
        out: Some(&out),
        episode: Some((&name, ticks)),
        model: Some(&model),
        view: args.view,
    };
    let shutdown = Shutdown::on_signals()?;
    let prefix = config.runtime.prefix.as_str();
    let limit = args
        .seconds
        .map(|s| Instant::now() + Duration::from_secs_f64(s + 15.0));
    let done = || path.exists() || limit.is_some_and(|l| Instant::now() >= l);
    let (failed, restarts) = match crate::up::link_of(args)? {
        // The policy on another machine (or a stand-in for one), through the bridges.
        #[cfg(feature = "full")]
        Some(link) => {
            let scratch = tempfile::tempdir()?;
            let mut rig = lab::remote::RemoteRig::start(config, &plan, link, scratch.path(), None)?;
            tracing::info!(
            "up: {} drives the slave along the {angle} degree ruler from the far side ({link:?}) under prefix {prefix}",
            model.display()
        );
            let failed = rig.supervise_until(&shutdown, done);
            drop(rig);
            (failed, String::new())
        }
        // Without the lab crate `UpArgs::check` refused `--remote` already.
        _ => {
            let run = SupervisedRun::start(
                &plan,
                prefix,
                config_path,
                Output::choose(args.verbose),
                LogPlace {
                    dir: &out,
                    name: &format!("{name}.log"),
                    header: &format!("bilateral up --autonomous, episode {name}, prefix {prefix}"),
                    who: "up",
                },
            )?;
            tracing::info!(
                "up: {} drives the slave along the {angle} degree ruler under prefix {prefix}",
                model.display()
            );
            run.run_until(&shutdown, done)
        }
    };
    if let Some(reason) = failed {
        eprintln!("up: {reason}; stopped the others (device first)");
        if !restarts.is_empty() {
            eprintln!("up: {restarts}");
        }
        return Ok(ExitCode::from(shared::exit::EXIT_RESOURCE));
    }
    let episode = logger::reader::read_episode(&path)
        .with_context(|| format!("the run was not recorded in {}", path.display()))?;
    let outcome = eval::episode_trace::outcome(&run_config, &episode, seed);
    // What the evaluation says this model does at this angle, for the same length of run: the
    // spread of its 20 paper trials (development seeds) in virtual time, a few seconds of CPU.
    // (Not for an assisted run: the evaluation's trials are autonomous.)
    let evaluated = args
        .seconds
        .filter(|_| !assist)
        .map(|s| evaluation_spread(&model, angle, s, config))
        .transpose()?;
    let beside = evaluated.map_or(String::new(), |e| {
        format!(
            "; the evaluation's {} paper trials of the same model and length: {:.1}-{:.1} mm, \
             median {:.1} mm, {} clean ({})",
            e.trials,
            e.range_mm[0],
            e.range_mm[1],
            e.median_mm,
            e.clean,
            if outcome.drawn_m * 1e3 >= e.range_mm[0] && outcome.drawn_m * 1e3 <= e.range_mm[1] {
                "this run within its spread"
            } else {
                "this run OUTSIDE its spread"
            }
        )
    });
    let figure = path.with_extension("png");
    eval::figures::trajectory(
        &figure,
        &run_config.simulator.world,
        &outcome,
        &format!(
            "{}, processes, {angle} deg: drew {:.1} mm{}",
            model.file_name().unwrap_or_default().to_string_lossy(),
            outcome.drawn_m * 1e3,
            evaluated.map_or(String::new(), |e| format!(
                " (evaluated: {:.0}-{:.0}, median {:.0})",
                e.range_mm[0], e.range_mm[1], e.median_mm
            ))
        ),
    )?;
    let lost = episode.lost_total().unwrap_or("?");
    let after = match (outcome.after_line_distance_m, outcome.after_line_stray_m) {
        (Some(d), Some(s)) => format!(
            "; after the line the tip stayed within {:.1} mm of the ruler, {:.1} mm of stray marks",
            d * 1e3,
            s * 1e3
        ),
        _ => String::new(),
    };
    let stops = if outcome.safety_stops > 0 {
        format!(
            "; the safety envelope stopped it {} time(s)",
            outcome.safety_stops
        )
    } else {
        String::new()
    };
    let restarts = if restarts.is_empty() {
        String::new()
    } else {
        format!("; {restarts}")
    };
    println!(
        "{label} drew {:.1} mm along the {angle} degree ruler through the real processes \
         ({} device samples, {} without a usable policy command, {lost} frames lost){after}{stops}{restarts} -> {}{beside}",
        outcome.drawn_m * 1e3,
        episode.device_samples.len(),
        outcome.stale_ticks,
        if outcome.success { "success" } else { "FAILED" }
    );
    if assist {
        let marked = episode
            .control_states
            .iter()
            .filter(|s| s.flags & shared::frames::control_flags::OPERATOR_INTERVENED != 0)
            .count();
        let begun = eval::episode_trace::spans_begun(
            &episode.control_states,
            shared::frames::control_flags::OPERATOR_INTERVENED,
        );
        println!(
            "the operator intervened {begun} time(s), {marked} ticks marked as corrections{}",
            if marked == 0 {
                " (a correction episode without a marked span teaches nothing: `bilateral train --corrections` refuses it)"
            } else {
                ""
            }
        );
    }
    println!("episode {}, figure {}", path.display(), figure.display());
    Ok(if outcome.success {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(shared::exit::EXIT_FAILURE)
    })
}
