//! Attitude estimator: a Mahony complementary filter on SO(3) with gyro-bias estimation, the
//! accelerometer for roll and pitch and the magnetometer for heading only.
//!
//! A multirotor's accelerometer reads thrust over mass along body −z whatever the tilt, so on
//! its own it cannot tell a steady lean from level (the vehicle accelerates sideways instead).
//! When a velocity (NED) is given — GPS in flight, the simulator's velocity here — its
//! derivative is the linear acceleration `a`, and the accelerometer is matched against the
//! specific force `a − g` it must then read (the DCM way); without one, against `−g`.

use crate::sensors::SensorInputs;
use nalgebra::{UnitQuaternion, Vector3};

/// Estimator gains (EST_* parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    /// Attitude correction from the accelerometer, 1/s.
    pub kp_acc: f64,
    /// Gyro-bias learning, 1/s².
    pub ki_bias: f64,
    /// Heading correction from the magnetometer, 1/s.
    pub kp_mag: f64,
    /// Magnetic declination, rad (east positive).
    pub declination: f64,
    /// Local gravity, m/s².
    pub gravity: f64,
}

/// Which inputs the estimate currently rests on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Health {
    /// A finite gyro sample arrived this step.
    pub gyro: bool,
    /// The accelerometer read within ±50 % of 1 g this step (usable as a gravity reference).
    pub accel: bool,
    /// A finite magnetometer sample with a horizontal component arrived recently.
    pub mag: bool,
    /// The attitude has been initialised from the accelerometer.
    pub initialised: bool,
}

impl Health {
    /// Good enough to fly on: initialised and the gyro is live.
    pub fn ok(&self) -> bool {
        self.initialised && self.gyro
    }
}

/// The filter's state.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimator {
    attitude: UnitQuaternion<f64>,
    velocity: Option<Vector3<f64>>,
    bias: Vector3<f64>,
    rates: Vector3<f64>,
    health: Health,
}

impl Default for Estimator {
    fn default() -> Self {
        Estimator {
            attitude: UnitQuaternion::identity(),
            velocity: None,
            bias: Vector3::zeros(),
            rates: Vector3::zeros(),
            health: Health::default(),
        }
    }
}

/// Heading of the horizontal part of a NED vector, rad.
fn heading(v: &Vector3<f64>) -> f64 {
    v.y.atan2(v.x)
}

impl Estimator {
    /// Estimated attitude body→NED.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        self.attitude
    }

    /// Bias-corrected body rates, rad/s.
    pub fn rates(&self) -> Vector3<f64> {
        self.rates
    }

    /// Estimated gyro bias, rad/s.
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.bias
    }

    /// Health flags.
    pub fn health(&self) -> Health {
        self.health
    }

    /// Advance by `dt` seconds with this step's samples; `velocity_ned` (m/s), when known,
    /// compensates the accelerometer for linear acceleration.
    pub fn update(
        &mut self,
        cfg: &EstimatorConfig,
        s: &SensorInputs,
        velocity_ned: Option<Vector3<f64>>,
        dt: f64,
    ) {
        let linear_accel = match (self.velocity, velocity_ned) {
            (Some(before), Some(now)) if dt > 0.0 => (now - before) / dt,
            _ => Vector3::zeros(),
        };
        self.velocity = velocity_ned;
        let accel = s.accel.filter(|a| {
            let n = a.norm();
            a.iter().all(|x| x.is_finite()) && n > 0.5 * cfg.gravity && n < 1.5 * cfg.gravity
        });
        let mag = s
            .mag
            .filter(|m| m.iter().all(|x| x.is_finite()) && m.norm() > 1e-6);
        let gyro = s.gyro.filter(|g| g.iter().all(|x| x.is_finite()));
        self.health.gyro = gyro.is_some();
        self.health.accel = accel.is_some();
        if mag.is_some() {
            self.health.mag = true;
        }
        if !self.health.initialised {
            if let Some(a) = accel {
                self.initialise(cfg, &a, mag.as_ref());
            }
            return;
        }
        // Error vectors (body axes) from each reference; the bias integrates both.
        let mut correction = Vector3::zeros();
        let mut error = Vector3::zeros();
        if let Some(a) = accel {
            // Specific force is a − g (NED): at rest it points "up", (0, 0, −1).
            let measured_up = a.normalize();
            let expected = linear_accel - Vector3::new(0.0, 0.0, cfg.gravity);
            let predicted_up = self.attitude.inverse() * expected.normalize();
            let e = measured_up.cross(&predicted_up);
            correction += cfg.kp_acc * e;
            error += e;
        }
        if let Some(m) = mag {
            // Heading only: the yaw error, turned about NED z, so roll and pitch are untouched.
            let field_ned = self.attitude * m;
            let yaw_error = wrap_pi(heading(&field_ned) - cfg.declination);
            let e = self.attitude.inverse() * Vector3::new(0.0, 0.0, -yaw_error);
            correction += cfg.kp_mag * e;
            error += e;
        }
        self.bias -= cfg.ki_bias * error * dt;
        if let Some(g) = gyro {
            self.rates = g - self.bias;
        }
        let w = self.rates + correction;
        self.attitude *= UnitQuaternion::from_scaled_axis(w * dt);
    }

    fn initialise(
        &mut self,
        cfg: &EstimatorConfig,
        accel: &Vector3<f64>,
        mag: Option<&Vector3<f64>>,
    ) {
        // Level from gravity: roll = atan2(−f_y, −f_z), pitch = atan2(f_x, √(f_y² + f_z²)).
        let roll = (-accel.y).atan2(-accel.z);
        let pitch = accel
            .x
            .atan2((accel.y * accel.y + accel.z * accel.z).sqrt());
        let tilt = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
        let yaw = mag.map_or(0.0, |m| cfg.declination - heading(&(tilt * m)));
        self.attitude = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        self.health.initialised = true;
    }
}

/// Wrap an angle to (−π, π].
pub fn wrap_pi(x: f64) -> f64 {
    // Most calls are already in range (errors, small changes): skip the division.
    if x > -std::f64::consts::PI && x <= std::f64::consts::PI {
        return x;
    }
    let y = (x + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if y <= -std::f64::consts::PI {
        y + std::f64::consts::TAU
    } else {
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CFG: EstimatorConfig = EstimatorConfig {
        kp_acc: 0.5,
        ki_bias: 0.05,
        kp_mag: 0.5,
        declination: 0.0,
        gravity: 9.81,
    };
    const FIELD: Vector3<f64> = Vector3::new(0.27, 0.0, 0.04);

    /// Sensors of a vehicle at rest with attitude `q` and a gyro bias.
    fn at_rest(q: &UnitQuaternion<f64>, bias: Vector3<f64>) -> SensorInputs {
        SensorInputs {
            gyro: Some(bias),
            accel: Some(q.inverse() * Vector3::new(0.0, 0.0, -9.81)),
            mag: Some(q.inverse() * FIELD),
            ..Default::default()
        }
    }

    #[test]
    fn initialises_from_gravity_and_the_field() {
        let q = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        let mut e = Estimator::default();
        e.update(&CFG, &at_rest(&q, Vector3::zeros()), None, 0.0025);
        assert!(e.health().ok());
        assert!(
            e.attitude().angle_to(&q) < 1e-9,
            "{}",
            e.attitude().angle_to(&q)
        );
    }

    #[test]
    fn learns_the_gyro_bias_and_holds_the_attitude() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.05, -2.0);
        let bias = Vector3::new(0.01, -0.008, 0.005);
        let mut e = Estimator::default();
        for _ in 0..(400 * 120) {
            e.update(&CFG, &at_rest(&q, bias), None, 0.0025);
        }
        assert!(
            (e.gyro_bias() - bias).norm() < 1e-4,
            "bias {:?}",
            e.gyro_bias()
        );
        assert!(e.attitude().angle_to(&q).to_degrees() < 0.05);
        assert!(e.health().ok() && e.health().mag && e.health().accel);
    }

    #[test]
    fn tracks_a_rotation_from_the_gyro_and_recovers_heading_from_the_magnetometer() {
        let mut e = Estimator::default();
        let mut q = UnitQuaternion::identity();
        e.update(&CFG, &at_rest(&q, Vector3::zeros()), None, 0.0025);
        // Spin at 1 rad/s in yaw for 1 s with a gyro that reads 5 % low: the magnetometer
        // pulls the heading back afterwards.
        let w = Vector3::new(0.0, 0.0, 1.0);
        for _ in 0..400 {
            q *= UnitQuaternion::from_scaled_axis(w * 0.0025);
            let mut s = at_rest(&q, Vector3::zeros());
            s.gyro = Some(w * 0.95);
            e.update(&CFG, &s, None, 0.0025);
        }
        let after_turn = e.attitude().angle_to(&q);
        assert!(after_turn > 0.02, "the gyro error shows first");
        for _ in 0..(400 * 60) {
            e.update(&CFG, &at_rest(&q, Vector3::zeros()), None, 0.0025);
        }
        assert!(e.attitude().angle_to(&q).to_degrees() < 0.1);
    }

    #[test]
    fn a_steady_lean_is_held_when_the_velocity_tells_the_acceleration() {
        // Leaning 10° in roll with thrust along body −z: the accelerometer reads "level", the
        // vehicle accelerates sideways at g tan 10°. Told the velocity, the estimate holds.
        let q = UnitQuaternion::from_euler_angles(10f64.to_radians(), 0.0, 0.0);
        let lateral = 9.81 * 10f64.to_radians().tan();
        let thrust_only = Vector3::new(0.0, 0.0, -9.81 / 10f64.to_radians().cos());
        let run = |aided: bool| {
            let mut e = Estimator::default();
            e.update(
                &CFG,
                &at_rest(&q, Vector3::zeros()),
                Some(Vector3::zeros()),
                0.0025,
            );
            for k in 1..(400 * 5) {
                let v = Vector3::new(0.0, lateral * k as f64 * 0.0025, 0.0);
                let s = SensorInputs {
                    accel: Some(thrust_only),
                    ..at_rest(&q, Vector3::zeros())
                };
                e.update(&CFG, &s, aided.then_some(v), 0.0025);
            }
            e.attitude().angle_to(&q).to_degrees()
        };
        assert!(run(true) < 0.01, "aided {}", run(true));
        assert!(
            run(false) > 5.0,
            "unaided drifts toward level: {}",
            run(false)
        );
    }

    #[test]
    fn wraps_to_minus_pi_pi() {
        assert!((wrap_pi(3.5) - (3.5 - std::f64::consts::TAU)).abs() < 1e-12);
        assert_eq!(wrap_pi(std::f64::consts::PI), std::f64::consts::PI);
        assert!((wrap_pi(-7.0) - (-7.0 + std::f64::consts::TAU)).abs() < 1e-12);
    }
}
