//! The controller's nominal model of a Touch arm (paper, Table I): inertia, gravity and
//! friction, one per arm ([`NominalModel::for_arm`]: `[control.master]`/`[control.slave]`
//! where given, the shared `[control]` values otherwise). The real arm (or the simulator)
//! differs from it; the observers absorb the difference.

use shared::config::{ArmNominal, ArmRole, ControlConfig};
use shared::Joint3;

/// Velocity over which the nominal Coulomb friction ramps up (rad/s).
pub const COULOMB_SMOOTHING_RAD_S: f64 = 0.01;

/// Nominal parameters of one arm, joint 3 absolute.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalModel {
    /// Nominal inertia J_n per joint (kg·m²).
    pub inertia: Joint3,
    /// Gravity amplitudes: `[0, M2 cos θ2, M3 sin θ3]` (N·m).
    pub gravity: Joint3,
    /// Viscous friction D (N·m·s/rad).
    pub viscous: Joint3,
    /// Coulomb friction (N·m).
    pub coulomb: Joint3,
    /// Whether gravity is modelled.
    pub use_gravity: bool,
    /// Whether friction is modelled.
    pub use_friction: bool,
}

impl NominalModel {
    /// The shared model of a controller configuration (`[control]`'s keys, without either
    /// arm's own table).
    pub fn from_config(c: &ControlConfig) -> Self {
        Self::with_parameters(
            c,
            &ArmNominal {
                inertia_kg_m2: c.inertia_kg_m2,
                gravity_nm: c.gravity_nm,
                viscous_nms_per_rad: c.viscous_nms_per_rad,
                coulomb_nm: c.coulomb_nm,
            },
        )
    }

    /// The model of `arm` in a controller configuration: its own table where given.
    pub fn for_arm(c: &ControlConfig, arm: ArmRole) -> Self {
        Self::with_parameters(c, &c.nominal(arm))
    }

    /// `parameters` with the configuration's choice of what is modelled.
    pub fn with_parameters(c: &ControlConfig, parameters: &ArmNominal) -> Self {
        Self {
            inertia: parameters.inertia_kg_m2,
            gravity: parameters.gravity_nm,
            viscous: parameters.viscous_nms_per_rad,
            coulomb: parameters.coulomb_nm,
            use_gravity: c.gravity_compensation,
            use_friction: c.friction_compensation,
        }
    }

    /// Gravity torque of joint `i` at angles `q` (N·m); 0 when gravity is not modelled.
    pub fn gravity_torque(&self, q: &Joint3, i: usize) -> f64 {
        if !self.use_gravity {
            return 0.0;
        }
        match i {
            1 => self.gravity[1] * q[1].cos(),
            2 => self.gravity[2] * q[2].sin(),
            _ => 0.0,
        }
    }

    /// Friction torque of joint `i` at velocity `omega` (N·m); 0 when friction is not modelled.
    pub fn friction_torque(&self, omega: f64, i: usize) -> f64 {
        if !self.use_friction {
            return 0.0;
        }
        self.viscous[i] * omega + self.coulomb[i] * (omega / COULOMB_SMOOTHING_RAD_S).tanh()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gravity_follows_the_papers_form() {
        let m = NominalModel::from_config(&ControlConfig::default());
        let q = [0.3, 0.0, std::f64::consts::FRAC_PI_2];
        assert_eq!(m.gravity_torque(&q, 0), 0.0);
        assert!((m.gravity_torque(&q, 1) - 0.095).abs() < 1e-12);
        assert!((m.gravity_torque(&q, 2) - 0.095).abs() < 1e-12);
        let off = NominalModel {
            use_gravity: false,
            ..m
        };
        assert_eq!(off.gravity_torque(&q, 1), 0.0);
    }

    #[test]
    fn each_arm_gets_its_own_table() {
        let mut c = ControlConfig::default();
        c.slave.gravity_nm = Some([0.0, 0.08, 0.11]);
        let (m, s) = (
            NominalModel::for_arm(&c, ArmRole::Master),
            NominalModel::for_arm(&c, ArmRole::Slave),
        );
        assert_eq!(m, NominalModel::from_config(&c));
        assert_eq!(s.gravity, [0.0, 0.08, 0.11]);
        assert_eq!(s.inertia, m.inertia);
    }
}
