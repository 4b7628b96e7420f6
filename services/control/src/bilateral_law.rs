//! Position control, force control and the 4-channel bilateral law (paper, eqs. 1, 2, 5, 6):
//!
//! ```text
//! τ_ref_s = (J/2)(Kp + Kv s)(θ_m - θ_s) - (Kf/2)(τ_res_m + τ_res_s)
//! τ_ref_m = (J/2)(Kp + Kv s)(θ_s - θ_m) - (Kf/2)(τ_res_m + τ_res_s)
//! ```
//!
//! The difference of the two arms is position-controlled (θ_m - θ_s → 0), their sum
//! force-controlled (τ_res_m + τ_res_s → 0: the law of action and reaction).

use crate::arm_observer::ArmEstimate;
use shared::config::{ArmRole, ControlConfig};
use shared::Joint3;

/// Gains of the law and the nominal inertia of one arm, which scales that arm's position
/// control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    /// Kp (1/s²).
    pub kp: f64,
    /// Kv (1/s).
    pub kv: f64,
    /// Kf (dimensionless).
    pub kf: f64,
    /// Nominal inertia J per joint (kg·m²).
    pub inertia: Joint3,
}

impl Gains {
    /// The gains of a controller configuration with the shared nominal inertia.
    pub fn from_config(c: &ControlConfig) -> Self {
        Self {
            kp: c.kp,
            kv: c.kv,
            kf: c.kf,
            inertia: c.inertia_kg_m2,
        }
    }

    /// The gains with `arm`'s own nominal inertia (`[control.master]`/`[control.slave]`).
    pub fn for_arm(c: &ControlConfig, arm: ArmRole) -> Self {
        Self {
            inertia: c.nominal(arm).inertia_kg_m2,
            ..Self::from_config(c)
        }
    }
}

/// A command for one arm: angle, angular velocity and reaction torque to reach.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmCommand {
    /// Angle command (rad).
    pub angle: Joint3,
    /// Angular velocity command (rad/s).
    pub velocity: Joint3,
    /// Reaction torque command (N·m).
    pub reaction: Joint3,
}

impl From<&ArmEstimate> for ArmCommand {
    fn from(e: &ArmEstimate) -> Self {
        Self {
            angle: e.angle,
            velocity: e.velocity,
            reaction: e.reaction,
        }
    }
}

/// Position control, eq. 1 scaled by the inertia: `J (Kp (θ_cmd - θ) + Kv (ω_cmd - ω))` (N·m).
pub fn position_control(g: &Gains, cmd: &ArmCommand, arm: &ArmEstimate) -> Joint3 {
    let mut out = [0.0; 3];
    for i in 0..3 {
        out[i] = g.inertia[i]
            * (g.kp * (cmd.angle[i] - arm.angle[i]) + g.kv * (cmd.velocity[i] - arm.velocity[i]));
    }
    out
}

/// Force control, eq. 2: `-Kf (τ_cmd + τ_res)` (N·m).
pub fn force_control(g: &Gains, cmd: &ArmCommand, arm: &ArmEstimate) -> Joint3 {
    let mut out = [0.0; 3];
    for i in 0..3 {
        out[i] = -g.kf * (cmd.reaction[i] + arm.reaction[i]);
    }
    out
}

/// The slave's torque reference, eq. 5, with `master` as the other side: the measured master in
/// teleoperation, the policy's master command under model 2 (N·m).
pub fn slave_reference(g: &Gains, master: &ArmCommand, slave: &ArmEstimate) -> Joint3 {
    half_sum(
        position_control(g, master, slave),
        force_control(g, master, slave),
    )
}

/// The master's torque reference, eq. 6, with `slave` as the other side (N·m).
pub fn master_reference(g: &Gains, slave: &ArmCommand, master: &ArmEstimate) -> Joint3 {
    half_sum(
        position_control(g, slave, master),
        force_control(g, slave, master),
    )
}

/// Both torque references of the 4-channel law, eqs. 5 and 6: (master, slave) (N·m), each arm's
/// position control scaled by its own nominal inertia (`master_gains`, `slave_gains`). Each half
/// needs only its own arm and the other's angle, velocity and reaction torque, which is what
/// lets the law be split between two machines ([`crate::split_law`]).
pub fn four_channel(
    master_gains: &Gains,
    slave_gains: &Gains,
    master: &ArmEstimate,
    slave: &ArmEstimate,
) -> (Joint3, Joint3) {
    let slave_ref = slave_reference(slave_gains, &ArmCommand::from(master), slave);
    let master_ref = master_reference(master_gains, &ArmCommand::from(slave), master);
    (master_ref, slave_ref)
}

fn half_sum(a: Joint3, b: Joint3) -> Joint3 {
    [
        0.5 * (a[0] + b[0]),
        0.5 * (a[1] + b[1]),
        0.5 * (a[2] + b[2]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn arm(angle: Joint3, velocity: Joint3, reaction: Joint3) -> ArmEstimate {
        ArmEstimate {
            angle,
            velocity,
            reaction,
            disturbance: [0.0; 3],
        }
    }

    #[test]
    fn law_is_antisymmetric_in_position_and_common_in_force() {
        let g = Gains::from_config(&ControlConfig::default());
        let m = arm([0.1, 0.2, 0.3], [0.0; 3], [0.01, 0.02, 0.0]);
        let s = arm([0.0, 0.2, 0.31], [0.0; 3], [0.03, -0.02, 0.0]);
        let (tm, ts) = four_channel(&g, &g, &m, &s);
        // Joint 1: position error 0.1 rad -> J/2 Kp 0.1 towards each other, force sum 0.04.
        let pos = 0.5 * 4.0e-3 * 100.0 * 0.1;
        let force = -0.5 * 0.04;
        assert!((ts[0] - (pos + force)).abs() < 1e-12);
        assert!((tm[0] - (-pos + force)).abs() < 1e-12);
        // Joint 2: no position error, forces cancel: nothing to do.
        assert!(tm[1].abs() < 1e-12 && ts[1].abs() < 1e-12);
    }
}
