//! `bilateral eval --model FILE --angles 15,45 --trials 20`: autonomous trials in virtual time
//! with ONNX Runtime in the loop; the success table beside the paper's.

use anyhow::Context;
use clap::Args;
use inference::eval::{run_trial, EvalSettings, TrialOutcome};
use inference::PolicyRunner;
use models::runtime::OrtPolicy;
use shared::frames::ControlMode;
use shared::Config;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `bilateral eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// The ONNX policy (model 1 or 2; the kind is read from its metadata).
    #[arg(long)]
    pub model: PathBuf,
    /// Edge inclinations (deg), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "15,45")]
    pub angles: Vec<f64>,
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
    /// Print every trial's trace (every 0.25 s) to stderr.
    #[arg(long)]
    pub verbose: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `bilateral eval`.
pub fn run(args: &EvalArgs, config: &Config) -> anyhow::Result<ExitCode> {
    let policy = OrtPolicy::open(&args.model, None)
        .with_context(|| format!("cannot load {}", args.model.display()))?;
    let mode = match policy.metadata().model_kind {
        1 => ControlMode::AutonomousModel1,
        _ => ControlMode::AutonomousModel2,
    };
    let settings = EvalSettings {
        seconds: args.seconds,
        latency_s: args.latency_ms * 1e-3,
        ..EvalSettings::default()
    };
    let mut runner = PolicyRunner::new(policy, config.control.period_s, settings.expiry_s);
    let mut outcomes: Vec<TrialOutcome> = Vec::new();
    for &angle in &args.angles {
        for i in 0..args.trials {
            let o = run_trial(config, &mut runner, mode, angle, args.seed + i, &settings)?;
            eprintln!(
                "{angle:>4} deg seed {:>5}: drew {:5.1} mm{}",
                o.seed,
                o.drawn_m * 1e3,
                if o.success { "" } else { "  (failed)" }
            );
            if args.verbose {
                eprintln!("  stale {}", o.stale_ticks);
                for p in o.trace.iter().step_by(25) {
                    eprintln!("  t {:.2} tip {:7.1} {:7.1} {:7.1} mm mark {} edge {} fcmd {:6.2} {:6.2} {:6.2} fresp {:6.2} {:6.2} {:6.2}", p.time_s, p.tip[0]*1e3, p.tip[1]*1e3, p.tip[2]*1e3, p.marking as u8, p.on_edge as u8, p.force_command[0], p.force_command[1], p.force_command[2], p.force_response[0], p.force_response[1], p.force_response[2]);
                }
            }
            outcomes.push(o);
        }
    }
    for &angle in &args.angles {
        let of: Vec<_> = outcomes.iter().filter(|o| o.angle_deg == angle).collect();
        let ok = of.iter().filter(|o| o.success).count();
        println!("{angle} deg: {ok}/{} succeeded", of.len());
    }
    Ok(ExitCode::SUCCESS)
}
