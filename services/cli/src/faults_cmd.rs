//! `bilateral faults`: runs the process-level fault matrix ([`crate::faults`]) and prints it as
//! a table (Markdown, for the README) or JSON.

use anyhow::Context;
use clap::Args;
use rig::faults::{self, Setup};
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
}

/// Config of every process in the matrix when none is given: the defaults, with device and
/// control asking for SCHED_FIFO at 40 and locked memory, each pinned
/// to its own CPU as the deployment pins them, so that each loop's witness runs on its CPU
/// (an unpinned loop has no CPU to be judged beside: a stall of one CPU then looked like the
/// loop's own lateness whenever the witness ran on the other).
pub const MATRIX_CONFIG: &str =
    "[runtime]\nrealtime_priority = 40\ndevice_cpu = 1\ncontrol_cpu = 0\n";

/// The set-up of the matrix in `work_dir`: the heavy model written there, the config file.
pub fn setup(
    model: &Path,
    config_path: Option<&Path>,
    config: &Config,
    work_dir: &Path,
) -> anyhow::Result<Setup> {
    std::fs::create_dir_all(work_dir)?;
    let heavy_model = work_dir.join("heavy.onnx");
    // 8 layers of 2048 units: about 900 MB of weights read per step. 3 layers (340 MB) took
    // 16-18 ms a step on a quiet 2-core VM, inside the 20 ms period: the case then tested
    // nothing. 8 layers keep it more than twice the period on that machine.
    models::fixtures::heavy(model, &heavy_model, 2048, 8)
        .context("cannot write the heavy model")?;
    let config = match config_path {
        Some(p) => (p.to_path_buf(), config.clone()),
        None => {
            let p = work_dir.join("matrix.toml");
            std::fs::write(&p, MATRIX_CONFIG)?;
            let c = Config::load(&p)?;
            (p, c)
        }
    };
    Ok(Setup {
        model: std::path::absolute(model)?,
        heavy_model,
        config: Some(config.0),
        work_dir: work_dir.to_path_buf(),
        prefix: format!("{}faults_", config.1.runtime.prefix),
        limits: config.1,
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
    let s = setup(&args.model, config_path, config, &work)?;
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
        outcomes.push(faults::run_case(case, &s, i));
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&outcomes)?);
    } else {
        print!("{}", faults::table(&outcomes));
    }
    Ok(if outcomes.iter().all(|o| o.passed()) {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(crate::EXIT_FAILURE)
    })
}
