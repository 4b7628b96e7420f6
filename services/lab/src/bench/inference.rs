//! `bilateral bench inference`: the policy in its own process, in a real-time autonomous run
//! (control in the model's mode, the simulated device with nobody at the master): the step
//! time inside the inference process over the whole run (median / p99 / p99.9 / max, written
//! by the process itself on exit), and the time a model swap takes, from `model load`'s request
//! to the answer that the new model runs, with the control ticks that went without a usable
//! command meanwhile.

use anyhow::Context;
use clap::Args;
use inference::app::RunStats;
use rig::health::collect;
use rig::model_client::ModelClient;
use rig::process::Service;
use rig::supervisor::{Env, RestartPolicy, Supervisor};
use rig::topology::{Plan, Topology};
use shared::frames::{service_id, ControlMode};
use shared::ipc::Ipc;
use shared::model_frames::model_result;
use shared::timing::{format_us, Window};
use shared::Config;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Arguments of `bilateral bench inference`.
#[derive(Debug, Args)]
pub struct InferenceArgs {
    /// The ONNX model (model 1, 2 or 3).
    #[arg(long)]
    pub model: PathBuf,
    /// Step the model at this policy period instead of its own (s; a whole number of control
    /// periods): a copy declaring it, the same network. The step costs what it costs at the
    /// trained rate; the arm's motion is not the trained one's.
    #[arg(long)]
    pub period: Option<f64>,
    /// Length of the run (s).
    #[arg(long, default_value_t = 30.0, value_parser = shared::arg_range::seconds_within(2.0, 86_400.0))]
    pub seconds: f64,
    /// Time between swaps (s); the swaps alternate between the model and a copy of it with
    /// another identity.
    #[arg(long, default_value_t = 2.0, value_parser = shared::arg_range::seconds_within(0.5, 86_400.0))]
    pub swap_every: f64,
}

fn ms(ns: u64) -> f64 {
    ns as f64 / 1e6
}

/// Runs the bench with the policy at `args.model`, which runs in control's `mode`.
pub fn run(
    args: &InferenceArgs,
    mode: ControlMode,
    config: &Config,
    config_path: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    if !(args.seconds.is_finite() && args.seconds >= 2.0 && args.swap_every >= 0.5) {
        anyhow::bail!("--seconds must be at least 2 and --swap-every at least 0.5");
    }
    let scratch = tempfile::tempdir()?;
    let mut model = std::path::absolute(&args.model)?;
    if let Some(period) = args.period {
        if let Some(e) = inference::loader::wrong_period(&model, period, config.control.period_s) {
            anyhow::bail!("--period: {e}");
        }
        let at = scratch.path().join("at-period.onnx");
        crate::fixtures::at_period(&model, &at, period)?;
        model = at;
    }
    let variant = scratch.path().join("variant.onnx");
    crate::fixtures::variant(&model, &variant)?;
    let stats_file = scratch.path().join("inference-stats.json");
    let plan = Plan {
        mode,
        seed: Some(config.device.seed),
        angle: Some(15.0),
        model: Some(&model),
        ..Plan::default()
    };
    let mut topology = Topology::local(&plan).without(Service::Logger);
    if let Some(inference) = topology.node_mut("inference") {
        inference
            .args
            .extend(["--stats".into(), stats_file.display().to_string()]);
    }
    let prefix = format!("{}bench_inference_", config.runtime.prefix);
    let mut system = Supervisor::start(topology, Env::local(&prefix, config_path, None))?
        .with_policy(RestartPolicy::Never);
    let result = swaps(&prefix, args, &model, &variant);
    let control = collect(&prefix, Duration::from_millis(300), &[service_id::CONTROL])
        .ok()
        .and_then(|h| h.get(&service_id::CONTROL).copied());
    system.stop();
    let (swap_times, refused) = result?;
    let text = std::fs::read_to_string(&stats_file).with_context(|| {
        format!(
            "the inference process wrote no statistics to {}",
            stats_file.display()
        )
    })?;
    let stats: RunStats = serde_json::from_str(&text)?;
    println!(
        "bench inference: {} in its own process{}, {:.0} s real-time autonomous run, 15 deg ruler",
        args.model.display(),
        args.period.map_or(String::new(), |p| format!(
            " at a {:.0} Hz policy rate",
            1.0 / p
        )),
        args.seconds
    );
    println!(
        "  policy step in the inference process ({} steps, {} failed, {} periods missed): {}",
        stats.steps,
        stats.failed_steps,
        stats.missed_periods,
        format_us(&stats.step_time)
    );
    let s = swap_times.stats();
    println!(
        "  model swap, request to answer ({} swaps, {refused} refused): median {:.1} ms, p99 {:.1} ms, max {:.1} ms",
        swap_times.count(),
        ms(s.median_ns),
        ms(s.p99_ns),
        ms(s.max_ns)
    );
    if let Some(h) = control {
        println!(
            "  control: {} ticks, {} device ticks missed, {} ticks without a usable policy command (the start included)",
            h.ticks, h.missed_ticks, h.faults
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Swaps between `a` and `b` every `swap_every` for `seconds`; the request-to-answer times.
fn swaps(prefix: &str, args: &InferenceArgs, a: &Path, b: &Path) -> anyhow::Result<(Window, u64)> {
    let node = Ipc::open(prefix, "bench-inference")?;
    let client = ModelClient::open(&node)?;
    let mut times = Window::new();
    let mut refused = 0;
    let end = Instant::now() + Duration::from_secs_f64(args.seconds);
    let mut next = Instant::now() + Duration::from_secs_f64(args.swap_every);
    let mut which = [b, a].into_iter().cycle();
    while Instant::now() + Duration::from_secs_f64(args.swap_every / 2.0) < end {
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
        next += Duration::from_secs_f64(args.swap_every);
        let path = which.next().expect("cycle");
        let sent = Instant::now();
        match client.load(path, Duration::from_secs(10))? {
            Some(s) if s.result == model_result::LOADED => {
                times.record(sent.elapsed().as_nanos() as u64)
            }
            Some(_) => refused += 1,
            None => {}
        }
    }
    std::thread::sleep(end.saturating_duration_since(Instant::now()));
    Ok((times, refused))
}
