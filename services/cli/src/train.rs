//! `bilateral train --model 1|2|3 --data DIR --out FILE.onnx`: trains a policy on the episodes in
//! DIR (or the LeRobot dataset there) and writes the ONNX model with its loss curves and model card beside it.
//! `--corrections CORR --round N` (model 2) adds an operator's corrections (DAgger).

use clap::Args;
use models::dataset::ModelKind;
use shared::Config;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `bilateral train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// 1: slave torque reference; 2: master angle/velocity/torque command; 3: chunks of master
    /// commands from a window of steps (`[training.chunked]`).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=3))]
    pub model: u32,
    /// Directory of episode files (`bilateral record` writes them), or a LeRobot dataset
    /// `bilateral export lerobot` wrote (docs/lerobot.md).
    #[arg(long)]
    pub data: PathBuf,
    /// The ONNX file to write; FILE.loss.png and FILE.md are written beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Training steps; overrides `training.iterations` (model 3: `training.chunked.iterations`).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Seed; overrides `training.seed`.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The position-only ablation: the policy sees the slave's angle and velocity, not its
    /// reaction torque (sets `training.force_inputs = false`).
    #[arg(long)]
    pub position_only: bool,
    /// Model 2 only: a directory of correction episodes (assisted runs, `bilateral assist` or
    /// `bilateral up --mode assist`) to train with beside the demonstrations (DAgger); their
    /// marked spans count, the rest of each run does not (docs/learning.md).
    #[arg(long, requires = "round")]
    pub corrections: Option<PathBuf>,
    /// The correction round the model makes (1 for the first retraining); written in its card.
    #[arg(long, requires = "corrections", value_parser = clap::value_parser!(u32).range(1..))]
    pub round: Option<u32>,
}

/// Runs `bilateral train`.
pub fn run(args: &TrainArgs, mut config: Config) -> anyhow::Result<ExitCode> {
    if let Some(n) = args.iterations {
        if args.model == 3 {
            config.training.chunked.iterations = n;
        } else {
            config.training.iterations = n;
        }
    }
    if let Some(s) = args.seed {
        config.training.seed = s;
    }
    if args.position_only {
        config.training.force_inputs = false;
    }
    config.validate()?;
    if args.corrections.is_some() && args.model != 2 {
        anyhow::bail!(
            "--corrections trains model 2 (the master's commands, what the operator corrects through the master), not model {}",
            args.model
        );
    }
    let corrections = args
        .corrections
        .as_ref()
        .zip(args.round)
        .map(|(dir, round)| models::pipeline::Corrections {
            dir: dir.clone(),
            round,
        });
    let progress = std::io::stderr().is_terminal();
    let (o, steps) = match ModelKind::from_number(args.model) {
        Some(kind) => (
            models::pipeline::train_model(
                &config,
                kind,
                &args.data,
                corrections.as_ref(),
                &args.out,
                progress,
            )?,
            config.training.iterations,
        ),
        None => (
            models::pipeline::train_chunked_model(&config, &args.data, &args.out, progress)?,
            config.training.chunked.iterations,
        ),
    };
    println!(
        "model {}: {} steps in {:.0} s; validation MSE {:.4e} (hold-last-value baseline {:.4e}) on {}",
        args.model,
        steps,
        o.report.seconds,
        o.validation_loss,
        o.report.baseline_loss,
        o.episodes.1
    );
    if let Some(prior) = o.report.prior_loss {
        println!("  the bilateral prior alone (master = slave now): validation MSE {prior:.4e}");
    }
    for (i, s) in o.outputs.iter().enumerate() {
        println!(
            "  {:<32} validation MSE {:.3e}  baseline {:.3e}",
            s.name, o.report.validation_per_output[i], o.report.baseline_per_output[i]
        );
    }
    println!(
        "wrote {}, {}, {}",
        o.onnx.display(),
        o.figure.display(),
        o.card.display()
    );
    Ok(ExitCode::SUCCESS)
}

impl TrainArgs {
    /// Refuses a data or corrections directory that does not exist (exit code 2).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        crate::args::existing("--data", &self.data)?;
        match &self.corrections {
            Some(c) => crate::args::existing("--corrections", c),
            None => Ok(()),
        }
    }
}
