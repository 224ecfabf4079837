//! What the core is given each step and what it gives back: time, sensor samples, motor outputs.

use nalgebra::{UnitQuaternion, Vector3};

/// Time since boot, microseconds: the vehicle's one clock (docs/design.md §2).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Micros(pub u64);

impl Micros {
    /// Seconds since boot.
    pub fn as_secs_f64(self) -> f64 {
        self.0 as f64 * 1e-6
    }

    /// Seconds from `earlier` to `self` (negative if `earlier` is later).
    pub fn secs_since(self, earlier: Micros) -> f64 {
        (self.0 as f64 - earlier.0 as f64) * 1e-6
    }
}

/// The simulator's true state, for controller-only studies (EST_TRUTH) and the altitude loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Attitude body→NED.
    pub attitude: UnitQuaternion<f64>,
    /// Body rates p, q, r, FRD, rad/s.
    pub rates: Vector3<f64>,
    /// Position, NED, m.
    pub position_ned: Vector3<f64>,
    /// Velocity, NED, m/s.
    pub velocity_ned: Vector3<f64>,
}

/// One step's sensor samples; `None` means no new sample (or the sensor failed).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SensorInputs {
    /// Body rates, FRD, rad/s.
    pub gyro: Option<Vector3<f64>>,
    /// Specific force, FRD, m/s² (at rest `[0, 0, −9.81]`).
    pub accel: Option<Vector3<f64>>,
    /// Magnetic field, FRD, gauss.
    pub mag: Option<Vector3<f64>>,
    /// Static pressure, Pa.
    pub baro_pressure_pa: Option<f64>,
    /// Age of `baro_pressure_pa` at this step's time (measurement to now), s, as the source
    /// knows it (the MS5611 driver: since its pressure conversion started); 0 when the source
    /// has no known latency (the physics link). The navigation filter fuses the pressure at
    /// `now − age − EK3_HGT_DELAY`, and refuses (and counts) an age that is not finite or
    /// outside 0 … its buffer.
    pub baro_delay_s: f64,
    /// The GPS receiver's latest solution, held between its epochs (`None`: no receiver, no
    /// fix, or silent). A new epoch is told by a new [`GpsSample::time_of_week_ms`]; the
    /// navigation filter fuses each epoch once.
    pub gps: Option<GpsSample>,
    /// True state, when a simulator provides it.
    pub truth: Option<Truth>,
}

/// GPS_FIX_TYPE, with MAVLink's numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum GpsFixType {
    /// A receiver with no fix.
    NoFix = 1,
    /// 2-D fix (no altitude).
    Fix2d = 2,
    /// 3-D fix.
    Fix3d = 3,
}

/// One GPS epoch as a u-blox receiver reports it (NAV-PVT): geodetic position (WGS-84),
/// velocity, accuracy and time. Every field is as the receiver says; the navigation filter
/// checks it before use.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsSample {
    /// Fix type.
    pub fix: GpsFixType,
    /// Latitude, degrees (north positive).
    pub latitude_deg: f64,
    /// Longitude, degrees (east positive).
    pub longitude_deg: f64,
    /// Altitude above mean sea level, m.
    pub altitude_msl_m: f64,
    /// Velocity, NED, m/s.
    pub velocity_ned: Vector3<f64>,
    /// Satellites used in the solution.
    pub satellites: u8,
    /// Horizontal dilution of precision.
    pub hdop: f64,
    /// Vertical dilution of precision.
    pub vdop: f64,
    /// Horizontal position accuracy (1σ), m.
    pub horizontal_accuracy_m: f64,
    /// Vertical position accuracy (1σ), m.
    pub vertical_accuracy_m: f64,
    /// Speed accuracy (1σ), m/s.
    pub speed_accuracy_mps: f64,
    /// GPS week number.
    pub week: u16,
    /// Time of week of the epoch, ms.
    pub time_of_week_ms: u32,
    /// Age of the solution when it was delivered (measurement to output), s.
    pub delay_s: f64,
}

impl GpsSample {
    /// Milliseconds since the GPS epoch (week 0): orders epochs across a week rollover.
    pub fn gps_time_ms(&self) -> u64 {
        u64::from(self.week) * 604_800_000 + u64::from(self.time_of_week_ms)
    }
}

/// Motor commands in servo-channel order (ArduPilot Quad-X: 1 front-right, 2 rear-left,
/// 3 front-left, 4 rear-right), µs. Fractional: the plant takes f64, the wire rounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorOutputs {
    /// Pulse width per channel, µs.
    pub pwm_us: [f64; 4],
}

#[cfg(test)]
impl GpsSample {
    /// A good 3-D fix at rest at CMAC (ArduPilot's SITL home), its epoch at `t_us` (tests).
    pub(crate) fn at_rest(t_us: u64) -> GpsSample {
        let o = crate::nav::GeoPoint::CMAC;
        GpsSample {
            fix: GpsFixType::Fix3d,
            latitude_deg: o.latitude_deg,
            longitude_deg: o.longitude_deg,
            altitude_msl_m: o.altitude_m,
            velocity_ned: Vector3::zeros(),
            satellites: 10,
            hdop: 0.9,
            vdop: 1.3,
            horizontal_accuracy_m: 0.6,
            vertical_accuracy_m: 1.0,
            speed_accuracy_mps: 0.1,
            week: 2300,
            time_of_week_ms: (t_us / 100_000 * 100) as u32,
            delay_s: 0.1,
        }
    }
}
