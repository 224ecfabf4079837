//! The sensor suite: IMU (gyro + specific-force accelerometer), magnetometer, barometer, GPS
//! ([`gps`]).
//!
//! Each channel has white noise, a turn-on bias drawn from the seed and a bias random walk, and
//! is sampled at its own rate on the plant's clock (sample-and-hold between samples). Every
//! sensor draws from its own stream of the seed (`noise`), so switching one sensor's noise off does not change
//! another's sequence.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::airframe::{ImuErrors, NoiseModel, SensorSuite};
use crate::noise::Noise;

pub mod gps;

pub use autopilot_core::sensors::{GpsFixType, GpsSample};
pub use gps::{Gps, GpsFaults, GpsTruth, Home};

/// A sensor that faults can target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorId {
    /// The gyro.
    Gyro,
    /// The accelerometer.
    Accel,
    /// Gyro and accelerometer together.
    Imu,
    /// The magnetometer.
    Mag,
    /// The barometer.
    Baro,
    /// The GPS receiver.
    Gps,
}

impl SensorId {
    /// Whether a fault on `self` affects `other`.
    pub fn covers(self, other: SensorId) -> bool {
        self == other
            || (self == SensorId::Imu && matches!(other, SensorId::Gyro | SensorId::Accel))
    }
}

/// How a sensor fails.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorFailure {
    /// Keeps reporting the last value it had.
    Stuck,
    /// Stops reporting.
    Silent,
}

/// Barometer reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroSample {
    /// Static pressure, Pa.
    pub pressure: f64,
    /// Air temperature, °C.
    pub temperature: f64,
}

/// The latest reading of every sensor; `None` while a sensor is silent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SensorSample {
    /// Body rates, FRD, rad/s.
    pub gyro: Option<Vector3<f64>>,
    /// Specific force, FRD, m/s² (at rest `[0, 0, −g]`).
    pub accel: Option<Vector3<f64>>,
    /// Magnetic field, FRD, gauss.
    pub mag: Option<Vector3<f64>>,
    /// Barometer.
    pub baro: Option<BaroSample>,
    /// GPS solution (held between epochs; `None` without a fix).
    pub gps: Option<GpsSample>,
}

/// What the sensors measure, from the plant.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    /// Attitude body→NED.
    pub attitude: UnitQuaternion<f64>,
    /// Body rates, rad/s.
    pub rates: Vector3<f64>,
    /// Specific force, body, m/s².
    pub specific_force: Vector3<f64>,
    /// Height above mean sea level, m (the barometer's).
    pub altitude_amsl: f64,
    /// Position NED from home, m, and velocity NED, m/s (the GPS's).
    pub gps: GpsTruth,
}

/// Failure state of each sensor at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SensorFaults {
    /// Gyro failure.
    pub gyro: Option<SensorFailure>,
    /// Accelerometer failure.
    pub accel: Option<SensorFailure>,
    /// Magnetometer failure.
    pub mag: Option<SensorFailure>,
    /// Barometer failure.
    pub baro: Option<SensorFailure>,
    /// GPS faults.
    pub gps: GpsFaults,
}

/// One noisy vector channel with its bias state.
#[derive(Debug, Clone)]
struct Channel {
    model: NoiseModel,
    bias: Vector3<f64>,
    rng: Noise,
    /// Time not yet taken into the bias walk, s.
    walk_pending: f64,
}

/// The bias walks in steps of this much time: a bias that moves every 10 ms is
/// indistinguishable from one that moves every sample, and costs a tenth of the draws.
const WALK_STEP_S: f64 = 0.01;

impl Channel {
    fn new(model: NoiseModel, seed: u64, stream: u32) -> Self {
        let mut rng = Noise::stream(seed, stream);
        let bias = rng.reference_gaussian3() * model.bias;
        Channel {
            model,
            bias,
            rng,
            walk_pending: 0.0,
        }
    }

    fn measure(&mut self, truth: Vector3<f64>, dt: f64) -> Vector3<f64> {
        self.walk_pending += dt;
        if self.walk_pending >= WALK_STEP_S {
            let step = self.model.bias_walk * self.walk_pending.sqrt();
            self.bias += self.rng.gaussian3() * step;
            self.walk_pending = 0.0;
        }
        truth + self.bias + self.rng.gaussian3() * self.model.noise
    }
}

/// Sample-and-hold timing for one sensor.
#[derive(Debug, Clone, Copy)]
struct Schedule {
    period: f64,
    last: Option<f64>,
}

impl Schedule {
    fn new(rate: f64) -> Self {
        Schedule {
            period: 1.0 / rate,
            last: None,
        }
    }

    /// Returns the time since the previous sample when a new one is due at `t`.
    fn due(&mut self, t: f64) -> Option<f64> {
        match self.last {
            Some(last) if t - last < self.period - 1e-9 => None,
            last => {
                self.last = Some(t);
                Some(last.map_or(self.period, |l| t - l))
            }
        }
    }
}

/// ISA troposphere: pressure (Pa) and temperature (°C) at a height above sea level.
pub fn isa(altitude_amsl: f64) -> BaroSample {
    let ratio = 1.0 - 2.255_77e-5 * altitude_amsl;
    BaroSample {
        pressure: 101_325.0 * ratio.powf(5.255_88),
        temperature: 15.0 - 0.0065 * altitude_amsl,
    }
}

/// The simulated sensor suite.
#[derive(Debug, Clone)]
pub struct Sensors {
    suite: SensorSuite,
    gyro: Channel,
    accel: Channel,
    mag_rng: Noise,
    /// The magnetometer's soft-iron inverse and hard-iron offsets (gauss), when it has errors.
    mag_distortion: Option<(Matrix3<f64>, Vector3<f64>)>,
    baro_rng: Noise,
    imu_schedule: Schedule,
    mag_schedule: Schedule,
    baro_schedule: Schedule,
    gps: Gps,
    sample: SensorSample,
    /// Value each sensor had when it last reported (what a stuck sensor repeats).
    held: SensorSample,
    /// The airframe's IMU errors and the body → sensor rotation, if it has any.
    imu_errors: Option<(ImuErrors, UnitQuaternion<f64>)>,
    /// Ground-contact impulse not yet sensed: velocity change (body, m/s), rotation (body,
    /// rad) and the time left to spread them over, s.
    contact: Contact,
}

/// A ground contact's shock as the IMU feels it: the plant stops and levels the vehicle in one
/// sub-step, a real frame does it over the few milliseconds its legs take, so the Δv and Δθ are
/// spread over [`CONTACT_S`] or longer (a 0.5 m/s touchdown reads ≈ 5 g for 10 ms, not 20 g in one
/// sample).
#[derive(Debug, Clone, Copy, Default)]
struct Contact {
    dv: Vector3<f64>,
    dtheta: Vector3<f64>,
    left_s: f64,
}

/// How long a touchdown's shock lasts at the IMU at least, s.
pub const CONTACT_S: f64 = 0.01;
/// The largest mean specific force of a touchdown's shock, m/s² (8 g).
pub const CONTACT_MAX_SHOCK: f64 = 8.0 * 9.81;
/// The largest mean rate of a touchdown's levelling, rad/s (≈ 570 °/s).
pub const CONTACT_MAX_TURN: f64 = 10.0;

impl Contact {
    /// The share of the pending impulse felt over the `dt` before a sample, as a mean specific
    /// force (m/s²) and rate (rad/s).
    fn release(&mut self, dt: f64) -> (Vector3<f64>, Vector3<f64>) {
        if self.left_s <= 0.0 || dt <= 0.0 {
            return (Vector3::zeros(), Vector3::zeros());
        }
        let share = (dt / self.left_s).min(1.0);
        let (dv, dtheta) = (self.dv * share, self.dtheta * share);
        self.dv -= dv;
        self.dtheta -= dtheta;
        self.left_s = (self.left_s - dt).max(0.0);
        if self.left_s == 0.0 {
            *self = Contact::default();
        }
        (dv / dt, dtheta / dt)
    }
}

impl Sensors {
    /// A sensor suite at ArduPilot's SITL home; `noise = false` gives ideal sensors.
    pub fn new(suite: &SensorSuite, noise: bool, seed: u64) -> Self {
        Self::at(suite, noise, seed, &Home::default())
    }

    /// A sensor suite whose GPS reports positions about `home`.
    pub fn at(suite: &SensorSuite, noise: bool, seed: u64, home: &Home) -> Self {
        let gps = Gps::new(&suite.gps, noise, seed, home.point());
        let mut suite = *suite;
        if !noise {
            let ideal = NoiseModel {
                noise: 0.0,
                bias: 0.0,
                bias_walk: 0.0,
            };
            suite.gyro = ideal;
            suite.accel = ideal;
            suite.mag_noise = 0.0;
            suite.baro_noise = 0.0;
        }
        Sensors {
            gyro: Channel::new(suite.gyro, seed, 1),
            accel: Channel::new(suite.accel, seed, 2),
            mag_rng: Noise::stream(seed, 3),
            mag_distortion: distortion(&suite.mag_errors),
            baro_rng: Noise::stream(seed, 4),
            imu_schedule: Schedule::new(suite.imu_rate),
            mag_schedule: Schedule::new(suite.mag_rate),
            baro_schedule: Schedule::new(suite.baro_rate),
            gps,
            suite,
            sample: SensorSample::default(),
            held: SensorSample::default(),
            contact: Contact::default(),
            imu_errors: (!suite.imu_errors.is_none()).then(|| {
                let m = suite.imu_errors.misalignment;
                (
                    suite.imu_errors,
                    UnitQuaternion::from_euler_angles(m.x, m.y, m.z).inverse(),
                )
            }),
        }
    }

    /// A ground contact just changed the body's velocity by `dv_body` (m/s, body frame) and
    /// turned it by `dtheta_body` (rad): the IMU feels it over the next [`CONTACT_S`] or longer.
    pub fn contact(&mut self, dv_body: Vector3<f64>, dtheta_body: Vector3<f64>) {
        let c = &mut self.contact;
        c.dv += dv_body;
        c.dtheta += dtheta_body;
        // A hard or skidding touchdown takes longer: the shock stays within what an IMU and a
        // navigator take (the autopilot refuses readings past 16 g).
        c.left_s = CONTACT_S
            .max(c.dv.norm() / CONTACT_MAX_SHOCK)
            .max(c.dtheta.norm() / CONTACT_MAX_TURN);
    }

    /// Samples every sensor that is due at time `t`.
    pub fn update(&mut self, t: f64, truth: &Truth, faults: &SensorFaults) {
        if let Some(dt) = self.imu_schedule.due(t) {
            let (shock, turn) = self.contact.release(dt);
            let mut gyro = self.gyro.measure(truth.rates + turn, dt);
            let mut accel = self.accel.measure(truth.specific_force + shock, dt);
            if let Some((e, mount)) = &self.imu_errors {
                // The sensor's axes are the body's turned by the misalignment (body → sensor).
                gyro = mount * gyro + e.gyro_offset;
                accel = (mount * accel).component_mul(&e.accel_scale) + e.accel_offset;
            }
            self.sample.gyro = apply(gyro, faults.gyro, &mut self.held.gyro);
            self.sample.accel = apply(accel, faults.accel, &mut self.held.accel);
        }
        if self.mag_schedule.due(t).is_some() {
            let mut field = truth.attitude.inverse() * self.suite.mag_field
                + self.mag_rng.gaussian3() * self.suite.mag_noise;
            if let Some((m_inv, offsets)) = &self.mag_distortion {
                field = m_inv * field - offsets;
            }
            self.sample.mag = apply(field, faults.mag, &mut self.held.mag);
        }
        if self.baro_schedule.due(t).is_some() {
            let mut baro = isa(truth.altitude_amsl);
            baro.pressure += self.baro_rng.gaussian() * self.suite.baro_noise;
            self.sample.baro = apply(baro, faults.baro, &mut self.held.baro);
        }
        self.gps.update(t, &truth.gps, &faults.gps);
        self.sample.gps = self.gps.sample();
    }

    /// The latest readings.
    pub fn sample(&self) -> &SensorSample {
        &self.sample
    }
}

/// ArduPilot SITL's magnetometer errors as applied to a field in gauss: M⁻¹ and the offsets
/// (None without errors, so an airframe without them reads the field bit for bit).
fn distortion(e: &crate::airframe::MagErrors) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    if *e == crate::airframe::MagErrors::default() {
        return None;
    }
    // The airframe check refuses a singular matrix.
    let m_inv = e.matrix().try_inverse().unwrap_or_else(Matrix3::identity);
    Some((
        m_inv,
        e.offsets / autopilot_core::calibration::compass::MGAUSS_PER_GAUSS,
    ))
}

/// A fresh reading as the (possibly failed) sensor reports it.
fn apply<T: Copy>(fresh: T, failure: Option<SensorFailure>, held: &mut Option<T>) -> Option<T> {
    match failure {
        None => {
            *held = Some(fresh);
            Some(fresh)
        }
        Some(SensorFailure::Stuck) => *held,
        Some(SensorFailure::Silent) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::airframe::Airframe;

    fn at_rest() -> Truth {
        Truth {
            attitude: UnitQuaternion::identity(),
            rates: Vector3::zeros(),
            specific_force: Vector3::new(0.0, 0.0, -9.81),
            altitude_amsl: 30.0,
            gps: GpsTruth {
                position_ned: Vector3::zeros(),
                velocity_ned: Vector3::zeros(),
            },
        }
    }

    #[test]
    fn isa_matches_the_standard_table() {
        assert!((isa(0.0).pressure - 101_325.0).abs() < 1e-6);
        // ISA at 1000 m: 89 874.6 Pa, 8.5 °C.
        assert!((isa(1000.0).pressure - 89_874.6).abs() < 5.0);
        assert!((isa(1000.0).temperature - 8.5).abs() < 1e-9);
    }

    #[test]
    fn bias_walk_grows_like_sqrt_time() {
        let mut suite = Airframe::default_quad().sensors;
        suite.gyro = NoiseModel {
            noise: 0.0,
            bias: 0.0,
            bias_walk: 0.01,
        };
        // Many independent runs: after 100 s the bias spread is 0.01·√100 = 0.1 rad/s.
        let mut sum_sq = 0.0;
        let runs = 400;
        for seed in 0..runs {
            let mut s = Sensors::new(&suite, true, seed);
            for k in 0..=1000 {
                s.update(k as f64 * 0.1, &at_rest(), &SensorFaults::default());
            }
            sum_sq += s.sample().gyro.unwrap().x.powi(2);
        }
        let spread = (sum_sq / runs as f64).sqrt();
        assert!((spread / 0.1 - 1.0).abs() < 0.1, "spread {spread}");
    }

    #[test]
    fn stuck_repeats_and_silent_disappears() {
        let suite = Airframe::default_quad().sensors;
        let mut s = Sensors::new(&suite, true, 1);
        s.update(0.0, &at_rest(), &SensorFaults::default());
        let before = s.sample().gyro;
        let stuck = SensorFaults {
            gyro: Some(SensorFailure::Stuck),
            baro: Some(SensorFailure::Silent),
            ..Default::default()
        };
        s.update(0.01, &at_rest(), &stuck);
        s.update(0.02, &at_rest(), &stuck);
        assert_eq!(s.sample().gyro, before);
        assert_ne!(s.sample().accel, None);
        assert_eq!(s.sample().baro, None);
        s.update(0.03, &at_rest(), &SensorFaults::default());
        assert_ne!(s.sample().gyro, before, "recovers with fresh noise");
    }

    #[test]
    fn hard_and_soft_iron_distort_the_field_as_ardupilot_sitl_does() {
        let mut suite = Airframe::default_quad().sensors;
        suite.mag_noise = 0.0;
        let clean = {
            let mut s = Sensors::new(&suite, false, 5);
            s.update(0.0, &at_rest(), &SensorFaults::default());
            s.sample().mag.unwrap()
        };
        suite.mag_errors = crate::airframe::MagErrors {
            offsets: Vector3::new(150.0, -220.0, 120.0),
            diagonals: Vector3::new(1.05, 0.95, 1.0),
            offdiagonals: Vector3::new(0.03, 0.0, -0.02),
        };
        let mut s = Sensors::new(&suite, false, 5);
        s.update(0.0, &at_rest(), &SensorFaults::default());
        let raw = s.sample().mag.unwrap();
        // ArduPilot's correction with COMPASS_OFS = offsets and COMPASS_DIA/ODI = the matrix
        // gives the clean field back.
        let e = suite.mag_errors;
        let back = e.matrix() * (raw + e.offsets / 1000.0);
        assert!((back - clean).norm() < 1e-12, "{back} vs {clean}");
        assert!((raw - clean).norm() > 0.2, "the errors change the reading");
    }

    #[test]
    fn imu_errors_read_as_the_airframe_says() {
        let mut suite = Airframe::default_quad().sensors;
        suite.imu_errors = crate::airframe::ImuErrors {
            gyro_offset: Vector3::new(0.02, -0.01, 0.005),
            accel_offset: Vector3::new(0.5, -0.4, 0.3),
            accel_scale: Vector3::new(1.02, 0.98, 1.03),
            misalignment: Vector3::new(2.0f64.to_radians(), 0.0, 0.0),
        };
        let mut s = Sensors::new(&suite, false, 1);
        s.update(0.0, &at_rest(), &SensorFaults::default());
        let a = s.sample().accel.unwrap();
        // Rolled 2° on the frame, the sensor sees gravity partly on its y axis.
        let (sin, cos) = 2.0f64.to_radians().sin_cos();
        let want = Vector3::new(0.5, -9.81 * sin * 0.98 - 0.4, -9.81 * cos * 1.03 + 0.3);
        assert!((a - want).norm() < 1e-9, "{a} vs {want}");
        assert!((s.sample().gyro.unwrap() - Vector3::new(0.02, -0.01, 0.005)).norm() < 1e-12);
        // Without errors (the default airframe) the samples are the truth.
        let mut plain = Sensors::new(&Airframe::default_quad().sensors, false, 1);
        plain.update(0.0, &at_rest(), &SensorFaults::default());
        assert_eq!(plain.sample().accel, Some(Vector3::new(0.0, 0.0, -9.81)));
    }

    #[test]
    fn rates_hold_between_samples() {
        let suite = Airframe::default_quad().sensors; // baro at 50 Hz
        let mut s = Sensors::new(&suite, true, 3);
        s.update(0.0, &at_rest(), &SensorFaults::default());
        let baro = s.sample().baro;
        s.update(0.0025, &at_rest(), &SensorFaults::default());
        assert_eq!(s.sample().baro, baro, "held until 20 ms have passed");
        s.update(0.02, &at_rest(), &SensorFaults::default());
        assert_ne!(s.sample().baro, baro);
    }
}
