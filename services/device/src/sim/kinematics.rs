//! Forward and inverse kinematics of the Touch with the HD API's absolute joint 3: θ1 is the
//! base yaw, θ2 the upper arm's elevation from horizontal, θ3 the forearm's angle from the
//! downward vertical (it already contains θ2, because the parallel linkage drives it).
//! Base frame: x forward, y left, z up, origin at the shoulder.

use nalgebra::{Matrix3, Vector3};
use shared::config::KinematicsConfig;
use shared::Joint3;

/// Link lengths of a Touch arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kinematics {
    /// Shoulder to elbow (m).
    pub upper_arm: f64,
    /// Elbow to gimbal (m).
    pub forearm: f64,
}

impl From<&KinematicsConfig> for Kinematics {
    fn from(c: &KinematicsConfig) -> Self {
        Self {
            upper_arm: c.upper_arm_m,
            forearm: c.forearm_m,
        }
    }
}

impl Kinematics {
    /// Horizontal distance of the gimbal from the base axis (m).
    pub fn reach(&self, q: &Joint3) -> f64 {
        shared::kinematics::reach(self.links(), q)
    }

    /// `[upper arm, forearm]` (m).
    pub fn links(&self) -> [f64; 2] {
        [self.upper_arm, self.forearm]
    }

    /// Position of the gimbal point (the pencil tip on the slave) (m).
    pub fn tip(&self, q: &Joint3) -> Vector3<f64> {
        Vector3::from(shared::kinematics::tip(self.links(), q))
    }

    /// Jacobian d tip / d q; column j is the tip's velocity per unit velocity of joint j
    /// ([`shared::kinematics::jacobian`]).
    pub fn jacobian(&self, q: &Joint3) -> Matrix3<f64> {
        let j = shared::kinematics::jacobian(self.links(), q);
        Matrix3::from_fn(|r, c| j[r][c])
    }

    /// Joint angles that put the tip at `p`, elbow above the wrist (the Touch's only
    /// configuration), or `None` if `p` is out of reach.
    pub fn inverse(&self, p: &Vector3<f64>) -> Option<Joint3> {
        let (l1, l2) = (self.upper_arm, self.forearm);
        let q1 = p.y.atan2(p.x);
        let rho = p.x.hypot(p.y);
        let d2 = rho * rho + p.z * p.z;
        let cos_delta = (d2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        if !(-1.0..=1.0).contains(&cos_delta) {
            return None;
        }
        // delta: angle from the upper arm's direction down to the forearm's direction.
        let delta = cos_delta.acos();
        let q2 = p.z.atan2(rho) + (l2 * delta.sin()).atan2(l1 + l2 * delta.cos());
        let forearm_direction = q2 - delta; // angle of the forearm from horizontal
        let q3 = forearm_direction + std::f64::consts::FRAC_PI_2;
        Some([q1, q2, q3])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn touch() -> Kinematics {
        Kinematics::from(&KinematicsConfig::default())
    }

    #[test]
    fn home_pose_tip() {
        // Upper arm horizontal, forearm straight down: tip one link forward, one link down.
        let p = touch().tip(&[0.0, 0.0, 0.0]);
        assert!((p - Vector3::new(0.13335, 0.0, -0.13335)).norm() < 1e-12);
    }

    #[test]
    fn inverse_undoes_forward() {
        let k = touch();
        for q in [[0.0, 0.25, 0.3], [-0.3, 0.1, 0.5], [0.4, 0.35, 0.1]] {
            let back = k.inverse(&k.tip(&q)).expect("reachable");
            for i in 0..3 {
                assert!((back[i] - q[i]).abs() < 1e-9, "{q:?} -> {back:?}");
            }
        }
        assert!(k.inverse(&Vector3::new(0.5, 0.0, 0.0)).is_none());
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let k = touch();
        let q = [0.2, 0.3, 0.4];
        let j = k.jacobian(&q);
        let h = 1e-7;
        for col in 0..3 {
            let mut qp = q;
            qp[col] += h;
            let fd = (k.tip(&qp) - k.tip(&q)) / h;
            assert!((fd - j.column(col)).norm() < 1e-6);
        }
    }
}
