//! Faults at scheduled times: a motor's effectiveness scaled (0 = failed), a sensor stuck or
//! silent.

use nalgebra::Vector4;
use serde::Deserialize;

use crate::sensors::{SensorFailure, SensorFaults, SensorId};

/// One scheduled fault, active from `at_s` until `until_s` (or the end of the run).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Fault {
    /// The motor on `channel` produces `scale` × its healthy thrust and drag torque.
    Motor {
        /// Servo channel, 1-based.
        channel: usize,
        /// Effectiveness, 0 (failed) to 1 (healthy).
        scale: f64,
        /// Start, s.
        at_s: f64,
        /// End, s.
        #[serde(default)]
        until_s: Option<f64>,
    },
    /// A sensor fails.
    Sensor {
        /// Which sensor.
        sensor: SensorId,
        /// How.
        failure: SensorFailure,
        /// Start, s.
        at_s: f64,
        /// End, s.
        #[serde(default)]
        until_s: Option<f64>,
    },
}

/// Why a fault cannot be scheduled.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FaultError {
    /// Channel outside 1..=motors.
    #[error("motor channel {0} does not exist (channels 1 to {1})")]
    NoSuchMotor(usize, usize),
    /// Scale outside 0..=1 or not finite.
    #[error("motor scale {0} must lie in 0..=1")]
    BadScale(f64),
    /// End before start, or a non-finite time.
    #[error("fault window {0}..{1:?} s is empty or not finite")]
    BadWindow(f64, Option<f64>),
}

impl Fault {
    fn window(&self) -> (f64, Option<f64>) {
        match *self {
            Fault::Motor { at_s, until_s, .. } | Fault::Sensor { at_s, until_s, .. } => {
                (at_s, until_s)
            }
        }
    }

    /// Whether the fault acts at time `t`.
    pub fn active(&self, t: f64) -> bool {
        let (at, until) = self.window();
        t >= at && until.is_none_or(|u| t < u)
    }

    /// Checks the fault against a vehicle with `motors` motors.
    pub fn validate(&self, motors: usize) -> Result<(), FaultError> {
        let (at, until) = self.window();
        if !at.is_finite() || until.is_some_and(|u| !u.is_finite() || u <= at) {
            return Err(FaultError::BadWindow(at, until));
        }
        if let Fault::Motor { channel, scale, .. } = *self {
            if channel == 0 || channel > motors {
                return Err(FaultError::NoSuchMotor(channel, motors));
            }
            if !(0.0..=1.0).contains(&scale) {
                return Err(FaultError::BadScale(scale));
            }
        }
        Ok(())
    }
}

/// Per-motor effectiveness at time `t` (1 where no fault acts).
pub fn motor_scale(faults: &[Fault], t: f64) -> Vector4<f64> {
    let mut scale = Vector4::repeat(1.0);
    for f in faults.iter().filter(|f| f.active(t)) {
        if let Fault::Motor {
            channel, scale: s, ..
        } = *f
        {
            scale[channel - 1] *= s;
        }
    }
    scale
}

/// Sensor failures at time `t`.
pub fn sensor_faults(faults: &[Fault], t: f64) -> SensorFaults {
    let mut out = SensorFaults::default();
    for f in faults.iter().filter(|f| f.active(t)) {
        if let Fault::Sensor {
            sensor, failure, ..
        } = *f
        {
            for (id, slot) in [
                (SensorId::Gyro, &mut out.gyro),
                (SensorId::Accel, &mut out.accel),
                (SensorId::Mag, &mut out.mag),
                (SensorId::Baro, &mut out.baro),
            ] {
                if sensor.covers(id) {
                    *slot = Some(failure);
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scheduled_motor_fault_scales_only_its_motor_inside_its_window() {
        let f = [Fault::Motor {
            channel: 3,
            scale: 0.7,
            at_s: 5.0,
            until_s: Some(7.0),
        }];
        assert_eq!(motor_scale(&f, 4.9), Vector4::repeat(1.0));
        assert_eq!(motor_scale(&f, 5.0), Vector4::new(1.0, 1.0, 0.7, 1.0));
        assert_eq!(motor_scale(&f, 7.0), Vector4::repeat(1.0));
    }

    #[test]
    fn imu_fault_covers_gyro_and_accel() {
        let f = [Fault::Sensor {
            sensor: SensorId::Imu,
            failure: SensorFailure::Silent,
            at_s: 0.0,
            until_s: None,
        }];
        let s = sensor_faults(&f, 1.0);
        assert_eq!(s.gyro, Some(SensorFailure::Silent));
        assert_eq!(s.accel, Some(SensorFailure::Silent));
        assert_eq!(s.mag, None);
    }

    #[test]
    fn invalid_faults_are_refused() {
        let motor = |channel, scale| Fault::Motor {
            channel,
            scale,
            at_s: 1.0,
            until_s: None,
        };
        assert_eq!(
            motor(5, 0.5).validate(4),
            Err(FaultError::NoSuchMotor(5, 4))
        );
        assert_eq!(motor(1, 1.5).validate(4), Err(FaultError::BadScale(1.5)));
        assert!(motor(1, 0.0).validate(4).is_ok());
        let f = Fault::Sensor {
            sensor: SensorId::Baro,
            failure: SensorFailure::Stuck,
            at_s: 2.0,
            until_s: Some(1.0),
        };
        assert!(matches!(f.validate(4), Err(FaultError::BadWindow(..))));
    }
}
