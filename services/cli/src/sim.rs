//! `bilateral sim ...`: runs on the in-process harness in virtual time.

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use harness::remote::LinkSettings;
use harness::{Report, Tick};
use shared::config::{DelayCompensation, EdgeKind};
use shared::exit::{EXIT_CONFIG, EXIT_FAILURE};
use shared::Config;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Simulation subcommands.
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// One teleoperation demonstration by the virtual operator. With --delay-ms, --jitter-ms,
    /// --loss or --compensation, master and slave run as two sides of a delayed link (the split
    /// law of two machines).
    Teleop(TeleopArgs),
    /// The split law at several one-way delays, without and with delay compensation: one
    /// demonstration per cell, printed as a table.
    DelayTable(DelayTableArgs),
    /// Identification on seeded simulated arm pairs: the fit against the simulator's truth,
    /// and teleoperation with the identified against the nominal models.
    Identify(crate::identify::SimIdentifyArgs),
}

/// The delay compensation on the command line.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum CompensationArg {
    /// The received values as they are.
    None,
    /// The communication disturbance observer.
    Cdob,
}

impl From<CompensationArg> for DelayCompensation {
    fn from(c: CompensationArg) -> Self {
        match c {
            CompensationArg::None => DelayCompensation::None,
            CompensationArg::Cdob => DelayCompensation::Cdob,
        }
    }
}

/// Arguments of `bilateral sim delay-table`.
#[derive(Debug, Args)]
pub struct DelayTableArgs {
    /// Ruler inclination (degrees).
    #[arg(long, default_value_t = 30.0)]
    pub angle: f64,
    /// Seed of the demonstration.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Virtual seconds per run.
    #[arg(long, default_value_t = 20.0, value_parser = shared::arg_range::seconds_within(0.0, 3600.0))]
    pub seconds: f64,
    /// One-way delays (ms), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "0,5,10,20,50")]
    pub delays_ms: Vec<f64>,
    /// Prints the rows as JSON lines instead of a table.
    #[arg(long)]
    pub json: bool,
}

/// Which edge is on the paper.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum EdgeArg {
    /// A straight ruler at --angle.
    Ruler,
    /// The protractor's arc.
    Protractor,
}

/// Arguments of `bilateral sim teleop`.
#[derive(Debug, Args)]
pub struct TeleopArgs {
    /// Ruler inclination (degrees); overrides the config.
    #[arg(long)]
    pub angle: Option<f64>,
    /// Seed of the demonstration (operator's speed, forces, start point, tremor).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Virtual seconds to simulate.
    #[arg(long, default_value_t = 10.0, value_parser = shared::arg_range::seconds_within(0.0, 3600.0))]
    pub seconds: f64,
    /// Edge on the paper; overrides the config.
    #[arg(long, value_enum)]
    pub edge: Option<EdgeArg>,
    /// Writes every tick (1 kHz) to this CSV file.
    #[arg(long)]
    pub csv: Option<PathBuf>,
    /// Prints the metrics as one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// One-way delay of the link between master and slave (ms).
    #[arg(long)]
    pub delay_ms: Option<f64>,
    /// Extra delay per report drawn uniformly from 0 to this (ms).
    #[arg(long)]
    pub jitter_ms: Option<f64>,
    /// Probability that a report is lost.
    #[arg(long)]
    pub loss: Option<f64>,
    /// Delay compensation; overrides `control.remote.compensation`.
    #[arg(long, value_enum)]
    pub compensation: Option<CompensationArg>,
}

impl TeleopArgs {
    /// Checks the link's values, when the run is split.
    pub fn check_link(&self) -> Result<(), harness::remote::LinkError> {
        self.link().map_or(Ok(()), |l| l.validate())
    }

    /// The link when the run is split, `None` for the one controller.
    fn link(&self) -> Option<LinkSettings> {
        let split = self.delay_ms.is_some()
            || self.jitter_ms.is_some()
            || self.loss.is_some()
            || self.compensation.is_some();
        split.then(|| LinkSettings {
            delay_ms: self.delay_ms.unwrap_or(0.0),
            jitter_ms: self.jitter_ms.unwrap_or(0.0),
            loss: self.loss.unwrap_or(0.0),
            outage_s: None,
        })
    }
}

/// Runs a simulation subcommand.
pub fn run(cmd: SimCommand, mut config: Config) -> anyhow::Result<ExitCode> {
    match cmd {
        SimCommand::Identify(args) => crate::identify::run_study(&args, &config),
        SimCommand::Teleop(args) => {
            if let Some(angle) = args.angle {
                config.simulator.world.ruler_angle_deg = angle;
            }
            if let Some(edge) = args.edge {
                config.simulator.world.edge = match edge {
                    EdgeArg::Ruler => EdgeKind::Ruler,
                    EdgeArg::Protractor => EdgeKind::Protractor,
                };
            }
            if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 3600.0) {
                eprintln!(
                    "error: --seconds must be in (0, 3600], got {}",
                    args.seconds
                );
                return Ok(ExitCode::from(EXIT_CONFIG));
            }
            if let Some(c) = args.compensation {
                config.control.remote.compensation = c.into();
            }
            if let Err(e) = config.validate() {
                eprintln!("error: {e}");
                return Ok(ExitCode::from(EXIT_CONFIG));
            }
            teleop(&config, &args)
        }
        SimCommand::DelayTable(args) => {
            config.simulator.world.ruler_angle_deg = args.angle;
            config.simulator.world.edge = EdgeKind::Ruler;
            if let Err(e) = config.validate() {
                eprintln!("error: {e}");
                return Ok(ExitCode::from(EXIT_CONFIG));
            }
            delay_table(&config, &args)
        }
    }
}

fn delay_table(config: &Config, args: &DelayTableArgs) -> anyhow::Result<ExitCode> {
    let rows = harness::remote::delay_table(
        config,
        args.seed,
        args.seconds,
        &args.delays_ms,
        &[DelayCompensation::None, DelayCompensation::Cdob],
    );
    if args.json {
        for r in &rows {
            println!("{}", serde_json::to_string(r)?);
        }
        return Ok(ExitCode::SUCCESS);
    }
    let r = &config.control.remote;
    println!(
        "split 4-channel law, ruler at {:.1} deg, seed {}, {:.0} s per run; cdob cut-off {} rad/s, leak {} rad/s",
        args.angle, args.seed, args.seconds, r.cdob_cutoff_rad_s, r.cdob_leak_rad_s
    );
    println!(
        "| one-way delay | compensation | free tracking RMS j1/j2/j3 [mrad] | operator's free-motion effort j1/j2/j3 [mNm] | action-reaction error | stable | final velocity RMS [rad/s] | drawn [mm] |"
    );
    println!("|---:|---|---|---|---:|---|---:|---:|");
    for row in &rows {
        let rep = &row.run.report;
        let f = |v: [f64; 3], k: f64, p: usize| v.map(|x| format!("{:.p$}", x * k)).join(" / ");
        println!(
            "| {} ms | {} | {} | {} | {:.3} | {} | {:.4} | {:.1} |",
            row.delay_ms,
            match row.compensation {
                DelayCompensation::None => "none",
                DelayCompensation::Cdob => "cdob",
            },
            f(rep.free_tracking_rms_rad, 1e3, 2),
            f(rep.free_master_effort_rms_nm, 1e3, 1),
            rep.action_reaction_ratio,
            if row.run.stable { "yes" } else { "NO" },
            row.run.final_velocity_rms_rad_s,
            rep.drawn_length_m * 1e3,
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn teleop(config: &Config, args: &TeleopArgs) -> anyhow::Result<ExitCode> {
    let mut writer = match &args.csv {
        Some(path) => Some(
            csv::Writer::from_path(path)
                .with_context(|| format!("cannot create {}", path.display()))?,
        ),
        None => None,
    };
    if let Some(w) = writer.as_mut() {
        w.write_record(CSV_HEADER)
            .context("cannot write the CSV header")?;
    }
    let mut csv_error = None;
    let started = Instant::now();
    let mut write = |tick: &Tick| {
        if let (Some(w), None) = (writer.as_mut(), csv_error.as_ref()) {
            if let Err(e) = w.write_record(csv_row(tick)) {
                csv_error = Some(e);
            }
        }
    };
    let (report, split) = match args.link() {
        None => (harness::run(config, args.seed, args.seconds, write), None),
        Some(link) => {
            let r = harness::remote::run(config, args.seed, args.seconds, link, |t| write(&t.tick));
            (r.report.clone(), Some(r))
        }
    };
    let wall = started.elapsed().as_secs_f64();
    if let Some(e) = csv_error {
        return Err(e).context("cannot write the CSV file");
    }
    if let Some(mut w) = writer {
        w.flush().context("cannot write the CSV file")?;
    }
    match (&split, args.json) {
        (Some(s), true) => println!("{}", serde_json::to_string(s)?),
        (None, true) => println!("{}", serde_json::to_string(&report)?),
        (_, false) => print_report(&report, wall),
    }
    if let (Some(s), false) = (&split, args.json) {
        println!(
            "  link: {} ms one way, jitter {} ms, loss {}, compensation {:?}; reports lost {} / {} (to slave), {} / {} (to master)",
            s.link.delay_ms, s.link.jitter_ms, s.link.loss, s.compensation,
            s.to_slave.1, s.to_slave.0, s.to_master.1, s.to_master.0
        );
        println!(
            "  stable: {} (velocity RMS in the last {} s {:.4} rad/s, peak 1 s window {:.4}); link lost {} ticks",
            if s.stable { "yes" } else { "NO" },
            harness::remote::CALM_WINDOW_S,
            s.final_velocity_rms_rad_s,
            s.peak_velocity_rms_rad_s,
            s.link_lost_ticks
        );
    }
    let stable = split.as_ref().is_none_or(|s| s.stable);
    Ok(if report.success && stable {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(EXIT_FAILURE)
    })
}

const CSV_HEADER: [&str; 38] = [
    "t_s",
    "phase",
    "mode",
    "flags",
    "theta_m1",
    "theta_m2",
    "theta_m3",
    "theta_s1",
    "theta_s2",
    "theta_s3",
    "omega_m1",
    "omega_m2",
    "omega_m3",
    "omega_s1",
    "omega_s2",
    "omega_s3",
    "tau_res_m1",
    "tau_res_m2",
    "tau_res_m3",
    "tau_res_s1",
    "tau_res_s2",
    "tau_res_s3",
    "tau_ref_m1",
    "tau_ref_m2",
    "tau_ref_m3",
    "tau_ref_s1",
    "tau_ref_s2",
    "tau_ref_s3",
    "tip_x",
    "tip_y",
    "tip_z",
    "force_x",
    "force_y",
    "force_z",
    "ext_s1",
    "ext_s2",
    "ext_s3",
    "on_paper",
];

fn csv_row(t: &Tick) -> Vec<String> {
    let (m, s, truth) = (&t.state.master, &t.state.slave, &t.truth);
    let mut row = vec![
        format!("{:.3}", t.time_s),
        format!("{:?}", t.phase),
        t.state.mode.to_string(),
        t.state.flags.to_string(),
    ];
    let groups: [&[f64; 3]; 10] = [
        &m.angle,
        &s.angle,
        &m.velocity,
        &s.velocity,
        &m.reaction_torque,
        &s.reaction_torque,
        &m.torque_reference,
        &s.torque_reference,
        &truth.pencil_tip,
        &truth.contact_force,
    ];
    for g in groups {
        row.extend(g.iter().map(|v| format!("{v:.6e}")));
    }
    row.extend(
        truth
            .slave_external_torque
            .iter()
            .map(|v| format!("{v:.6e}")),
    );
    row.push(truth.pencil_on_paper.to_string());
    row
}

fn print_report(r: &Report, wall_s: f64) {
    let mrad = |v: [f64; 3]| v.map(|x| format!("{:.2}", x * 1e3)).join(" / ");
    let mnm = |v: [f64; 3]| v.map(|x| format!("{:.1}", x * 1e3)).join(" / ");
    println!(
        "teleoperation, ruler at {:.1} deg, seed {}, {:.1} s virtual",
        r.angle_deg, r.seed, r.seconds
    );
    println!(
        "  tracking RMS(theta_m - theta_s) while moving [mrad]: {}",
        mrad(r.tracking_rms_rad)
    );
    println!(
        "  ... in free motion ({} ticks) [mrad]:            {}",
        r.free_ticks,
        mrad(r.free_tracking_rms_rad)
    );
    println!(
        "  operator's effort RMS(tau_res_m) there [mNm]:    {}",
        mnm(r.free_master_effort_rms_nm)
    );
    println!(
        "  RMS(tau_res_m + tau_res_s) on the edge [mNm]:     {}",
        mnm(r.force_sum_rms_nm)
    );
    println!(
        "  RMS(tau_res_s) on the edge [mNm]:                 {}",
        mnm(r.slave_reaction_rms_nm)
    );
    println!(
        "  action/reaction ratio ({} ticks):               {:.3}",
        r.edge_ticks, r.action_reaction_ratio
    );
    println!(
        "  reaction observer error / true torque:           {:.3}",
        r.observer_error_ratio
    );
    println!(
        "  max motor torque [mNm]:                          {}",
        mnm(r.max_motor_torque_nm)
    );
    println!(
        "  mean paper force while drawing [N]:              {:.2}",
        r.mean_paper_force_n
    );
    println!(
        "  drawn along the edge: {:.1} mm -> {}",
        r.drawn_length_m * 1e3,
        if r.success { "success" } else { "FAILURE" }
    );
    println!(
        "  wall time {:.3} s ({:.0}x real time)",
        wall_s,
        r.seconds / wall_s.max(1e-9)
    );
}

impl SimCommand {
    /// Refuses lengths, link settings and seed lists out of range (exit code 2).
    pub fn check(&self) -> Result<(), crate::error::CliError> {
        use crate::error::CliError;
        match self {
            SimCommand::Teleop(a) => a
                .check_link()
                .map_err(|e| CliError::bad_input(format!("--delay-ms/--jitter-ms/--loss: {e}"))),
            SimCommand::DelayTable(a) => {
                for d in &a.delays_ms {
                    harness::remote::LinkSettings::delay(*d)
                        .validate()
                        .map_err(|e| CliError::bad_input(format!("--delays-ms: {e}")))?;
                }
                if a.delays_ms.is_empty() {
                    return Err(CliError::bad_input("--delays-ms needs at least one delay"));
                }
                Ok(())
            }
            SimCommand::Identify(a) => {
                if a.seeds.is_empty() {
                    return Err(CliError::bad_input("--seeds needs at least one seed"));
                }
                Ok(())
            }
        }
    }
}
