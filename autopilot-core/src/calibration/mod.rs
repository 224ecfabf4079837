//! Sensor calibration, as ArduPilot's AP_InertialSensor and AP_AccelCal do it: the corrections
//! applied to every sample before the navigation filter ([`ImuCorrection`]), the still-detector
//! the calibrations sample through ([`StillDetector`]), and the fits ([`accel`], [`imu`]; the compass's fit and correction in [`compass`]).
//!
//! Clock-free like the rest of the core: samples come with the vehicle's time. The MAVLink
//! side (the commands, the 6-position exchange, the texts) is `mav/calibration.rs`.

pub mod accel;
pub mod compass;
pub mod imu;

use crate::params::{Id, Params};
use crate::sensors::{Micros, SensorInputs};
use nalgebra::{UnitQuaternion, Vector3};

/// Standard gravity, m/s² (ArduPilot's GRAVITY_MSS): what a still accelerometer must read.
pub const GRAVITY: f64 = 9.80665;

/// The IMU corrections of the parameters (INS_GYROFFS_*, INS_ACCOFFS_*, INS_ACCSCAL_*,
/// AHRS_TRIM_*), applied as AP_InertialSensor applies them: gyro − offset; accel
/// (raw − offset)·scale per axis; then the board's level (AHRS trim) rotated out of both.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuCorrection {
    /// Gyro offsets, rad/s, sensor axes.
    pub gyro_offset: Vector3<f64>,
    /// Accelerometer offsets, m/s², sensor axes.
    pub accel_offset: Vector3<f64>,
    /// Accelerometer scale factors per axis.
    pub accel_scale: Vector3<f64>,
    /// The board's attitude on a level vehicle (roll, pitch from AHRS_TRIM_X/Y), board → vehicle.
    pub trim: UnitQuaternion<f64>,
    /// Nothing to correct (the defaults): samples pass bit-identical.
    identity: bool,
}

impl Default for ImuCorrection {
    fn default() -> Self {
        ImuCorrection {
            gyro_offset: Vector3::zeros(),
            accel_offset: Vector3::zeros(),
            accel_scale: Vector3::repeat(1.0),
            trim: UnitQuaternion::identity(),
            identity: true,
        }
    }
}

impl ImuCorrection {
    /// The corrections the parameters hold.
    pub fn from_params(p: &Params) -> ImuCorrection {
        let v = |x, y, z| Vector3::new(p.get(x), p.get(y), p.get(z));
        let gyro_offset = v(Id::InsGyroffsX, Id::InsGyroffsY, Id::InsGyroffsZ);
        let accel_offset = v(Id::InsAccoffsX, Id::InsAccoffsY, Id::InsAccoffsZ);
        let accel_scale = v(Id::InsAccscalX, Id::InsAccscalY, Id::InsAccscalZ);
        let (roll, pitch) = (p.get(Id::AhrsTrimX), p.get(Id::AhrsTrimY));
        let identity = gyro_offset == Vector3::zeros()
            && accel_offset == Vector3::zeros()
            && accel_scale == Vector3::repeat(1.0)
            && roll == 0.0
            && pitch == 0.0;
        ImuCorrection {
            gyro_offset,
            accel_offset,
            accel_scale,
            trim: UnitQuaternion::from_euler_angles(roll, pitch, 0.0),
            identity,
        }
    }

    /// A gyro sample in the vehicle's axes.
    pub fn gyro(&self, raw: Vector3<f64>) -> Vector3<f64> {
        self.trim * (raw - self.gyro_offset)
    }

    /// An accelerometer sample with offsets and scale applied, still in the board's axes (what
    /// the level calibration reads the board's tilt from).
    pub fn accel_board(&self, raw: Vector3<f64>) -> Vector3<f64> {
        (raw - self.accel_offset).component_mul(&self.accel_scale)
    }

    /// An accelerometer sample in the vehicle's axes.
    pub fn accel(&self, raw: Vector3<f64>) -> Vector3<f64> {
        self.trim * self.accel_board(raw)
    }

    /// This step's samples with the IMU corrected (the rest as given).
    pub fn apply(&self, s: &SensorInputs) -> SensorInputs {
        if self.identity {
            return *s;
        }
        SensorInputs {
            gyro: s.gyro.map(|g| self.gyro(g)),
            accel: s.accel.map(|a| self.accel(a)),
            ..*s
        }
    }
}

/// Length of one block of the still-detector, s.
pub const BLOCK_S: f64 = 0.25;
/// Blocks in the still-detector's window (1 s).
pub const BLOCKS: usize = 4;
/// Largest spread (1σ) of a still gyro axis within a block, rad/s (≈ 1.1 °/s).
const STILL_GYRO_SD: f64 = 0.02;
/// Largest change of the gyro mean between blocks, rad/s (ArduPilot's gyro convergence, 0.1 °/s,
/// on the mean of a block).
pub const GYRO_CONVERGE: f64 = 0.1 * std::f64::consts::PI / 180.0;
/// Largest rate a still (uncalibrated) gyro reads, rad/s (20 °/s): a steadier turn is motion.
const STILL_RATE_MAX: f64 = 0.35;
/// Largest spread (1σ) of a still accelerometer axis within a block, m/s².
const STILL_ACCEL_SD: f64 = 0.5;
/// Largest change of the accelerometer mean between blocks, m/s².
const STILL_ACCEL_STEP: f64 = 0.3;

/// Sums over one block of samples.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Block {
    n: u32,
    gyro: Vector3<f64>,
    gyro_sq: Vector3<f64>,
    accel: Vector3<f64>,
    accel_sq: Vector3<f64>,
}

impl Block {
    fn mean(&self) -> (Vector3<f64>, Vector3<f64>) {
        let n = f64::from(self.n.max(1));
        (self.gyro / n, self.accel / n)
    }

    fn sd(&self) -> (Vector3<f64>, Vector3<f64>) {
        let n = f64::from(self.n.max(1));
        let (g, a) = self.mean();
        let var = |sq: Vector3<f64>, m: Vector3<f64>| {
            (sq / n - m.component_mul(&m)).map(|v| v.max(0.0).sqrt())
        };
        (var(self.gyro_sq, g), var(self.accel_sq, a))
    }
}

/// Why the vehicle is not still.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Motion {
    /// Not a full window of samples yet.
    Settling,
    /// The gyro mean moved between blocks, or reads a turn: its largest change, rad/s.
    Gyro(f64),
    /// The accelerometer is shaking or changing: its largest spread or change, m/s².
    Accel(f64),
}

/// A still window: the raw means over it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StillWindow {
    /// Mean raw gyro, rad/s.
    pub gyro: Vector3<f64>,
    /// Mean raw accelerometer, m/s².
    pub accel: Vector3<f64>,
    /// When the window began.
    pub since: Micros,
    /// Samples in it.
    pub samples: u32,
}

/// Whether the vehicle has been still for the last second of raw IMU samples (blocks of
/// [`BLOCK_S`]: each calm, each mean close to the last), and the means over that second.
#[derive(Debug, Clone, Default)]
pub struct StillDetector {
    current: Block,
    started: Option<Micros>,
    /// Complete blocks, newest last, with their start times.
    done: Vec<(Micros, Block)>,
}

impl StillDetector {
    /// One step's raw samples (those without both gyro and accelerometer are skipped).
    pub fn sample(&mut self, now: Micros, s: &SensorInputs) {
        let (Some(g), Some(a)) = (s.gyro, s.accel) else {
            return;
        };
        if !(g.iter().all(|v| v.is_finite()) && a.iter().all(|v| v.is_finite())) {
            return;
        }
        let started = *self.started.get_or_insert(now);
        if now.secs_since(started) >= BLOCK_S && self.current.n > 0 {
            self.done.push((started, self.current));
            if self.done.len() > BLOCKS {
                self.done.remove(0);
            }
            self.current = Block::default();
            self.started = Some(now);
        }
        let b = &mut self.current;
        b.n += 1;
        b.gyro += g;
        b.gyro_sq += g.component_mul(&g);
        b.accel += a;
        b.accel_sq += a.component_mul(&a);
    }

    /// Forget the samples (a new position to sample from scratch).
    pub fn restart(&mut self) {
        *self = StillDetector::default();
    }

    /// The last second if the vehicle was still through it.
    pub fn still(&self) -> Result<StillWindow, Motion> {
        if self.done.len() < BLOCKS {
            return Err(Motion::Settling);
        }
        let mut prev: Option<(Vector3<f64>, Vector3<f64>)> = None;
        let mut total = Block::default();
        for (_, b) in &self.done {
            let (gm, am) = b.mean();
            let (gsd, asd) = b.sd();
            if gsd.max() > STILL_GYRO_SD {
                return Err(Motion::Gyro(gsd.max()));
            }
            if gm.norm() > STILL_RATE_MAX {
                return Err(Motion::Gyro(gm.norm()));
            }
            if asd.max() > STILL_ACCEL_SD {
                return Err(Motion::Accel(asd.max()));
            }
            if let Some((pg, pa)) = prev {
                let dg = (gm - pg).norm();
                if dg > GYRO_CONVERGE {
                    return Err(Motion::Gyro(dg));
                }
                let da = (am - pa).norm();
                if da > STILL_ACCEL_STEP {
                    return Err(Motion::Accel(da));
                }
            }
            prev = Some((gm, am));
            total.n += b.n;
            total.gyro += b.gyro;
            total.accel += b.accel;
        }
        let (gyro, accel) = total.mean();
        Ok(StillWindow {
            gyro,
            accel,
            since: self.done[0].0,
            samples: total.n,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(g: Vector3<f64>, a: Vector3<f64>) -> SensorInputs {
        SensorInputs {
            gyro: Some(g),
            accel: Some(a),
            ..SensorInputs::default()
        }
    }

    #[test]
    fn defaults_pass_samples_unchanged() {
        let c = ImuCorrection::from_params(&Params::default());
        let s = inputs(Vector3::new(0.1, -0.2, 0.3), Vector3::new(0.5, 0.1, -9.7));
        assert_eq!(c.apply(&s), s);
    }

    #[test]
    fn corrections_invert_offset_scale_and_tilt() {
        let mut p = Params::default();
        for (n, v) in [
            ("INS_GYROFFS_X", 0.02),
            ("INS_ACCOFFS_X", 0.4),
            ("INS_ACCOFFS_Z", -0.3),
            ("INS_ACCSCAL_Z", 1.02),
            ("AHRS_TRIM_X", 0.03),
        ] {
            p.set(n, v).unwrap();
        }
        let c = ImuCorrection::from_params(&p);
        // A level vehicle whose board is rolled 0.03 rad: the board reads gravity tilted.
        let board = UnitQuaternion::from_euler_angles(0.03, 0.0, 0.0);
        let f = board.inverse() * Vector3::new(0.0, 0.0, -GRAVITY);
        let raw = Vector3::new(f.x + 0.4, f.y, f.z / 1.02 - 0.3);
        let out = c.accel(raw);
        assert!(
            (out - Vector3::new(0.0, 0.0, -GRAVITY)).norm() < 1e-9,
            "{out}"
        );
        assert!((c.gyro(Vector3::new(0.02, 0.0, 0.0))).norm() < 1e-12);
    }

    #[test]
    fn still_needs_a_calm_second_and_refuses_a_turn() {
        let mut d = StillDetector::default();
        let a = Vector3::new(0.0, 0.0, -GRAVITY);
        // 1.25 s: four complete blocks.
        for k in 0..500 {
            d.sample(Micros(k * 2500), &inputs(Vector3::new(0.01, 0.0, 0.0), a));
        }
        let w = d.still().expect("still");
        assert!((w.gyro.x - 0.01).abs() < 1e-12);
        let mut spin = StillDetector::default();
        for k in 0..600 {
            spin.sample(Micros(k * 2500), &inputs(Vector3::new(0.0, 0.0, 0.5), a));
        }
        assert!(matches!(spin.still(), Err(Motion::Gyro(_))));
    }
}
