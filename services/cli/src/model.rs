//! `bilateral model load FILE` asks the running inference process to swap its model and waits
//! for the answer (loaded, or refused with the reason); `bilateral model show` prints which
//! model runs and since when.

use clap::Subcommand;
use rig::model_client::ModelClient;
use shared::clock::{Clock, MonotonicClock};
use shared::ipc::Ipc;
use shared::model_frames::{model_result, ModelStatus};
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// Model subcommands.
#[derive(Debug, Subcommand)]
pub enum ModelCommand {
    /// Loads FILE into the running inference process; it replaces the running model only if
    /// every check passes.
    Load {
        /// The ONNX policy.
        file: PathBuf,
        /// How long to wait for the answer (s).
        #[arg(long, default_value_t = 10.0)]
        timeout: f64,
    },
    /// Prints the running model, since when, and the outcome of the last request.
    Show,
}

/// Runs a model subcommand.
pub fn run(cmd: ModelCommand, prefix: &str) -> anyhow::Result<ExitCode> {
    let node = Ipc::open(prefix, "model-request")?;
    let client = ModelClient::open(&node)?;
    let clock = MonotonicClock::new();
    match cmd {
        ModelCommand::Show => match client.status(Duration::from_secs(1)) {
            Some(s) => {
                print!("{}", describe(&s, clock.now()));
                Ok(ExitCode::SUCCESS)
            }
            None => {
                eprintln!("error: no inference process answers under prefix {prefix}");
                Ok(ExitCode::from(crate::EXIT_FAILURE))
            }
        },
        ModelCommand::Load { file, timeout } => {
            let path = std::path::absolute(&file)?;
            let wait = Duration::from_secs_f64(timeout.clamp(0.1, 600.0));
            match client.load(&path, wait)? {
                Some(s) if s.result == model_result::LOADED => {
                    println!("loaded {}", path.display());
                    print!("{}", describe(&s, clock.now()));
                    Ok(ExitCode::SUCCESS)
                }
                Some(s) => {
                    eprintln!("error: refused {}: {}", path.display(), s.reason());
                    eprintln!("the running model is unchanged: {}", s.path());
                    Ok(ExitCode::from(crate::EXIT_FAILURE))
                }
                None => {
                    eprintln!(
                        "error: no answer from an inference process under prefix {prefix} within {:.1} s",
                        wait.as_secs_f64()
                    );
                    Ok(ExitCode::from(crate::EXIT_FAILURE))
                }
            }
        }
    }
}

/// The status in words.
pub fn describe(s: &ModelStatus, now_ns: u64) -> String {
    let age = now_ns.saturating_sub(s.since_ns) as f64 / 1e9;
    let mut out = format!(
        "model {} ({:016x}), kind {}, running for {age:.1} s (since unix time {:.3} s)\n",
        s.path(),
        s.model_hash,
        s.model_kind,
        s.since_unix_ms as f64 / 1e3
    );
    match s.result {
        model_result::LOADED => out += &format!("last request {}: loaded\n", s.request_id),
        model_result::REJECTED => {
            out += &format!("last request {}: refused: {}\n", s.request_id, s.reason())
        }
        _ => {}
    }
    out
}
