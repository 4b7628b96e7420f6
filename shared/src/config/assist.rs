//! `[control.assist]`: assisted autonomy (`ControlMode::Assist`). The policy's master command
//! pulls the master compliantly while the 4-channel law couples master and slave as in
//! teleoperation, so the operator's hand feels the policy and wins wherever it pushes back.
//!
//! The slave follows the policy's command as in autonomous model 2, blended with the measured
//! master by the policy's share of authority (all the policy's at full authority, all the
//! master's, teleoperation, while the operator corrects); the master shows the policy to the
//! hand: its half of the 4-channel law (the operator feels what the slave touches) plus a pull
//! on joint i of `α (K_i (θ*_i - θ_i) + B_i (ω*_i - ω_i))`, clamped at `pull_limit_nm[i]`, a
//! spring and damper towards the policy's master angle θ* and velocity ω*. An assisted run in
//! which nobody intervenes drives the slave as the autonomous run of the same policy does.
//! α, the policy's authority, falls to `authority_floor` over `authority_fall_s` when the
//! operator intervenes
//! (the force of the hand at the stylus above `intervene_force_n` for `intervene_after_s`) and
//! rises back over `authority_rise_s` once released (below `release_force_n` for
//! `release_after_s`): the hysteresis and the dwell keep a tremor from toggling it, the ramps
//! keep the motors from a step. The floor keeps a weak pull on the hand while it corrects: the
//! operator still feels where the policy would go, and the hand's force still tells holding
//! against it (the intervention goes on) from letting go (the release).
//!
//! The defaults: about 170 N/m at the stylus on joint 2 (3 N·m/rad over the 133 mm upper arm)
//! and at most half of each motor's limit, 100/175/100 mN·m, about 0.75-1.3 N at the stylus,
//! within the Touch's 0.88 N continuous and 3.3 N peak force.

use super::check::{invalid, non_negative3, positive, positive3};
use super::ConfigError;
use crate::units::Joint3;
use serde::{Deserialize, Serialize};

/// The pull of the policy on the master and the intervention detector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AssistConfig {
    /// Stiffness of the pull towards the policy's master angle, per joint (N·m/rad).
    pub stiffness_nm_per_rad: Joint3,
    /// Damping of the pull towards the policy's master velocity, per joint (N·m·s/rad).
    pub damping_nms_per_rad: Joint3,
    /// Largest pull per joint (N·m); at most the motor's limit (`control.torque_limit_nm`).
    pub pull_limit_nm: Joint3,
    /// Time constant of the smoothing of the hand's force before the thresholds (s): the
    /// reaction observer's estimate carries the encoders' noise, a tenth of a newton here.
    pub force_filter_s: f64,
    /// The operator intervenes when the hand's force at the stylus (from the master's reaction
    /// torque) exceeds this for `intervene_after_s` (N).
    pub intervene_force_n: f64,
    /// ... and is released when it stays below this for `release_after_s` (N); below
    /// `intervene_force_n`.
    pub release_force_n: f64,
    /// Dwell above `intervene_force_n` before an intervention counts (s).
    pub intervene_after_s: f64,
    /// Dwell below `release_force_n` before the release counts (s).
    pub release_after_s: f64,
    /// The policy's authority falls from 1 to 0 over this time once the operator intervenes (s).
    pub authority_fall_s: f64,
    /// ... and rises from the floor to 1 over this time after the release (s).
    pub authority_rise_s: f64,
    /// The authority the pull keeps while the operator intervenes (0..1).
    pub authority_floor: f64,
}

impl Default for AssistConfig {
    fn default() -> Self {
        Self {
            stiffness_nm_per_rad: [2.0, 3.0, 2.0],
            damping_nms_per_rad: [0.03, 0.05, 0.03],
            pull_limit_nm: [0.1, 0.175, 0.1],
            force_filter_s: 0.03,
            intervene_force_n: 0.4,
            release_force_n: 0.2,
            intervene_after_s: 0.02,
            release_after_s: 0.3,
            authority_fall_s: 0.2,
            authority_rise_s: 0.5,
            authority_floor: 0.25,
        }
    }
}

impl AssistConfig {
    /// Checks the section against the motors' limits `torque_limit_nm`; errors name the key
    /// under `control.assist`.
    pub fn validate(&self, torque_limit_nm: &Joint3) -> Result<(), ConfigError> {
        non_negative3(
            "control.assist.stiffness_nm_per_rad",
            self.stiffness_nm_per_rad,
        )?;
        non_negative3(
            "control.assist.damping_nms_per_rad",
            self.damping_nms_per_rad,
        )?;
        positive3("control.assist.pull_limit_nm", self.pull_limit_nm)?;
        for i in 0..3 {
            if self.pull_limit_nm[i] > torque_limit_nm[i] {
                return invalid(
                    &format!("control.assist.pull_limit_nm[{i}]"),
                    format!(
                        "{} N·m is beyond the motor's limit, control.torque_limit_nm[{i}] = {} N·m",
                        self.pull_limit_nm[i], torque_limit_nm[i]
                    ),
                );
            }
        }
        positive("control.assist.intervene_force_n", self.intervene_force_n)?;
        positive("control.assist.release_force_n", self.release_force_n)?;
        if self.release_force_n >= self.intervene_force_n {
            return invalid(
                "control.assist.release_force_n",
                format!(
                    "must be below intervene_force_n ({} N) for the hysteresis, got {} N",
                    self.intervene_force_n, self.release_force_n
                ),
            );
        }
        for (key, v) in [
            ("force_filter_s", self.force_filter_s),
            ("intervene_after_s", self.intervene_after_s),
            ("release_after_s", self.release_after_s),
            ("authority_fall_s", self.authority_fall_s),
            ("authority_rise_s", self.authority_rise_s),
        ] {
            if !(v.is_finite() && (0.0..=5.0).contains(&v)) {
                return invalid(
                    &format!("control.assist.{key}"),
                    format!("must be within 0..=5 s, got {v}"),
                );
            }
        }
        if !(self.authority_floor.is_finite() && (0.0..1.0).contains(&self.authority_floor)) {
            return invalid(
                "control.assist.authority_floor",
                format!("must be within 0..1, got {}", self.authority_floor),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_valid_and_bad_values_are_named() {
        let limit = [0.2, 0.35, 0.2];
        AssistConfig::default().validate(&limit).unwrap();
        let mut c = AssistConfig {
            release_force_n: 0.4,
            ..AssistConfig::default()
        };
        let e = c.validate(&limit).unwrap_err().to_string();
        assert!(e.contains("control.assist.release_force_n"), "{e}");
        c = AssistConfig {
            pull_limit_nm: [0.1, 0.4, 0.1],
            ..AssistConfig::default()
        };
        let e = c.validate(&limit).unwrap_err().to_string();
        assert!(
            e.contains("pull_limit_nm[1]") && e.contains("motor's limit"),
            "{e}"
        );
        c = AssistConfig {
            authority_rise_s: f64::NAN,
            ..AssistConfig::default()
        };
        assert!(c.validate(&limit).is_err());
    }
}
