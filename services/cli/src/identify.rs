//! `bilateral identify`: measures each arm's nominal model (inertia, viscous and Coulomb
//! friction, gravity) on the arms the config names (the simulator by default, the Touch arms
//! with `device.backend = "touch"`, the stand-in library through the same backend), through the
//! real device process: it starts the device alone (nobody at the master), runs the excitation
//! of `[identify]` in a real-time loop of its own in control's place, fits the controller's
//! model, prints it beside the current config, and writes the `[control.master]` /
//! `[control.slave]` fragment and a figure of the fit. `--verify` then moves the arms freely
//! and reports the observers' free-air estimates with the old and the new parameters. Nothing
//! is written unless every run asked for finished and every fit succeeded.
//!
//! `bilateral sim identify` is the study in virtual time: seeded arm pairs drawn apart from the
//! nominal model, identified, compared with the simulator's truth, and teleoperated with the
//! nominal and the identified models.

use crate::error::CliError;
use anyhow::Context as _;
use clap::{Args, ValueEnum};
use control::nominal_model::NominalModel;
use identify::excitation::{Run, Status, StopReason};
use identify::fit::{fit, ArmFit, FitSettings, JointTrace};
use identify::live::{self, Progress};
use identify::plan::{ArmSet, PlanError, Program};
use identify::report;
use identify::study::{self, Demonstration};
use identify::verify::{free_air, FreeAir};
use indicatif::{ProgressBar, ProgressStyle};
use plot::{draw_err, ensure_font, legend, PlotError};
use plotters::prelude::*;
use rig::process::Service;
use rig::supervisor::{Env, RestartPolicy, Supervisor};
use rig::topology::{Node, Topology};
use shared::config::{ArmNominal, ArmRole, DeviceBackend};
use shared::shutdown::Shutdown;
use shared::Config;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Which arms `--arm` takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ArmArg {
    /// The master only (the slave holds).
    Master,
    /// The slave only (the master holds).
    Slave,
    /// Both, at the same time.
    Both,
}

impl ArmArg {
    fn set(self) -> ArmSet {
        match self {
            ArmArg::Master => ArmSet::MASTER,
            ArmArg::Slave => ArmSet::SLAVE,
            ArmArg::Both => ArmSet::BOTH,
        }
    }
}

/// Arguments of `bilateral identify`.
#[derive(Debug, Args)]
pub struct IdentifyArgs {
    /// The arms to identify.
    #[arg(long, value_enum, default_value_t = ArmArg::Both)]
    pub arm: ArmArg,
    /// The config fragment to write (`[control.master]`, `[control.slave]`); the figure of the
    /// fit goes beside it (same name, `.png`), the device's log too (`.log`).
    #[arg(long, default_value = "identified.toml")]
    pub out: PathBuf,
    /// After identifying, move the arms freely and report the disturbance observer's residual
    /// and the reaction force observer's estimate with the old and the new parameters.
    #[arg(long)]
    pub verify: bool,
    /// With --verify: check the parameters of this fragment (written by an earlier run)
    /// against the config's, without identifying; nothing is written.
    #[arg(long, requires = "verify")]
    pub params: Option<PathBuf>,
}

/// Arguments of `bilateral sim identify`.
#[derive(Debug, Args)]
pub struct SimIdentifyArgs {
    /// Seeds of the simulated arm pairs (both arms drawn: inertia and gravity ±10 %, friction
    /// ×0.5 to ×1.5, as the evaluation's hard conditions).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5")]
    pub seeds: Vec<u64>,
    /// Seed of the teleoperation demonstration run on each pair.
    #[arg(long, default_value_t = 1)]
    pub demo_seed: u64,
    /// Ruler inclination of the demonstration (degrees).
    #[arg(long, default_value_t = 30.0)]
    pub angle: f64,
    /// Virtual seconds of the demonstration.
    #[arg(long, default_value_t = 12.0, value_parser = shared::arg_range::seconds_within(0.0, 3600.0))]
    pub seconds: f64,
    /// Also writes every figure of the study as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Also writes each seed's drawn arms as a config (`arms-seed<N>.toml`, its
    /// `[simulator.master]` and `[simulator.slave]`) into this directory, for runs through the
    /// processes on the same arms (`bilateral --config FILE identify`, or the stand-in's
    /// `HD_STANDIN_CONFIG`).
    #[arg(long)]
    pub write_arms: Option<PathBuf>,
}

/// The `[simulator]` arms of a config, alone, as TOML.
pub fn arms_toml(
    simulator: &shared::config::SimulatorConfig,
    comment: &str,
) -> anyhow::Result<String> {
    #[derive(serde::Serialize)]
    struct Arms<'a> {
        master: &'a shared::config::PlantConfig,
        slave: &'a shared::config::PlantConfig,
    }
    #[derive(serde::Serialize)]
    struct Doc<'a> {
        simulator: Arms<'a>,
    }
    let body = toml::to_string(&Doc {
        simulator: Arms {
            master: &simulator.master,
            slave: &simulator.slave,
        },
    })?;
    Ok(format!("# {comment}\n{body}"))
}

/// `path` with its extension replaced by `ext`.
fn beside(path: &Path, ext: &str) -> PathBuf {
    path.with_extension(ext)
}

/// The model of `arm` in `fragment`'s own table merged over `config` (for `--params`).
fn models_of(config: &Config, fragment: &Config) -> Config {
    let mut c = config.clone();
    for arm in ArmRole::BOTH {
        if !fragment.control.arm_table(arm).is_empty() {
            *c.control.arm_table_mut(arm) = fragment.control.arm_table(arm).clone();
        }
    }
    c
}

/// The simulated arm's truth in the controller's terms, when the device is the simulator.
fn truth_of(config: &Config, arm: ArmRole) -> Option<ArmNominal> {
    (config.device.backend == DeviceBackend::Simulator).then(|| {
        let s = &config.simulator;
        let plant = match arm {
            ArmRole::Master => &s.master,
            ArmRole::Slave => &s.slave,
        };
        identify::sim::truth(plant, &s.kinematics, &config.identify.pose_rad)
    })
}

/// Runs one program through the device, with a progress bar; the run or why it could not.
fn live_run(
    config: &Config,
    arms: ArmSet,
    program: Program,
    shutdown: &Shutdown,
    title: &str,
) -> anyhow::Result<Run> {
    let progress = Progress::default();
    let bar = ProgressBar::new(1);
    bar.set_style(
        ProgressStyle::with_template("{prefix} [{bar:40}] {elapsed}/{duration} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(title.to_owned());
    let prefix = config.runtime.prefix.clone();
    let priority = config.runtime.realtime_priority;
    let cpu = config.runtime.control_cpu;
    let result = std::thread::scope(|s| {
        let handle = s.spawn(|| {
            // The loop runs in control's place: its priority and CPU.
            let granted = shared::realtime::pin_this_thread(priority, cpu);
            tracing::info!("identify: loop at {granted}");
            if priority > 0 && !granted.starts_with("FIFO") {
                println!("identify: warning: the loop runs at {granted}");
            }
            live::run(config, &prefix, arms, program, &progress, shutdown)
        });
        while !handle.is_finished() {
            let total = progress.total.load(Ordering::Relaxed);
            if total > 0 {
                bar.set_length(total);
                bar.set_position(progress.done.load(Ordering::Relaxed));
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        handle.join()
    });
    bar.finish_and_clear();
    let run = result.map_err(|_| anyhow::anyhow!("the identification loop panicked"))?;
    match run {
        Ok(r) => Ok(r),
        Err(live::LiveError::Plan(e @ PlanError::Unsafe { .. })) => Err(CliError::bad_input(
            format!("refused, nothing moved and nothing written: {e}"),
        )
        .into()),
        Err(e) => Err(anyhow::Error::from(e).context("the identification could not start")),
    }
}

/// The refusal of a run that stopped, with the device's own words for a device error.
fn stopped(config: &Config, what: &str, reason: &StopReason) -> anyhow::Error {
    let mut message = format!("{what} stopped, nothing written: {reason}");
    if matches!(reason, StopReason::DeviceError { .. }) {
        if let Ok(h) = rig::health::collect(
            &config.runtime.prefix,
            Duration::from_millis(300),
            &[shared::frames::service_id::DEVICE],
        ) {
            if let Some(d) = h.get(&shared::frames::service_id::DEVICE) {
                message.push_str(&format!(
                    " (device: {})",
                    shared::health_state::ServiceState::of_health(d)
                ));
            }
        }
    }
    CliError::failed(message).into()
}

/// Runs `bilateral identify`.
pub fn run(
    args: &IdentifyArgs,
    config: &Config,
    config_path: Option<&Path>,
) -> anyhow::Result<ExitCode> {
    let prefix = config.runtime.prefix.as_str();
    let arms = args.arm.set();
    let fragment_config = match &args.params {
        Some(p) => Some(models_of(config, &Config::load(p)?)),
        None => None,
    };
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        if !dir.is_dir() {
            return Err(CliError::bad_input(format!(
                "--out {}: no directory {}",
                args.out.display(),
                dir.display()
            ))
            .into());
        }
    }
    let running = rig::health::collect(prefix, Duration::from_millis(400), &[])?;
    if !running.is_empty() {
        let names: Vec<&str> = running
            .keys()
            .map(|id| shared::health_state::service_name(*id))
            .collect();
        return Err(CliError::resource(format!(
            "{} already running under prefix {prefix}: stop it (`bilateral up`, the systemd units) before identifying, the excitation takes control's place",
            names.join(", ")
        ))
        .into());
    }
    // Refused before anything starts if the excitation would leave the envelope or need
    // more than its budget (the start pose only matters for the first move).
    let pose = [config.identify.pose_rad; 2];
    for program in [Program::Identify, Program::Verify] {
        if let Err(e) = identify::plan::Plan::new(config, arms, program, pose) {
            return Err(CliError::bad_input(format!(
                "refused, nothing moved and nothing written: {e}"
            ))
            .into());
        }
    }
    // The device's log stays in the temporary directory unless the run succeeds.
    let scratch = tempfile::tempdir()?;
    let log = scratch.path().join("device.log");
    let shutdown = Shutdown::on_signals()?;
    // The device alone, up once it reports its health, stopped when dropped.
    let device = Supervisor::start(
        Topology {
            nodes: vec![Node::new(Service::Device, &["--nobody"])],
        },
        Env::local(prefix, config_path, Some(&log)),
    )?
    .with_policy(RestartPolicy::Never);
    println!(
        "identify: {} on the {} device; let go of the master: the arms move for about a minute to identify, 10 s more with --verify",
        match args.arm {
            ArmArg::Both => "both arms",
            ArmArg::Master => "the master",
            ArmArg::Slave => "the slave",
        },
        match config.device.backend {
            DeviceBackend::Simulator => "simulated",
            DeviceBackend::Touch => "Touch",
        },
    );

    // The parameters to verify against the config's: identified now, or a fragment's.
    let mut fits: Vec<(ArmFit, [JointTrace; 3])> = Vec::new();
    let new_config = match fragment_config {
        Some(c) => c,
        None => {
            let r = live_run(config, arms, Program::Identify, &shutdown, "identify")?;
            if let Status::Stopped(reason) = &r.status {
                return Err(stopped(config, "identification", reason));
            }
            println!("identify: {}", report::run_summary(&r, config));
            let irregular = identify::fit::irregular_intervals(&r.rows, config.control.period_s);
            if irregular * 100 > r.rows.len() {
                println!(
                    "identify: warning: {irregular} of {} device samples came off their period (late wake-ups); the fit leaves out the rows near them, but a loop without real-time priority (runtime.realtime_priority) on a busy PC spoils the data",
                    r.rows.len()
                );
            }
            let settings = FitSettings::of(config);
            for arm in arms.roles() {
                let f = fit(&r.rows, &r.plan, arm, &settings).map_err(|e| {
                    CliError::failed(format!("the fit failed, nothing written: {e}"))
                })?;
                fits.push(f);
            }
            let only: Vec<ArmFit> = fits.iter().map(|f| f.0).collect();
            study::with_identified(config, &only)
        }
    };
    let verified = if args.verify {
        let r = live_run(config, arms, Program::Verify, &shutdown, "verify")?;
        if let Status::Stopped(reason) = &r.status {
            return Err(stopped(config, "verification", reason));
        }
        let c = &config.control;
        let replay = |cfg: &Config, arm| {
            free_air(
                &r.rows,
                &r.plan,
                arm,
                NominalModel::for_arm(&cfg.control, arm),
                c.cutoff_rad_s,
                c.period_s,
            )
        };
        arms.roles()
            .map(|arm| (arm, replay(config, arm), replay(&new_config, arm)))
            .collect::<Vec<(ArmRole, FreeAir, FreeAir)>>()
    } else {
        Vec::new()
    };
    drop(device);

    for (f, _) in &fits {
        println!();
        print!(
            "{}",
            report::table(
                f,
                &config.control.nominal(f.arm),
                truth_of(config, f.arm).as_ref()
            )
        );
    }
    for (arm, old, new) in &verified {
        println!();
        print!("{}", report::verify_table(*arm, old, new));
    }
    if !fits.is_empty() {
        let only: Vec<ArmFit> = fits.iter().map(|f| f.0).collect();
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs());
        let comments = [
            format!(
                "bilateral identify --arm {} at unix time {unix}, device backend {:?}, pose {:?} rad",
                match args.arm {
                    ArmArg::Both => "both",
                    ArmArg::Master => "master",
                    ArmArg::Slave => "slave",
                },
                config.device.backend,
                config.identify.pose_rad
            ),
            "Add these tables to the lab's config (or pass this file with --config): each arm's nominal model for the controller.".to_owned(),
        ];
        let text = report::fragment(&only, &comments)?;
        std::fs::write(&args.out, text)
            .with_context(|| format!("cannot write {}", args.out.display()))?;
        let png = beside(&args.out, "png");
        figure(&png, &fits).with_context(|| format!("cannot draw {}", png.display()))?;
        let kept = beside(&args.out, "log");
        std::fs::copy(&log, &kept).with_context(|| format!("cannot write {}", kept.display()))?;
        println!();
        println!(
            "wrote {} (use it with --config, or add its tables to the config), {} and {}",
            args.out.display(),
            png.display(),
            kept.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// Runs `bilateral sim identify`.
pub fn run_study(args: &SimIdentifyArgs, config: &Config) -> anyhow::Result<ExitCode> {
    let demo = Demonstration {
        seed: args.demo_seed,
        angle_deg: args.angle,
        seconds: args.seconds,
    };
    let mut studies = Vec::new();
    if let Some(dir) = &args.write_arms {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        for seed in &args.seeds {
            let drawn =
                identify::sim::draw_arms(&config.simulator, &identify::sim::Spreads::HARD, *seed);
            let text = arms_toml(
                &drawn,
                &format!("the simulated arms of `bilateral sim identify --seeds {seed}`"),
            )?;
            let path = dir.join(format!("arms-seed{seed}.toml"));
            std::fs::write(&path, text)
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    for seed in &args.seeds {
        let s =
            study::study(config, *seed, &demo).with_context(|| format!("arms of seed {seed}"))?;
        studies.push(s);
    }
    for s in &studies {
        println!("seed {}: {}", s.seed, s.run);
    }
    println!("identified against the simulator's truth (fit - truth) / truth:");
    print!("{}", study::accuracy_table(&studies));
    println!();
    print!("{}", study::teleop_table(&studies, &demo));
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&studies)?;
        std::fs::write(path, text).with_context(|| format!("cannot write {}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The measured torque's colour (a light blue, solid: a few colours keep the PNG small).
const MEASURED: RGBColor = RGBColor(110, 160, 235);

/// Measured against modelled torque of every identified joint: one column per arm, one row
/// per joint.
fn figure(path: &Path, fits: &[(ArmFit, [JointTrace; 3])]) -> Result<(), PlotError> {
    ensure_font()?;
    let cols = fits.len().max(1);
    let root = BitMapBackend::new(path, (560 * cols as u32, 720)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| draw_err(path, e))?;
    let areas = root.split_evenly((3, cols));
    for (c, (f, traces)) in fits.iter().enumerate() {
        for (j, t) in traces.iter().enumerate() {
            let area = &areas[j * cols + c];
            let (x0, x1) = (
                t.time_s.first().copied().unwrap_or(0.0),
                t.time_s.last().copied().unwrap_or(1.0).max(1e-3),
            );
            let (lo, hi) = t
                .measured_nm
                .iter()
                .chain(&t.modelled_nm)
                .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(*v), hi.max(*v)));
            let pad = ((hi - lo) * 0.08).max(1e-4);
            let (lo, hi) = ((lo - pad) * 1e3, (hi + pad) * 1e3);
            let fitted = &f.joints[j];
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!(
                        "{} joint {}: residual {:.2} mN·m RMS",
                        f.arm.name(),
                        j + 1,
                        fitted.residual_rms_nm * 1e3
                    ),
                    ("sans-serif", 16),
                )
                .margin(8)
                .x_label_area_size(30)
                .y_label_area_size(50)
                .build_cartesian_2d(x0..x1, lo..hi)
                .map_err(|e| draw_err(path, e))?;
            chart
                .configure_mesh()
                .light_line_style(WHITE)
                .x_desc("time into the run (s)")
                .y_desc("torque (mN·m)")
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(|e| draw_err(path, e))?;
            // Lines broken where the joint's fitted rows stop (other joints' turns, slow rows).
            let pieces = |values: &[f64]| {
                let mut out: Vec<Vec<(f64, f64)>> = vec![Vec::new()];
                for k in 0..t.time_s.len() {
                    if k > 0 && t.time_s[k] - t.time_s[k - 1] > 0.02 {
                        out.push(Vec::new());
                    }
                    out.last_mut()
                        .expect("one at least")
                        .push((t.time_s[k], values[k] * 1e3));
                }
                out
            };
            for (k, piece) in pieces(&t.measured_nm).into_iter().enumerate() {
                let s = chart
                    .draw_series(LineSeries::new(piece, MEASURED.stroke_width(2)))
                    .map_err(|e| draw_err(path, e))?;
                if k == 0 {
                    s.label("measured (applied torque, filtered)")
                        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], MEASURED));
                }
            }
            for (k, piece) in pieces(&t.modelled_nm).into_iter().enumerate() {
                let s = chart
                    .draw_series(LineSeries::new(piece, RED.stroke_width(1)))
                    .map_err(|e| draw_err(path, e))?;
                if k == 0 {
                    s.label("identified model")
                        .legend(|(x, y)| PathElement::new([(x, y), (x + 20, y)], RED));
                }
            }
            legend(&mut chart, path)?;
        }
    }
    root.present().map_err(|e| draw_err(path, e))?;
    Ok(())
}

impl IdentifyArgs {
    /// Refuses a parameters file that does not exist (exit code 2).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        match &self.params {
            Some(p) => crate::args::existing("--params", p),
            None => Ok(()),
        }
    }
}
