//! What `bilateral identify` prints and writes: the table of fitted parameters beside the
//! current config's (and, on the simulator, its truth), and the TOML fragment with each
//! identified arm's `[control.<arm>]` table, which `bilateral up` (any `--config`) reads as it
//! is. The fragment is checked by parsing it as a whole configuration before it is returned.

use crate::fit::{ArmFit, Estimate};
use crate::verify::FreeAir;
use serde::Serialize;
use shared::config::{ArmNominal, ArmNominalConfig, ArmRole, Config};
use std::fmt::Write as _;

/// A value rounded to `digits` significant digits (the fragment's, for reading).
fn significant(v: f64, digits: i32) -> f64 {
    if v == 0.0 || !v.is_finite() {
        return v;
    }
    let scale = 10f64.powi(digits - 1 - v.abs().log10().floor() as i32);
    (v * scale).round() / scale
}

/// The nominal model with every value rounded to 4 significant digits.
pub fn rounded(n: &ArmNominal) -> ArmNominal {
    let r = |a: [f64; 3]| a.map(|v| significant(v, 4));
    ArmNominal {
        inertia_kg_m2: r(n.inertia_kg_m2),
        gravity_nm: r(n.gravity_nm),
        viscous_nms_per_rad: r(n.viscous_nms_per_rad),
        coulomb_nm: r(n.coulomb_nm),
    }
}

#[derive(Serialize)]
struct Fragment {
    control: FragmentControl,
}

#[derive(Serialize)]
struct FragmentControl {
    #[serde(skip_serializing_if = "Option::is_none")]
    master: Option<ArmNominalConfig>,
    #[serde(skip_serializing_if = "Option::is_none")]
    slave: Option<ArmNominalConfig>,
}

/// Why a fragment could not be made.
#[derive(Debug, thiserror::Error)]
pub enum FragmentError {
    /// The fragment does not load as a configuration (a value out of range).
    #[error("the identified parameters do not make a valid configuration: {0}")]
    Invalid(#[from] shared::ConfigError),
    /// TOML could not be written.
    #[error("cannot write TOML: {0}")]
    Toml(#[from] toml::ser::Error),
}

/// The TOML fragment of `fits` (one `[control.<arm>]` table each), `comments` (one line each)
/// on top, each arm's standard errors as comments under its table.
pub fn fragment(fits: &[ArmFit], comments: &[String]) -> Result<String, FragmentError> {
    let table = |arm: ArmRole| {
        fits.iter()
            .find(|f| f.arm == arm)
            .map(|f| ArmNominalConfig::from_nominal(&rounded(&f.nominal())))
    };
    let doc = Fragment {
        control: FragmentControl {
            master: table(ArmRole::Master),
            slave: table(ArmRole::Slave),
        },
    };
    let body = toml::to_string(&doc)?;
    let mut text = String::new();
    for c in comments {
        let _ = writeln!(text, "# {c}");
    }
    // Each table's standard errors right under its header.
    for line in body.lines() {
        let _ = writeln!(text, "{line}");
        for fit in fits {
            if line.trim() == format!("[control.{}]", fit.arm.name()) {
                let se = |f: fn(&crate::fit::JointFit) -> Option<Estimate>| {
                    fit.joints
                        .iter()
                        .map(|j| f(j).map_or("-".to_owned(), |e| format!("{:.2e}", e.std_error)))
                        .collect::<Vec<_>>()
                        .join(", ")
                };
                let _ = writeln!(
                    text,
                    "# standard errors: inertia [{}], gravity [{}], viscous [{}], coulomb [{}]",
                    se(|j| Some(j.inertia)),
                    se(|j| j.gravity),
                    se(|j| Some(j.viscous)),
                    se(|j| Some(j.coulomb)),
                );
            }
        }
    }
    Config::parse(&text, Some("the identified fragment"))?;
    Ok(text)
}

/// The table of one arm: each parameter and joint, the current config's value, the
/// identified one with its standard error, the change, and the truth where known.
pub fn table(fit: &ArmFit, current: &ArmNominal, truth: Option<&ArmNominal>) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{} arm{}",
        fit.arm.name(),
        if truth.is_some() {
            " (simulated: its truth beside)"
        } else {
            ""
        }
    );
    let _ = write!(
        out,
        "| parameter | joint | config | identified | ± s.e. | change |"
    );
    if truth.is_some() {
        let _ = write!(out, " truth | error |");
    }
    let _ = writeln!(out);
    let _ = write!(out, "|---|---|---|---|---|---|");
    if truth.is_some() {
        let _ = write!(out, "---|---|");
    }
    let _ = writeln!(out);
    type Get = fn(&ArmNominal) -> [f64; 3];
    let rows: [(&str, f64, &str, Get); 4] = [
        ("inertia", 1e3, "1e-3 kg m²", |n| n.inertia_kg_m2),
        ("viscous", 1e3, "mN m s/rad", |n| n.viscous_nms_per_rad),
        ("Coulomb", 1e3, "mN m", |n| n.coulomb_nm),
        ("gravity", 1e3, "mN m", |n| n.gravity_nm),
    ];
    let identified = fit.nominal();
    for (name, scale, unit, get) in rows {
        for j in 0..3 {
            let est = match name {
                "inertia" => Some(fit.joints[j].inertia),
                "viscous" => Some(fit.joints[j].viscous),
                "Coulomb" => Some(fit.joints[j].coulomb),
                _ => fit.joints[j].gravity,
            };
            let Some(est) = est else { continue };
            let (cur, got) = (get(current)[j], get(&identified)[j]);
            let change = if cur != 0.0 {
                format!("{:+.1} %", 100.0 * (got - cur) / cur)
            } else {
                "-".into()
            };
            let _ = write!(
                out,
                "| {name} ({unit}) | {} | {:.3} | {:.3} | {:.3} | {change} |",
                j + 1,
                cur * scale,
                got * scale,
                est.std_error * scale,
            );
            if let Some(t) = truth {
                let tv = get(t)[j];
                let _ = write!(
                    out,
                    " {:.3} | {:+.2} % |",
                    tv * scale,
                    100.0 * (got - tv) / tv
                );
            }
            let _ = writeln!(out);
        }
    }
    let fitted: Vec<String> = fit
        .joints
        .iter()
        .enumerate()
        .map(|(j, f)| {
            format!(
                "joint {}: {} samples, residual {:.2} of {:.1} mN m RMS",
                j + 1,
                f.rows,
                f.residual_rms_nm * 1e3,
                f.torque_rms_nm * 1e3
            )
        })
        .collect();
    let _ = writeln!(
        out,
        "fit: {}; actuation delay {:.2} ticks",
        fitted.join("; "),
        fit.delay_ticks
    );
    out
}

/// One line on how a run went: its length, and per moving arm the largest torque (against the
/// limit) and tracking error of each joint over the plan's ticks.
pub fn run_summary(run: &crate::excitation::Run, config: &Config) -> String {
    use crate::excitation::NO_SEGMENT;
    use crate::plan::arm_index;
    let period = config.control.period_s;
    let limit = config.control.torque_limit_nm;
    let mut parts = vec![format!(
        "{:.1} s of excitation",
        run.plan.total_ticks() as f64 * period
    )];
    for arm in run.plan.arms().roles() {
        let a = arm_index(arm);
        let (mut torque, mut error) = ([0.0f64; 3], [0.0f64; 3]);
        for r in run.rows.iter().filter(|r| r.segment != NO_SEGMENT) {
            for i in 0..3 {
                torque[i] = torque[i].max(r.command[a][i].abs());
                error[i] = error[i].max((r.reference[a][i] - r.angle[a][i]).abs());
            }
        }
        let list = |v: [f64; 3], f: &dyn Fn(usize, f64) -> String| {
            (0..3).map(|i| f(i, v[i])).collect::<Vec<_>>().join(", ")
        };
        parts.push(format!(
            "{}: largest torque {} mN m ({} % of the limit), tracking error {} mrad",
            arm.name(),
            list(torque, &|_, t| format!("{:.0}", t * 1e3)),
            list(torque, &|i, t| format!("{:.0}", 100.0 * t / limit[i])),
            list(error, &|_, e| format!("{:.1}", e * 1e3)),
        ));
    }
    parts.join("; ")
}

/// The `--verify` table of one arm: the free-air estimates with the old and the new model.
pub fn verify_table(arm: ArmRole, old: &FreeAir, new: &FreeAir) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{} arm in free air ({} ticks; should be near 0, mN m RMS per joint, largest in brackets)",
        arm.name(),
        new.ticks
    );
    let _ = writeln!(out, "| estimate | old parameters | new parameters |");
    let _ = writeln!(out, "|---|---|---|");
    let joints = |s: &crate::verify::Spread| {
        (0..3)
            .map(|i| format!("{:.2} ({:.1})", s.rms_nm[i] * 1e3, s.max_nm[i] * 1e3))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let _ = writeln!(
        out,
        "| reaction force observer | {} | {} |",
        joints(&old.reaction),
        joints(&new.reaction)
    );
    let _ = writeln!(
        out,
        "| disturbance observer residual | {} | {} |",
        joints(&old.disturbance_residual),
        joints(&new.disturbance_residual)
    );
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::JointFit;

    fn fit(arm: ArmRole) -> ArmFit {
        let e = |v: f64| Estimate {
            value: v,
            std_error: v * 0.01,
        };
        let j = |i: usize, g: Option<f64>| JointFit {
            inertia: e(4.123456e-3 + i as f64 * 1e-3),
            viscous: e(0.0134567),
            coulomb: e(0.00312345),
            gravity: g.map(e),
            rows: 5000,
            residual_rms_nm: 1e-3,
            residual_sigma_nm: 1e-3,
            torque_rms_nm: 0.05,
        };
        ArmFit {
            arm,
            joints: [j(0, None), j(1, Some(0.0971234)), j(2, Some(0.0912345))],
            delay_ticks: 1.0,
        }
    }

    #[test]
    fn the_fragment_loads_as_a_config_with_each_arm_its_own_model() {
        let fits = [fit(ArmRole::Master), fit(ArmRole::Slave)];
        let text = fragment(&fits, &["bilateral identify, test".into()]).unwrap();
        assert!(text.starts_with("# bilateral identify"), "{text}");
        assert!(text.contains("# standard errors"), "{text}");
        let c = Config::parse(&text, None).unwrap();
        let m = c.control.nominal(ArmRole::Master);
        assert_eq!(m.inertia_kg_m2[0], 4.123e-3);
        assert_eq!(m.gravity_nm, [0.0, 0.09712, 0.09123]);
        assert_eq!(c.control.nominal(ArmRole::Slave).coulomb_nm, [0.003123; 3]);
        // One arm only: the other keeps the shared values.
        let text = fragment(&fits[1..], &[]).unwrap();
        let c = Config::parse(&text, None).unwrap();
        assert!(c.control.master.is_empty());
        assert!(!c.control.slave.is_empty());
        let table = table(
            &fits[0],
            &Config::default().control.nominal(ArmRole::Master),
            None,
        );
        assert!(
            table.contains("| inertia (1e-3 kg m²) | 1 | 4.000 | 4.123 |"),
            "{table}"
        );
    }

    #[test]
    fn values_keep_four_significant_digits() {
        assert_eq!(significant(0.0043219, 4), 0.004322);
        assert_eq!(significant(123.456, 4), 123.5);
        assert_eq!(significant(0.0, 4), 0.0);
    }
}
