//! `bilateral eval --model FILE [--model FILE ...] [--baselines] [--conditions paper|hard]
//! [--angles 15,45 | --sweep FROM:TO:STEP] [--edge ruler|protractor]`: autonomous trials in
//! virtual time with ONNX Runtime in the loop (the `bilateral-eval` crate). Model files of one
//! recipe trained with different seeds (`model2.onnx`, `model2-seed2.onnx`, ...) form one policy,
//! reported as the mean and spread over its files. Prints the success table beside the paper's,
//! writes it as Markdown and JSON (every trial with its draws), and draws the traces of every
//! trial, one trajectory with its force vectors per model, and, with `--sweep`, the
//! generalisation curve.

use anyhow::Context;
use clap::{Args, ValueEnum};
use eval::conditions::Conditions;
use eval::figures::{self, Curve};
use eval::suite::{self, FileRow, PolicyKind, Report};
use eval::trial::{TrialOutcome, TrialSettings};
use shared::config::EdgeKind;
use shared::shutdown::Shutdown;
use shared::Config;
use std::path::PathBuf;
use std::process::ExitCode;

/// Which set of trial seeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TrialSet {
    /// The development set (from 1000).
    Dev,
    /// The held-out test set (from 50000).
    Test,
}

/// Which edge the trials draw along.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EdgeArg {
    /// The ruler, at each of `--angles`.
    Ruler,
    /// The protractor's arc (never seen in training).
    Protractor,
}

/// Arguments of `bilateral eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// ONNX policies (model 1 or 2; the kind is read from each file), repeated or
    /// comma-separated. Files named `NAME-seedN.onnx` join `NAME.onnx` as one policy.
    #[arg(long, required = true, value_delimiter = ',')]
    pub model: Vec<PathBuf>,
    /// Also run the baselines: each model's open-loop replay (its input frozen at the start)
    /// and hold.
    #[arg(long)]
    pub baselines: bool,
    /// The conditions: `paper` (the paper's lab) or `hard` (wider placement, friction, mass,
    /// noise, latency and start spreads).
    #[arg(long, default_value = "paper", value_parser = parse_conditions)]
    pub conditions: Conditions,
    /// Ruler inclinations (deg), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        default_value = "15,45"
    )]
    pub angles: Vec<f64>,
    /// Inclinations FROM:TO:STEP (deg) instead of `--angles`, and the generalisation curve.
    #[arg(long, value_parser = parse_sweep, allow_hyphen_values = true)]
    pub sweep: Option<Sweep>,
    /// The edge to draw along.
    #[arg(long, value_enum, default_value_t = EdgeArg::Ruler)]
    pub edge: EdgeArg,
    /// Trials per angle and file; trial i uses seed `seed + i` for every policy.
    #[arg(long, default_value_t = 20, value_parser = clap::value_parser!(u64).range(1..))]
    pub trials: u64,
    /// The trials: `dev`, the development set (seeds from 1000, which the committed models were
    /// tuned after), or `test`, the held-out set (seeds from 50000, never tuned on).
    #[arg(long, value_enum, default_value_t = TrialSet::Dev)]
    pub trials_from: TrialSet,
    /// First seed, in place of `--trials-from`'s.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Run the models' trials in real time through the real processes (device, control,
    /// inference, logger) instead of virtual time: the same worlds, measured the same way
    /// (no baselines).
    #[arg(long, conflicts_with_all = ["parity", "baselines", "sweep"])]
    pub through_processes: bool,
    /// Run the models' trials both ways and print them side by side: each trial's length in
    /// virtual time and through the processes, the median difference and the verdicts that
    /// agree (no baselines).
    #[arg(long, conflicts_with_all = ["baselines", "sweep"])]
    pub parity: bool,
    /// Length of a trial (s).
    #[arg(long, default_value_t = TrialSettings::default().seconds, value_parser = shared::arg_range::seconds_within(0.0, crate::args::DAY))]
    pub seconds: f64,
    /// Directory for the tables (Markdown, JSON) and the figures.
    #[arg(long, default_value = "eval")]
    pub out: PathBuf,
    /// Stem of the files written (default: the first policy's name, the edge and the
    /// conditions).
    #[arg(long)]
    pub name: Option<String>,
    /// Print every trial's trace (every 0.25 s) to stderr.
    #[arg(long)]
    pub verbose: bool,
    /// Print the JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// `--conditions`: `paper` or `hard` (also `bilateral assist`'s).
pub(crate) fn parse_conditions(s: &str) -> Result<Conditions, eval::conditions::UnknownConditions> {
    s.parse()
}

/// The inclinations of `--sweep FROM:TO:STEP` (deg).
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep(pub Vec<f64>);

/// A `--sweep` that spans no inclinations, in words.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("'{given}' {why}")]
pub struct BadSweep {
    given: String,
    why: String,
}

/// `FROM:TO:STEP` as the inclinations it spans.
fn parse_sweep(s: &str) -> Result<Sweep, BadSweep> {
    let bad = |why: String| BadSweep {
        given: s.to_owned(),
        why,
    };
    let parts: Vec<f64> = s
        .split(':')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| bad(format!("is not FROM:TO:STEP in degrees: {e}")))?;
    let [from, to, step] = parts[..] else {
        return Err(bad("is not FROM:TO:STEP (three numbers)".into()));
    };
    if !(step > 0.0 && to >= from && ((to - from) / step) < 1000.0) {
        return Err(bad(
            "has a STEP that is not positive or a TO below FROM (or spans over 1000 angles)".into(),
        ));
    }
    let n = ((to - from) / step + 1e-9).floor() as usize;
    Ok(Sweep((0..=n).map(|i| from + step * i as f64).collect()))
}

/// Runs `bilateral eval`.
pub fn run(args: &EvalArgs, config: &Config) -> anyhow::Result<ExitCode> {
    let library = config.inference.library();
    let mut base = config.clone();
    base.simulator.world.edge = match args.edge {
        EdgeArg::Ruler => EdgeKind::Ruler,
        EdgeArg::Protractor => EdgeKind::Protractor,
    };
    let angles = match (&args.sweep, args.edge) {
        (_, EdgeArg::Protractor) => vec![base.simulator.world.ruler_angle_deg],
        (Some(sweep), _) => sweep.0.clone(),
        (None, _) => args.angles.clone(),
    };
    let policies = suite::policies(&args.model, args.baselines, library)?;
    let first_seed = args.seed.unwrap_or(match args.trials_from {
        TrialSet::Dev => suite::DEV_FIRST_SEED,
        TrialSet::Test => suite::TEST_FIRST_SEED,
    });
    let plan = suite::Plan {
        policies,
        angles,
        trials: args.trials,
        first_seed,
        settings: TrialSettings {
            seconds: args.seconds,
            conditions: args.conditions,
        },
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let name = args.name.clone().unwrap_or_else(|| {
        let edge = if args.edge == EdgeArg::Protractor {
            "-protractor"
        } else {
            ""
        };
        let what = if args.sweep.is_some() { "-sweep" } else { "" };
        let how = if args.through_processes {
            "-processes"
        } else {
            ""
        };
        let set = match suite::trial_set(first_seed) {
            "test" => "-test",
            _ => "",
        };
        format!(
            "{}{edge}{what}-{}{set}{how}",
            plan.policies[0].label, args.conditions.name
        )
    });
    let verbose = args.verbose;
    let progress = |how: &'static str| {
        move |label: &str, file: usize, angle: Option<f64>, row: &FileRow| {
            eprintln!(
                "{label} (file {}) at {}{how}: {}/{} drew >= 2 cm ({} clean), mean {:.1} mm",
                file + 1,
                angle.map_or("protractor".into(), |a| format!("{a} deg")),
                row.successes,
                row.trials.len(),
                row.clean,
                row.mean_drawn_mm
            );
            if verbose {
                for o in &row.trials {
                    print_trace(o);
                }
            }
        }
    };
    if (args.parity || args.through_processes) && config.runtime.realtime_priority == 0 {
        // Measured: at normal scheduling the simulated device fell 0.2-1.8 s behind over 8 s
        // trials on an idle 2-core VM, and the commands met a plant younger than their moment.
        tracing::warn!(
            "the processes run at normal scheduling (runtime.realtime_priority = 0): a busy host \
             delays the device's ticks, its plant falls behind the clock and the trials are not \
             the virtual-time ones; the deployment gives device and control 70"
        );
    }
    let processes = || {
        crate::eval_processes::Processes::new(
            &args.out.join(format!("{name}-trials")),
            &config.runtime.prefix,
            Shutdown::on_signals()?,
        )
    };
    if args.parity {
        let virtual_time = suite::run(&base, &plan, library, None, progress(" in virtual time"))?;
        let mut p = processes()?;
        let through = suite::run(
            &base,
            &plan,
            library,
            Some(&mut p),
            progress(" through the processes"),
        )?;
        let rows = eval::parity::compare(&virtual_time, &through)?;
        let table = eval::parity::markdown(&rows);
        let stem = args.out.join(format!("{name}-parity"));
        let (md, js) = (stem.with_extension("md"), stem.with_extension("json"));
        std::fs::write(&md, &table).with_context(|| format!("cannot write {}", md.display()))?;
        let json = serde_json::to_string_pretty(&serde_json::json!({
            "rows": rows,
            "virtual_time": virtual_time,
            "processes": through,
        }))?;
        std::fs::write(&js, &json).with_context(|| format!("cannot write {}", js.display()))?;
        if args.json {
            println!("{json}");
        } else {
            print!("{table}");
            println!("\nwrote {} and {}", md.display(), js.display());
        }
        return Ok(ExitCode::SUCCESS);
    }
    let report = if args.through_processes {
        let mut p = processes()?;
        suite::run(
            &base,
            &plan,
            library,
            Some(&mut p),
            progress(" through the processes"),
        )?
    } else {
        suite::run(&base, &plan, library, None, progress(""))?
    };
    if args.sweep.is_some() && args.edge == EdgeArg::Ruler {
        draw_curve(args, &report, &name)?;
    } else {
        draw_trials(args, &base, &report, &name)?;
    }
    let json = serde_json::to_string_pretty(&report)?;
    let table = suite::markdown(&report);
    let (md, js) = (
        args.out.join(format!("{name}.md")),
        args.out.join(format!("{name}.json")),
    );
    std::fs::write(&md, &table).with_context(|| format!("cannot write {}", md.display()))?;
    std::fs::write(&js, &json).with_context(|| format!("cannot write {}", js.display()))?;
    if args.json {
        println!("{json}");
    } else {
        print!("{table}");
        println!(
            "\nwrote {}, {} and the figures in {}",
            md.display(),
            js.display(),
            args.out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The training inclinations of the paper's demonstrations (deg).
const TRAINING_DEG: [f64; 3] = [0.0, 30.0, 60.0];

fn draw_curve(args: &EvalArgs, report: &Report, name: &str) -> anyhow::Result<()> {
    let curves: Vec<Curve> = report
        .policies
        .iter()
        .map(|p| Curve {
            label: if p.files.len() > 1 {
                format!("{} (mean of {} seeds, bars: range)", p.label, p.files.len())
            } else {
                p.label.clone()
            },
            baseline: p.kind != PolicyKind::Model,
            points: p
                .rows
                .iter()
                .map(|r| {
                    (
                        r.angle_deg.unwrap_or(0.0),
                        r.success_rate,
                        r.success_range,
                        r.mean_drawn_mm,
                    )
                })
                .collect(),
        })
        .collect();
    let path = args.out.join(format!("{name}-curve.png"));
    figures::generalisation(
        &path,
        &curves,
        &TRAINING_DEG,
        &format!(
            "success (>= 2 cm along the ruler) against inclination, {} conditions, {} trials each",
            report.conditions.name, report.trials
        ),
    )?;
    Ok(())
}

/// Traces of every trial of each policy's first file at each angle, and one trajectory with
/// its force vectors per model policy and angle.
fn draw_trials(args: &EvalArgs, base: &Config, report: &Report, name: &str) -> anyhow::Result<()> {
    for p in &report.policies {
        if p.kind == PolicyKind::Hold {
            continue;
        }
        for row in &p.rows {
            let Some(first) = row.per_file.first() else {
                continue;
            };
            let angle = row.angle_deg;
            let label = angle.map_or("protractor".into(), |a| format!("{a}deg"));
            let slug = p.label.replace(' ', "-");
            let mut world = base.simulator.world.clone();
            if let Some(a) = angle {
                world.ruler_angle_deg = a;
            }
            let all: Vec<&TrialOutcome> = first.trials.iter().collect();
            figures::traces(
                &args.out.join(format!("{name}-{slug}-{label}-traces.png")),
                &world,
                &all,
                &traces_title(p.label.as_str(), &label, first, report),
            )?;
            if p.kind == PolicyKind::Model {
                let shown = first
                    .trials
                    .iter()
                    .find(|o| o.success)
                    .unwrap_or(&first.trials[0]);
                figures::trajectory(
                    &args
                        .out
                        .join(format!("{name}-{slug}-{label}-trajectory.png")),
                    &world,
                    shown,
                    &format!(
                        "{}, {label}, seed {}: drew {:.1} mm",
                        p.label,
                        shown.seed,
                        shown.drawn_m * 1e3
                    ),
                )?;
            }
        }
    }
    Ok(())
}

fn traces_title(policy: &str, label: &str, row: &FileRow, report: &Report) -> String {
    let arc = row
        .trials
        .iter()
        .filter_map(|o| o.arc_deg)
        .map(|d| format!("{d:.0}"))
        .collect::<Vec<_>>();
    let arc = if arc.is_empty() {
        String::new()
    } else {
        format!("; arc followed (deg): {}", arc.join(" "))
    };
    format!(
        "{policy}, {label}, {} conditions: {}/{} drew >= {:.0} mm touching the edge{arc}",
        report.conditions.name,
        row.successes,
        row.trials.len(),
        report.success_length_mm
    )
}

fn print_trace(o: &TrialOutcome) {
    eprintln!(
        "  seed {}: drew {:.1} mm, line ended at {}, after it farthest {} and stray marks {}, {} stale ticks, {} safety stops",
        o.seed,
        o.drawn_m * 1e3,
        o.line_end_s.map_or("-".into(), |t| format!("{t:.2} s")),
        o.after_line_distance_m.map_or("-".into(), |d| format!("{:.1} mm", d * 1e3)),
        o.after_line_stray_m.map_or("-".into(), |d| format!("{:.1} mm", d * 1e3)),
        o.stale_ticks,
        o.safety_stops
    );
    for p in o.trace.iter().step_by(25) {
        eprintln!(
            "    t {:.2} tip {:7.1} {:7.1} {:7.1} mm mark {} edge {} f_cmd {:6.2} {:6.2} {:6.2} f_resp {:6.2} {:6.2} {:6.2} N",
            p.time_s,
            p.tip[0] * 1e3,
            p.tip[1] * 1e3,
            p.tip[2] * 1e3,
            u8::from(p.marking),
            u8::from(p.on_edge),
            p.force_command[0],
            p.force_command[1],
            p.force_command[2],
            p.force_response[0],
            p.force_response[1],
            p.force_response[2]
        );
    }
}

impl EvalArgs {
    /// Refuses a missing model (exit code 2; clap refuses no trials and a length out of
    /// range).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        for m in &self.model {
            crate::args::existing("--model", m)?;
        }
        Ok(())
    }
}
