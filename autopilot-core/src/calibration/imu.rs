//! The gyro and level calibrations: both read one still second of samples
//! ([`super::StillWindow`]), as ArduPilot's `calibrate_gyros` and `calibrate_trim` average theirs.

use super::{GRAVITY, ImuCorrection, StillWindow};
use nalgebra::Vector3;
use thiserror::Error;

/// Largest trim the level calibration sets, rad (ArduPilot's HAL_INS_TRIM_LIMIT_DEG, 10°).
pub const TRIM_LIMIT: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// Why the level calibration refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum TrimError {
    /// The board is tilted more than [`TRIM_LIMIT`] (ArduPilot's lowercase wording).
    #[error("trim over maximum of 10 degrees")]
    OverLimit,
    /// The accelerometer does not read about one g.
    #[error("accelerometer reads {0:.2} m/s/s, not gravity")]
    NotGravity(f64),
}

/// Gyro offsets from a still window: the mean rate there, which a still vehicle does not turn
/// at (the Earth's 7e-5 rad/s is below the sensor's noise).
pub fn gyro_offsets(w: &StillWindow) -> Vector3<f64> {
    w.gyro
}

/// The board's roll and pitch on a level vehicle (AHRS_TRIM_X, _Y), rad, from a still window
/// with the accelerometer's offsets and scale applied (`cal`, its trim not).
pub fn level_trim(w: &StillWindow, cal: &ImuCorrection) -> Result<(f64, f64), TrimError> {
    let a = cal.accel_board(w.accel);
    trim_of(a)
}

/// Roll and pitch of the board from its specific force (ArduPilot's `_calculate_trim`).
pub fn trim_of(a: Vector3<f64>) -> Result<(f64, f64), TrimError> {
    let g = a.norm();
    if !(0.5 * GRAVITY..=1.5 * GRAVITY).contains(&g) {
        return Err(TrimError::NotGravity(g));
    }
    let pitch = a.x.atan2(a.y.hypot(a.z));
    let roll = (-a.y).atan2(-a.z);
    if roll.abs() > TRIM_LIMIT || pitch.abs() > TRIM_LIMIT {
        return Err(TrimError::OverLimit);
    }
    Ok((roll, pitch))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Micros;
    use nalgebra::UnitQuaternion;

    fn window(accel: Vector3<f64>) -> StillWindow {
        StillWindow {
            gyro: Vector3::new(0.01, -0.02, 0.003),
            accel,
            since: Micros(0),
            samples: 400,
        }
    }

    #[test]
    fn trim_recovers_a_tilted_board() {
        let board = UnitQuaternion::from_euler_angles(0.035, -0.02, 0.0);
        let f = board.inverse() * Vector3::new(0.0, 0.0, -GRAVITY);
        let (r, p) = level_trim(&window(f), &ImuCorrection::default()).unwrap();
        assert!(
            (r - 0.035).abs() < 1e-12 && (p + 0.02).abs() < 1e-12,
            "{r} {p}"
        );
        assert_eq!(gyro_offsets(&window(f)), Vector3::new(0.01, -0.02, 0.003));
    }

    #[test]
    fn trim_refuses_a_board_on_its_side_or_no_gravity() {
        let side = Vector3::new(0.0, -GRAVITY, 0.0);
        assert_eq!(trim_of(side), Err(TrimError::OverLimit));
        assert!(matches!(
            trim_of(Vector3::zeros()),
            Err(TrimError::NotGravity(_))
        ));
    }
}
