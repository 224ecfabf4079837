//! What the core is given each step and what it gives back: time, sensor samples, motor outputs.

use nalgebra::{UnitQuaternion, Vector3};

/// Time since boot, microseconds: the vehicle's one clock (DESIGN §2).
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
    /// True state, when a simulator provides it.
    pub truth: Option<Truth>,
}

/// Motor commands in servo-channel order (ArduPilot Quad-X: 1 front-right, 2 rear-left,
/// 3 front-left, 4 rear-right), µs. Fractional: the plant takes f64, the wire rounds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorOutputs {
    /// Pulse width per channel, µs.
    pub pwm_us: [f64; 4],
}
