//! `bilateral export lerobot --data DIR --out DATASET [--fps N]`: writes the episodes in DIR as
//! a LeRobot dataset (format v3.0) that LeRobot's `LeRobotDataset` loads, and prints what it
//! wrote against the episode files' size (`models::lerobot`, docs/lerobot.md).

use clap::{Args, Subcommand};
use models::lerobot::{self, ExportSettings};
use shared::Config;
use std::path::PathBuf;
use std::process::ExitCode;

/// Export subcommands.
#[derive(Debug, Subcommand)]
pub enum ExportCommand {
    /// Writes the episodes as a LeRobot dataset (v3.0: Parquet data and metadata).
    Lerobot(LerobotArgs),
}

/// Arguments of `bilateral export lerobot`.
#[derive(Debug, Args)]
pub struct LerobotArgs {
    /// Directory of episode files (`bilateral record` writes them).
    #[arg(long)]
    pub data: PathBuf,
    /// The dataset's directory, which must not exist yet.
    #[arg(long)]
    pub out: PathBuf,
    /// Frames per second: each frame is the mean of the control states over 1/fps (a divisor
    /// of the 1 kHz control rate).
    #[arg(long, default_value_t = 50)]
    pub fps: u32,
    /// The task of every episode (LeRobot's `task`).
    #[arg(long, default_value = "draw a line along the ruler")]
    pub task: String,
}

/// Runs an export subcommand.
pub fn run(cmd: &ExportCommand, config: &Config) -> anyhow::Result<ExitCode> {
    let ExportCommand::Lerobot(args) = cmd;
    let settings = ExportSettings {
        fps: args.fps,
        task: args.task.clone(),
        ..ExportSettings::default()
    };
    let r = lerobot::export(&args.data, &args.out, &settings, config)?;
    println!(
        "wrote {}: {} episodes, {} frames at {} fps, {:.2} MB ({:.1} % of the {:.2} MB of episode files); \
         timestamps true, at most {:.3} ms from nominal",
        r.out.display(),
        r.episodes,
        r.frames,
        r.fps,
        r.bytes as f64 / 1e6,
        100.0 * r.bytes as f64 / r.source_bytes.max(1) as f64,
        r.source_bytes as f64 / 1e6,
        r.worst_timestamp_offset_s * 1e3
    );
    Ok(ExitCode::SUCCESS)
}

impl ExportCommand {
    /// Refuses a data directory that does not exist (exit code 2).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        match self {
            ExportCommand::Lerobot(a) => crate::args::existing("--data", &a.data),
        }
    }
}
