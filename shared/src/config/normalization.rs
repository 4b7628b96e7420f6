//! `[normalization]`: the policies' min-max ranges (paper, Tables II and III).

use super::check::invalid;
use super::ConfigError;
use crate::units::Joint3;
use serde::{Deserialize, Serialize};

/// A per-joint min-max range.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointRange {
    /// Lower end per joint.
    pub min: Joint3,
    /// Upper end per joint.
    pub max: Joint3,
}

impl JointRange {
    /// A range from its per-joint ends.
    pub(crate) const fn new(min: Joint3, max: Joint3) -> Self {
        Self { min, max }
    }
}

/// Ranges of model 1 (Table II): slave inputs and slave torque reference outputs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Model1Ranges {
    /// Slave angle (rad).
    pub angle_rad: JointRange,
    /// Slave angular velocity (rad/s).
    pub velocity_rad_s: JointRange,
    /// Slave reaction torque (N·m).
    pub reaction_torque_nm: JointRange,
    /// Slave torque reference, the model's output (N·m).
    pub torque_reference_nm: JointRange,
}

impl Default for Model1Ranges {
    fn default() -> Self {
        Self {
            angle_rad: JointRange::new([-0.5, 0.1, 0.1], [0.5, 0.4, 0.5]),
            velocity_rad_s: JointRange::new([-0.35, -0.20, -0.05], [0.05, 0.05, 0.35]),
            reaction_torque_nm: JointRange::new([-0.25, -0.6, -0.1], [0.05, 0.05, 0.1]),
            torque_reference_nm: JointRange::new([-0.02, -0.025, -0.015], [0.02, 0.025, 0.015]),
        }
    }
}

/// Ranges of model 2 (Table III), used for its slave inputs and its master outputs alike.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Model2Ranges {
    /// Angle (rad).
    pub angle_rad: JointRange,
    /// Angular velocity (rad/s).
    pub velocity_rad_s: JointRange,
    /// Reaction torque (N·m).
    pub reaction_torque_nm: JointRange,
}

impl Default for Model2Ranges {
    fn default() -> Self {
        Self {
            angle_rad: JointRange::new([-0.5, 0.1, 0.1], [0.5, 0.4, 0.5]),
            velocity_rad_s: JointRange::new([-0.35, -0.20, -0.05], [0.05, 0.05, 0.35]),
            reaction_torque_nm: JointRange::new([-0.25, -0.6, -0.1], [0.25, 0.6, 0.1]),
        }
    }
}

/// Normalisation ranges of both policies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct NormalizationConfig {
    /// Table II.
    pub model1: Model1Ranges,
    /// Table III.
    pub model2: Model2Ranges,
}

impl JointRange {
    /// Checks that every joint's ends are finite and min is below max; errors name `key`.
    pub(crate) fn validate(&self, key: &str) -> Result<(), ConfigError> {
        for i in 0..3 {
            let (lo, hi) = (self.min[i], self.max[i]);
            if !(lo.is_finite() && hi.is_finite()) {
                return invalid(key, format!("joint {}: min and max must be finite", i + 1));
            }
            if lo >= hi {
                return invalid(
                    key,
                    format!("joint {}: min ({lo}) must be less than max ({hi})", i + 1),
                );
            }
        }
        Ok(())
    }
}

impl NormalizationConfig {
    /// Checks every range of `[normalization]`; the error names the first bad key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let n1 = &self.model1;
        n1.angle_rad.validate("normalization.model1.angle_rad")?;
        n1.velocity_rad_s
            .validate("normalization.model1.velocity_rad_s")?;
        n1.reaction_torque_nm
            .validate("normalization.model1.reaction_torque_nm")?;
        n1.torque_reference_nm
            .validate("normalization.model1.torque_reference_nm")?;
        let n2 = &self.model2;
        n2.angle_rad.validate("normalization.model2.angle_rad")?;
        n2.velocity_rad_s
            .validate("normalization.model2.velocity_rad_s")?;
        n2.reaction_torque_nm
            .validate("normalization.model2.reaction_torque_nm")?;
        Ok(())
    }
}
