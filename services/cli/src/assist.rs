//! `bilateral assist --model FILE [--angles 0,30,60] [--runs N] [--out DIR]`: assisted runs in
//! virtual time (model 2 or 3 pulling the master, the virtual corrector holding it and taking
//! over where the pencil goes wrong, `eval::assist`). Prints each run's takeovers, detected
//! interventions, marked ticks and what it drew; with `--out`, writes every run the corrector
//! took over in as a correction episode for `bilateral train --corrections` (a correction
//! round, docs/learning.md). Without `--out` it only measures (interventions per run).

use anyhow::Context;
use clap::Args;
use eval::assist::assisted_run;
use eval::conditions::Conditions;
use inference::PolicyRunner;
use onnx_policy::OrtPolicy;
use serde::Serialize;
use shared::Config;
use std::path::PathBuf;
use std::process::ExitCode;

/// The first seed of correction rounds' runs: apart from the development trials (1000) and
/// the held-out test trials (50000), so no round corrects a trial it is then scored on.
pub const CORRECTION_FIRST_SEED: u64 = 20_000;

/// Arguments of `bilateral assist`.
#[derive(Debug, Args)]
pub struct AssistArgs {
    /// The policy (model 2 or 3).
    #[arg(long)]
    pub model: PathBuf,
    /// Ruler inclinations (deg), comma-separated: the demonstrations' by default.
    #[arg(
        long,
        value_delimiter = ',',
        allow_negative_numbers = true,
        default_value = "0,30,60"
    )]
    pub angles: Vec<f64>,
    /// Runs per angle; run i uses seed `seed + i`.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..))]
    pub runs: u64,
    /// First seed.
    #[arg(long, default_value_t = CORRECTION_FIRST_SEED)]
    pub seed: u64,
    /// The conditions: `paper` or `hard`.
    #[arg(long, default_value = "hard", value_parser = crate::eval::parse_conditions)]
    pub conditions: Conditions,
    /// Length of a run (s).
    #[arg(long, default_value_t = 12.0, value_parser = shared::arg_range::seconds_within(0.0, 600.0))]
    pub seconds: f64,
    /// Directory to write the correction episodes into (`assist-ANGLE-SEED.mcap`, or
    /// `PREFIX-ANGLE-SEED.mcap` with `--prefix`); none: measure only.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Stem prefix of the episodes written (a round's name, `r1`).
    #[arg(long, default_value = "assist")]
    pub prefix: String,
    /// Print the JSON of every run instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// One run as printed.
#[derive(Debug, Serialize)]
struct Row {
    angle_deg: f64,
    seed: u64,
    takeovers: u64,
    interventions: u64,
    marked_ticks: u64,
    drawn_mm: f64,
    clean: bool,
    /// Why the corrector took over, each takeover in order.
    reasons: Vec<String>,
    episode: Option<String>,
}

/// Runs `bilateral assist`.
pub fn run(args: &AssistArgs, config: &Config) -> anyhow::Result<ExitCode> {
    let library = config.inference.library();
    let policy = OrtPolicy::open(&args.model, library)
        .with_context(|| format!("cannot load --model {}", args.model.display()))?;
    let mut runner = PolicyRunner::new(policy, config.control.period_s, args.conditions.expiry_s);
    runner.set_chunk_start(config.inference.chunk_start_s, config.control.period_s);
    let scratch = tempfile::tempdir().context("cannot make a scratch directory")?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| scratch.path().to_owned());
    let mut rows = Vec::new();
    for &angle in &args.angles {
        for i in 0..args.runs {
            let seed = args.seed + i;
            let name = format!("{}-{}-{seed}", args.prefix, angle.round() as i64);
            let r = assisted_run(
                config,
                &mut runner,
                angle,
                seed,
                args.conditions,
                args.seconds,
                &dir,
                &name,
            )
            .with_context(|| format!("assisted run at {angle} deg, seed {seed}"))?;
            let o = &r.outcome;
            rows.push(Row {
                angle_deg: angle,
                seed,
                takeovers: o.takeovers.unwrap_or(0),
                interventions: o.interventions.unwrap_or(0),
                marked_ticks: r.marked_ticks,
                drawn_mm: o.drawn_m * 1e3,
                clean: o.clean,
                reasons: o
                    .corrections
                    .iter()
                    .map(|c| c.reason.name().to_owned())
                    .collect(),
                episode: args
                    .out
                    .as_ref()
                    .and(r.episode.as_ref())
                    .map(|p| p.display().to_string()),
            });
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "| angle | seed | takeovers | why | interventions | marked ticks | drawn | clean | episode |"
    );
    println!("|---|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} deg | {} | {} | {} | {} | {} | {:.1} mm | {} | {} |",
            r.angle_deg,
            r.seed,
            r.takeovers,
            if r.reasons.is_empty() {
                "-".to_owned()
            } else {
                r.reasons.join(", ")
            },
            r.interventions,
            r.marked_ticks,
            r.drawn_mm,
            if r.clean { "yes" } else { "no" },
            r.episode.as_deref().unwrap_or("-")
        );
    }
    let n = rows.len().max(1) as f64;
    let interventions: u64 = rows.iter().map(|r| r.interventions).sum();
    let written = rows.iter().filter(|r| r.episode.is_some()).count();
    println!(
        "{} runs: {:.2} interventions per run, {} with a takeover{}",
        rows.len(),
        interventions as f64 / n,
        rows.iter().filter(|r| r.takeovers > 0).count(),
        match &args.out {
            Some(d) => format!(", {written} correction episodes in {}", d.display()),
            None => String::new(),
        }
    );
    Ok(ExitCode::SUCCESS)
}

impl AssistArgs {
    /// Refuses a missing model or a bad episode prefix (exit code 2; clap refuses no runs
    /// and a length out of range).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        crate::args::existing("--model", &self.model)?;
        crate::args::episode_name(&self.prefix)
    }
}
