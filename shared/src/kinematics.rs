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

/// Jacobian d tip / d q as rows x, y, z; column j is the tip's velocity per unit velocity of
/// joint j (m/rad).
pub fn jacobian(links: [f64; 2], q: &Joint3) -> [[f64; 3]; 3] {
    let (s1, c1) = q[0].sin_cos();
    let (s2, c2) = q[1].sin_cos();
    let (s3, c3) = q[2].sin_cos();
    let rho = reach(links, q);
    let (l1, l2) = (links[0], links[1]);
    [
        [-rho * s1, -l1 * s2 * c1, l2 * c3 * c1],
        [rho * c1, -l1 * s2 * s1, l2 * c3 * s1],
        [0.0, l1 * c2, l2 * s3],
    ]
}

/// The force at the tip (N) that joint torques `tau` (N·m) balance: `F` with `Jᵀ F = τ`; `None`
/// at a singularity (the arm stretched or folded).
pub fn tip_force(links: [f64; 2], q: &Joint3, tau: &Joint3) -> Option<[f64; 3]> {
    let j = jacobian(links, q);
    // Jᵀ: row i is column i of J.
    let a: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|k| j[k][i]));
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&a);
    if !d.is_finite() || d.abs() < 1e-9 {
        return None;
    }
    // Cramer's rule: column c of Jᵀ replaced by τ.
    Some(std::array::from_fn(|c| {
        let mut m = a;
        for (row, t) in m.iter_mut().zip(tau) {
            row[c] = *t;
        }
        det(&m) / d
    }))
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

    #[test]
    fn the_jacobian_is_the_tips_derivative_and_the_tip_force_balances_the_torques() {
        let links = [0.13335, 0.13335];
        let q = [0.2, 0.4, 0.7];
        let j = jacobian(links, &q);
        let h = 1e-7;
        for c in 0..3 {
            let mut qh = q;
            qh[c] += h;
            let (a, b) = (tip(links, &q), tip(links, &qh));
            for r in 0..3 {
                assert!(((b[r] - a[r]) / h - j[r][c]).abs() < 1e-6, "J[{r}][{c}]");
            }
        }
        let f = [0.3, -0.2, -1.0];
        let tau: Joint3 = std::array::from_fn(|c| (0..3).map(|r| j[r][c] * f[r]).sum());
        let back = tip_force(links, &q, &tau).unwrap();
        for r in 0..3 {
            assert!((back[r] - f[r]).abs() < 1e-9, "{back:?}");
        }
        // Stretched straight out (θ2 = 0, θ3 = 90°): joints 2 and 3 move the tip alike.
        assert!(tip_force(links, &[0.0, 0.0, std::f64::consts::FRAC_PI_2], &tau).is_none());
    }
}
