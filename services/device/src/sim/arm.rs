//! Rigid-body dynamics of one Touch arm in its motor coordinates (joint 3 absolute):
//! `M(q) q̈ + c(q, q̇) + G(q) + friction(q̇) + end_stops(q, q̇) = τ_motor + τ_external`.
//! The mass matrix couples joint 1 with the reach and joints 2/3 through the parallel linkage;
//! the Coriolis terms are derived from it, so the model conserves energy without friction.

use crate::sim::kinematics::Kinematics;
use nalgebra::{Matrix3, Vector3};
use shared::config::PlantConfig;
use shared::units::saturate;
use shared::Joint3;

/// Position and velocity of an arm's joints.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ArmState {
    /// Joint angles (rad).
    pub q: Joint3,
    /// Joint velocities (rad/s).
    pub qd: Joint3,
}

/// One simulated arm: its parameters and state.
#[derive(Debug, Clone)]
pub struct Arm {
    params: PlantConfig,
    kinematics: Kinematics,
    /// Current joint state.
    pub state: ArmState,
}

impl Arm {
    /// An arm at rest at `q`.
    pub fn new(params: &PlantConfig, kinematics: Kinematics, q: Joint3) -> Self {
        Self {
            params: params.clone(),
            kinematics,
            state: ArmState { q, qd: [0.0; 3] },
        }
    }

    /// The arm's link lengths.
    pub fn kinematics(&self) -> &Kinematics {
        &self.kinematics
    }

    /// The torques the motors actually give for a command: clipped at the motors' limits,
    /// a non-finite command gives no torque.
    pub fn motor_torque(&self, command: Joint3) -> Joint3 {
        saturate(command, self.params.torque_limit_nm)
    }

    /// Mass matrix M(q) (kg·m²).
    pub fn mass_matrix(&self, q: &Joint3) -> Matrix3<f64> {
        let p = &self.params;
        let rho = self.kinematics.reach(q);
        let m11 = p.inertia_kg_m2[0] + p.reach_mass_kg * rho * rho;
        let m23 = p.elbow_coupling_kg_m2 * (q[2] - q[1]).sin();
        Matrix3::new(
            m11,
            0.0,
            0.0, //
            0.0,
            p.inertia_kg_m2[1],
            m23, //
            0.0,
            m23,
            p.inertia_kg_m2[2],
        )
    }

    /// Partial derivatives dM/dq_k for k = 0, 1, 2.
    fn mass_matrix_derivatives(&self, q: &Joint3) -> [Matrix3<f64>; 3] {
        let p = &self.params;
        let k = &self.kinematics;
        let rho = k.reach(q);
        let drho_dq2 = -k.upper_arm * q[1].sin();
        let drho_dq3 = k.forearm * q[2].cos();
        let dm23 = p.elbow_coupling_kg_m2 * (q[2] - q[1]).cos();
        let mut d = [Matrix3::zeros(); 3];
        d[1][(0, 0)] = 2.0 * p.reach_mass_kg * rho * drho_dq2;
        d[1][(1, 2)] = -dm23;
        d[1][(2, 1)] = -dm23;
        d[2][(0, 0)] = 2.0 * p.reach_mass_kg * rho * drho_dq3;
        d[2][(1, 2)] = dm23;
        d[2][(2, 1)] = dm23;
        d
    }

    /// Coriolis and centrifugal torques c(q, q̇) = Ṁ q̇ - ½ ∂(q̇ᵀ M q̇)/∂q (N·m), in closed
    /// form for this mass matrix (checked against the general sum in the tests).
    pub fn coriolis(&self, state: &ArmState) -> Vector3<f64> {
        let dm = self.mass_matrix_derivatives(&state.q);
        let (a2, a3) = (dm[1][(0, 0)], dm[2][(0, 0)]);
        let b = dm[2][(1, 2)];
        let [w1, w2, w3] = state.qd;
        Vector3::new(
            a2 * w1 * w2 + a3 * w1 * w3,
            b * w3 * w3 - 0.5 * a2 * w1 * w1,
            -b * w2 * w2 - 0.5 * a3 * w1 * w1,
        )
    }

    /// The general Christoffel sum, for checking the closed form.
    #[cfg(test)]
    fn coriolis_general(&self, state: &ArmState) -> Vector3<f64> {
        let dm = self.mass_matrix_derivatives(&state.q);
        let qd = Vector3::from(state.qd);
        Vector3::from_fn(|i, _| {
            let mut sum = 0.0;
            for j in 0..3 {
                for k in 0..3 {
                    sum += (dm[k][(i, j)] - 0.5 * dm[i][(j, k)]) * qd[j] * qd[k];
                }
            }
            sum
        })
    }

    /// Gravity torques G(q) (N·m).
    pub fn gravity(&self, q: &Joint3) -> Vector3<f64> {
        let g = &self.params.gravity_nm;
        Vector3::new(0.0, g[1] * q[1].cos(), g[2] * q[2].sin())
    }

    /// Viscous plus smoothed Coulomb friction (N·m).
    pub fn friction(&self, qd: &Joint3) -> Vector3<f64> {
        let p = &self.params;
        Vector3::from_fn(|i, _| {
            p.viscous_nms_per_rad[i] * qd[i]
                + p.coulomb_nm[i] * (qd[i] / p.coulomb_smoothing_rad_s).tanh()
        })
    }

    /// Torques of the mechanical end stops (spring plus damping beyond a limit) (N·m).
    /// Joint 3's stop acts on the relative angle θ3-θ2, as the linkage's does.
    pub fn end_stops(&self, state: &ArmState) -> Vector3<f64> {
        let p = &self.params;
        let k = p.limit_stiffness_nm_per_rad;
        let damping = 0.05 * k;
        let relative = [state.q[0], state.q[1], state.q[2] - state.q[1]];
        let relative_rate = [state.qd[0], state.qd[1], state.qd[2] - state.qd[1]];
        let mut stop = [0.0; 3];
        for i in 0..3 {
            let over = if relative[i] > p.joint_max_rad[i] {
                relative[i] - p.joint_max_rad[i]
            } else if relative[i] < p.joint_min_rad[i] {
                relative[i] - p.joint_min_rad[i]
            } else {
                continue;
            };
            stop[i] = k * over + damping * relative_rate[i];
        }
        // The relative stop pushes joint 3 one way and joint 2 the other.
        Vector3::new(stop[0], stop[1] - stop[2], stop[2])
    }

    /// Joint accelerations for applied motor torques and external joint torques.
    pub fn acceleration(&self, motor: &Joint3, external: &Vector3<f64>) -> Vector3<f64> {
        let s = &self.state;
        let rhs = Vector3::from(*motor) + external
            - self.coriolis(s)
            - self.gravity(&s.q)
            - self.friction(&s.qd)
            - self.end_stops(s);
        // M is block diagonal: joint 1 alone, joints 2 and 3 coupled.
        let m = self.mass_matrix(&s.q);
        let det = m[(1, 1)] * m[(2, 2)] - m[(1, 2)] * m[(2, 1)];
        Vector3::new(
            rhs[0] / m[(0, 0)],
            (m[(2, 2)] * rhs[1] - m[(1, 2)] * rhs[2]) / det,
            (m[(1, 1)] * rhs[2] - m[(2, 1)] * rhs[1]) / det,
        )
    }

    /// Advances the state by `dt` seconds (semi-implicit Euler).
    pub fn integrate(&mut self, motor: &Joint3, external: &Vector3<f64>, dt: f64) {
        let qdd = self.acceleration(motor, external);
        for i in 0..3 {
            self.state.qd[i] += qdd[i] * dt;
            self.state.q[i] += self.state.qd[i] * dt;
        }
    }

    /// Kinetic energy ½ q̇ᵀ M q̇ (J).
    pub fn kinetic_energy(&self) -> f64 {
        let qd = Vector3::from(self.state.qd);
        0.5 * qd.dot(&(self.mass_matrix(&self.state.q) * qd))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::config::KinematicsConfig;

    fn arm(q: Joint3) -> Arm {
        let params = PlantConfig {
            viscous_nms_per_rad: [0.0; 3],
            coulomb_nm: [0.0; 3],
            gravity_nm: [0.0; 3],
            ..PlantConfig::default()
        };
        Arm::new(&params, Kinematics::from(&KinematicsConfig::default()), q)
    }

    #[test]
    fn free_motion_conserves_energy_without_friction_and_gravity() {
        let mut a = arm([0.0, 0.3, 0.4]);
        a.state.qd = [1.5, -0.8, 1.1];
        let e0 = a.kinetic_energy();
        for _ in 0..20_000 {
            a.integrate(&[0.0; 3], &Vector3::zeros(), 1e-5);
        }
        let e1 = a.kinetic_energy();
        assert!(
            ((e1 - e0) / e0).abs() < 1e-3,
            "energy drifted: {e0} -> {e1}"
        );
    }

    #[test]
    fn gravity_pulls_the_arm_down_and_torque_saturates() {
        let params = PlantConfig {
            coulomb_nm: [0.0; 3],
            ..PlantConfig::default()
        };
        let a = Arm::new(
            &params,
            Kinematics::from(&KinematicsConfig::default()),
            [0.0, 0.2, 0.3],
        );
        let acc = a.acceleration(&[0.0; 3], &Vector3::zeros());
        assert!(acc[1] < 0.0 && acc[2] < 0.0, "{acc:?}");
        assert_eq!(a.motor_torque([1.0, -1.0, f64::NAN]), [0.2, -0.35, 0.0]);
    }

    #[test]
    fn closed_form_coriolis_equals_the_general_sum() {
        let mut a = arm([0.1, 0.3, 0.5]);
        a.state.qd = [0.7, -1.3, 0.9];
        let d = a.coriolis(&a.state) - a.coriolis_general(&a.state);
        assert!(d.norm() < 1e-15, "{d:?}");
        let m = a.mass_matrix(&a.state.q);
        let acc = a.acceleration(&[0.01, 0.02, -0.01], &Vector3::zeros());
        let check = m.cholesky().unwrap().solve(
            &(Vector3::new(0.01, 0.02, -0.01) - a.coriolis(&a.state) - a.end_stops(&a.state)),
        );
        assert!((acc - check).norm() < 1e-9);
    }

    #[test]
    fn end_stop_pushes_back() {
        let a = arm([1.2, 0.3, 0.3]);
        let stop = a.end_stops(&a.state);
        assert!(stop[0] > 0.0);
    }
}
