//! `bilateral model load FILE` asks the running inference process to swap its model and waits
//! for the answer (loaded, or refused with the reason); `bilateral model show` prints which
//! model runs and since when; `bilateral model check FILE` checks a file against the policy
//! contract (docs/policies.md) with no process running, and prints its contract fields.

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
        #[arg(long, default_value_t = 10.0, value_parser = shared::arg_range::seconds_within(0.0, crate::args::DAY))]
        timeout: f64,
    },
    /// Prints the running model, since when, and the outcome of the last request.
    Show,
    /// Checks FILE against the policy contract (docs/policies.md): says pass, or each thing
    /// that is wrong with its fix, and prints the file's contract fields. Needs no running
    /// process.
    Check {
        /// The ONNX policy.
        file: PathBuf,
    },
}

/// Runs a model subcommand; `check` checks against the configured inference process (its
/// policy period and ONNX Runtime library).
pub fn run(cmd: ModelCommand, prefix: &str, config: &shared::Config) -> anyhow::Result<ExitCode> {
    if let ModelCommand::Check { file } = &cmd {
        let check =
            onnx_policy::check_file(file, config.inference.library(), shared::SCHEMA_VERSION)?;
        let (text, passed) = report(file, &check, config.control.period_s);
        print!("{text}");
        return Ok(if passed {
            ExitCode::SUCCESS
        } else {
            ExitCode::from(shared::exit::EXIT_FAILURE)
        });
    }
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
                Ok(ExitCode::from(shared::exit::EXIT_FAILURE))
            }
        },
        ModelCommand::Check { .. } => unreachable!("checked above, with no process"),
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
                    Ok(ExitCode::from(shared::exit::EXIT_FAILURE))
                }
                None => {
                    eprintln!(
                        "error: no answer from an inference process under prefix {prefix} within {:.1} s",
                        wait.as_secs_f64()
                    );
                    Ok(ExitCode::from(shared::exit::EXIT_FAILURE))
                }
            }
        }
    }
}

/// `bilateral model check`'s report of `check` (the file at `path`, for an inference process
/// whose control loop ticks every `period_s`), and whether the file passed: the verdict, each problem with its
/// fix, then the contract fields that could be read.
pub fn report(
    path: &std::path::Path,
    check: &onnx_policy::FileCheck,
    period_s: f64,
) -> (String, bool) {
    // Every refusal names the file first; the report names it once, above them.
    let prefix = format!("{}: ", path.display());
    let strip = |text: &str| text.strip_prefix(&prefix).unwrap_or(text).to_owned();
    let mut problems: Vec<(String, String)> = check
        .problems
        .iter()
        .map(|e| (strip(&e.to_string()), e.fix()))
        .collect();
    if let Some(m) = &check.metadata {
        let valid = m.policy_period_s.is_finite() && m.policy_period_s > 0.0;
        if let Some(e) = valid
            .then(|| inference::loader::wrong_period(path, m.policy_period_s, period_s))
            .flatten()
        {
            problems.push((
                strip(&e.to_string()),
                "export the model at a policy period of whole control periods (control.period_s)"
                    .into(),
            ));
        }
    }
    let passed = problems.is_empty();
    let mut out = if passed {
        format!("{}: pass\n", path.display())
    } else {
        let mut s = format!("{}: FAIL, {} problem(s)\n", path.display(), problems.len());
        for (what, fix) in &problems {
            s += &format!("  - {what}\n    fix: {fix}\n");
        }
        s
    };
    if let Some(sha) = &check.sha256 {
        out += &format!("sha256: {sha}\n");
    }
    if let Some(m) = &check.metadata {
        out += &format!(
            "model_kind: {}   schema_version: {}   metadata_version: {}\n\
             policy_period_s: {}   horizon_s: {}   input_mean_over_period: {}\n\
             LSTM state: {} layer(s) of {} units   data_hash: {}\n",
            m.model_kind,
            m.schema_version,
            m.metadata_version,
            m.policy_period_s,
            m.horizon_s,
            m.input_mean_over_period,
            m.num_layers,
            m.hidden_size,
            m.data_hash
        );
        for (side, signals) in [("inputs", &m.inputs), ("outputs", &m.outputs)] {
            out += &format!("{side} ({}):\n", signals.len());
            for (i, s) in signals.iter().enumerate() {
                out += &format!(
                    "  {i:>2} {:<28} {:<6} [{}, {}]\n",
                    s.name, s.unit, s.min, s.max
                );
            }
        }
    }
    if let Some((inputs, outputs)) = &check.graph {
        let list = |v: &[(String, String)]| {
            v.iter()
                .map(|(n, t)| format!("{n}: {t}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        out += &format!(
            "graph inputs: {}\ngraph outputs: {}\n",
            list(inputs),
            list(outputs)
        );
    }
    (out, passed)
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

impl ModelCommand {
    /// Refuses a model file that does not exist or a timeout out of range (exit code 2).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        match self {
            ModelCommand::Load { file, .. } => crate::args::existing("FILE", file),
            ModelCommand::Show | ModelCommand::Check { .. } => Ok(()),
        }
    }
}
