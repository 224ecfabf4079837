//! The X-quad mixer (eq. 14) derived from motor positions and spin directions.
//!
//! ```text
//!                 x (nose, forward)
//!                 ^
//!      ch3 (CW)   |    ch1 (CCW)          body frame FRD: x forward, y right, z down
//!          o      |      o                rotor i at r_i = (x_i, y_i, 0), thrust T_i = kT Ω_i²
//!            \    |    /                  along −z, reaction torque ±kQ Ω_i² about z
//!              \  |  /
//!   -----------  [+]  ------------> y (right)
//!              /     \
//!            /         \
//!          o             o
//!      ch2 (CCW)       ch4 (CW)
//! ```
//!
//! Force and torque of rotor i about the centre of gravity:
//! `τ_i = r_i × (0, 0, −T_i) = (−y_i T_i, x_i T_i, 0)` plus `s_i kQ Ω_i²` about z, where
//! `s_i = +1` for a CCW rotor (its drag reaction turns the body clockwise seen from above, +z FRD).
//! Stacking rows gives eq. (14) in FRD with the paper's `b` as kT and the moment arm
//! `l/√2` entering exactly once through the positions:
//!
//! ```text
//! [ U1 ]   [   kT       kT       kT       kT    ] [ Ω1² ]
//! [ τx ] = [ −kT y1   −kT y2   −kT y3   −kT y4  ] [ Ω2² ]
//! [ τy ]   [  kT x1    kT x2    kT x3    kT x4  ] [ Ω3² ]
//! [ τz ]   [  s1 kQ    s2 kQ    s3 kQ    s4 kQ  ] [ Ω4² ]
//! ```
//!
//! The paper numbers motors 1 = rear-right, 2 = front-right, 3 = front-left, 4 = rear-left
//! (docs/design.md §3); this matrix is written for the airframe file's channels instead, so the
//! paper's numbering is mapped once, in `airframes/*.toml`.

use nalgebra::Matrix4;

use crate::airframe::Airframe;

/// Rows U1 (total thrust, N, along −z), τx, τy, τz (N m) per unit Ω² of each motor.
pub fn effectiveness(airframe: &Airframe) -> Matrix4<f64> {
    let kt = airframe.rotor.k_thrust;
    let kq = airframe.rotor.k_torque;
    let mut m = Matrix4::zeros();
    for (i, mount) in airframe.motors.iter().enumerate() {
        let r = mount.position;
        m[(0, i)] = kt;
        m[(1, i)] = -kt * r.y;
        m[(2, i)] = kt * r.x;
        m[(3, i)] = mount.spin.reaction_sign() * kq;
    }
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quad_x_signs_match_the_picture() {
        let a = Airframe::default_quad();
        let m = effectiveness(&a);
        // Speeding up the right-hand motors (1 front-right, 4 rear-right) rolls left (−x).
        assert!(m[(1, 0)] < 0.0 && m[(1, 3)] < 0.0);
        assert!(m[(1, 1)] > 0.0 && m[(1, 2)] > 0.0);
        // Front motors (1, 3) pitch the nose up (+y).
        assert!(m[(2, 0)] > 0.0 && m[(2, 2)] > 0.0);
        assert!(m[(2, 1)] < 0.0 && m[(2, 3)] < 0.0);
        // CCW motors 1 and 2 yaw right (+z).
        assert!(m[(3, 0)] > 0.0 && m[(3, 1)] > 0.0);
        assert!(m[(3, 2)] < 0.0 && m[(3, 3)] < 0.0);
        // Each rotor's roll/pitch arm is l/√2.
        let arm = a.arm_length / 2f64.sqrt();
        assert!((m[(1, 0)].abs() - a.rotor.k_thrust * arm).abs() < 1e-15);
        // Equal speeds: no net torque.
        let t = m * nalgebra::Vector4::repeat(1e5);
        assert!(t[1].abs() < 1e-12 && t[2].abs() < 1e-12 && t[3].abs() < 1e-12);
        assert!(m.try_inverse().is_some(), "the mixer must be invertible");
    }
}
