//! The error-state Kalman filter inside [`super::NavFilter`].
//!
//! Nominal state: attitude `q` (body→NED), velocity and position NED, gyro bias (rad/s) and the
//! body-z accelerometer bias (m/s²). The nominal state is predicted from every IMU sample; the
//! 13-state error covariance is predicted from the delta angle and delta velocity accumulated
//! over [`COV_DT`] (about EKF3's 12 ms), and the measurements are fused there, one scalar at a
//! time, each correction injected into the nominal state at once (so the next scalar's
//! innovation sees it).
//!
//! Error state `[δθ (NED, rad), δv, δp, δb_gyro, δb_accel_z]`, the attitude error taken on the
//! left: `q_true = exp(δθ) ⊗ q`. So a yaw error is `δθ.z` whatever the tilt, and the heading
//! measurement's Jacobian is one element.

use nalgebra::{SMatrix, SVector, UnitQuaternion, Vector3};

/// Number of error states.
pub const N: usize = 13;
/// Error-state vector.
pub type Vec13 = SVector<f64, N>;
/// Error covariance.
pub type Mat13 = SMatrix<f64, N, N>;

/// Indices of the error-state blocks.
pub const THETA: usize = 0;
/// Velocity NED.
pub const VEL: usize = 3;
/// Position NED.
pub const POS: usize = 6;
/// Gyro bias.
pub const GBIAS: usize = 9;
/// Accelerometer body-z bias.
pub const ABIAS_Z: usize = 12;

/// Interval of the covariance prediction and the fusions, s (every 4th step at 400 Hz).
pub const COV_DT: f64 = 0.01;

/// Largest variances kept (EKF3's ConstrainVariances): the unobserved states must not grow
/// without bound and lose the covariance its precision.
const MAX_VAR: [f64; N] = [
    1.0, 1.0, 1.0, 1e3, 1e3, 1e3, 1e6, 1e6, 1e6, 1e-3, 1e-3, 1e-3, 1.0,
];

/// The nominal state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nominal {
    /// Attitude body→NED.
    pub q: UnitQuaternion<f64>,
    /// Velocity NED, m/s.
    pub v: Vector3<f64>,
    /// Position NED, m.
    pub p: Vector3<f64>,
    /// Gyro bias, rad/s (the gyro reads rate + bias).
    pub bg: Vector3<f64>,
    /// Accelerometer body-z bias, m/s² (the accelerometer reads specific force + bias).
    pub ba_z: f64,
}

/// Process noise (EK3_*_P_NSE).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProcessNoise {
    /// Gyro noise, rad/s.
    pub gyro: f64,
    /// Accelerometer noise, m/s².
    pub accel: f64,
    /// Gyro bias walk, rad/s².
    pub gyro_bias: f64,
    /// Accelerometer bias walk, m/s³.
    pub accel_bias: f64,
}

/// One scalar fusion's outcome.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scalar {
    /// Innovation (measured − predicted).
    pub innovation: f64,
    /// Innovation variance.
    pub variance: f64,
}

/// The filter: nominal state, covariance and the IMU accumulated since the last covariance step.
#[derive(Debug, Clone)]
pub struct Ekf {
    /// Nominal state.
    pub x: Nominal,
    /// Error covariance.
    pub p: Mat13,
    acc_dt: f64,
    acc_dv_body: Vector3<f64>,
}

impl Ekf {
    /// A filter at `x` with diagonal covariance `sigma²`.
    pub fn new(x: Nominal, sigma: &Vec13) -> Ekf {
        Ekf {
            x,
            p: Mat13::from_diagonal(&sigma.component_mul(sigma)),
            acc_dt: 0.0,
            acc_dv_body: Vector3::zeros(),
        }
    }

    /// Predict the nominal state over `dt` from a bias-corrected rate and specific force
    /// (body); true when a covariance step is due.
    pub fn predict_nominal(
        &mut self,
        rate: &Vector3<f64>,
        force: &Vector3<f64>,
        gravity: f64,
        dt: f64,
    ) -> bool {
        // Half-step attitude for the velocity: second order in the rotation during the step.
        let half = self.x.q * UnitQuaternion::from_scaled_axis(rate * (0.5 * dt));
        let accel = half * force + Vector3::new(0.0, 0.0, gravity);
        let v0 = self.x.v;
        self.x.v += accel * dt;
        self.x.p += (v0 + self.x.v) * (0.5 * dt);
        self.x.q *= UnitQuaternion::from_scaled_axis(rate * dt);
        self.acc_dt += dt;
        self.acc_dv_body += force * dt;
        self.acc_dt >= COV_DT - 1e-9
    }

    /// Predict the covariance over the accumulated interval and start a new one.
    pub fn predict_covariance(&mut self, n: &ProcessNoise) {
        let t = self.acc_dt;
        if t <= 0.0 {
            return;
        }
        let r = *self.x.q.to_rotation_matrix().matrix();
        let dv_ned = r * self.acc_dv_body;
        // F = I + A·T with A's blocks: δθ̇ = −R δb_g, δv̇ = −[R f]× δθ − R ẑ δb_az, δṗ = δv.
        // P ← F P Fᵀ is computed as P + A P + (A P)ᵀ + A P Aᵀ with A sparse: the dense
        // product would cost 13³ twice per step.
        let skew = dv_ned.cross_matrix(); // [R f T]×
        let neg_rt = -r * t;
        let neg_rz_t = -r.column(2) * t;
        // AP = A·P (rows of A times P), block by block.
        let mut ap = Mat13::zeros();
        {
            let p_gb = self.p.fixed_rows::<3>(GBIAS).into_owned();
            ap.fixed_rows_mut::<3>(THETA).copy_from(&(neg_rt * p_gb));
            let p_th = self.p.fixed_rows::<3>(THETA).into_owned();
            let p_ab = self.p.fixed_rows::<1>(ABIAS_Z).into_owned();
            ap.fixed_rows_mut::<3>(VEL)
                .copy_from(&(-skew * p_th + neg_rz_t * p_ab));
            let p_v = self.p.fixed_rows::<3>(VEL).into_owned() * t;
            ap.fixed_rows_mut::<3>(POS).copy_from(&p_v);
        }
        // A·P·Aᵀ = (A·(A·P)ᵀ)ᵀ, with the same sparse rows applied to (AP)ᵀ.
        let apt = ap.transpose();
        let mut apat = Mat13::zeros();
        {
            let gb = apt.fixed_rows::<3>(GBIAS).into_owned();
            apat.fixed_rows_mut::<3>(THETA).copy_from(&(neg_rt * gb));
            let th = apt.fixed_rows::<3>(THETA).into_owned();
            let ab = apt.fixed_rows::<1>(ABIAS_Z).into_owned();
            apat.fixed_rows_mut::<3>(VEL)
                .copy_from(&(-skew * th + neg_rz_t * ab));
            let v = apt.fixed_rows::<3>(VEL).into_owned() * t;
            apat.fixed_rows_mut::<3>(POS).copy_from(&v);
        }
        self.p += ap + apt + apat;
        // Process noise as EKF3 sets it: per step, (interval × noise)².
        let dang = (t * n.gyro).powi(2);
        let dvel = (t * n.accel).powi(2);
        let gb = (t * n.gyro_bias).powi(2);
        let ab = (t * n.accel_bias).powi(2);
        for i in 0..3 {
            self.p[(THETA + i, THETA + i)] += dang;
            self.p[(VEL + i, VEL + i)] += dvel;
            self.p[(GBIAS + i, GBIAS + i)] += gb;
        }
        self.p[(ABIAS_Z, ABIAS_Z)] += ab;
        self.constrain();
        self.acc_dt = 0.0;
        self.acc_dv_body = Vector3::zeros();
    }

    /// Symmetric, non-negative diagonal, bounded variances.
    fn constrain(&mut self) {
        for (i, max) in MAX_VAR.iter().enumerate() {
            for j in (i + 1)..N {
                let m = 0.5 * (self.p[(i, j)] + self.p[(j, i)]);
                self.p[(i, j)] = m;
                self.p[(j, i)] = m;
            }
            let d = self.p[(i, i)];
            // NaN and negative variances fall to 0, too large ones to their cap.
            if d.is_nan() || d < 0.0 || d > *max {
                let keep = if d > 0.0 { *max } else { 0.0 };
                // Cut the row and column with the variance so the correlations stay ≤ 1.
                let scale = if d > 0.0 { (keep / d).sqrt() } else { 0.0 };
                for j in 0..N {
                    if j != i {
                        self.p[(i, j)] *= scale;
                        self.p[(j, i)] *= scale;
                    }
                }
                self.p[(i, i)] = keep;
            }
        }
    }

    /// Innovation variance of the measurement of error state `i` with noise variance `r`.
    pub fn variance_of(&self, i: usize, r: f64) -> f64 {
        self.p[(i, i)] + r
    }

    /// Fuse `innovation` of a direct measurement of error state `i` (H = eᵢ) with noise
    /// variance `r`; the correction is injected into the nominal state at once. Returns the
    /// correction (so a caller can shift stored states by it).
    pub fn fuse_direct(&mut self, i: usize, innovation: f64, r: f64) -> Vec13 {
        let s = self.p[(i, i)] + r;
        if s.is_nan() || s <= 0.0 || !innovation.is_finite() {
            return Vec13::zeros();
        }
        let pht: Vec13 = self.p.column(i).into_owned();
        let k = pht / s;
        // K·PHᵀᵀ = PHᵀ·PHᵀᵀ/S is symmetric; the rounding is trimmed at the next prediction.
        self.p -= k * pht.transpose();
        let dx = k * innovation;
        self.inject(&dx);
        dx
    }

    /// Apply an error-state correction to the nominal state.
    pub fn inject(&mut self, dx: &Vec13) {
        let dth = dx.fixed_rows::<3>(THETA).into_owned();
        self.x.q = UnitQuaternion::from_scaled_axis(dth) * self.x.q;
        self.x.v += dx.fixed_rows::<3>(VEL);
        self.x.p += dx.fixed_rows::<3>(POS);
        self.x.bg += dx.fixed_rows::<3>(GBIAS);
        self.x.ba_z += dx[ABIAS_Z];
    }

    /// Reset states `i..i+3` (velocity or position) to `value`, their variance to `var` and
    /// their correlations to zero (EKF3's ResetVelocity / ResetPosition).
    pub fn reset_block(&mut self, i: usize, dims: usize, value: &[f64], var: f64) {
        for (k, v) in value.iter().enumerate().take(dims) {
            let j = i + k;
            // By the state index, not the block's start: a reset of the height alone
            // (`POS + 2`) must move the height.
            match j {
                VEL..POS => self.x.v[j - VEL] = *v,
                POS..GBIAS => self.x.p[j - POS] = *v,
                _ => {}
            }
            for m in 0..N {
                self.p[(j, m)] = 0.0;
                self.p[(m, j)] = 0.0;
            }
            self.p[(j, j)] = var;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reset_of_one_axis_moves_that_axis_of_the_state() {
        let mut e = at_rest();
        e.reset_block(POS + 2, 1, &[-3.0], 0.04);
        e.reset_block(VEL + 1, 1, &[0.7], 0.01);
        assert_eq!(e.x.p, Vector3::new(0.0, 0.0, -3.0));
        assert_eq!(e.x.v, Vector3::new(0.0, 0.7, 0.0));
        assert_eq!(e.p[(POS + 2, POS + 2)], 0.04);
        assert_eq!(e.p[(POS + 2, VEL + 2)], 0.0);
    }

    fn at_rest() -> Ekf {
        let sigma = Vec13::from_column_slice(&[
            0.1, 0.1, 0.1, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 0.01, 0.01, 0.01, 0.2,
        ]);
        Ekf::new(
            Nominal {
                q: UnitQuaternion::identity(),
                v: Vector3::zeros(),
                p: Vector3::zeros(),
                bg: Vector3::zeros(),
                ba_z: 0.0,
            },
            &sigma,
        )
    }

    #[test]
    fn the_sparse_covariance_step_equals_the_dense_one() {
        let mut e = at_rest();
        e.x.q = UnitQuaternion::from_euler_angles(0.2, -0.1, 1.0);
        // Some correlations to carry through.
        for i in 0..N {
            for j in 0..N {
                if i != j {
                    e.p[(i, j)] =
                        1e-5 * ((i * 7 + j * 3) % 5) as f64 * if i < j { 1.0 } else { 0.0 };
                }
            }
        }
        // Below every variance cap, so `constrain` leaves it alone.
        e.p = 0.5 * (e.p + e.p.transpose()) + Mat13::identity() * 0.0009;
        let force = Vector3::new(0.3, -0.2, -9.7);
        for _ in 0..4 {
            e.predict_nominal(&Vector3::zeros(), &force, 9.81, 0.0025);
        }
        let r = *e.x.q.to_rotation_matrix().matrix();
        let t = 0.01;
        let mut f = Mat13::identity();
        f.fixed_view_mut::<3, 3>(THETA, GBIAS).copy_from(&(-r * t));
        f.fixed_view_mut::<3, 3>(VEL, THETA)
            .copy_from(&(-(r * force * t).cross_matrix()));
        f.fixed_view_mut::<3, 1>(VEL, ABIAS_Z)
            .copy_from(&(-r.column(2) * t));
        f.fixed_view_mut::<3, 3>(POS, VEL)
            .copy_from(&(Matrix3Ext::identity() * t));
        let dense = f * e.p * f.transpose();
        let n = ProcessNoise {
            gyro: 0.0,
            accel: 0.0,
            gyro_bias: 0.0,
            accel_bias: 0.0,
        };
        e.predict_covariance(&n);
        assert!(
            (e.p - dense).abs().max() < 1e-12,
            "{}",
            (e.p - dense).abs().max()
        );
    }

    type Matrix3Ext = nalgebra::Matrix3<f64>;

    #[test]
    fn a_direct_fusion_pulls_the_state_by_the_kalman_gain() {
        let mut e = at_rest();
        // Position variance 1, noise 1: half of the innovation.
        e.fuse_direct(POS, 2.0, 1.0);
        assert!((e.x.p.x - 1.0).abs() < 1e-12);
        assert!((e.p[(POS, POS)] - 0.5).abs() < 1e-12);
    }
}
