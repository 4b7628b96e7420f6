//! The same trials in virtual time and through the real processes, side by side
//! (`bilateral eval --parity`): for each model, angle and seed, the length each drew and the two
//! verdicts, and per model and angle the median of the per-trial differences and how many
//! verdicts agree. A trial's difference is `|processes - virtual|` over the virtual-time length,
//! or over the success length where the virtual trial drew less (so that two trials that both
//! drew almost nothing do not count as far apart).

use crate::suite::Report;
use serde::Serialize;

/// One trial, both ways.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PairedTrial {
    /// The trial's seed.
    pub seed: u64,
    /// Drawn in virtual time (mm).
    pub virtual_mm: f64,
    /// Drawn through the processes (mm).
    pub processes_mm: f64,
    /// `|processes - virtual| / max(virtual, success length)`.
    pub difference: f64,
    /// The paper's success in virtual time and through the processes.
    pub success: (bool, bool),
    /// Clean success in virtual time and through the processes.
    pub clean: (bool, bool),
    /// Median delay from a command's input to its first use (ms), virtual time and processes.
    pub command_delay_ms: (Option<f64>, Option<f64>),
    /// Commands first used at another control tick than their horizon after their input,
    /// virtual time and processes (see `TrialOutcome::commands_off_tick`).
    pub commands_off_tick: (Option<u64>, Option<u64>),
}

/// One model at one angle, both ways.
#[derive(Debug, Clone, Serialize)]
pub struct ParityRow {
    /// The policy.
    pub label: String,
    /// Nominal inclination (deg); none on the protractor.
    pub angle_deg: Option<f64>,
    /// Every trial, in seed order.
    pub trials: Vec<PairedTrial>,
    /// Median of the per-trial differences.
    pub median_difference: f64,
    /// Trials with the same paper verdict both ways.
    pub same_success: usize,
    /// Trials with the same clean verdict both ways.
    pub same_clean: usize,
}

/// Why two reports cannot be compared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParityError {
    /// They are not of the same trials.
    #[error("the two runs are not of the same trials: {0}")]
    Different(String),
}

/// Pairs the trials of `virtual_time` and `processes`, which must be of the same policies,
/// angles and seeds.
pub fn compare(virtual_time: &Report, processes: &Report) -> Result<Vec<ParityRow>, ParityError> {
    let success_mm = virtual_time.success_length_mm;
    if virtual_time.policies.len() != processes.policies.len() {
        return Err(ParityError::Different("another number of policies".into()));
    }
    let mut out = Vec::new();
    for (v, p) in virtual_time.policies.iter().zip(&processes.policies) {
        if v.label != p.label || v.rows.len() != p.rows.len() {
            return Err(ParityError::Different(format!(
                "{} against {}",
                v.label, p.label
            )));
        }
        for (vr, pr) in v.rows.iter().zip(&p.rows) {
            let vt = vr.per_file.iter().flat_map(|f| &f.trials);
            let pt = pr.per_file.iter().flat_map(|f| &f.trials);
            let mut trials = Vec::new();
            for (a, b) in vt.zip(pt) {
                if a.seed != b.seed || a.angle_deg != b.angle_deg {
                    return Err(ParityError::Different(format!(
                        "{}: seed {} at {} deg against seed {} at {} deg",
                        v.label, a.seed, a.angle_deg, b.seed, b.angle_deg
                    )));
                }
                let (va, pb) = (a.drawn_m * 1e3, b.drawn_m * 1e3);
                trials.push(PairedTrial {
                    seed: a.seed,
                    virtual_mm: va,
                    processes_mm: pb,
                    difference: (pb - va).abs() / va.max(success_mm),
                    success: (a.success, b.success),
                    clean: (a.clean, b.clean),
                    command_delay_ms: (
                        a.command_delay_ms.map(|d| d[1]),
                        b.command_delay_ms.map(|d| d[1]),
                    ),
                    commands_off_tick: (a.commands_off_tick, b.commands_off_tick),
                });
            }
            let mut d: Vec<f64> = trials.iter().map(|t| t.difference).collect();
            d.sort_by(f64::total_cmp);
            let median_difference = match d.len() {
                0 => 0.0,
                n if n % 2 == 1 => d[n / 2],
                n => 0.5 * (d[n / 2 - 1] + d[n / 2]),
            };
            out.push(ParityRow {
                label: v.label.clone(),
                angle_deg: vr.angle_deg,
                median_difference,
                same_success: trials.iter().filter(|t| t.success.0 == t.success.1).count(),
                same_clean: trials.iter().filter(|t| t.clean.0 == t.clean.1).count(),
                trials,
            });
        }
    }
    Ok(out)
}

fn verdict(success: bool, clean: bool) -> &'static str {
    match (success, clean) {
        (true, true) => "clean",
        (true, false) => "success",
        _ => "FAIL",
    }
}

/// The summary table, then every trial.
pub fn markdown(rows: &[ParityRow]) -> String {
    let angle = |a: Option<f64>| a.map_or("protractor".into(), |a| format!("{a} deg"));
    let mut s = String::from(
        "| policy | angle | trials | median difference | same paper verdict | same clean verdict | mean drawn, virtual / processes | command used after its input (median of trials), virtual / processes | commands used off their tick (all trials), virtual / processes |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let n = r.trials.len();
        let mean =
            |f: fn(&PairedTrial) -> f64| r.trials.iter().map(f).sum::<f64>() / n.max(1) as f64;
        let delay = |pick: fn(&PairedTrial) -> Option<f64>| {
            let mut v: Vec<f64> = r.trials.iter().filter_map(pick).collect();
            v.sort_by(f64::total_cmp);
            v.get(v.len() / 2)
                .map_or("-".into(), |d| format!("{d:.1} ms"))
        };
        let off =
            |pick: fn(&PairedTrial) -> Option<u64>| r.trials.iter().filter_map(pick).sum::<u64>();
        s += &format!(
            "| {} | {} | {n} | {:.1} % | {}/{n} | {}/{n} | {:.1} / {:.1} mm | {} / {} | {} / {} |\n",
            r.label,
            angle(r.angle_deg),
            r.median_difference * 100.0,
            r.same_success,
            r.same_clean,
            mean(|t| t.virtual_mm),
            mean(|t| t.processes_mm),
            delay(|t| t.command_delay_ms.0),
            delay(|t| t.command_delay_ms.1),
            off(|t| t.commands_off_tick.0),
            off(|t| t.commands_off_tick.1),
        );
    }
    s += "\n| policy | angle | seed | virtual time | processes | difference | commands off their tick, virtual / processes |\n|---|---|---|---|---|---|---|\n";
    for r in rows {
        for t in &r.trials {
            s += &format!(
                "| {} | {} | {} | {:.1} mm ({}) | {:.1} mm ({}) | {:.1} % | {} / {} |\n",
                r.label,
                angle(r.angle_deg),
                t.seed,
                t.virtual_mm,
                verdict(t.success.0, t.clean.0),
                t.processes_mm,
                verdict(t.success.1, t.clean.1),
                t.difference * 100.0,
                t.commands_off_tick.0.map_or("-".into(), |n| n.to_string()),
                t.commands_off_tick.1.map_or("-".into(), |n| n.to_string()),
            );
        }
    }
    s
}
