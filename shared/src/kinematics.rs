//! Forward kinematics of a Touch arm with the HD API's absolute joint 3 (θ1 base yaw, θ2 the
//! upper arm's elevation from horizontal, θ3 the forearm's angle from the downward vertical):
//! the one formula the simulator and the controller's safety envelope both use. Base frame:
//! x forward, y left, z up, origin at the shoulder.

use crate::units::Joint3;

/// Horizontal distance of the gimbal from the base axis (m), for links `[upper arm, forearm]`.
pub fn reach(links: [f64; 2], q: &Joint3) -> f64 {
    links[0] * q[1].cos() + links[1] * q[2].sin()
}

/// Position of the gimbal point (the pencil tip on the slave) (m).
pub fn tip(links: [f64; 2], q: &Joint3) -> [f64; 3] {
    let rho = reach(links, q);
    [
        rho * q[0].cos(),
        rho * q[0].sin(),
        links[0] * q[1].sin() - links[1] * q[2].cos(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn home_pose_is_one_link_forward_and_one_down() {
        let p = tip([0.1, 0.2], &[0.0, 0.0, 0.0]);
        assert!((p[0] - 0.1).abs() < 1e-15 && p[1] == 0.0 && (p[2] + 0.2).abs() < 1e-15);
        let p = tip([0.1, 0.2], &[std::f64::consts::FRAC_PI_2, 0.0, 0.0]);
        assert!(p[0].abs() < 1e-15 && (p[1] - 0.1).abs() < 1e-15);
    }
}
