//! `bilateral sim ...`: runs on the in-process harness in virtual time.

use crate::{EXIT_CONFIG, EXIT_FAILURE};
use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};
use harness::{Report, Tick};
use shared::config::EdgeKind;
use shared::Config;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

/// Simulation subcommands.
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// One teleoperation demonstration by the virtual operator.
    Teleop(TeleopArgs),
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
    #[arg(long, default_value_t = 10.0)]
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
}

/// Runs a simulation subcommand.
pub fn run(cmd: SimCommand, mut config: Config) -> anyhow::Result<ExitCode> {
    match cmd {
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
            if let Err(e) = config.validate() {
                eprintln!("error: {e}");
                return Ok(ExitCode::from(EXIT_CONFIG));
            }
            teleop(&config, &args)
        }
    }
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
    let report = harness::run(config, args.seed, args.seconds, |tick| {
        if let (Some(w), None) = (writer.as_mut(), csv_error.as_ref()) {
            if let Err(e) = w.write_record(csv_row(tick)) {
                csv_error = Some(e);
            }
        }
    });
    let wall = started.elapsed().as_secs_f64();
    if let Some(e) = csv_error {
        return Err(e).context("cannot write the CSV file");
    }
    if let Some(mut w) = writer {
        w.flush().context("cannot write the CSV file")?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_report(&report, wall);
    }
    Ok(if report.success {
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
