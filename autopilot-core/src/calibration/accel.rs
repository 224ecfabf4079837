//! The accelerometer calibrations: ArduPilot's simple one (one level position: offsets, scale 1)
//! and the 6-position one (AP_AccelCal's axis-aligned ellipsoid: offsets and a scale per axis,
//! fitted so every sample reads one g), with the position order and names of
//! ACCELCAL_VEHICLE_POS.

use super::GRAVITY;
use nalgebra::{SMatrix, SVector, Vector3};
use thiserror::Error;

/// The positions in the order asked for (ACCELCAL_VEHICLE_POS 1..=6) and ArduPilot's words.
pub const POSITIONS: [&str; 6] = [
    "level",
    "on its LEFT side",
    "on its RIGHT side",
    "nose DOWN",
    "nose UP",
    "on its BACK",
];

/// Largest RMS misfit (m/s²) of an accepted fit (AP_AccelCal starts its calibrators with 0.5).
pub const FITNESS_MAX: f64 = 0.5;
/// Largest offset per axis accepted, m/s² (ArduPilot's 3.5 m/s² accel offset limit).
pub const OFFSET_MAX: f64 = 3.5;
/// Accepted scale factors.
pub const SCALE_RANGE: std::ops::RangeInclusive<f64> = 0.8..=1.2;

/// A fit's result.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AccelFit {
    /// INS_ACCOFFS_*, m/s².
    pub offset: Vector3<f64>,
    /// INS_ACCSCAL_*.
    pub scale: Vector3<f64>,
    /// RMS of |(x − offset)·scale| − g over the samples, m/s².
    pub fitness: f64,
}

/// Why a fit was refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum FitError {
    /// Fewer samples than the six unknowns.
    #[error("{0} samples, 6 needed")]
    TooFew(usize),
    /// Two samples in (nearly) the same position: the axes are not all seen both ways.
    #[error("samples {0} and {1} are the same position")]
    SamePosition(usize, usize),
    /// The normal equations are singular (the samples do not pin every axis down).
    #[error("samples do not determine offsets and scales")]
    Degenerate,
    /// The solution misfits the samples.
    #[error("fitness {0:.3} over {FITNESS_MAX}")]
    Misfit(f64),
    /// Offsets or scales outside what a sensor plausibly has.
    #[error("offsets {0:?} or scales {1:?} out of range")]
    OutOfRange([f64; 3], [f64; 3]),
    /// A sample is not finite.
    #[error("a sample is not finite")]
    NotFinite,
}

/// The simple calibration: the vehicle level, one averaged sample; offsets are what is left
/// after gravity, scales 1 (ArduPilot's `simple_accel_cal`).
pub fn simple(level_mean: Vector3<f64>) -> Result<AccelFit, FitError> {
    if !level_mean.iter().all(|v| v.is_finite()) {
        return Err(FitError::NotFinite);
    }
    let offset = level_mean - Vector3::new(0.0, 0.0, -GRAVITY);
    if offset.amax() > OFFSET_MAX {
        return Err(FitError::OutOfRange(offset.into(), [1.0; 3]));
    }
    Ok(AccelFit {
        offset,
        scale: Vector3::repeat(1.0),
        fitness: 0.0,
    })
}

/// Two samples closer than this are one position, m/s² (half the distance of two orthogonal
/// one-g readings).
const SAME_POSITION: f64 = 0.5 * std::f64::consts::SQRT_2 * GRAVITY;

/// The 6-position fit: offsets `o` and scales `s` with |s·(xᵢ − o)| = g for every averaged
/// sample xᵢ, by Gauss-Newton from o = 0, s = 1 (AP_AccelCal's axis-aligned ellipsoid).
pub fn fit(samples: &[Vector3<f64>]) -> Result<AccelFit, FitError> {
    if samples.len() < 6 {
        return Err(FitError::TooFew(samples.len()));
    }
    if !samples.iter().all(|x| x.iter().all(|v| v.is_finite())) {
        return Err(FitError::NotFinite);
    }
    for i in 0..samples.len() {
        for j in 0..i {
            if (samples[i] - samples[j]).norm() < SAME_POSITION {
                return Err(FitError::SamePosition(j + 1, i + 1));
            }
        }
    }
    // beta = (o, s).
    let mut beta = SVector::<f64, 6>::new(0.0, 0.0, 0.0, 1.0, 1.0, 1.0);
    for _ in 0..50 {
        let mut jtj = SMatrix::<f64, 6, 6>::zeros();
        let mut jtr = SVector::<f64, 6>::zeros();
        for x in samples {
            let (r, j) = residual(&beta, x);
            jtj += j * j.transpose();
            jtr += j * r;
        }
        // The smallest singular value against the largest: a near-singular system is a set of
        // samples that leaves some offset or scale free.
        let sv = jtj.singular_values();
        // (NaN compares false: refused too.)
        let conditioned = sv.min() > 1e-9 * sv.max();
        if !conditioned {
            return Err(FitError::Degenerate);
        }
        let Some(delta) = jtj.lu().solve(&jtr) else {
            return Err(FitError::Degenerate);
        };
        beta -= delta;
        if delta.norm() < 1e-12 {
            break;
        }
    }
    let offset = Vector3::new(beta[0], beta[1], beta[2]);
    let scale = Vector3::new(beta[3], beta[4], beta[5]);
    let sum_sq: f64 = samples.iter().map(|x| residual(&beta, x).0.powi(2)).sum();
    let fitness = (sum_sq / samples.len() as f64).sqrt();
    if !fitness.is_finite() || fitness > FITNESS_MAX {
        return Err(FitError::Misfit(fitness));
    }
    if offset.amax() > OFFSET_MAX || !scale.iter().all(|s| SCALE_RANGE.contains(s)) {
        return Err(FitError::OutOfRange(offset.into(), scale.into()));
    }
    Ok(AccelFit {
        offset,
        scale,
        fitness,
    })
}

/// One sample's residual |s·(x − o)| − g and its gradient in (o, s).
fn residual(beta: &SVector<f64, 6>, x: &Vector3<f64>) -> (f64, SVector<f64, 6>) {
    let o = Vector3::new(beta[0], beta[1], beta[2]);
    let s = Vector3::new(beta[3], beta[4], beta[5]);
    let d = x - o;
    let u = s.component_mul(&d);
    let n = u.norm().max(1e-12);
    let mut j = SVector::<f64, 6>::zeros();
    for k in 0..3 {
        j[k] = -s[k] * u[k] / n;
        j[3 + k] = d[k] * u[k] / n;
    }
    (n - GRAVITY, j)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    /// What an accelerometer with these errors reads in the six positions, its board tilted by
    /// `tilt` (the fit is blind to a rotation).
    fn six(
        offset: Vector3<f64>,
        err_scale: Vector3<f64>,
        tilt: UnitQuaternion<f64>,
    ) -> Vec<Vector3<f64>> {
        let g = GRAVITY;
        [
            Vector3::new(0.0, 0.0, -g),
            Vector3::new(0.0, -g, 0.0),
            Vector3::new(0.0, g, 0.0),
            Vector3::new(g, 0.0, 0.0),
            Vector3::new(-g, 0.0, 0.0),
            Vector3::new(0.0, 0.0, g),
        ]
        .iter()
        .map(|f| (tilt * f).component_mul(&err_scale) + offset)
        .collect()
    }

    #[test]
    fn six_positions_recover_offsets_and_scales_exactly() {
        let offset = Vector3::new(0.6, -0.45, 0.3);
        let err = Vector3::new(1.03, 0.97, 1.05);
        let tilt = UnitQuaternion::from_euler_angles(0.03, -0.02, 0.01);
        let f = fit(&six(offset, err, tilt)).unwrap();
        assert!((f.offset - offset).norm() < 1e-9, "{}", f.offset);
        let want = Vector3::new(1.0 / err.x, 1.0 / err.y, 1.0 / err.z);
        assert!((f.scale - want).norm() < 1e-9, "{}", f.scale);
        assert!(f.fitness < 1e-9);
    }

    #[test]
    fn one_position_six_times_is_refused() {
        let level = vec![Vector3::new(0.1, 0.0, -9.7); 6];
        assert_eq!(fit(&level), Err(FitError::SamePosition(1, 2)));
        assert_eq!(fit(&level[..3]), Err(FitError::TooFew(3)));
    }

    #[test]
    fn samples_that_leave_an_axis_free_are_degenerate() {
        // Six distinct readings, all in the x-y plane: nothing says what z's offset and scale
        // are.
        let g = GRAVITY;
        let flat: Vec<_> = (0..6)
            .map(|k| {
                let a = k as f64 * std::f64::consts::PI / 3.0;
                Vector3::new(g * a.cos(), g * a.sin(), 0.0)
            })
            .collect();
        assert_eq!(fit(&flat), Err(FitError::Degenerate));
    }

    #[test]
    fn simple_takes_gravity_out_of_the_level_sample() {
        let f = simple(Vector3::new(0.3, -0.2, -9.80665 + 0.25)).unwrap();
        assert!((f.offset - Vector3::new(0.3, -0.2, 0.25)).norm() < 1e-12);
        assert_eq!(f.scale, Vector3::repeat(1.0));
        assert!(simple(Vector3::new(5.0, 0.0, -9.8)).is_err());
    }
}
