//! `bilateral faults`: runs the process-level fault matrix ([`lab::faults`]) and prints it as
//! a table (Markdown, for the README) or JSON; `--chaos` runs a seeded compound chaos run
//! ([`lab::faults::chaos`]) instead.

use clap::Args;
use lab::faults::{self, Setup};
use shared::Config;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `bilateral faults`.
#[derive(Debug, Args)]
pub struct FaultsArgs {
    /// The policy of the autonomous run (model 2).
    #[arg(long, default_value = "models/model2.onnx")]
    pub model: PathBuf,
    /// Run only the cases whose name contains this (e.g. `control`, `SIGKILL`).
    #[arg(long)]
    pub only: Option<String>,
    /// Keep each case's episodes and service log here (default: a temporary directory).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Instead of the matrix, one autonomous run with `--faults` faults drawn from `--seed`
    /// (SIGKILL, SIGSTOP of a random length, SIGTERM on random services at random times, some
    /// overlapping); prints the schedule first, then what each fault did.
    #[arg(long)]
    pub chaos: bool,
    /// With --chaos: the seed the schedule is drawn from.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// With --chaos: how many faults.
    #[arg(long, default_value_t = 20)]
    pub faults: usize,
    /// With --chaos: the run's length (s).
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
}

/// The schedule of `bilateral faults --chaos`, or the argument error naming what is wrong.
pub fn chaos_schedule(
    args: &FaultsArgs,
) -> Result<faults::chaos::Schedule, crate::error::CliError> {
    if args.faults == 0 {
        return Err(crate::error::CliError::bad_input(
            "--faults must be at least 1",
        ));
    }
    faults::chaos::Schedule::draw(args.seed, args.faults, args.seconds)
        .map_err(|e| crate::error::CliError::bad_input(format!("--chaos: {e}")))
}

fn run_chaos(args: &FaultsArgs, s: &Setup, work: &Path) -> anyhow::Result<ExitCode> {
    let schedule = chaos_schedule(args)?;
    // Printed first, so that a run that fails or hangs can be rerun from its seed.
    eprint!("{}", schedule.describe());
    let outcome =
        faults::chaos::run_judged(&schedule, s, &work.join(format!("chaos-{}", args.seed)))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outcome)?);
    } else {
        print!("{}", outcome.table());
    }
    Ok(if outcome.passed() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(shared::exit::EXIT_FAILURE)
    })
}

/// Runs `bilateral faults`.
pub fn run(
    args: &FaultsArgs,
    config: &Config,
    config_path: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    let scratch = tempfile::tempdir()?;
    let work = args
        .out
        .clone()
        .unwrap_or_else(|| scratch.path().to_path_buf());
    let s = Setup::prepare(&args.model, config_path, config, &work, !args.chaos)?;
    if args.chaos {
        return run_chaos(args, &s, &work);
    }
    let mut outcomes = Vec::new();
    for (i, case) in faults::matrix().iter().enumerate() {
        if args
            .only
            .as_ref()
            .is_some_and(|o| !case.name().contains(o.as_str()))
        {
            continue;
        }
        eprintln!("fault case: {}", case.name());
        outcomes.push(faults::run_judged(case, &s, i));
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outcomes)?);
    } else {
        print!("{}", faults::table(&outcomes));
    }
    Ok(if outcomes.iter().all(|o| o.passed()) {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(shared::exit::EXIT_FAILURE)
    })
}

impl FaultsArgs {
    /// Refuses a missing model or a chaos schedule that cannot be drawn (exit code 2).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        crate::args::existing("--model", &self.model)?;
        if self.chaos {
            chaos_schedule(self)?;
        }
        Ok(())
    }
}
