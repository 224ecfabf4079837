//! Faults at scheduled times: a motor's effectiveness scaled (0 = failed), a sensor stuck or
//! silent, a GPS position glitch or a degraded constellation, and (for tests only) wrong truth
//! keys in the JSON reply.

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
    /// The GPS position jumps `metres` north (velocity unaffected) — `kind = "gps_glitch"`.
    #[serde(rename = "gps_glitch")]
    GpsGlitch {
        /// Size of the jump, m (negative: south).
        metres: f64,
        /// Start, s.
        at_s: f64,
        /// End, s.
        #[serde(default)]
        until_s: Option<f64>,
    },
    /// The GPS sees only `satellites` satellites — `kind = "gps_sats"` (see
    /// [`crate::sensors::gps`] for what a degraded fix reports).
    #[serde(rename = "gps_sats")]
    GpsSats {
        /// Satellites in view.
        satellites: u8,
        /// Start, s.
        at_s: f64,
        /// End, s.
        #[serde(default)]
        until_s: Option<f64>,
    },
    /// Test only: the JSON reply's truth keys (position, velocity, quaternion) are wrong by
    /// [`TRUTH_OFFSET`] while every sensor key stays right — `kind = "truth_offset"`. Proves the
    /// autopilot flies on its sensors.
    #[serde(rename = "truth_offset")]
    TruthOffset {
        /// Start, s.
        at_s: f64,
        /// End, s.
        #[serde(default)]
        until_s: Option<f64>,
    },
}

/// How wrong the truth keys are under [`Fault::TruthOffset`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthOffset {
    /// Added to the position, NED, m.
    pub position_ned: [f64; 3],
    /// Added to the velocity, NED, m/s.
    pub velocity_ned: [f64; 3],
    /// Yaw added to the attitude, degrees.
    pub yaw_deg: f64,
}

/// The offset of [`Fault::TruthOffset`]: 20 m north, 5 m up, 1 m/s north, 30° of yaw.
pub const TRUTH_OFFSET: TruthOffset = TruthOffset {
    position_ned: [20.0, 0.0, -5.0],
    velocity_ned: [1.0, 0.0, 0.0],
    yaw_deg: 30.0,
};

/// Most satellites a degraded-fix fault may name.
pub const SATELLITES_MAX: u8 = 64;
/// Largest GPS glitch, m.
pub const GLITCH_MAX_M: f64 = 100_000.0;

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
    /// A GPS glitch that is not finite or too large.
    #[error("GPS glitch {0} m must be finite and within ±100 km")]
    BadGlitch(f64),
    /// More satellites than a receiver tracks.
    #[error("{0} satellites: at most 64")]
    BadSatellites(u8),
}

impl Fault {
    fn window(&self) -> (f64, Option<f64>) {
        match *self {
            Fault::Motor { at_s, until_s, .. }
            | Fault::Sensor { at_s, until_s, .. }
            | Fault::GpsGlitch { at_s, until_s, .. }
            | Fault::GpsSats { at_s, until_s, .. }
            | Fault::TruthOffset { at_s, until_s } => (at_s, until_s),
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
        match *self {
            Fault::Motor { channel, scale, .. } => {
                if channel == 0 || channel > motors {
                    return Err(FaultError::NoSuchMotor(channel, motors));
                }
                if !(0.0..=1.0).contains(&scale) {
                    return Err(FaultError::BadScale(scale));
                }
            }
            Fault::GpsGlitch { metres, .. }
                if !metres.is_finite() || metres.abs() > GLITCH_MAX_M =>
            {
                return Err(FaultError::BadGlitch(metres));
            }
            Fault::GpsSats { satellites, .. } if satellites > SATELLITES_MAX => {
                return Err(FaultError::BadSatellites(satellites));
            }
            _ => {}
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
        match *f {
            Fault::Sensor {
                sensor, failure, ..
            } => {
                for (id, slot) in [
                    (SensorId::Gyro, &mut out.gyro),
                    (SensorId::Accel, &mut out.accel),
                    (SensorId::Mag, &mut out.mag),
                    (SensorId::Baro, &mut out.baro),
                    (SensorId::Gps, &mut out.gps.failure),
                ] {
                    if sensor.covers(id) {
                        *slot = Some(failure);
                    }
                }
            }
            Fault::GpsGlitch { metres, .. } => out.gps.glitch_north_m += metres,
            Fault::GpsSats { satellites, .. } => {
                // Two overlapping degradations: the worse one holds.
                out.gps.satellites =
                    Some(out.gps.satellites.map_or(satellites, |s| s.min(satellites)));
            }
            Fault::Motor { .. } | Fault::TruthOffset { .. } => {}
        }
    }
    out
}

/// Whether the truth keys are offset at time `t`.
pub fn truth_offset(faults: &[Fault], t: f64) -> bool {
    faults
        .iter()
        .any(|f| matches!(f, Fault::TruthOffset { .. }) && f.active(t))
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

    #[test]
    fn gps_faults_are_spelt_in_scenario_tables_and_combine() {
        let opts: crate::PlantOptions = toml::from_str(
            r#"
            home = { latitude_deg = 51.5, longitude_deg = -0.12, altitude_m = 20.0 }
            [[faults]]
            kind = "sensor"
            sensor = "gps"
            failure = "stuck"
            at_s = 1.0
            [[faults]]
            kind = "gps_glitch"
            metres = 50.0
            at_s = 2.0
            until_s = 7.0
            [[faults]]
            kind = "gps_sats"
            satellites = 5
            at_s = 3.0
            [[faults]]
            kind = "gps_sats"
            satellites = 3
            at_s = 4.0
            until_s = 5.0
            [[faults]]
            kind = "truth_offset"
            at_s = 0.0
            "#,
        )
        .unwrap();
        assert_eq!(opts.home.latitude_deg, 51.5);
        let f = &opts.faults;
        assert!(f.iter().all(|f| f.validate(4).is_ok()));
        let at = |t| sensor_faults(f, t).gps;
        assert_eq!(at(1.5).failure, Some(SensorFailure::Stuck));
        assert_eq!((at(2.5).glitch_north_m, at(2.5).satellites), (50.0, None));
        assert_eq!(at(4.5).satellites, Some(3), "the worse degradation holds");
        assert_eq!(at(6.0).satellites, Some(5));
        assert_eq!(at(8.0).glitch_north_m, 0.0);
        assert!(truth_offset(f, 0.0));
        assert_eq!(
            sensor_faults(f, 8.0).baro,
            None,
            "GPS faults touch only the GPS"
        );
        let bad = Fault::GpsGlitch {
            metres: f64::NAN,
            at_s: 1.0,
            until_s: None,
        };
        assert_eq!(
            bad.validate(4).unwrap_err().to_string(),
            "GPS glitch NaN m must be finite and within ±100 km"
        );
        let many = Fault::GpsSats {
            satellites: 99,
            at_s: 1.0,
            until_s: None,
        };
        assert_eq!(many.validate(4), Err(FaultError::BadSatellites(99)));
    }
}
