//! `bilateral eval --model FILE --angles 15,45 --trials 20`: autonomous trials in virtual time
//! with ONNX Runtime in the loop. Prints the success table beside the paper's, writes it as
//! Markdown and JSON, and draws the traces of every trial and one trial's trajectory with its
//! force vectors. `--edge protractor` runs the trials on the protractor's arc instead.

use anyhow::Context;
use clap::{Args, ValueEnum};
use eval::figures;
use eval::trial::{run_trial, EvalSettings, TrialOutcome};
use inference::PolicyRunner;
use models::runtime::OrtPolicy;
use serde::Serialize;
use shared::config::EdgeKind;
use shared::frames::ControlMode;
use shared::Config;
use std::path::PathBuf;
use std::process::ExitCode;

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
    /// The ONNX policy (model 1 or 2; the kind is read from its metadata).
    #[arg(long)]
    pub model: PathBuf,
    /// Ruler inclinations (deg), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "15,45")]
    pub angles: Vec<f64>,
    /// The edge to draw along.
    #[arg(long, value_enum, default_value_t = EdgeArg::Ruler)]
    pub edge: EdgeArg,
    /// Trials per angle; trial i uses seed `seed + i`.
    #[arg(long, default_value_t = 20)]
    pub trials: u64,
    /// First seed.
    #[arg(long, default_value_t = 1000)]
    pub seed: u64,
    /// Length of a trial (s).
    #[arg(long, default_value_t = EvalSettings::default().seconds)]
    pub seconds: f64,
    /// Emulated policy latency (ms).
    #[arg(long, default_value_t = 20.0)]
    pub latency_ms: f64,
    /// Directory for the table (Markdown, JSON) and the figures.
    #[arg(long, default_value = "eval")]
    pub out: PathBuf,
    /// Print every trial's trace (every 0.25 s) to stderr.
    #[arg(long)]
    pub verbose: bool,
    /// Print the JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// The outcome at one edge set-up.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// `ruler` or `protractor`.
    pub edge: &'static str,
    /// Ruler inclination (deg); none for the protractor.
    pub angle_deg: Option<f64>,
    /// Trials run.
    pub trials: usize,
    /// Trials that drew at least the success length.
    pub successes: usize,
    /// `successes / trials`.
    pub success_rate: f64,
    /// Mean length drawn along the edge (mm).
    pub mean_drawn_mm: f64,
    /// Shortest length drawn (mm).
    pub min_drawn_mm: f64,
    /// The paper's success rate for this model at this angle (Sec. IV-D), if it reports one.
    pub paper_success_rate: Option<f64>,
}

/// Everything `--json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The model file.
    pub model: String,
    /// Its identity (first 8 bytes of its SHA-256, hex).
    pub model_hash: String,
    /// 1 or 2.
    pub model_kind: u32,
    /// Success length (mm).
    pub success_length_mm: f64,
    /// Trial length (s), emulated latency (ms), first seed.
    pub seconds: f64,
    /// Emulated policy latency (ms).
    pub latency_ms: f64,
    /// Seed of the first trial.
    pub first_seed: u64,
    /// One row per angle (or the protractor).
    pub results: Vec<Row>,
}

/// The paper's success rates (Sec. IV-D, 20 trials each).
fn paper_rate(kind: u32, angle: f64) -> Option<f64> {
    let table = [
        (1, 15.0, 0.90),
        (1, 45.0, 0.65),
        (2, 15.0, 0.75),
        (2, 45.0, 0.70),
    ];
    table
        .iter()
        .find(|(k, a, _)| *k == kind && *a == angle)
        .map(|(_, _, rate)| *rate)
}

/// Runs `bilateral eval`.
pub fn run(args: &EvalArgs, config: &Config) -> anyhow::Result<ExitCode> {
    let library = config.inference.library();
    let policy = OrtPolicy::open(&args.model, library)
        .with_context(|| format!("cannot load {}", args.model.display()))?;
    let kind = policy.metadata().model_kind;
    let mode = match kind {
        1 => ControlMode::AutonomousModel1,
        _ => ControlMode::AutonomousModel2,
    };
    let model_hash = format!("{:016x}", policy.identity());
    let settings = EvalSettings {
        seconds: args.seconds,
        latency_s: args.latency_ms * 1e-3,
        ..EvalSettings::default()
    };
    let mut runner = PolicyRunner::new(policy, config.control.period_s, settings.expiry_s);
    let mut base = config.clone();
    let setups: Vec<Option<f64>> = match args.edge {
        EdgeArg::Ruler => {
            base.simulator.world.edge = EdgeKind::Ruler;
            args.angles.iter().map(|a| Some(*a)).collect()
        }
        EdgeArg::Protractor => {
            base.simulator.world.edge = EdgeKind::Protractor;
            vec![None]
        }
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let model_stem = args
        .model
        .file_stem()
        .map_or("model".into(), |s| s.to_string_lossy().into_owned());
    // One table per model and edge, so the protractor's does not replace the ruler's.
    let stem = match args.edge {
        EdgeArg::Ruler => model_stem.clone(),
        EdgeArg::Protractor => format!("{model_stem}-protractor"),
    };
    let mut rows = Vec::new();
    for setup in setups {
        let angle = setup.unwrap_or(base.simulator.world.ruler_angle_deg);
        let mut outcomes: Vec<TrialOutcome> = Vec::new();
        for i in 0..args.trials {
            let o = run_trial(&base, &mut runner, mode, angle, args.seed + i, &settings)?;
            if args.verbose {
                print_trace(&o, setup);
            }
            outcomes.push(o);
        }
        let label = setup.map_or("protractor".into(), |a| format!("{a}deg"));
        draw(args, &base, angle, &model_stem, &label, &outcomes)?;
        rows.push(row(kind, setup, &outcomes));
    }
    let report = Report {
        model: args.model.display().to_string(),
        model_hash,
        model_kind: kind,
        success_length_mm: config.simulator.world.success_length_m * 1e3,
        seconds: args.seconds,
        latency_ms: args.latency_ms,
        first_seed: args.seed,
        results: rows,
    };
    let json = serde_json::to_string_pretty(&report)?;
    let table = markdown(&report);
    let (md, js) = (
        args.out.join(format!("{stem}.md")),
        args.out.join(format!("{stem}.json")),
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

fn row(kind: u32, setup: Option<f64>, outcomes: &[TrialOutcome]) -> Row {
    let n = outcomes.len();
    let successes = outcomes.iter().filter(|o| o.success).count();
    let drawn: Vec<f64> = outcomes.iter().map(|o| o.drawn_m * 1e3).collect();
    Row {
        edge: if setup.is_some() {
            "ruler"
        } else {
            "protractor"
        },
        angle_deg: setup,
        trials: n,
        successes,
        success_rate: if n > 0 {
            successes as f64 / n as f64
        } else {
            0.0
        },
        mean_drawn_mm: drawn.iter().sum::<f64>() / n.max(1) as f64,
        min_drawn_mm: drawn.iter().copied().fold(f64::INFINITY, f64::min),
        paper_success_rate: setup.and_then(|a| paper_rate(kind, a)),
    }
}

fn draw(
    args: &EvalArgs,
    base: &Config,
    angle: f64,
    stem: &str,
    label: &str,
    outcomes: &[TrialOutcome],
) -> anyhow::Result<()> {
    let Some(first) = outcomes.first() else {
        return Ok(());
    };
    let world = eval::trial::trial_config(base, angle, first.seed, &EvalSettings::default())
        .simulator
        .world;
    let all: Vec<&TrialOutcome> = outcomes.iter().collect();
    let ok = all.iter().filter(|o| o.success).count();
    figures::traces(
        &args.out.join(format!("{stem}-{label}-traces.png")),
        &world,
        &all,
        &format!(
            "{stem}, {label}: {ok}/{} drew >= {:.0} mm (green: success, red: failure)",
            all.len(),
            base.simulator.world.success_length_m * 1e3
        ),
    )?;
    let shown = outcomes.iter().find(|o| o.success).unwrap_or(first);
    figures::trajectory(
        &args.out.join(format!("{stem}-{label}-trajectory.png")),
        &world,
        shown,
        &format!(
            "{stem}, {label}, seed {}: drew {:.1} mm",
            shown.seed,
            shown.drawn_m * 1e3
        ),
    )?;
    Ok(())
}

/// The table in Markdown, with the paper's rates beside.
pub fn markdown(r: &Report) -> String {
    let mut s = format!(
        "Model {} ({}, {}): trials of {} s in virtual time, {} ms policy latency, seeds from {}; success: >= {:.0} mm drawn along the edge.\n\n",
        r.model_kind, r.model, r.model_hash, r.seconds, r.latency_ms, r.first_seed, r.success_length_mm
    );
    s += "| edge | inclination | successes | success rate | paper | mean drawn | shortest |\n";
    s += "|---|---|---|---|---|---|---|\n";
    for row in &r.results {
        s += &format!(
            "| {} | {} | {}/{} | {:.0} % | {} | {:.1} mm | {:.1} mm |\n",
            row.edge,
            row.angle_deg.map_or("-".into(), |a| format!("{a} deg")),
            row.successes,
            row.trials,
            row.success_rate * 100.0,
            row.paper_success_rate
                .map_or("-".into(), |p| format!("{:.0} %", p * 100.0)),
            row.mean_drawn_mm,
            row.min_drawn_mm
        );
    }
    s
}

fn print_trace(o: &TrialOutcome, setup: Option<f64>) {
    eprintln!(
        "{} seed {}: drew {:.1} mm, {} stale ticks",
        setup.map_or("protractor".into(), |a| format!("{a} deg")),
        o.seed,
        o.drawn_m * 1e3,
        o.stale_ticks
    );
    for p in o.trace.iter().step_by(25) {
        eprintln!(
            "  t {:.2} tip {:7.1} {:7.1} {:7.1} mm mark {} edge {} f_cmd {:6.2} {:6.2} {:6.2} f_resp {:6.2} {:6.2} {:6.2} N",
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
