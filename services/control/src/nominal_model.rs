//! The controller's nominal model of a Touch arm (paper, Table I): inertia, gravity and
//! friction. The real arm (or the simulator) differs from it; the observers absorb the
//! difference.

use shared::config::ControlConfig;
use shared::Joint3;

/// Velocity over which the nominal Coulomb friction ramps up (rad/s).
const COULOMB_SMOOTHING_RAD_S: f64 = 0.01;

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
    /// The model of a controller configuration.
    pub fn from_config(c: &ControlConfig) -> Self {
        Self {
            inertia: c.inertia_kg_m2,
            gravity: c.gravity_nm,
            viscous: c.viscous_nms_per_rad,
            coulomb: c.coulomb_nm,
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
}
