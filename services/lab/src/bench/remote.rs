//! `bilateral bench remote`: the age of the policy command control applies (from the lab's
//! stamp of the control state it answers to the tick that uses it, in the lab's clock), in
//! autonomous runs of model 2 on the 15-degree ruler with the inference process on this
//! machine, over two bridges on loopback, over two bridges between network namespaces, and
//! through the namespaces' delaying wire (5 ms ± 2 ms each way, 1 % loss). Prints median /
//! p99 / max per link, at every tick and at each command's first use (the latency).
//! The namespace rows need root.

use crate::netlab::WireSpec;
use crate::remote::{command_ages, summary_ms, RemoteLink, RemoteRig};
use clap::Args;
use rig::supervisor::{Env, RestartPolicy, Supervisor};
use rig::topology::{Plan, Topology};
use shared::frames::ControlMode;
use shared::Config;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

/// Arguments of `bilateral bench remote`.
#[derive(Debug, Args)]
pub struct RemoteArgs {
    /// The policy (model 2 by default).
    #[arg(long, default_value = "models/model2.onnx")]
    pub model: PathBuf,
    /// Length of each run (s).
    #[arg(long, default_value_t = 10.0, value_parser = shared::arg_range::seconds_within(2.0, 86_400.0))]
    pub seconds: f64,
}

/// One row of the table.
#[derive(Debug, Clone)]
pub struct Row {
    /// The link.
    pub link: String,
    /// Age at every tick that used a command: median, p99, max (ms).
    pub every: (f64, f64, f64),
    /// Age at first use: median, p99, max (ms).
    pub first: (f64, f64, f64),
    /// Ticks that used a command, ticks held.
    pub ticks: (usize, usize),
    /// Length drawn along the ruler (mm).
    pub drawn_mm: f64,
}

fn run_one(
    config: &Config,
    model: &Path,
    mode: ControlMode,
    seconds: f64,
    link: Option<RemoteLink>,
    name: &str,
) -> anyhow::Result<Row> {
    let dir = tempfile::tempdir()?;
    let episodes = dir.path().join("episodes");
    let ticks = (seconds / config.control.period_s).round() as u64;
    let plan = Plan {
        mode,
        seed: Some(1),
        angle: Some(15.0),
        out: Some(&episodes),
        episode: Some((name, ticks)),
        model: Some(model),
        view: false,
    };
    let mut c = config.clone();
    c.runtime.prefix = format!(
        "{}remote{}_{name}_",
        config.runtime.prefix,
        std::process::id()
    );
    c.simulator.world.ruler_angle_deg = 15.0;
    let log = dir.path().join("services.log");
    let path = episodes.join(format!("{name}.mcap"));
    let wait = Duration::from_secs_f64(seconds + 30.0);
    let recorded = match link {
        Some(link) => {
            let rig = RemoteRig::start(&c, &plan, link, dir.path(), Some(&log))?;
            let ok = crate::remote::wait_for(&path, wait);
            drop(rig);
            shared::ipc::remove_prefix_files(&c.runtime.prefix);
            ok
        }
        None => {
            let cfg = dir.path().join("local.toml");
            std::fs::write(&cfg, c.to_toml())?;
            let mut system = Supervisor::start(
                Topology::local(&plan),
                Env::local(&c.runtime.prefix, Some(&cfg), Some(&log)),
            )?
            .with_policy(RestartPolicy::Never);
            let ok = crate::remote::wait_for(&path, wait);
            system.stop();
            shared::ipc::remove_prefix_files(&c.runtime.prefix);
            ok
        }
    };
    if !recorded {
        anyhow::bail!(
            "{name}: no episode recorded\n{}",
            std::fs::read_to_string(&log).unwrap_or_default()
        );
    }
    let e = logger::reader::read_episode(&path)?;
    let a = command_ages(&e.control_states, &e.policy_commands);
    let outcome = eval::episode_trace::outcome(&c, &e, 1);
    Ok(Row {
        link: name.into(),
        every: summary_ms(&a.applied),
        first: summary_ms(&a.first_use),
        ticks: (a.applied.len(), a.held),
        drawn_mm: outcome.drawn_m * 1e3,
    })
}

/// Runs the bench with the policy at `args.model`, which runs in control's `mode`.
pub fn run(args: &RemoteArgs, mode: ControlMode, config: &Config) -> anyhow::Result<ExitCode> {
    if !(args.seconds.is_finite() && args.seconds >= 2.0) {
        anyhow::bail!("--seconds must be at least 2, got {}", args.seconds);
    }
    let model = std::path::absolute(&args.model)?;
    let root = nix::unistd::geteuid().is_root();
    let mut cases: Vec<(&str, Option<RemoteLink>)> = vec![
        ("local", None),
        (
            "loopback",
            Some(RemoteLink::Loopback { clock_offset_ns: 0 }),
        ),
    ];
    if root {
        cases.push((
            "veth",
            Some(RemoteLink::Namespaces {
                wire: None,
                clock_offset_ns: 0,
            }),
        ));
        cases.push((
            "delayed",
            Some(RemoteLink::Namespaces {
                wire: Some(WireSpec {
                    delay: Duration::from_millis(5),
                    jitter: Duration::from_millis(2),
                    loss: 0.01,
                    seed: 7,
                }),
                clock_offset_ns: 0,
            }),
        ));
    } else {
        eprintln!("bench remote: not root, so no namespace rows (veth, delayed)");
    }
    let mut rows = Vec::new();
    for (name, link) in cases {
        eprintln!("bench remote: {name} ...");
        rows.push(run_one(config, &model, mode, args.seconds, link, name)?);
    }
    println!(
        "bench remote: {} s autonomous runs of {} on the 15-degree ruler; command age at control \
         (lab stamp of the answered state to the tick that applies it), ms",
        args.seconds,
        model.file_name().unwrap_or_default().to_string_lossy()
    );
    println!("| link | every tick: median / p99 / max | first use: median / p99 / max | ticks with a command / held | drawn |");
    println!("|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {:.1} / {:.1} / {:.1} | {:.1} / {:.1} / {:.1} | {} / {} | {:.1} mm |",
            r.link,
            r.every.0,
            r.every.1,
            r.every.2,
            r.first.0,
            r.first.1,
            r.first.2,
            r.ticks.0,
            r.ticks.1,
            r.drawn_mm
        );
    }
    Ok(ExitCode::SUCCESS)
}
