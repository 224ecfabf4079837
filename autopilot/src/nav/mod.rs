//! The navigation filter: attitude, velocity and position (NED) from the IMU, barometer,
//! magnetometer and GPS — what the vehicle flies on and what it reports.
//!
//! Sans I/O like the rest of the core: [`NavFilter::update`] is stepped with the vehicle's time
//! and this step's samples, nothing else.
//!
//! Frames: NED about the [`NavFilter::origin`] (set at the first good GPS fix; before it, about
//! the boot position and the first barometer height). Height is up from that same datum:
//! `height = −position.z`.
//!
//! This first version is the complementary pair the vehicle had (Mahony attitude,
//! baro/accelerometer height) with the GPS passed through; the error-state Kalman filter
//! replaces its inside behind the same interface.

pub mod geo;

use crate::altitude::HeightEstimator;
use crate::estimator::{Estimator, EstimatorConfig, Health};
use crate::params::{Id, Params};
use crate::sensors::{GpsFixType, GpsSample, Micros, SensorInputs};
pub use geo::GeoPoint;
use nalgebra::{UnitQuaternion, Vector3};

/// The filter's tuning, from the parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavConfig {
    /// Attitude complementary filter gains.
    pub attitude: EstimatorConfig,
    /// Baro/accelerometer height filter time constant, s.
    pub height_tc: f64,
    /// Least satellites for a fix the filter uses.
    pub min_satellites: u8,
}

impl NavConfig {
    /// The tuning the parameters give.
    pub fn from_params(p: &Params) -> NavConfig {
        NavConfig {
            attitude: EstimatorConfig {
                kp_acc: p.get(Id::EstKpAcc),
                ki_bias: p.get(Id::EstKiBias),
                kp_mag: p.get(Id::EstKpMag),
                declination: p.get(Id::CompassDec),
                gravity: p.get(Id::VehGravity),
            },
            height_tc: p.get(Id::AltEstTc),
            min_satellites: 6,
        }
    }
}

/// ArduPilot's EKF_STATUS_FLAGS, as the filter judges its own solution.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NavFlags {
    /// Attitude good.
    pub attitude: bool,
    /// Horizontal velocity good.
    pub velocity_horiz: bool,
    /// Vertical velocity good.
    pub velocity_vert: bool,
    /// Horizontal position (relative) good.
    pub pos_horiz_rel: bool,
    /// Horizontal position (absolute) good.
    pub pos_horiz_abs: bool,
    /// Vertical position (absolute) good.
    pub pos_vert_abs: bool,
    /// Constant-position mode: no horizontal aiding, the position held at its last value.
    pub const_pos_mode: bool,
    /// Horizontal position good once armed (relative).
    pub pred_pos_horiz_rel: bool,
    /// Horizontal position good once armed (absolute).
    pub pred_pos_horiz_abs: bool,
    /// GPS measurements are being rejected as a glitch.
    pub gps_glitching: bool,
}

impl NavFlags {
    /// The EKF_STATUS_FLAGS bitmask.
    pub fn bits(&self) -> u16 {
        [
            (self.attitude, 1),
            (self.velocity_horiz, 2),
            (self.velocity_vert, 4),
            (self.pos_horiz_rel, 8),
            (self.pos_horiz_abs, 16),
            (self.pos_vert_abs, 32),
            (self.const_pos_mode, 128),
            (self.pred_pos_horiz_rel, 256),
            (self.pred_pos_horiz_abs, 512),
            (self.gps_glitching, 32768),
        ]
        .iter()
        .filter(|(on, _)| *on)
        .fold(0, |acc, (_, bit)| acc | bit)
    }
}

/// Innovation test ratios (EKF_STATUS_REPORT's "variances"): innovation over its gate, so 1 is
/// at the gate and over 1 is rejected.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TestRatios {
    /// GPS velocity.
    pub velocity: f64,
    /// GPS horizontal position.
    pub pos_horiz: f64,
    /// Height (barometer).
    pub pos_vert: f64,
    /// Magnetometer.
    pub compass: f64,
}

/// What the filter refused, by cause (monotonic counts, for announcements and the logs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NavCounts {
    /// GPS epochs fused.
    pub gps_fused: u64,
    /// GPS epochs refused before fusion: non-finite or out-of-range fields, no 3-D fix, too
    /// few satellites, time not after the last epoch.
    pub gps_malformed: u64,
    /// GPS epochs refused by the innovation gates (glitches).
    pub gps_rejected: u64,
}

/// The filter's solution after a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavSolution {
    /// Attitude body→NED.
    pub attitude: UnitQuaternion<f64>,
    /// Bias-corrected body rates, FRD, rad/s.
    pub rates: Vector3<f64>,
    /// Position about the origin, NED, m (horizontal part meaningful when `flags.pos_horiz_rel`).
    pub position_ned: Vector3<f64>,
    /// Velocity, NED, m/s (horizontal part meaningful when `flags.velocity_horiz`).
    pub velocity_ned: Vector3<f64>,
    /// Self-judged quality.
    pub flags: NavFlags,
    /// Innovation test ratios of the last fusions.
    pub test_ratios: TestRatios,
}

impl NavSolution {
    /// Height above the datum, m (up).
    pub fn height(&self) -> f64 {
        -self.position_ned.z
    }

    /// Climb rate, m/s (up).
    pub fn climb_rate(&self) -> f64 {
        -self.velocity_ned.z
    }
}

/// The navigation filter's state.
#[derive(Debug, Clone)]
pub struct NavFilter {
    attitude: Estimator,
    height: HeightEstimator,
    origin: Option<GeoPoint>,
    last_gps: Option<GpsSample>,
    last_fused_ms: Option<u64>,
    horizontal: Option<(Vector3<f64>, Vector3<f64>)>,
    counts: NavCounts,
    solution: NavSolution,
}

impl Default for NavFilter {
    fn default() -> Self {
        NavFilter {
            attitude: Estimator::default(),
            height: HeightEstimator::default(),
            origin: None,
            last_gps: None,
            last_fused_ms: None,
            horizontal: None,
            counts: NavCounts::default(),
            solution: NavSolution {
                attitude: UnitQuaternion::identity(),
                rates: Vector3::zeros(),
                position_ned: Vector3::zeros(),
                velocity_ned: Vector3::zeros(),
                flags: NavFlags::default(),
                test_ratios: TestRatios::default(),
            },
        }
    }
}

impl NavFilter {
    /// The solution of the last step.
    pub fn solution(&self) -> &NavSolution {
        &self.solution
    }

    /// The attitude filter's view of its inputs (gyro live, accelerometer, magnetometer,
    /// initialised).
    pub fn health(&self) -> Health {
        self.attitude.health()
    }

    /// The local frame's origin, set at the first good GPS fix.
    pub fn origin(&self) -> Option<GeoPoint> {
        self.origin
    }

    /// The receiver's last epoch that was well-formed (what GPS_RAW_INT reports), fused or not.
    pub fn gps(&self) -> Option<&GpsSample> {
        self.last_gps.as_ref()
    }

    /// Refusal and fusion counts since boot.
    pub fn counts(&self) -> NavCounts {
        self.counts
    }

    /// Estimated position as a geodetic point (needs an origin).
    pub fn location(&self) -> Option<GeoPoint> {
        self.origin.map(|o| o.offset(&self.solution.position_ned))
    }

    /// Advance `dt` seconds at `now` with this step's samples.
    pub fn update(&mut self, cfg: &NavConfig, now: Micros, s: &SensorInputs, dt: f64) {
        let _ = now;
        if let Some(g) = s.gps {
            self.take_gps(cfg, &g);
        }
        // Until the Kalman filter: without a GPS the simulator's velocity (when given) still
        // aids the attitude filter, as it did before this module.
        let velocity = self
            .horizontal
            .map(|(_, v)| v)
            .or(s.truth.map(|t| t.velocity_ned));
        self.attitude.update(&cfg.attitude, s, velocity, dt);
        let attitude = self.attitude.attitude();
        self.height.update(
            &attitude,
            s.accel,
            s.baro_pressure_pa,
            cfg.attitude.gravity,
            cfg.height_tc,
            dt,
        );
        let (height, climb) = self.height.get();
        let (p, v) = self.horizontal.unwrap_or_default();
        let h = self.attitude.health();
        let horizontal = self.horizontal.is_some();
        self.solution = NavSolution {
            attitude,
            rates: self.attitude.rates(),
            position_ned: Vector3::new(p.x, p.y, -height),
            velocity_ned: Vector3::new(v.x, v.y, -climb),
            flags: NavFlags {
                attitude: h.ok(),
                velocity_horiz: horizontal,
                velocity_vert: h.ok(),
                pos_horiz_rel: horizontal,
                pos_horiz_abs: horizontal,
                pos_vert_abs: h.ok(),
                const_pos_mode: !horizontal,
                pred_pos_horiz_rel: horizontal,
                pred_pos_horiz_abs: horizontal,
                gps_glitching: false,
            },
            test_ratios: TestRatios::default(),
        };
    }

    fn take_gps(&mut self, cfg: &NavConfig, g: &GpsSample) {
        let t = g.gps_time_ms();
        if self.last_fused_ms == Some(t) {
            return; // the same epoch, held by the receiver
        }
        let finite = [g.latitude_deg, g.longitude_deg, g.altitude_msl_m]
            .iter()
            .chain(g.velocity_ned.iter())
            .all(|x| x.is_finite());
        let usable = finite
            && g.latitude_deg.abs() <= 90.0
            && g.longitude_deg.abs() <= 180.0
            && g.fix >= GpsFixType::Fix3d
            && g.satellites >= cfg.min_satellites
            && self.last_fused_ms.is_none_or(|last| t > last);
        self.last_fused_ms = Some(self.last_fused_ms.map_or(t, |last| last.max(t)));
        if !usable {
            self.counts.gps_malformed += 1;
            return;
        }
        self.last_gps = Some(*g);
        let here = GeoPoint {
            latitude_deg: g.latitude_deg,
            longitude_deg: g.longitude_deg,
            altitude_m: g.altitude_msl_m,
        };
        let origin = *self.origin.get_or_insert_with(|| GeoPoint {
            // The origin's altitude puts the fix at the current baro height.
            altitude_m: g.altitude_msl_m - self.height.get().0,
            ..here
        });
        self.horizontal = Some((here.ned_from(&origin), g.velocity_ned));
        self.counts.gps_fused += 1;
    }
}
