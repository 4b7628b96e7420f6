//! `bilateral train` end to end: the data set from episode files, training with a progress
//! bar, the ONNX file, a PNG of the loss curves and a model card with the measured losses,
//! written side by side (`FILE.onnx`, `FILE.loss.png`, `FILE.md`).

use crate::dataset::{self, DatasetError, ModelKind};
use crate::onnx::{self, ExportError};
use crate::plot::{self, PlotError};
use crate::policy::{ChunkShape, PolicyMetadata, CHUNKED_METADATA_VERSION, METADATA_VERSION};
use crate::train::{self, TrainError, TrainReport};
use crate::train_chunked;
use indicatif::{ProgressBar, ProgressStyle};
use shared::Config;
use std::path::{Path, PathBuf};

/// Why the pipeline failed.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The data set.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// Training.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// The ONNX file.
    #[error(transparent)]
    Export(#[from] ExportError),
    /// The figure.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// The model card.
    #[error("cannot write {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The reason.
        source: std::io::Error,
    },
}

/// What `train_model` produced.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The ONNX file.
    pub onnx: PathBuf,
    /// The loss curves.
    pub figure: PathBuf,
    /// The model card.
    pub card: PathBuf,
    /// Losses and time.
    pub report: TrainReport,
    /// Validation loss after the last step.
    pub validation_loss: f32,
    /// Episodes trained on, and the held-out one.
    pub episodes: (Vec<String>, String),
    /// Size of the ONNX file (bytes).
    pub onnx_bytes: u64,
    /// The model's outputs.
    pub outputs: Vec<crate::policy::Signal>,
}

/// Training's progress bar for model `model` over `steps` (hidden without `progress`).
fn progress_bar(progress: bool, steps: usize, model: u32) -> ProgressBar {
    let bar = if progress {
        ProgressBar::new(steps as u64)
    } else {
        ProgressBar::hidden()
    };
    bar.set_style(
        ProgressStyle::with_template("model {prefix} [{bar:40}] {pos}/{len} {msg} ({eta} left)")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(model.to_string());
    bar
}

/// Correction episodes to train with (DAgger): their directory and the round they make.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Corrections {
    /// The directory of assisted runs (every round's so far).
    pub dir: PathBuf,
    /// The round the model trained on them is (1 for the first retraining).
    pub round: u32,
}

/// Trains `kind` on the episodes in `data` (and, for model 2, the correction episodes in
/// `corrections`) and writes `out` (and its figure and card).
pub fn train_model(
    config: &Config,
    kind: ModelKind,
    data: &Path,
    corrections: Option<&Corrections>,
    out: &Path,
    progress: bool,
) -> Result<Outcome, PipelineError> {
    // candle sizes its thread pool on first use: one thread is faster here and deterministic.
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let set =
        dataset::load_with_corrections(data, corrections.map(|c| c.dir.as_path()), kind, config)?;
    let t = &config.training;
    let bar = progress_bar(progress, t.iterations, kind as u32);
    let (net, report) = train::train(&set, t, |step, loss| {
        bar.set_position(step as u64 + 1);
        if step % 10 == 0 {
            bar.set_message(format!("loss {loss:.3e}"));
        }
    })?;
    bar.finish_and_clear();
    let weights = net.weights()?;
    let meta = PolicyMetadata {
        metadata_version: METADATA_VERSION,
        model_kind: kind as u32,
        schema_version: shared::SCHEMA_VERSION,
        policy_period_s: set.policy_period_s,
        horizon_s: set.horizon_s,
        input_mean_over_period: t.average_over_period,
        inputs: set.inputs.clone(),
        outputs: set.outputs.clone(),
        data_hash: set.data_hash.clone(),
        hidden_size: t.hidden_size,
        num_layers: t.layers,
        chunk: None,
    };
    onnx::write(out, &weights, &meta)?;
    let validation_loss = report.validation_loss.last().map_or(f32::NAN, |v| v.1);
    let figure = out.with_extension("loss.png");
    let title = format!("model {}: training and validation loss", kind as u32);
    plot::loss_curves(
        &figure,
        &title,
        &report.train_loss,
        &report.validation_loss,
        report.baseline_loss,
    )?;
    let onnx_bytes = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    let outcome = Outcome {
        onnx: out.to_owned(),
        figure,
        card: out.with_extension("md"),
        validation_loss,
        episodes: (
            set.train
                .iter()
                .filter(|s| s.weights.is_none())
                .map(|s| s.name.clone())
                .collect(),
            set.validation.name.clone(),
        ),
        onnx_bytes,
        outputs: set.outputs.clone(),
        report,
    };
    // The demonstrations' length, from the held-out one: its samples after the dropped start.
    let samples = set.validation.inputs.len() as f64;
    let demo_s = (t.drop_first_s + samples * set.policy_period_s + set.horizon_s).round();
    let mut card = model_card(config, kind, data, &outcome, &meta, demo_s);
    if let Some(c) = corrections {
        card = with_corrections(card, c, &set, out, t.correction_weight);
    }
    std::fs::write(&outcome.card, card).map_err(|source| PipelineError::Io {
        path: outcome.card.display().to_string(),
        source,
    })?;
    Ok(outcome)
}

/// The data set model 3 trains on: model 2's signals sampled at model 3's period, each
/// target one period ahead (a chunk's first step).
pub fn chunked_config(config: &Config) -> Config {
    let mut c = config.clone();
    let period = config.training.chunked.policy_period_s;
    c.training.policy_period_s = period;
    c.training.horizon_s = period;
    c
}

/// Trains model 3 on the episodes in `data` and writes `out` (and its figure and card).
pub fn train_chunked_model(
    config: &Config,
    data: &Path,
    out: &Path,
    progress: bool,
) -> Result<Outcome, PipelineError> {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "1");
    }
    let config = chunked_config(config);
    let set = dataset::load(data, ModelKind::MasterCommand, &config)?;
    let t = &config.training;
    let c = &t.chunked;
    let bar = progress_bar(progress, c.iterations, 3);
    let (net, report) = train_chunked::train(&set, c, t.seed, |step, loss| {
        bar.set_position(step as u64 + 1);
        if step % 10 == 0 {
            bar.set_message(format!("loss {loss:.3e}"));
        }
    })?;
    bar.finish_and_clear();
    let weights = net.weights()?;
    let meta = PolicyMetadata {
        metadata_version: CHUNKED_METADATA_VERSION,
        model_kind: 3,
        schema_version: shared::SCHEMA_VERSION,
        policy_period_s: set.policy_period_s,
        horizon_s: set.horizon_s,
        input_mean_over_period: t.average_over_period,
        inputs: set.inputs.clone(),
        outputs: set.outputs.clone(),
        data_hash: set.data_hash.clone(),
        hidden_size: c.width,
        num_layers: c.layers,
        chunk: Some(ChunkShape {
            window_steps: c.window_steps,
            chunk_steps: c.chunk_steps,
        }),
    };
    onnx::write_chunked(out, &weights, &meta)?;
    let validation_loss = report.validation_loss.last().map_or(f32::NAN, |v| v.1);
    let figure = out.with_extension("loss.png");
    plot::loss_curves(
        &figure,
        "model 3: training and validation loss (whole chunks)",
        &report.train_loss,
        &report.validation_loss,
        report.baseline_loss,
    )?;
    let onnx_bytes = std::fs::metadata(out).map(|m| m.len()).unwrap_or(0);
    let outcome = Outcome {
        onnx: out.to_owned(),
        figure,
        card: out.with_extension("md"),
        validation_loss,
        episodes: (
            set.train.iter().map(|s| s.name.clone()).collect(),
            set.validation.name.clone(),
        ),
        onnx_bytes,
        outputs: set.outputs.clone(),
        report,
    };
    let samples = set.validation.inputs.len() as f64;
    let demo_s = (t.drop_first_s + samples * set.policy_period_s + set.horizon_s).round();
    let card = chunked_card(&config, data, &outcome, &meta, demo_s);
    std::fs::write(&outcome.card, card).map_err(|source| PipelineError::Io {
        path: outcome.card.display().to_string(),
        source,
    })?;
    Ok(outcome)
}

fn chunked_card(
    config: &Config,
    data: &Path,
    o: &Outcome,
    meta: &PolicyMetadata,
    demo_s: f64,
) -> String {
    let t = &config.training;
    let c = &t.chunked;
    let seen = if t.force_inputs {
        "the slave's angle, angular velocity and reaction torque"
    } else {
        "the slave's angle and angular velocity only (the position-only ablation: no force input)"
    };
    let mut train_args = String::new();
    if c.iterations != shared::config::ChunkedConfig::default().iterations {
        train_args += &format!(" --iterations {}", c.iterations);
    }
    if t.seed != shared::config::TrainingConfig::default().seed {
        train_args += &format!(" --seed {}", t.seed);
    }
    if !t.force_inputs {
        train_args += " --position-only";
    }
    let name = o
        .onnx
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let period_ms = meta.policy_period_s * 1e3;
    format!(
        "# Model card: `{name}` (model 3)\n\n\
         Generated by `bilateral train` from the run that wrote the model; every number below was\n\
         measured in that run.\n\n\
         - **Predicts** a chunk of {k} master commands (angle, angular velocity and reaction torque,\n  \
         9 values each), {period_ms:.0} ms apart, the first {period_ms:.0} ms ahead, from {seen} over the\n  \
         last {h} policy steps ({n_in} values each), stepped every {period} s with no carried state.\n\
         - **Network**: a {layers}-layer pre-norm transformer encoder (width {d}, {heads} heads,\n  \
         feed-forward {ff}) and a linear chunk head, plus model 2's bilateral prior on the newest step\n  \
         ({bytes} bytes of ONNX, opset 17, stateless). Inputs and outputs are min-max normalised with\n  \
         the ranges in the file's `bilateral.policy` metadata (layout 2, the paper's Table III).\n\
         - **Data**: {n_train} demonstrations for training, 1 held out for validation (`{val}`), from\n  \
         `{data}`; SHA-256 of the episode files `{hash}`. The first {drop} s of each are dropped.\n\
         - **Training**: {iters} steps of AdamW (lr {lr} to {lr_final}), batch {batch} random (window,\n  \
         chunk) pairs, MSE in standardised units (folded into the exported weights), seed {seed}, one\n  \
         CPU thread: {secs:.0} s.\n\
         - **Losses** (MSE over whole chunks, normalised units, every window of the held-out\n  \
         demonstration): validation {val_loss:.4e} (holding the present command {base:.4e}, ratio\n  \
         {ratio:.2}); training, mean of the last 100 steps, {train_tail:.4e}.{prior} Curves: `{fig}`.\n\n\
         ## Reproduce\n\n\
         ```sh\n\
         bilateral record --fast --angle 0,30,60 --count 5 --seconds {demo_s} --out data/\n\
         bilateral train --model 3 --data data/ --out {name}{train_args}\n\
         ```\n",
        k = c.chunk_steps,
        h = c.window_steps,
        n_in = meta.inputs.len(),
        period = meta.policy_period_s,
        layers = c.layers,
        d = c.width,
        heads = c.heads,
        ff = c.feed_forward,
        bytes = o.onnx_bytes,
        n_train = o.episodes.0.len(),
        val = o.episodes.1,
        data = data.display(),
        hash = meta.data_hash,
        drop = t.drop_first_s,
        iters = c.iterations,
        lr = c.learning_rate,
        lr_final = c.learning_rate_final,
        batch = c.batch,
        seed = t.seed,
        secs = o.report.seconds,
        val_loss = o.validation_loss,
        base = o.report.baseline_loss,
        ratio = o.validation_loss / o.report.baseline_loss,
        train_tail = {
            let last: Vec<f32> = o.report.train_loss.iter().rev().take(100).copied().collect();
            last.iter().sum::<f32>() / last.len().max(1) as f32
        },
        prior = o.report.prior_loss.map_or(String::new(), |p| format!(
            " The bilateral prior alone (master = slave now): {p:.4e}."
        )),
        fig = o.figure.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
    )
}

/// The card of a model trained with corrections: what they were, and its round.
fn with_corrections(
    card: String,
    c: &Corrections,
    set: &dataset::Dataset,
    out: &Path,
    weight: f64,
) -> String {
    let corrected: Vec<&dataset::Sequence> =
        set.train.iter().filter(|s| s.weights.is_some()).collect();
    let marked: usize = corrected.iter().map(|s| s.weighted_steps()).sum();
    let steps: usize = corrected.iter().map(|s| s.targets.len()).sum();
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let (head, tail) = card.split_once("\n## Reproduce").unwrap_or((&card, ""));
    let head = head.replacen(
        "(model 2)",
        &format!("(model 2, correction round {})", c.round),
        1,
    );
    format!(
        "{head}- **Corrections** (round {round}, DAgger): {n} assisted runs from `{dir}` (SHA-256 `{hash}`),\n  \
         {marked} of their {steps} steps marked as the operator's corrections. Each training window comes\n  \
         from an episode drawn in proportion to its counting steps (every demonstration step, an assisted\n  \
         run's marked ones), an assisted run's among the windows that overlap a marked step; the loss\n  \
         weighs every demonstration step and every marked step 1, an assisted run's unmarked steps (the\n  \
         policy's own doing) 0. Trained from scratch, with the same seed, on the demonstrations and every\n  \
         round's corrections so far.{weight}\n\
         \n## Reproduce{tail_fixed}",
        round = c.round,
        n = corrected.len(),
        dir = c.dir.display(),
        hash = set.corrections_hash.as_deref().unwrap_or("-"),
        weight = if (weight - 1.0).abs() > 0.0 {
            format!(" A marked step counts as {weight} demonstration steps in the draw of windows (`training.correction_weight`).")
        } else {
            String::new()
        },
        tail_fixed = tail.replacen(
            &format!("--out {name}"),
            &format!(
                "--corrections {} --round {} --out {name}",
                c.dir.display(),
                c.round
            ),
            1
        ),
    )
}

fn model_card(
    config: &Config,
    kind: ModelKind,
    data: &Path,
    o: &Outcome,
    meta: &PolicyMetadata,
    demo_s: f64,
) -> String {
    let t = &config.training;
    let seen = if t.force_inputs {
        "the slave's angle, angular velocity and reaction torque"
    } else {
        "the slave's angle and angular velocity only (the position-only ablation: no force input)"
    };
    let mut train_args = String::new();
    if t.iterations != shared::config::TrainingConfig::default().iterations {
        train_args += &format!(" --iterations {}", t.iterations);
    }
    if t.seed != shared::config::TrainingConfig::default().seed {
        train_args += &format!(" --seed {}", t.seed);
    }
    if !t.force_inputs {
        train_args += " --position-only";
    }
    let what = match kind {
        ModelKind::TorqueReference => "the slave's torque reference (3 values, N·m), 20 ms ahead",
        ModelKind::MasterCommand => {
            "the master's angle, angular velocity and reaction torque (9 values), 20 ms ahead"
        }
    };
    let last_train: Vec<f32> = o
        .report
        .train_loss
        .iter()
        .rev()
        .take(100)
        .copied()
        .collect();
    let train_tail = last_train.iter().sum::<f32>() / last_train.len().max(1) as f32;
    let name = o
        .onnx
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    format!(
        "# Model card: `{name}` (model {kind})\n\n\
         Generated by `bilateral train` from the run that wrote the model; every number below was\n\
         measured in that run.\n\n\
         - **Predicts** {what}, from {seen} ({n_in}\n  \
         values), stepped every {period} s with carried LSTM state.\n\
         - **Network**: {layers} LSTM layers of {hidden} units and a linear layer ({bytes} bytes of ONNX,\n  \
         opset 17). Inputs and outputs are min-max normalised with the ranges in the file's\n  \
         `bilateral.policy` metadata ({table}); the inference process normalises and denormalises.\n\
         - **Data**: {n_train} demonstrations for training, 1 held out for validation (`{val}`), from\n  \
         `{data}`; SHA-256 of the episode files `{hash}`. The first {drop} s of each (synchronisation)\n  \
         are dropped.\n\
         - **Training**: {iters} steps of Adam (lr {lr}), batch {batch} random windows of {window} s from\n  \
         random demonstrations, {loss}, seed {seed}, one CPU thread: {secs:.0} s.\n\
         - **Losses** (MSE, normalised units): validation {val_loss:.4e} on the held-out demonstration\n  \
         (hold-last-value baseline {base:.4e}, ratio {ratio:.2}); training, mean of the last 100 steps,\n  \
         {train_tail:.4e}.{prior} Curves: `{fig}`.\n\n\
         ## Reproduce\n\n\
         ```sh\n\
         bilateral record --fast --angle 0,30,60 --count 5 --seconds {demo_s} --out data/\n\
         bilateral train --model {kind} --data data/ --out {name}{train_args}\n\
         ```\n",
        kind = kind as u32,
        period = meta.policy_period_s,
        layers = t.layers,
        hidden = t.hidden_size,
        bytes = o.onnx_bytes,
        table = if kind == ModelKind::TorqueReference { "the paper's Table II" } else { "the paper's Table III" },
        n_train = o.episodes.0.len(),
        val = o.episodes.1,
        data = data.display(),
        hash = meta.data_hash,
        drop = t.drop_first_s,
        iters = t.iterations,
        n_in = meta.inputs.len(),
        loss = if t.standardize_models.contains(&(kind as u32)) {
            "MSE in standardised\n  units (folded into the exported weights)"
        } else {
            "MSE"
        },
        lr = t.learning_rate,
        batch = t.batch,
        window = t.window_s,
        seed = t.seed,
        secs = o.report.seconds,
        val_loss = o.validation_loss,
        base = o.report.baseline_loss,
        ratio = o.validation_loss / o.report.baseline_loss,
        prior = o.report.prior_loss.map_or(String::new(), |p| format!(
            " The bilateral prior alone (master = slave now, what a policy could run without the\n  master): {p:.4e}."
        )),
        fig = o.figure.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
    )
}
