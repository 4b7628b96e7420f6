//! The observers of one arm, per joint: pseudo-derivative velocity, disturbance observer and
//! reaction force observer (paper, Sec. II-A; the usual acceleration-control discretisation):
//!
//! - disturbance: `d̂ = g/(s+g) (τ_motor + J_n g ω) - J_n g ω`, everything that is not
//!   `J_n θ̈` (gravity, friction, inertia error, external torque); adding it to the torque
//!   reference makes the arm behave as the nominal inertia `J_n θ̈ = τ_ref`;
//! - reaction: the same with the modelled gravity and friction removed before the filter, so it
//!   estimates the torque the arm exerts on its surroundings (minus the external torque).

use crate::filters::{LowPass, PseudoDerivative};
use crate::nominal_model::NominalModel;
use shared::Joint3;

/// What the observers know about an arm after one sample.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmEstimate {
    /// Measured angle (rad).
    pub angle: Joint3,
    /// Pseudo-derivative velocity (rad/s).
    pub velocity: Joint3,
    /// Disturbance estimate d̂ (N·m).
    pub disturbance: Joint3,
    /// Reaction torque estimate (N·m).
    pub reaction: Joint3,
}

/// Pseudo-derivative, disturbance observer and reaction force observer of one arm.
#[derive(Debug, Clone)]
pub struct ArmObserver {
    model: NominalModel,
    cutoff: f64,
    velocity: [PseudoDerivative; 3],
    disturbance: [LowPass; 3],
    reaction: [LowPass; 3],
    last_motor: Joint3,
    started: bool,
}

impl ArmObserver {
    /// Observers with cut-off `cutoff` (rad/s) at period `period` (s).
    pub fn new(model: NominalModel, cutoff: f64, period: f64) -> Self {
        Self {
            model,
            cutoff,
            velocity: [PseudoDerivative::new(cutoff, period); 3],
            disturbance: [LowPass::new(cutoff, period); 3],
            reaction: [LowPass::new(cutoff, period); 3],
            last_motor: [0.0; 3],
            started: false,
        }
    }

    /// The nominal model the observers use.
    pub fn model(&self) -> &NominalModel {
        &self.model
    }

    /// Forgets all history (after a non-finite sample): the next sample starts from rest.
    pub fn reset(&mut self) {
        for i in 0..3 {
            self.velocity[i].reset();
            self.disturbance[i].reset_to(0.0);
            self.reaction[i].reset_to(0.0);
        }
        self.last_motor = [0.0; 3];
        self.started = false;
    }

    /// Feeds one measured angle vector; the motor torque applied since the previous sample is
    /// the one given to [`ArmObserver::set_motor_torque`].
    pub fn step(&mut self, angle: &Joint3) -> ArmEstimate {
        let mut est = ArmEstimate {
            angle: *angle,
            ..ArmEstimate::default()
        };
        if !self.started {
            // Start the disturbance estimate at the modelled gravity so the arm does not sag
            // while the filter fills (0 when gravity is not modelled).
            for i in 0..3 {
                self.disturbance[i].reset_to(self.model.gravity_torque(angle, i));
            }
            self.started = true;
        }
        for i in 0..3 {
            let omega = self.velocity[i].step(angle[i]);
            let jgw = self.model.inertia[i] * self.cutoff * omega;
            let known = self.model.gravity_torque(angle, i) + self.model.friction_torque(omega, i);
            est.velocity[i] = omega;
            est.disturbance[i] = self.disturbance[i].step(self.last_motor[i] + jgw) - jgw;
            est.reaction[i] = self.reaction[i].step(self.last_motor[i] + jgw - known) - jgw;
        }
        est
    }

    /// Records the motor torque that will be applied until the next sample (N·m).
    pub fn set_motor_torque(&mut self, torque: Joint3) {
        self.last_motor = torque;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::config::ControlConfig;

    /// A nominal arm (exactly the observer's model) pushed by a constant external torque: the
    /// reaction observer must converge to minus that torque.
    #[test]
    fn reaction_observer_recovers_an_external_torque_on_the_nominal_plant() {
        let cfg = ControlConfig::default();
        let model = NominalModel::from_config(&cfg);
        let mut obs = ArmObserver::new(model, cfg.cutoff_rad_s, cfg.period_s);
        let external = [0.02, -0.05, 0.01];
        let (mut q, mut qd) = ([0.0, 0.3, 0.3], [0.0; 3]);
        let mut est = ArmEstimate::default();
        for _ in 0..3000 {
            est = obs.step(&q);
            // Hold still with a stiff PD plus gravity; the observer sees the motor torque.
            let mut motor = [0.0; 3];
            for i in 0..3 {
                motor[i] = -2.0 * (q[i] - if i > 0 { 0.3 } else { 0.0 }) - 0.05 * est.velocity[i]
                    + model.gravity_torque(&q, i);
            }
            obs.set_motor_torque(motor);
            let sub = 10;
            for _ in 0..sub {
                for i in 0..3 {
                    let acc = (motor[i] + external[i]
                        - model.gravity_torque(&q, i)
                        - model.friction_torque(qd[i], i))
                        / model.inertia[i];
                    qd[i] += acc * 1e-4;
                    q[i] += qd[i] * 1e-4;
                }
            }
        }
        for i in 0..3 {
            assert!(
                (est.reaction[i] + external[i]).abs() < 5e-4,
                "joint {i}: {:?}",
                est.reaction
            );
        }
    }
}
