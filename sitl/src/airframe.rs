//! The airframe: every physical constant of the vehicle, read from a TOML file (docs/design.md §8).
//!
//! Each value in the file is written as `{ value = …, unit = "…", source = "…" }` so the file
//! says where every number comes from (Table I, derived, or assumed and why). Loading checks
//! the unit against the one this code expects and the value against a plausible range; a bad
//! file fails naming the file, the line, the key and the reason.

use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use serde::Deserialize;
use toml::Spanned;

/// The default airframe: the paper's quad with the consistent constant set.
pub const DEFAULT_AIRFRAME_TOML: &str = include_str!("../../airframes/paper-quad.toml");

/// Why an airframe file was refused.
#[derive(Debug, thiserror::Error)]
pub enum AirframeError {
    /// The file could not be read.
    #[error("{file}: cannot read airframe")]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// TOML syntax or shape error (toml's message carries the line and column).
    #[error("{file}: {message}")]
    Syntax {
        /// The file.
        file: PathBuf,
        /// toml's message.
        message: String,
    },
    /// A value with the wrong unit or outside its range.
    #[error("{file}:{line}: key `{key}`: {reason}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// 1-based line of the value.
        line: usize,
        /// Dotted key path.
        key: String,
        /// What is wrong.
        reason: String,
    },
}

/// Rotation sense of a propeller seen from above.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Spin {
    /// Counter-clockwise seen from above: its drag reaction yaws the body clockwise (+z FRD).
    Ccw,
    /// Clockwise seen from above.
    Cw,
}

impl Spin {
    /// +1 for CCW, −1 for CW: the sign of the rotor's reaction torque about body +z (down).
    pub fn reaction_sign(self) -> f64 {
        match self {
            Spin::Ccw => 1.0,
            Spin::Cw => -1.0,
        }
    }
}

/// One motor: which servo channel drives it, where it sits and how it spins.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorMount {
    /// Servo channel, 1-based (ArduPilot numbering).
    pub channel: usize,
    /// Rotor hub position relative to the centre of gravity, body FRD, m.
    pub position: Vector3<f64>,
    /// Rotation sense.
    pub spin: Spin,
}

/// Rotor aerodynamics and inertia.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rotor {
    /// Thrust coefficient kT, N s²/rad² (thrust = kT Ω²).
    pub k_thrust: f64,
    /// Drag-torque coefficient kQ, N m s²/rad² (reaction torque = kQ Ω²).
    pub k_torque: f64,
    /// Rotor + bell inertia about its axis J_TP, kg m².
    pub inertia: f64,
}

/// Motor + ESC: the static PWM→Ω² line (eq. 16) and the first-order lag (eq. 21).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motor {
    /// Time constant tau_m, s.
    pub tau: f64,
    /// Lowest PWM the ESC accepts, µs.
    pub pwm_min: f64,
    /// Highest PWM the ESC accepts, µs.
    pub pwm_max: f64,
    /// Below this PWM the motor is stopped, µs.
    pub pwm_start: f64,
    /// a_Ω of eq. (16), (rad/s)² per µs.
    pub omega_sq_slope: f64,
    /// b_Ω of eq. (16), (rad/s)².
    pub omega_sq_offset: f64,
    /// Highest rotor speed, rad/s.
    pub omega_max: f64,
}

/// Flight battery: Li-Po cells in series (the open-circuit voltage curve is
/// [`crate::battery::LIPO_OCV`]), an ohmic resistance and one RC polarisation branch per cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryPack {
    /// Cells in series (a whole number).
    pub cells: f64,
    /// Capacity, A h.
    pub capacity_ah: f64,
    /// Ohmic internal resistance of one cell (with its share of the wiring), Ω.
    pub cell_resistance: f64,
    /// Polarisation resistance of one cell (the slow part of the sag), Ω.
    pub polarisation_resistance: f64,
    /// Time constant of the polarisation branch, s (0: no polarisation).
    pub polarisation_time: f64,
    /// Electrical-to-shaft efficiency of motor + ESC, 0..1.
    pub efficiency: f64,
    /// Current of everything but the motors, A.
    pub avionics_current: f64,
}

/// One noisy channel (gyro, accelerometer, …): white noise, initial bias, bias random walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseModel {
    /// White noise, 1σ per sample.
    pub noise: f64,
    /// Initial bias, 1σ (drawn once per run from the seed).
    pub bias: f64,
    /// Bias random walk, per √s.
    pub bias_walk: f64,
}

/// The sensor suite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSuite {
    /// Gyro, rad/s.
    pub gyro: NoiseModel,
    /// Accelerometer, m/s².
    pub accel: NoiseModel,
    /// IMU sample rate, Hz.
    pub imu_rate: f64,
    /// Gyro, accelerometer errors and mounting a calibration finds (all zero / one by default).
    pub imu_errors: ImuErrors,
    /// Earth field at the flying site, NED, gauss.
    pub mag_field: Vector3<f64>,
    /// Magnetometer white noise, gauss.
    pub mag_noise: f64,
    /// Magnetometer rate, Hz.
    pub mag_rate: f64,
    /// Magnetometer errors (hard and soft iron), as ArduPilot SITL's SIM_MAG1_OFS/DIA/ODI.
    pub mag_errors: MagErrors,
    /// Barometer white noise, Pa.
    pub baro_noise: f64,
    /// Barometer rate, Hz.
    pub baro_rate: f64,
    /// Altitude of the home point above mean sea level, m (what the barometer reads).
    pub home_altitude: f64,
    /// GPS receiver.
    pub gps: GpsModel,
}

/// A magnetometer's hard- and soft-iron errors, ArduPilot SITL's model (AP_Compass_SITL): the
/// sensor reads M⁻¹ · field − offsets (mGauss), M the symmetric matrix of the diagonals and
/// off-diagonals (xy, xz, yz), so the autopilot's correction with the same values
/// (COMPASS_OFS/DIA/ODI, ArduPilot SITL's SIM_MAG1_OFS/DIA/ODI) undoes them: one type for
/// both. The default (no errors) reads the field as it is.
pub use autopilot_core::calibration::compass::Correction as MagErrors;

/// The IMU's fixed errors (the calibrations' work): a gyro offset, an accelerometer offset and
/// scale per axis, and a mounting misalignment. The sensor reads, in its own axes,
/// `gyro = Rᵀ·ω + gyro_offset` and `accel = accel_scale ⊙ (Rᵀ·f) + accel_offset`, R the
/// sensor→body rotation of `misalignment` (roll, pitch, yaw).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuErrors {
    /// Gyro offset, rad/s.
    pub gyro_offset: Vector3<f64>,
    /// Accelerometer offset, m/s².
    pub accel_offset: Vector3<f64>,
    /// Accelerometer scale error per axis (1: none).
    pub accel_scale: Vector3<f64>,
    /// Mounting misalignment of the IMU, roll, pitch, yaw, rad.
    pub misalignment: Vector3<f64>,
}

impl Default for ImuErrors {
    fn default() -> Self {
        ImuErrors {
            gyro_offset: Vector3::zeros(),
            accel_offset: Vector3::zeros(),
            accel_scale: Vector3::repeat(1.0),
            misalignment: Vector3::zeros(),
        }
    }
}

impl ImuErrors {
    /// No error at all: samples pass untouched.
    pub fn is_none(&self) -> bool {
        *self == ImuErrors::default()
    }
}

/// A GPS receiver (u-blox M8/M9-like): rate, latency, cold start, error model, constellation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsModel {
    /// Navigation rate, Hz.
    pub rate: f64,
    /// Measurement to output, s.
    pub delay: f64,
    /// Time to the first fix, s.
    pub cold_start: f64,
    /// Gauss-Markov horizontal error, σ per axis, m.
    pub horizontal_walk: f64,
    /// Gauss-Markov vertical error, σ, m.
    pub vertical_walk: f64,
    /// Correlation time of the walk, s.
    pub walk_tau: f64,
    /// White horizontal position noise per axis, m.
    pub horizontal_noise: f64,
    /// White vertical position noise, m.
    pub vertical_noise: f64,
    /// White velocity noise per axis, m/s.
    pub velocity_noise: f64,
    /// Satellites used with a clear sky.
    pub satellites: u8,
    /// HDOP with a clear sky.
    pub hdop: f64,
    /// VDOP with a clear sky.
    pub vdop: f64,
}

/// The 3-DOF test bench of Fig. 5: position fixed, rotation free about a pivot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bench {
    /// Centre of gravity relative to the pivot, body FRD, m (+z: CoG below the pivot).
    pub cg_offset: Vector3<f64>,
    /// Viscous friction per body axis, N m s/rad.
    pub viscous: Vector3<f64>,
    /// Coulomb friction per body axis, N m.
    pub coulomb: Vector3<f64>,
    /// Rate below which Coulomb friction is smoothed (tanh), rad/s.
    pub coulomb_smoothing: f64,
    /// Height of the pivot above the ground, m.
    pub pivot_height: f64,
}

/// Every physical constant of the vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Airframe {
    /// Human name.
    pub name: String,
    /// Mass, kg.
    pub mass: f64,
    /// Gravity, m/s².
    pub gravity: f64,
    /// Principal inertia (Ixx, Iyy, Izz), kg m².
    pub inertia: Vector3<f64>,
    /// Drag area Cd·A per body axis, m².
    pub drag_area: Vector3<f64>,
    /// Air density, kg/m³.
    pub air_density: f64,
    /// Centre-to-motor distance l, m.
    pub arm_length: f64,
    /// Rotor constants (all rotors alike).
    pub rotor: Rotor,
    /// Motor constants (all motors alike).
    pub motor: Motor,
    /// Motor mounts in servo-channel order (index 0 is channel 1).
    pub motors: Vec<MotorMount>,
    /// Battery.
    pub battery: BatteryPack,
    /// Sensors.
    pub sensors: SensorSuite,
    /// Test bench.
    pub bench: Bench,
}

impl Airframe {
    /// The paper's quad with the consistent constants (airframes/paper-quad.toml).
    pub fn default_quad() -> Self {
        Self::parse(
            DEFAULT_AIRFRAME_TOML,
            Path::new("airframes/paper-quad.toml"),
        )
        .expect("the shipped default airframe is valid")
    }

    /// Reads and validates an airframe file.
    pub fn load(path: &Path) -> Result<Self, AirframeError> {
        let text = std::fs::read_to_string(path).map_err(|source| AirframeError::Io {
            file: path.to_owned(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// Parses and validates airframe TOML; `file` names it in errors.
    pub fn parse(text: &str, file: &Path) -> Result<Self, AirframeError> {
        let raw: RawAirframe = toml::from_str(text).map_err(|e| AirframeError::Syntax {
            file: file.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        let v = Validator { text, file };
        raw.validate(&v)
    }

    /// Weight, N.
    pub fn weight(&self) -> f64 {
        self.mass * self.gravity
    }

    /// Rotor speed at which the rotors together carry the weight, rad/s.
    pub fn hover_omega(&self) -> f64 {
        (self.weight() / (self.motors.len() as f64 * self.rotor.k_thrust)).sqrt()
    }

    /// Steady rotor speed for a PWM (eq. 16, clamped; 0 below the start PWM), rad/s.
    pub fn omega_for_pwm(&self, pwm_us: f64) -> f64 {
        let m = &self.motor;
        if pwm_us.is_nan() || pwm_us < m.pwm_start {
            return 0.0;
        }
        let pwm = pwm_us.min(m.pwm_max);
        let omega_sq = (m.omega_sq_slope * pwm - m.omega_sq_offset).max(0.0); // eq. (16)
        omega_sq.sqrt().min(m.omega_max)
    }

    /// PWM whose steady rotor speed is `omega` (inverse of eq. 16), µs.
    pub fn pwm_for_omega(&self, omega: f64) -> f64 {
        (omega * omega + self.motor.omega_sq_offset) / self.motor.omega_sq_slope
    }

    /// PWM at which equal motors hover, µs.
    pub fn hover_pwm(&self) -> f64 {
        self.pwm_for_omega(self.hover_omega())
    }
}

/// `{ value, unit, source }` as written in the file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Quantity {
    value: toml::Value,
    unit: String,
    #[allow(dead_code)] // documentation for humans; required so every value names its origin
    source: String,
}

type Q = Spanned<Quantity>;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAirframe {
    name: String,
    body: RawBody,
    rotor: RawRotor,
    motor: RawMotor,
    motors: Vec<Spanned<RawMount>>,
    battery: RawBattery,
    sensors: RawSensors,
    bench: RawBench,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBody {
    mass: Q,
    gravity: Q,
    ixx: Q,
    iyy: Q,
    izz: Q,
    drag_area: Q,
    air_density: Q,
    arm_length: Q,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRotor {
    k_thrust: Q,
    k_torque: Q,
    inertia: Q,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotor {
    tau: Q,
    pwm_min: Q,
    pwm_max: Q,
    pwm_start: Q,
    omega_sq_slope: Q,
    omega_sq_offset: Q,
    omega_max: Q,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMount {
    channel: usize,
    angle: Q,
    spin: Spin,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBattery {
    cells: Q,
    capacity: Q,
    cell_resistance: Q,
    polarisation_resistance: Q,
    polarisation_time: Q,
    efficiency: Q,
    avionics_current: Q,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNoise {
    noise: Q,
    bias: Q,
    bias_walk: Q,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSensors {
    gyro: RawNoise,
    accel: RawNoise,
    imu_rate: Q,
    /// Optional IMU errors (ImuErrors); absent: none.
    #[serde(default)]
    gyro_offset: Option<Q>,
    #[serde(default)]
    accel_offset: Option<Q>,
    #[serde(default)]
    accel_scale: Option<Q>,
    #[serde(default)]
    imu_misalignment: Option<Q>,
    mag_field: Q,
    mag_noise: Q,
    mag_rate: Q,
    /// Optional: no errors when left out.
    mag_offsets: Option<Q>,
    mag_diagonals: Option<Q>,
    mag_offdiagonals: Option<Q>,
    baro_noise: Q,
    baro_rate: Q,
    home_altitude: Q,
    gps: RawGps,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGps {
    rate: Q,
    delay: Q,
    cold_start: Q,
    horizontal_walk: Q,
    vertical_walk: Q,
    walk_tau: Q,
    horizontal_noise: Q,
    vertical_noise: Q,
    velocity_noise: Q,
    satellites: Q,
    hdop: Q,
    vdop: Q,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBench {
    cg_offset: Q,
    viscous: Q,
    coulomb: Q,
    coulomb_smoothing: Q,
    pivot_height: Q,
}

/// Checks units and ranges and turns spans into line numbers.
struct Validator<'a> {
    text: &'a str,
    file: &'a Path,
}

impl Validator<'_> {
    fn error(&self, span_start: usize, key: &str, reason: String) -> AirframeError {
        let line = self.text[..span_start.min(self.text.len())]
            .bytes()
            .filter(|&b| b == b'\n')
            .count()
            + 1;
        AirframeError::Invalid {
            file: self.file.to_owned(),
            line,
            key: key.to_owned(),
            reason,
        }
    }

    fn unit(&self, q: &Q, key: &str, unit: &str) -> Result<(), AirframeError> {
        if q.get_ref().unit != unit {
            return Err(self.error(
                q.span().start,
                key,
                format!("unit must be \"{unit}\", found \"{}\"", q.get_ref().unit),
            ));
        }
        Ok(())
    }

    fn check_range(
        &self,
        q: &Q,
        key: &str,
        x: f64,
        range: &RangeInclusive<f64>,
    ) -> Result<f64, AirframeError> {
        if !x.is_finite() || !range.contains(&x) {
            return Err(self.error(
                q.span().start,
                key,
                format!(
                    "{x} is outside the plausible range {}..={} {}",
                    range.start(),
                    range.end(),
                    q.get_ref().unit
                ),
            ));
        }
        Ok(x)
    }

    fn number(&self, q: &Q, key: &str) -> Result<f64, AirframeError> {
        match &q.get_ref().value {
            toml::Value::Float(x) => Ok(*x),
            toml::Value::Integer(i) => Ok(*i as f64),
            other => Err(self.error(
                q.span().start,
                key,
                format!("value must be a number, found {}", other.type_str()),
            )),
        }
    }

    /// A scalar with the given unit inside `range`.
    fn scalar(
        &self,
        q: &Q,
        key: &str,
        unit: &str,
        range: RangeInclusive<f64>,
    ) -> Result<f64, AirframeError> {
        self.unit(q, key, unit)?;
        let x = self.number(q, key)?;
        self.check_range(q, key, x, &range)
    }

    /// A 3-vector with the given unit, every component inside `range`.
    fn vector(
        &self,
        q: &Q,
        key: &str,
        unit: &str,
        range: RangeInclusive<f64>,
    ) -> Result<Vector3<f64>, AirframeError> {
        self.unit(q, key, unit)?;
        let items = match &q.get_ref().value {
            toml::Value::Array(a) if a.len() == 3 => a,
            _ => {
                return Err(self.error(
                    q.span().start,
                    key,
                    "value must be an array of 3 numbers".into(),
                ));
            }
        };
        let mut v = Vector3::zeros();
        for (i, item) in items.iter().enumerate() {
            let x = match item {
                toml::Value::Float(x) => *x,
                toml::Value::Integer(n) => *n as f64,
                _ => {
                    return Err(self.error(
                        q.span().start,
                        key,
                        "value must be an array of 3 numbers".into(),
                    ));
                }
            };
            v[i] = self.check_range(q, key, x, &range)?;
        }
        Ok(v)
    }

    fn noise(&self, raw: &RawNoise, key: &str, unit: &str) -> Result<NoiseModel, AirframeError> {
        Ok(NoiseModel {
            noise: self.scalar(&raw.noise, &format!("{key}.noise"), unit, 0.0..=10.0)?,
            bias: self.scalar(&raw.bias, &format!("{key}.bias"), unit, 0.0..=10.0)?,
            bias_walk: self.scalar(
                &raw.bias_walk,
                &format!("{key}.bias_walk"),
                &format!("{unit}/sqrt(s)"),
                0.0..=1.0,
            )?,
        })
    }
}

impl Validator<'_> {
    fn gps(&self, g: &RawGps) -> Result<GpsModel, AirframeError> {
        let k = |name: &str| format!("sensors.gps.{name}");
        let model = GpsModel {
            rate: self.scalar(&g.rate, &k("rate"), "Hz", 1.0..=25.0)?,
            delay: self.scalar(&g.delay, &k("delay"), "s", 0.0..=1.0)?,
            cold_start: self.scalar(&g.cold_start, &k("cold_start"), "s", 0.0..=600.0)?,
            horizontal_walk: self.scalar(
                &g.horizontal_walk,
                &k("horizontal_walk"),
                "m",
                0.0..=100.0,
            )?,
            vertical_walk: self.scalar(&g.vertical_walk, &k("vertical_walk"), "m", 0.0..=100.0)?,
            walk_tau: self.scalar(&g.walk_tau, &k("walk_tau"), "s", 0.1..=10_000.0)?,
            horizontal_noise: self.scalar(
                &g.horizontal_noise,
                &k("horizontal_noise"),
                "m",
                0.0..=100.0,
            )?,
            vertical_noise: self.scalar(
                &g.vertical_noise,
                &k("vertical_noise"),
                "m",
                0.0..=100.0,
            )?,
            velocity_noise: self.scalar(
                &g.velocity_noise,
                &k("velocity_noise"),
                "m/s",
                0.0..=10.0,
            )?,
            satellites: self
                .scalar(&g.satellites, &k("satellites"), "1", 4.0..=64.0)?
                .round() as u8,
            hdop: self.scalar(&g.hdop, &k("hdop"), "1", 0.5..=10.0)?,
            vdop: self.scalar(&g.vdop, &k("vdop"), "1", 0.5..=10.0)?,
        };
        Ok(model)
    }
}

impl RawAirframe {
    /// The airframe, every value checked against its range; the first bad one is the error
    /// (in file order: body, motor, motors, then the rest as the struct lists them).
    fn validate(&self, v: &Validator) -> Result<Airframe, AirframeError> {
        let b = &self.body;
        let arm_length = v.scalar(&b.arm_length, "body.arm_length", "m", 0.01..=5.0)?;
        let motor = v.motor(&self.motor)?;
        let motors = v.motors(&self.motors, arm_length)?;
        Ok(Airframe {
            name: self.name.clone(),
            mass: v.scalar(&b.mass, "body.mass", "kg", 0.01..=100.0)?,
            gravity: v.scalar(&b.gravity, "body.gravity", "m/s^2", 0.0..=30.0)?,
            inertia: Vector3::new(
                v.scalar(&b.ixx, "body.ixx", "kg m^2", 1e-6..=10.0)?,
                v.scalar(&b.iyy, "body.iyy", "kg m^2", 1e-6..=10.0)?,
                v.scalar(&b.izz, "body.izz", "kg m^2", 1e-6..=10.0)?,
            ),
            drag_area: v.vector(&b.drag_area, "body.drag_area", "m^2", 0.0..=10.0)?,
            air_density: v.scalar(&b.air_density, "body.air_density", "kg/m^3", 0.0..=2.0)?,
            arm_length,
            rotor: v.rotor(&self.rotor)?,
            motor,
            motors,
            battery: v.battery(&self.battery)?,
            sensors: v.sensors(&self.sensors)?,
            bench: v.bench(&self.bench)?,
        })
    }
}

impl Validator<'_> {
    fn motor(&self, m: &RawMotor) -> Result<Motor, AirframeError> {
        let motor = Motor {
            tau: self.scalar(&m.tau, "motor.tau", "s", 0.001..=5.0)?,
            pwm_min: self.scalar(&m.pwm_min, "motor.pwm_min", "us", 500.0..=1500.0)?,
            pwm_max: self.scalar(&m.pwm_max, "motor.pwm_max", "us", 1500.0..=2500.0)?,
            pwm_start: self.scalar(&m.pwm_start, "motor.pwm_start", "us", 500.0..=2000.0)?,
            omega_sq_slope: self.scalar(
                &m.omega_sq_slope,
                "motor.omega_sq_slope",
                "(rad/s)^2/us",
                1e-3..=1e6,
            )?,
            omega_sq_offset: self.scalar(
                &m.omega_sq_offset,
                "motor.omega_sq_offset",
                "(rad/s)^2",
                -1e9..=1e9,
            )?,
            omega_max: self.scalar(&m.omega_max, "motor.omega_max", "rad/s", 1.0..=1e5)?,
        };
        if motor.pwm_start < motor.pwm_min || motor.pwm_start >= motor.pwm_max {
            return Err(self.error(
                m.pwm_start.span().start,
                "motor.pwm_start",
                "must lie in [pwm_min, pwm_max)".into(),
            ));
        }
        Ok(motor)
    }

    /// The four mounts, listed in channel order, on arms of `arm_length`.
    fn motors(
        &self,
        mounts: &[Spanned<RawMount>],
        arm_length: f64,
    ) -> Result<Vec<MotorMount>, AirframeError> {
        let mut motors = Vec::with_capacity(mounts.len());
        for (i, mount) in mounts.iter().enumerate() {
            let key = format!("motors[{i}]");
            let r = mount.get_ref();
            let expected = i + 1;
            if r.channel != expected {
                return Err(self.error(
                    mount.span().start,
                    &format!("{key}.channel"),
                    format!(
                        "motors must be listed in channel order: expected {expected}, found {}",
                        r.channel
                    ),
                ));
            }
            // Angle from the nose, positive toward the right (clockwise seen from above).
            let angle = self
                .scalar(&r.angle, &format!("{key}.angle"), "deg", -360.0..=360.0)?
                .to_radians();
            motors.push(MotorMount {
                channel: r.channel,
                position: Vector3::new(arm_length * angle.cos(), arm_length * angle.sin(), 0.0),
                spin: r.spin,
            });
        }
        if motors.len() != 4 {
            return Err(self.error(
                0,
                "motors",
                format!("a quadcopter has 4 motors, found {}", motors.len()),
            ));
        }
        Ok(motors)
    }

    fn rotor(&self, r: &RawRotor) -> Result<Rotor, AirframeError> {
        Ok(Rotor {
            k_thrust: self.scalar(&r.k_thrust, "rotor.k_thrust", "N s^2/rad^2", 1e-9..=1e-2)?,
            k_torque: self.scalar(&r.k_torque, "rotor.k_torque", "N m s^2/rad^2", 0.0..=1e-3)?,
            inertia: self.scalar(&r.inertia, "rotor.inertia", "kg m^2", 0.0..=1.0)?,
        })
    }

    fn battery(&self, bat: &RawBattery) -> Result<BatteryPack, AirframeError> {
        // 16S at most: a full pack stays inside the physics link's 0-100 V battery range.
        let cells = self.scalar(&bat.cells, "battery.cells", "1", 1.0..=16.0)?;
        if cells.fract() != 0.0 {
            return Err(self.error(
                bat.cells.span().start,
                "battery.cells",
                format!("cells must be a whole number, found {cells}"),
            ));
        }
        Ok(BatteryPack {
            cells,
            capacity_ah: self.scalar(&bat.capacity, "battery.capacity", "Ah", 0.01..=100.0)?,
            cell_resistance: self.scalar(
                &bat.cell_resistance,
                "battery.cell_resistance",
                "ohm",
                0.0..=1.0,
            )?,
            polarisation_resistance: self.scalar(
                &bat.polarisation_resistance,
                "battery.polarisation_resistance",
                "ohm",
                0.0..=1.0,
            )?,
            polarisation_time: self.scalar(
                &bat.polarisation_time,
                "battery.polarisation_time",
                "s",
                0.0..=3600.0,
            )?,
            efficiency: self.scalar(&bat.efficiency, "battery.efficiency", "1", 0.05..=1.0)?,
            avionics_current: self.scalar(
                &bat.avionics_current,
                "battery.avionics_current",
                "A",
                0.0..=100.0,
            )?,
        })
    }

    fn sensors(&self, s: &RawSensors) -> Result<SensorSuite, AirframeError> {
        Ok(SensorSuite {
            gyro: self.noise(&s.gyro, "sensors.gyro", "rad/s")?,
            accel: self.noise(&s.accel, "sensors.accel", "m/s^2")?,
            imu_rate: self.scalar(&s.imu_rate, "sensors.imu_rate", "Hz", 1.0..=100_000.0)?,
            imu_errors: self.imu_errors(s)?,
            mag_field: self.vector(&s.mag_field, "sensors.mag_field", "gauss", -2.0..=2.0)?,
            mag_noise: self.scalar(&s.mag_noise, "sensors.mag_noise", "gauss", 0.0..=1.0)?,
            mag_rate: self.scalar(&s.mag_rate, "sensors.mag_rate", "Hz", 0.1..=10_000.0)?,
            mag_errors: self.mag_errors(s)?,
            baro_noise: self.scalar(&s.baro_noise, "sensors.baro_noise", "Pa", 0.0..=1000.0)?,
            baro_rate: self.scalar(&s.baro_rate, "sensors.baro_rate", "Hz", 0.1..=10_000.0)?,
            home_altitude: self.scalar(
                &s.home_altitude,
                "sensors.home_altitude",
                "m",
                -500.0..=9000.0,
            )?,
            gps: self.gps(&s.gps)?,
        })
    }

    /// The magnetometer's errors; each part optional, the matrix must be invertible.
    fn mag_errors(&self, s: &RawSensors) -> Result<MagErrors, AirframeError> {
        let mut e = MagErrors::default();
        if let Some(q) = &s.mag_offsets {
            e.offsets = self.vector(q, "sensors.mag_offsets", "mGauss", -3000.0..=3000.0)?;
        }
        if let Some(q) = &s.mag_diagonals {
            e.diagonals = self.vector(q, "sensors.mag_diagonals", "1", 0.0..=5.0)?;
        }
        if let Some(q) = &s.mag_offdiagonals {
            e.offdiagonals = self.vector(q, "sensors.mag_offdiagonals", "1", -1.0..=1.0)?;
        }
        if e.matrix().determinant().abs() < 1e-6 {
            let q = s.mag_offdiagonals.as_ref().or(s.mag_diagonals.as_ref());
            return Err(self.error(
                q.map_or(0, |q| q.span().start),
                "sensors.mag_diagonals",
                "the soft-iron matrix of mag_diagonals and mag_offdiagonals is singular".into(),
            ));
        }
        Ok(e)
    }

    fn imu_errors(&self, s: &RawSensors) -> Result<ImuErrors, AirframeError> {
        let mut e = ImuErrors::default();
        if let Some(q) = &s.gyro_offset {
            e.gyro_offset = self.vector(q, "sensors.gyro_offset", "rad/s", -0.5..=0.5)?;
        }
        if let Some(q) = &s.accel_offset {
            e.accel_offset = self.vector(q, "sensors.accel_offset", "m/s^2", -3.0..=3.0)?;
        }
        if let Some(q) = &s.accel_scale {
            e.accel_scale = self.vector(q, "sensors.accel_scale", "1", 0.85..=1.15)?;
        }
        if let Some(q) = &s.imu_misalignment {
            let deg = self.vector(q, "sensors.imu_misalignment", "deg", -10.0..=10.0)?;
            e.misalignment = deg.map(f64::to_radians);
        }
        Ok(e)
    }

    fn bench(&self, bench: &RawBench) -> Result<Bench, AirframeError> {
        Ok(Bench {
            cg_offset: self.vector(&bench.cg_offset, "bench.cg_offset", "m", -1.0..=1.0)?,
            viscous: self.vector(&bench.viscous, "bench.viscous", "N m s/rad", 0.0..=100.0)?,
            coulomb: self.vector(&bench.coulomb, "bench.coulomb", "N m", 0.0..=100.0)?,
            coulomb_smoothing: self.scalar(
                &bench.coulomb_smoothing,
                "bench.coulomb_smoothing",
                "rad/s",
                1e-6..=10.0,
            )?,
            pivot_height: self.scalar(
                &bench.pivot_height,
                "bench.pivot_height",
                "m",
                0.0..=100.0,
            )?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn imu_errors_are_read_and_checked_with_their_line() {
        let text = DEFAULT_AIRFRAME_TOML.replace(
            "imu_rate = {",
            "accel_offset = { value = [0.5, -0.4, 0.3], unit = \"m/s^2\", source = \"test\" }\n\
             imu_misalignment = { value = [2.0, -1.0, 0.0], unit = \"deg\", source = \"test\" }\n\
             imu_rate = {",
        );
        let a = Airframe::parse(&text, Path::new("t.toml")).unwrap();
        let e = a.sensors.imu_errors;
        assert_eq!(e.accel_offset, Vector3::new(0.5, -0.4, 0.3));
        assert!((e.misalignment.x - 2.0f64.to_radians()).abs() < 1e-12);
        assert_eq!(e.accel_scale, Vector3::repeat(1.0));
        assert!(Airframe::default_quad().sensors.imu_errors.is_none());
        let bad = DEFAULT_AIRFRAME_TOML.replace(
            "imu_rate = {",
            "accel_scale = { value = [1.0, 2.0, 1.0], unit = \"1\", source = \"test\" }\nimu_rate = {",
        );
        let err = Airframe::parse(&bad, Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("t.toml") && err.contains("sensors.accel_scale"),
            "{err}"
        );
    }

    #[test]
    fn default_airframe_hovers_where_the_notes_say() {
        let a = Airframe::default_quad();
        // docs/design.md §8: hover ≈ 456 rad/s, ≈ 1370 µs.
        assert!((a.hover_omega() - 456.9).abs() < 1.0, "{}", a.hover_omega());
        assert!((a.hover_pwm() - 1371.5).abs() < 1.0, "{}", a.hover_pwm());
        assert_eq!(a.omega_for_pwm(1049.0), 0.0);
        assert!((a.omega_for_pwm(2000.0) - 750.0).abs() < 1e-9);
        assert!((a.omega_for_pwm(a.hover_pwm()) - a.hover_omega()).abs() < 1e-9);
    }

    #[test]
    fn magnetometer_errors_are_optional_and_checked_with_file_and_line() {
        assert_eq!(
            Airframe::default_quad().sensors.mag_errors,
            MagErrors::default()
        );
        let rate = "mag_rate = { value = 100.0, unit = \"Hz\", source = \"assumed\" }";
        let a = with(
            rate,
            &format!(
                "{rate}\nmag_offsets = {{ value = [150, -220, 120], unit = \"mGauss\", source = \"test\" }}\n\
                 mag_diagonals = {{ value = [1.05, 0.95, 1.0], unit = \"1\", source = \"test\" }}\n\
                 mag_offdiagonals = {{ value = [0.03, 0.0, -0.02], unit = \"1\", source = \"test\" }}"
            ),
        )
        .unwrap();
        let e = a.sensors.mag_errors;
        assert_eq!(e.offsets, Vector3::new(150.0, -220.0, 120.0));
        assert_eq!(e.matrix()[(0, 1)], 0.03);
        let bad = with(
            rate,
            &format!("{rate}\nmag_offsets = {{ value = [150, -220, 5000], unit = \"mGauss\", source = \"test\" }}"),
        )
        .unwrap_err()
        .to_string();
        let line = line_of("mag_rate =") + 1;
        assert!(
            bad.starts_with(&format!(
                "bad.toml:{line}: key `sensors.mag_offsets`: 5000 is outside"
            )),
            "{bad}"
        );
        let singular = with(
            rate,
            &format!("{rate}\nmag_offdiagonals = {{ value = [1, 0, 0], unit = \"1\", source = \"test\" }}\n\
                      mag_diagonals = {{ value = [1, 1, 1], unit = \"1\", source = \"test\" }}"),
        )
        .unwrap_err()
        .to_string();
        assert!(singular.contains("singular"), "{singular}");
    }

    #[test]
    fn shipped_variants_load() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../airframes");
        let literal = Airframe::load(&dir.join("paper-quad-literal-inertia.toml")).unwrap();
        assert_eq!(literal.inertia.y, 28.37e-3);
        let fast = Airframe::load(&dir.join("paper-quad-tau50ms.toml")).unwrap();
        assert_eq!(fast.motor.tau, 0.05);
    }

    fn with(replace: &str, by: &str) -> Result<Airframe, AirframeError> {
        assert!(DEFAULT_AIRFRAME_TOML.contains(replace), "{replace}");
        let text = DEFAULT_AIRFRAME_TOML.replacen(replace, by, 1);
        Airframe::parse(&text, Path::new("bad.toml"))
    }

    fn line_of(needle: &str) -> usize {
        DEFAULT_AIRFRAME_TOML
            .lines()
            .position(|l| l.contains(needle))
            .unwrap()
            + 1
    }

    #[test]
    fn wrong_unit_names_file_line_and_key() {
        let err = with("unit = \"kg\",", "unit = \"g\",")
            .unwrap_err()
            .to_string();
        let line = line_of("mass =");
        assert_eq!(
            err,
            format!("bad.toml:{line}: key `body.mass`: unit must be \"kg\", found \"g\"")
        );
    }

    #[test]
    fn the_pack_is_read_in_whole_cells() {
        let a = Airframe::default_quad();
        assert_eq!(a.battery.cells, 3.0);
        assert_eq!(a.battery.capacity_ah, 3.3);
        assert!((a.battery.cells * a.battery.cell_resistance - 0.03).abs() < 1e-12);
        let err = with("cells = { value = 3,", "cells = { value = 2.5,")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("battery.cells") && err.contains("whole"),
            "{err}"
        );
        assert!(with("cells = { value = 3,", "cells = { value = 30,").is_err());
    }

    #[test]
    fn out_of_range_value_is_refused() {
        let err = with("value = 0.26,", "value = -1.0,")
            .unwrap_err()
            .to_string();
        assert!(err.contains("key `motor.tau`"), "{err}");
        assert!(err.contains("outside the plausible range"), "{err}");
        assert!(
            err.starts_with(&format!("bad.toml:{}:", line_of("tau ="))),
            "{err}"
        );
    }

    #[test]
    fn missing_key_and_unknown_key_are_refused() {
        let err = with("[rotor]", "[rotor]\nblade_count = 2")
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown field `blade_count`"), "{err}");
        assert!(
            err.starts_with("bad.toml: TOML parse error at line"),
            "{err}"
        );
        let err = Airframe::parse("name = \"x\"", Path::new("short.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("missing field"), "{err}");
    }

    #[test]
    fn unreadable_file_names_the_file() {
        let err = Airframe::load(Path::new("/nonexistent/quad.toml"))
            .unwrap_err()
            .to_string();
        assert!(
            err.starts_with("/nonexistent/quad.toml: cannot read airframe"),
            "{err}"
        );
    }

    #[test]
    fn gps_receiver_is_read_with_its_units_and_ranges() {
        let gps = Airframe::default_quad().sensors.gps;
        assert_eq!((gps.rate, gps.delay, gps.cold_start), (5.0, 0.12, 3.0));
        assert!(gps.vertical_walk > gps.horizontal_walk);
        assert_eq!(gps.satellites, 14);
        let err = with(
            "rate = { value = 5.0, unit = \"Hz\"",
            "rate = { value = 50.0, unit = \"Hz\"",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("key `sensors.gps.rate`"), "{err}");
        assert!(err.contains("outside the plausible range"), "{err}");
        let err = with(
            "delay = { value = 0.12, unit = \"s\"",
            "delay = { value = 120, unit = \"ms\"",
        )
        .unwrap_err()
        .to_string();
        assert!(
            err.contains("key `sensors.gps.delay`: unit must be \"s\""),
            "{err}"
        );
    }
}
