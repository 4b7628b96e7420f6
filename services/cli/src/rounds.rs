//! `bilateral rounds --eval EVAL.json --assist R0.json,R1.json,... --out DIR`: the correction
//! rounds' table and figure (issue 33, `models/corrections/rounds.sh`). EVAL.json is the
//! `bilateral eval` JSON of every round's model on the same trials (round i's model is the i-th
//! policy in it); R*.json the `bilateral assist --json` runs of each round's model on those
//! trials. Writes DIR/results.md (per round and angle: autonomous clean successes, excursions
//! beyond 10 mm after the line and safety stops; assisted interventions per run and runs with a
//! takeover) and DIR/rounds.png (excursions and interventions against the round).

use anyhow::Context;
use clap::Args;
use eval::figures::RoundSeries;
use serde_json::Value;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `bilateral rounds`.
#[derive(Debug, Args)]
pub struct RoundsArgs {
    /// `bilateral eval` JSON of the rounds' models, round 0 first.
    #[arg(long)]
    pub eval: PathBuf,
    /// `bilateral assist --json` output per round, round 0 first, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub assist: Vec<PathBuf>,
    /// Directory to write results.md and rounds.png into.
    #[arg(long)]
    pub out: PathBuf,
    /// A line above the table (what was run).
    #[arg(long, default_value = "")]
    pub caption: String,
}

fn read_json(path: &PathBuf) -> anyhow::Result<Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))
}

/// Runs `bilateral rounds`.
pub fn run(args: &RoundsArgs) -> anyhow::Result<ExitCode> {
    let eval = read_json(&args.eval)?;
    let policies = eval["policies"]
        .as_array()
        .with_context(|| format!("{}: no `policies`", args.eval.display()))?;
    if policies.len() < args.assist.len() {
        anyhow::bail!(
            "{} has {} policies for {} rounds of assisted runs",
            args.eval.display(),
            policies.len(),
            args.assist.len()
        );
    }
    let mut table = String::new();
    if !args.caption.is_empty() {
        table += &format!("{}\n\n", args.caption);
    }
    table += "| round | model | angle | clean (autonomous) | excursions > 10 mm | safety stops | interventions per assisted run | assisted runs with a takeover | takeovers, why |\n|---|---|---|---|---|---|---|---|---|\n";
    let mut upper: Vec<RoundSeries> = Vec::new();
    let mut lower: Vec<RoundSeries> = Vec::new();
    for (round, (policy, assist_path)) in policies.iter().zip(&args.assist).enumerate() {
        let runs = read_json(assist_path)?;
        let runs = runs
            .as_array()
            .with_context(|| format!("{}: not a list of runs", assist_path.display()))?;
        let label = policy["label"].as_str().unwrap_or("?");
        for row in policy["rows"].as_array().into_iter().flatten() {
            let angle = row["angle_deg"].as_f64().unwrap_or(f64::NAN);
            let trials = row["per_file"][0]["trials"].as_u64().unwrap_or(20);
            let clean = row["clean_rate"].as_f64().unwrap_or(0.0) * trials as f64;
            let excursions = row["after_line_excursions"].as_u64().unwrap_or(0);
            let stops = row["safety_stopped_trials"].as_u64().unwrap_or(0);
            let at: Vec<&Value> = runs
                .iter()
                .filter(|r| r["angle_deg"].as_f64() == Some(angle))
                .collect();
            let interventions: u64 = at.iter().filter_map(|r| r["interventions"].as_u64()).sum();
            let per_run = interventions as f64 / at.len().max(1) as f64;
            let taken = at
                .iter()
                .filter(|r| r["takeovers"].as_u64().unwrap_or(0) > 0)
                .count();
            let mut why: Vec<(String, usize)> = Vec::new();
            for r in at
                .iter()
                .flat_map(|r| r["reasons"].as_array().into_iter().flatten())
            {
                let r = r.as_str().unwrap_or("?").to_owned();
                match why.iter_mut().find(|w| w.0 == r) {
                    Some(w) => w.1 += 1,
                    None => why.push((r, 1)),
                }
            }
            let why = if why.is_empty() {
                "-".to_owned()
            } else {
                why.iter()
                    .map(|(r, n)| format!("{r} {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            table += &format!(
                "| {round} | {label} | {angle} deg | {:.0}/{trials} | {excursions}/{trials} | {stops}/{trials} | {per_run:.2} | {taken}/{} | {why} |\n",
                clean,
                at.len()
            );
            let add = |series: &mut Vec<RoundSeries>, name: String, value: f64| match series
                .iter_mut()
                .find(|s| s.label == name)
            {
                Some(s) => s.points.push((round as f64, value)),
                None => series.push(RoundSeries {
                    label: name,
                    points: vec![(round as f64, value)],
                }),
            };
            add(
                &mut upper,
                format!("excursions > 10 mm, {angle} deg"),
                excursions as f64,
            );
            add(&mut upper, format!("clean successes, {angle} deg"), clean);
            add(&mut lower, format!("{angle} deg"), per_run);
        }
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot make {}", args.out.display()))?;
    let md = args.out.join("results.md");
    std::fs::write(&md, &table).with_context(|| format!("cannot write {}", md.display()))?;
    let png = args.out.join("rounds.png");
    eval::figures::rounds(
        &png,
        "correction rounds: held-out hard trials",
        &upper,
        &lower,
    )?;
    print!("{table}");
    println!("wrote {}, {}", md.display(), png.display());
    Ok(ExitCode::SUCCESS)
}

impl RoundsArgs {
    /// Refuses evaluation or assist files that do not exist (exit code 2).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        crate::args::existing("--eval", &self.eval)?;
        for f in &self.assist {
            crate::args::existing("--assist", f)?;
        }
        Ok(())
    }
}
