//! `[control.envelope]`: the safety envelope of autonomous modes. Whatever a policy outputs,
//! control brings the arms to safe hold (with the usual bumpless blend) when the slave's pencil
//! tip leaves a box in the base frame or a slave joint moves faster than its bound. The
//! defaults are what a lab would set around the paper's task: the box spans the paper's
//! drawing area (about 16 cm by 16 cm around the ruler's pivot) from just under the paper to
//! 5 cm above it, and 1 rad/s per joint is about 13 cm/s at the tip, several times the
//! demonstrations' fastest motion.

use super::check::{finite, invalid, positive};
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Bounds on the slave in autonomous modes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvelopeConfig {
    /// Whether the envelope is enforced in autonomous modes (teleoperation is never limited:
    /// the operator is in charge there).
    pub enabled: bool,
    /// Lowest x, y, z of the slave's pencil tip in the base frame (m): x forward, y left, z up.
    pub tip_min_m: [f64; 3],
    /// Highest x, y, z of the slave's pencil tip (m).
    pub tip_max_m: [f64; 3],
    /// Largest speed of each slave joint (rad/s).
    pub joint_velocity_max_rad_s: [f64; 3],
    /// Upper arm and forearm lengths the tip is computed with (m). The Touch: 133.35 mm each.
    pub link_lengths_m: [f64; 2],
}

impl Default for EnvelopeConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            tip_min_m: [0.08, -0.09, -0.105],
            tip_max_m: [0.24, 0.07, -0.045],
            joint_velocity_max_rad_s: [1.0, 1.0, 1.0],
            link_lengths_m: [0.13335, 0.13335],
        }
    }
}

impl EnvelopeConfig {
    /// Checks the bounds; errors name the key under `control.envelope`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        for i in 0..3 {
            let (lo, hi) = (self.tip_min_m[i], self.tip_max_m[i]);
            finite(&format!("control.envelope.tip_min_m[{i}]"), lo)?;
            finite(&format!("control.envelope.tip_max_m[{i}]"), hi)?;
            if lo >= hi {
                return invalid(
                    "control.envelope.tip_min_m",
                    format!(
                        "axis {}: min ({lo}) must be less than tip_max_m ({hi})",
                        ["x", "y", "z"][i]
                    ),
                );
            }
            positive(
                &format!("control.envelope.joint_velocity_max_rad_s[{i}]"),
                self.joint_velocity_max_rad_s[i],
            )?;
        }
        for (i, l) in self.link_lengths_m.iter().enumerate() {
            positive(&format!("control.envelope.link_lengths_m[{i}]"), *l)?;
        }
        Ok(())
    }
}
