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
//! Inside is an error-state Kalman filter ([`ekf`]): the IMU predicts every step, the
//! covariance and the fusions run every [`ekf::COV_DT`]. Fusions, as ArduPilot's EKF3 does
//! them: barometer height, GPS velocity (3-D) and horizontal position at their measurement
//! time (a buffer of past states: the innovation is taken against the state of
//! `now − delay_s`, the barometer's `now − baro_delay_s − EK3_HGT_DELAY`, the correction
//! applied to every state since), magnetometer heading (yaw
//! only, with COMPASS_DEC), each behind an innovation gate (EK3_*_I_GATE). A GPS position
//! refused for 7 s (EKF3's retry time) or a position variance grown past EK3_GLITCH_RAD resets
//! the position and velocity to the GPS. Without GPS aiding a zero horizontal velocity is
//! fused (EKF3's constant-position mode), so the unobserved velocity never tilts the attitude.

pub mod ekf;
pub mod geo;

use crate::estimator::{Health, wrap_pi};
use crate::params::{Id, Params};
use crate::sensors::{GpsFixType, GpsSample, Micros, SensorInputs};
use ekf::{Ekf, Nominal, POS, ProcessNoise, THETA, VEL, Vec13};
pub use geo::GeoPoint;
use nalgebra::{UnitQuaternion, Vector3};

/// GPS position refused this long is taken as the truth and the filter resets to it (EKF3's
/// gpsRetryTimeNoTAS_ms), s.
pub const GPS_RETRY_S: f64 = 7.0;
/// No GPS fused for this long: the horizontal solution is lost (constant-position mode), s.
pub const GPS_TIMEOUT_S: f64 = 2.5;
/// Barometer refused this long: the height resets to it (EKF3's hgtRetryTime), s.
const BARO_RETRY_S: f64 = 5.0;
/// A held sample (the sensors sample-and-hold between their epochs) is fused again after this
/// long, so a steady reading still counts, s.
const REFUSE_HELD_S: f64 = 0.1;
/// A heading realigned on a new compass correction waits for the vehicle to turn slower than
/// this (rad/s, about 6 °/s) for [`REALIGN_STILL_S`]: the field is read through the estimated
/// tilt, which a hand's spin leaves degrees off, and the realigned yaw is trusted at once.
const REALIGN_MAX_RATE: f64 = 0.1;
/// How long the vehicle must be that still, s.
const REALIGN_STILL_S: f64 = 0.5;
/// Constant-position pseudo-measurement noise on the ground (disarmed), m (EKF3's 0.5 m).
const CONST_POS_NSE_DISARMED: f64 = 0.5;
/// Largest implied speed between two GPS epochs before the second is refused as impossible, m/s.
const GPS_MAX_SPEED: f64 = 300.0;
/// Largest GPS latency accepted, s (the buffer holds a little more).
const GPS_MAX_DELAY_S: f64 = 0.5;
/// Largest barometer age accepted, s: with EK3_HGT_DELAY's 0.25 s at most the measurement
/// time stays inside the buffer (0.64 s). An MS5611 sample is 10-20 ms old.
pub const BARO_MAX_DELAY_S: f64 = 0.3;
/// Tilt standard deviation under which the attitude is good, rad.
const ATTITUDE_GOOD_RAD: f64 = 0.1;
/// Past states kept for delayed fusion (one per covariance step: 0.64 s).
const HISTORY: usize = 64;

/// The filter's tuning, from the parameters (EK3_* with ArduPilot's names and units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavConfig {
    /// Local gravity, m/s².
    pub gravity: f64,
    /// Magnetic declination, rad (east positive).
    pub declination: f64,
    /// IMU process noise.
    pub process: ProcessNoise,
    /// GPS horizontal velocity noise (EK3_VELNE_M_NSE), m/s.
    pub vel_ne_noise: f64,
    /// GPS vertical velocity noise (EK3_VELD_M_NSE), m/s.
    pub vel_d_noise: f64,
    /// GPS horizontal position noise (EK3_POSNE_M_NSE), m.
    pub pos_ne_noise: f64,
    /// Barometer height noise (EK3_ALT_M_NSE), m.
    pub alt_noise: f64,
    /// Barometer delay added to the sample's own age (EK3_HGT_DELAY), s.
    pub hgt_delay_s: f64,
    /// The GPS's lag when GPS_DELAY_MS overrides the one its driver reports, s.
    pub gps_delay_s: Option<f64>,
    /// Heading noise (EK3_YAW_M_NSE), rad.
    pub yaw_noise: f64,
    /// Innovation gates, standard deviations (EK3_*_I_GATE / 100).
    pub vel_gate: f64,
    /// Position gate, σ.
    pub pos_gate: f64,
    /// Height gate, σ.
    pub hgt_gate: f64,
    /// Heading gate, σ.
    pub mag_gate: f64,
    /// EK3_GLITCH_RAD, m: a position variance past its square resets to the GPS.
    pub glitch_radius: f64,
    /// EK3_NOAID_M_NSE, m: the constant-position pseudo-measurement's noise in flight.
    pub noaid_noise: f64,
    /// Least satellites for a fix the filter uses.
    pub min_satellites: u8,
}

impl NavConfig {
    /// The tuning the parameters give.
    pub fn from_params(p: &Params) -> NavConfig {
        let gate = |id| (p.get(id) * 0.01).max(1.0);
        NavConfig {
            gravity: p.get(Id::VehGravity),
            declination: p.get(Id::CompassDec),
            process: ProcessNoise {
                gyro: p.get(Id::Ek3GyroPNse),
                accel: p.get(Id::Ek3AccPNse),
                gyro_bias: p.get(Id::Ek3GbiasPNse),
                accel_bias: p.get(Id::Ek3AbiasPNse),
            },
            vel_ne_noise: p.get(Id::Ek3VelneMNse),
            vel_d_noise: p.get(Id::Ek3VeldMNse),
            pos_ne_noise: p.get(Id::Ek3PosneMNse),
            alt_noise: p.get(Id::Ek3AltMNse),
            hgt_delay_s: p.get(Id::Ek3HgtDelay) * 1e-3,
            gps_delay_s: Some(p.get(Id::GpsDelayMs) * 1e-3).filter(|&d| d > 0.0),
            yaw_noise: p.get(Id::Ek3YawMNse),
            vel_gate: gate(Id::Ek3VelIGate),
            pos_gate: gate(Id::Ek3PosIGate),
            hgt_gate: gate(Id::Ek3HgtIGate),
            mag_gate: gate(Id::Ek3MagIGate),
            glitch_radius: p.get(Id::Ek3GlitchRad),
            noaid_noise: p.get(Id::Ek3NoaidMNse),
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
    /// Barometer samples refused before fusion: a pressure not finite or outside
    /// 1 … 1200 hPa, or an age not finite or outside 0 … [`BARO_MAX_DELAY_S`].
    pub baro_malformed: u64,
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

/// One past state, for fusing a delayed measurement at its own time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Past {
    t_us: f64,
    p: Vector3<f64>,
    v: Vector3<f64>,
}

/// A checked barometer sample waiting for the next fusion step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct BaroMeasurement {
    pa: f64,
    /// Vehicle time of the measurement (the step's time − its age − EK3_HGT_DELAY), µs.
    t_us: f64,
}

/// A checked GPS epoch waiting for the next fusion step.
#[derive(Debug, Clone, Copy, PartialEq)]
struct GpsMeasurement {
    /// Vehicle time of the measurement (arrival − delay), µs.
    t_us: f64,
    here: GeoPoint,
    velocity: Vector3<f64>,
    pos_var: f64,
    vel_ne_var: f64,
    vel_d_var: f64,
}

/// The navigation filter's state.
#[derive(Debug, Clone)]
pub struct NavFilter {
    ekf: Option<Ekf>,
    health: Health,
    origin: Option<GeoPoint>,
    last_gps: Option<GpsSample>,
    /// Newest GPS time seen (ms since the GPS epoch): an older epoch is refused.
    last_epoch_ms: Option<u64>,
    /// The last epoch's time as received: the receiver holds its epoch between solutions.
    last_received_ms: Option<u64>,
    pending: Option<GpsMeasurement>,
    history: [Past; HISTORY],
    history_len: usize,
    history_head: usize,
    aiding: bool,
    glitching: bool,
    last_gps_fused: Option<Micros>,
    last_pos_pass: Option<Micros>,
    baro_ref_pa: Option<f64>,
    /// The newest barometer sample since the last fusion step: a driver that gives each
    /// sample once (the MS5611's, on the step its conversion is read) would otherwise lose
    /// those that arrive between two fusion steps.
    baro_pending: Option<BaroMeasurement>,
    /// Last baro sample and its height: the ISA conversion's `powf` is costly and the baro holds
    /// each sample over several steps.
    last_baro: Option<(f64, f64)>,
    last_baro_fused: Option<Micros>,
    last_baro_pass: Option<Micros>,
    last_mag: Option<Vector3<f64>>,
    last_mag_fused: Option<Micros>,
    last_mag_pass: Option<Micros>,
    /// The compass correction changed: align the heading to the next usable field taken
    /// still.
    realign_yaw: bool,
    last_gyro: Option<Vector3<f64>>,
    /// Since when the gyro has read under [`REALIGN_MAX_RATE`].
    still_since: Option<Micros>,
    rate: Vector3<f64>,
    armed: bool,
    /// Where constant-position mode holds the vehicle (the position when aiding stopped).
    held_position: Option<Vector3<f64>>,
    ratios: TestRatios,
    counts: NavCounts,
    solution: NavSolution,
}

impl Default for NavFilter {
    fn default() -> Self {
        NavFilter {
            ekf: None,
            health: Health::default(),
            origin: None,
            last_gps: None,
            last_epoch_ms: None,
            last_received_ms: None,
            pending: None,
            history: [Past::default(); HISTORY],
            history_len: 0,
            history_head: 0,
            aiding: false,
            glitching: false,
            last_gps_fused: None,
            last_pos_pass: None,
            baro_ref_pa: None,
            baro_pending: None,
            last_baro: None,
            last_baro_fused: None,
            last_baro_pass: None,
            last_mag: None,
            last_mag_fused: None,
            last_mag_pass: None,
            realign_yaw: false,
            still_since: None,
            last_gyro: None,
            rate: Vector3::zeros(),
            armed: false,
            held_position: None,
            ratios: TestRatios::default(),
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

/// Barometric height of `pa` above `reference_pa` (ISA troposphere), m.
pub fn baro_height(pa: f64, reference_pa: f64) -> f64 {
    44_330.77 * (1.0 - (pa / reference_pa).powf(0.190_263))
}

/// Heading of the horizontal part of a NED vector, rad.
fn heading(v: &Vector3<f64>) -> f64 {
    v.y.atan2(v.x)
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Older than `limit` seconds (or never).
fn stale(since: Option<Micros>, now: Micros, limit: f64) -> bool {
    since.is_none_or(|t| now.secs_since(t) >= limit)
}

impl NavFilter {
    /// The compass's correction changed (a calibration was saved): the heading is aligned to
    /// the next usable magnetometer sample at once, as at boot, instead of at the pace of
    /// EK3_YAW_M_NSE from a heading aligned on the old correction.
    pub fn realign_yaw(&mut self) {
        self.realign_yaw = true;
    }

    /// The solution of the last step.
    pub fn solution(&self) -> &NavSolution {
        &self.solution
    }

    /// The filter's view of its inputs (gyro live, accelerometer, magnetometer, initialised).
    pub fn health(&self) -> Health {
        self.health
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

    /// Estimated gyro bias, rad/s (zero before initialisation).
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.ekf.as_ref().map_or(Vector3::zeros(), |e| e.x.bg)
    }

    /// Estimated accelerometer body-z bias, m/s².
    pub fn accel_bias_z(&self) -> f64 {
        self.ekf.as_ref().map_or(0.0, |e| e.x.ba_z)
    }

    /// Standard deviations of the tilt (roll/pitch combined), heading (rad), horizontal
    /// position (m) and height (m).
    pub fn sigmas(&self) -> [f64; 4] {
        self.ekf.as_ref().map_or([f64::INFINITY; 4], |e| {
            let p = &e.p;
            [
                (p[(THETA, THETA)] + p[(THETA + 1, THETA + 1)]).sqrt(),
                p[(THETA + 2, THETA + 2)].sqrt(),
                (p[(POS, POS)] + p[(POS + 1, POS + 1)]).sqrt(),
                p[(POS + 2, POS + 2)].sqrt(),
            ]
        })
    }

    /// The barometer calibration (ArduPilot's `resetHeightDatum`): `pressure_pa` is the height
    /// datum from now on, the height here 0; the origin's altitude rises by the height given up,
    /// so the vehicle's altitude above sea level stays where it was.
    pub fn reset_height_datum(&mut self, pressure_pa: f64) {
        if !(pressure_pa.is_finite() && pressure_pa > 1000.0 && pressure_pa < 120_000.0) {
            return;
        }
        self.baro_ref_pa = Some(pressure_pa);
        self.last_baro = None;
        let Some(e) = self.ekf.as_mut() else {
            return;
        };
        let dz = -e.x.p.z;
        e.x.p.z = 0.0;
        self.shift_history_z(dz);
        if let Some(h) = self.held_position.as_mut() {
            h.z += dz;
        }
        if let Some(o) = self.origin.as_mut() {
            o.altitude_m += dz;
        }
    }

    /// The IMU corrections changed: the learned gyro and accelerometer biases start again from
    /// zero (their variances kept: the new corrections leave about as much to learn).
    pub fn reset_imu_biases(&mut self) {
        if let Some(e) = self.ekf.as_mut() {
            e.x.bg = Vector3::zeros();
            e.x.ba_z = 0.0;
        }
    }

    /// Tell the filter whether the vehicle is armed: without GPS it then expects motion and
    /// holds its constant position loosely (EK3_NOAID_M_NSE) instead of at 0.5 m.
    pub fn set_armed(&mut self, armed: bool) {
        self.armed = armed;
    }

    /// Advance `dt` seconds at `now` with this step's samples.
    pub fn update(&mut self, cfg: &NavConfig, now: Micros, s: &SensorInputs, dt: f64) {
        let g = cfg.gravity;
        let gyro = s.gyro.filter(finite3);
        // Any finite reading predicts (a hard manoeuvre is not a fault); only one near 1 g may
        // align the attitude.
        let accel = s.accel.filter(|a| finite3(a) && a.norm() < 16.0 * g);
        let level_accel = accel.filter(|a| (0.5 * g..1.5 * g).contains(&a.norm()));
        let mag = s.mag.filter(|m| finite3(m) && m.norm() > 1e-6);
        self.health.gyro = gyro.is_some();
        self.health.accel = level_accel.is_some();
        self.health.mag |= mag.is_some();
        if let Some(sample) = s.gps {
            self.take_gps(cfg, now, &sample);
        }
        if let Some(pa) = s.baro_pressure_pa {
            self.take_baro(cfg, now, pa, s.baro_delay_s);
        }
        if let Some(g) = gyro {
            self.last_gyro = Some(g);
            self.still_since =
                (g.norm() < REALIGN_MAX_RATE).then(|| self.still_since.unwrap_or(now));
        }
        if self.ekf.is_none() {
            if let Some(a) = level_accel {
                self.initialise(cfg, now, &a, mag.as_ref());
            }
            self.publish(now);
            return;
        }
        let ekf = self.ekf.as_mut().expect("initialised above");
        let raw = self.last_gyro.unwrap_or_default();
        let rate = raw - ekf.x.bg;
        // No accelerometer sample: predict as if unaccelerated rather than free-falling.
        let force = accel.map_or(ekf.x.q.inverse() * Vector3::new(0.0, 0.0, -g), |a| {
            a - Vector3::new(0.0, 0.0, ekf.x.ba_z)
        });
        self.rate = rate;
        if ekf.predict_nominal(&rate, &force, g, dt) {
            ekf.predict_covariance(&cfg.process);
            if let Some(b) = self.baro_pending.take() {
                self.fuse_baro(cfg, now, &b);
            }
            if let Some(m) = mag {
                self.fuse_mag(cfg, now, &m);
            }
            if let Some(m) = self.pending.take() {
                self.fuse_gps(cfg, now, &m);
            }
            if self.aiding && stale(self.last_gps_fused, now, GPS_TIMEOUT_S) {
                self.aiding = false;
                self.glitching = false;
            }
            if self.aiding {
                self.held_position = None;
            } else {
                // Constant-position mode (EKF3's AID_NONE): the last position, fused as a
                // measurement, bounds the velocity the IMU alone would integrate and with it
                // the tilt error; loosely in flight, where the vehicle does move.
                let here = self.state().p;
                let held = *self.held_position.get_or_insert(here);
                let sigma = if self.armed {
                    cfg.noaid_noise
                } else {
                    CONST_POS_NSE_DISARMED
                };
                for i in 0..2 {
                    let p = self.state().p[i];
                    self.fuse(POS + i, held[i] - p, sigma * sigma);
                }
                self.ratios.velocity = 0.0;
                self.ratios.pos_horiz = 0.0;
            }
            self.remember(now);
        }
        self.publish(now);
    }

    fn initialise(
        &mut self,
        cfg: &NavConfig,
        now: Micros,
        a: &Vector3<f64>,
        mag: Option<&Vector3<f64>>,
    ) {
        // Level from gravity: roll = atan2(−f_y, −f_z), pitch = atan2(f_x, √(f_y² + f_z²)).
        let roll = (-a.y).atan2(-a.z);
        let pitch = a.x.atan2((a.y * a.y + a.z * a.z).sqrt());
        let tilt = UnitQuaternion::from_euler_angles(roll, pitch, 0.0);
        let yaw = mag.map_or(0.0, |m| cfg.declination - heading(&(tilt * m)));
        let x = Nominal {
            q: UnitQuaternion::from_euler_angles(roll, pitch, yaw),
            v: Vector3::zeros(),
            p: Vector3::zeros(),
            bg: Vector3::zeros(),
            ba_z: 0.0,
        };
        let yaw_sigma = if mag.is_some() { 0.1 } else { 1.0 };
        let sigma = Vec13::from_column_slice(&[
            0.05, 0.05, yaw_sigma, 0.5, 0.5, 0.5, 1.0, 1.0, 1.0, 0.01, 0.01, 0.01, 0.2,
        ]);
        self.ekf = Some(Ekf::new(x, &sigma));
        self.health.initialised = true;
        self.last_mag_pass = Some(now);
        self.last_baro_pass = Some(now);
    }

    /// Fuse a direct measurement of error state `i` and shift the stored past states by the
    /// same correction, so a delayed measurement is compared with the corrected history.
    fn fuse(&mut self, i: usize, innovation: f64, r: f64) {
        let Some(ekf) = self.ekf.as_mut() else {
            return;
        };
        let dx = ekf.fuse_direct(i, innovation, r);
        let dp = dx.fixed_rows::<3>(POS).into_owned();
        let dv = dx.fixed_rows::<3>(VEL).into_owned();
        for k in 0..self.history_len {
            let h = &mut self.history[k];
            h.p += dp;
            h.v += dv;
        }
    }

    fn variance(&self, i: usize) -> f64 {
        self.ekf.as_ref().map_or(f64::INFINITY, |e| e.p[(i, i)])
    }

    fn state(&self) -> Nominal {
        self.ekf.as_ref().map_or(
            Nominal {
                q: UnitQuaternion::identity(),
                v: Vector3::zeros(),
                p: Vector3::zeros(),
                bg: Vector3::zeros(),
                ba_z: 0.0,
            },
            |e| e.x,
        )
    }

    fn remember(&mut self, now: Micros) {
        let x = self.state();
        self.history[self.history_head] = Past {
            t_us: now.0 as f64,
            p: x.p,
            v: x.v,
        };
        self.history_head = (self.history_head + 1) % HISTORY;
        self.history_len = (self.history_len + 1).min(HISTORY);
    }

    /// Position and velocity at `t_us`, interpolated in the stored history (the current state
    /// when `t_us` is newer than the newest, the oldest when older than the oldest).
    fn past(&self, t_us: f64) -> (Vector3<f64>, Vector3<f64>) {
        self.past_at(t_us, f64::INFINITY)
    }

    /// As [`Self::past`], the current state taken as the state of `now_us`: a measurement
    /// between the newest stored state and now is interpolated towards the current state, and
    /// one of `now_us` (no delay) is compared with the current state itself.
    fn past_at(&self, t_us: f64, now_us: f64) -> (Vector3<f64>, Vector3<f64>) {
        let x = self.state();
        if t_us >= now_us {
            return (x.p, x.v);
        }
        let mut newer = Past {
            t_us: now_us,
            p: x.p,
            v: x.v,
        };
        for k in 1..=self.history_len {
            let h = self.history[(self.history_head + HISTORY - k) % HISTORY];
            if h.t_us <= t_us {
                if !newer.t_us.is_finite() || newer.t_us <= h.t_us {
                    return (h.p, h.v);
                }
                let w = (t_us - h.t_us) / (newer.t_us - h.t_us);
                return (h.p + (newer.p - h.p) * w, h.v + (newer.v - h.v) * w);
            }
            newer = h;
        }
        (newer.p, newer.v)
    }

    /// Check a barometer sample and keep it, with its measurement time, for the next fusion.
    fn take_baro(&mut self, cfg: &NavConfig, now: Micros, pa: f64, age_s: f64) {
        let pressure_ok = pa.is_finite() && pa > 1000.0 && pa < 120_000.0;
        // An age past the buffer cannot be fused at its time, and a source that reports one
        // is not to be trusted with the pressure either: the sample is lost, and counted.
        let age_ok = age_s.is_finite() && (0.0..=BARO_MAX_DELAY_S).contains(&age_s);
        if !(pressure_ok && age_ok) {
            self.counts.baro_malformed += 1;
            return;
        }
        self.baro_pending = Some(BaroMeasurement {
            pa,
            t_us: now.0 as f64 - (age_s + cfg.hgt_delay_s) * 1e6,
        });
    }

    fn fuse_baro(&mut self, cfg: &NavConfig, now: Micros, m: &BaroMeasurement) {
        let pa = m.pa;
        let reference = *self.baro_ref_pa.get_or_insert(pa);
        let (height, fresh) = match self.last_baro {
            Some((last, h)) if last == pa => (h, false),
            _ => (baro_height(pa, reference), true),
        };
        self.last_baro = Some((pa, height));
        if !fresh && !stale(self.last_baro_fused, now, REFUSE_HELD_S) {
            return;
        }
        self.last_baro_fused = Some(now);
        let r = cfg.alt_noise * cfg.alt_noise;
        let z = -height;
        // Against the state of the measurement's time; with no age that is the current state.
        let innovation = z - self.past_at(m.t_us, now.0 as f64).0.z;
        let s = self.variance(POS + 2) + r;
        let ratio = innovation * innovation / (cfg.hgt_gate * cfg.hgt_gate * s);
        self.ratios.pos_vert = ratio.sqrt();
        if ratio < 1.0 {
            self.last_baro_pass = Some(now);
            self.fuse(POS + 2, innovation, r);
        } else if stale(self.last_baro_pass, now, BARO_RETRY_S) {
            // Refused for the retry time: the baro is the only height there is; take it.
            // The measured height carried to now by the state's own change since it was
            // measured (the whole history moves by the same innovation).
            let z_now = self.state().p.z + innovation;
            if let Some(e) = self.ekf.as_mut() {
                e.reset_block(POS + 2, 1, &[z_now], r);
                // EKF3's ResetHeight: the climb rate that let the height stray is as doubtful,
                // so its variance opens up (cross terms dropped) and the baro pulls it back.
                let vz = e.x.v.z;
                let var =
                    e.p[(VEL + 2, VEL + 2)].max((cfg.vel_d_noise * cfg.vel_d_noise).max(0.25));
                e.reset_block(VEL + 2, 1, &[vz], var);
            }
            self.shift_history_z(innovation);
            self.last_baro_pass = Some(now);
        }
    }

    fn shift_history_z(&mut self, dz: f64) {
        for k in 0..self.history_len {
            self.history[k].p.z += dz;
        }
    }

    fn fuse_mag(&mut self, cfg: &NavConfig, now: Micros, m: &Vector3<f64>) {
        let fresh = self.last_mag != Some(*m);
        self.last_mag = Some(*m);
        if !fresh && !stale(self.last_mag_fused, now, REFUSE_HELD_S) {
            return;
        }
        let x = self.state();
        let field = x.q * m;
        // Near vertical field or vehicle upside down: no heading to read.
        if field.xy().norm() < 0.2 * field.norm() || (x.q * Vector3::z()).z < 0.0 {
            return;
        }
        self.last_mag_fused = Some(now);
        let r = cfg.yaw_noise * cfg.yaw_noise;
        let innovation = wrap_pi(cfg.declination - heading(&field));
        let s = self.variance(THETA + 2) + r;
        let ratio = innovation * innovation / (cfg.mag_gate * cfg.mag_gate * s);
        self.ratios.compass = ratio.sqrt();
        let still = self
            .still_since
            .is_some_and(|t| now.secs_since(t) >= REALIGN_STILL_S);
        if self.realign_yaw && still {
            self.realign_yaw = false;
            if let Some(e) = self.ekf.as_mut() {
                e.x.q = UnitQuaternion::from_scaled_axis(Vector3::z() * innovation) * e.x.q;
                e.reset_block(THETA + 2, 1, &[0.0], r);
            }
            self.last_mag_pass = Some(now);
        } else if ratio < 1.0 {
            self.last_mag_pass = Some(now);
            self.fuse(THETA + 2, innovation, r);
        } else if stale(self.last_mag_pass, now, BARO_RETRY_S) {
            // A heading refused that long (a yaw aligned without a compass): align to it.
            if let Some(e) = self.ekf.as_mut() {
                e.x.q = UnitQuaternion::from_scaled_axis(Vector3::z() * innovation) * e.x.q;
                e.reset_block(THETA + 2, 1, &[0.0], r);
            }
            self.last_mag_pass = Some(now);
        }
    }

    fn take_gps(&mut self, cfg: &NavConfig, now: Micros, g: &GpsSample) {
        let t = g.gps_time_ms();
        if self.last_received_ms.replace(t) == Some(t) {
            return; // the same epoch, held by the receiver
        }
        let after = self.last_epoch_ms.is_none_or(|last| t > last);
        let delay_s = cfg.gps_delay_s.unwrap_or(g.delay_s);
        self.last_epoch_ms = Some(self.last_epoch_ms.map_or(t, |last| last.max(t)));
        let finite = [
            g.latitude_deg,
            g.longitude_deg,
            g.altitude_msl_m,
            delay_s,
            g.horizontal_accuracy_m,
            g.speed_accuracy_mps,
        ]
        .iter()
        .chain(g.velocity_ned.iter())
        .all(|x| x.is_finite());
        let here = GeoPoint {
            latitude_deg: g.latitude_deg,
            longitude_deg: g.longitude_deg,
            altitude_m: g.altitude_msl_m,
        };
        let possible = |last: &GpsSample| {
            let there = GeoPoint {
                latitude_deg: last.latitude_deg,
                longitude_deg: last.longitude_deg,
                altitude_m: last.altitude_msl_m,
            };
            let elapsed = (t.saturating_sub(last.gps_time_ms()) as f64 * 1e-3).max(0.05);
            here.ned_from(&there).norm() <= GPS_MAX_SPEED * elapsed
                && g.velocity_ned.norm() <= GPS_MAX_SPEED
        };
        let usable = finite
            && after
            && g.latitude_deg.abs() <= 90.0
            && g.longitude_deg.abs() <= 180.0
            && g.fix >= GpsFixType::Fix3d
            && g.satellites >= cfg.min_satellites
            && (0.0..=GPS_MAX_DELAY_S).contains(&delay_s)
            && self.last_gps.as_ref().is_none_or(possible);
        if !usable {
            self.counts.gps_malformed += 1;
            return;
        }
        self.last_gps = Some(*g);
        let sq = |x: f64| x * x;
        self.pending = Some(GpsMeasurement {
            t_us: now.0 as f64 - delay_s * 1e6,
            here,
            velocity: g.velocity_ned,
            pos_var: sq(cfg.pos_ne_noise.max(g.horizontal_accuracy_m)),
            vel_ne_var: sq(cfg.vel_ne_noise.max(g.speed_accuracy_mps)),
            vel_d_var: sq(cfg.vel_d_noise.max(g.speed_accuracy_mps)),
        });
    }

    fn fuse_gps(&mut self, cfg: &NavConfig, now: Micros, m: &GpsMeasurement) {
        let origin = *self.origin.get_or_insert_with(|| GeoPoint {
            // The origin's altitude puts the fix at the current height estimate, so the
            // barometer's datum stays the frame's.
            altitude_m: m.here.altitude_m + self.ekf.as_ref().map_or(0.0, |e| e.x.p.z),
            ..m.here
        });
        let ne = m.here.ned_from(&origin);
        if !self.aiding {
            self.reset_to_gps(now, m, &ne);
            return;
        }
        let (p0, v0) = self.past(m.t_us);
        let vel_r = [m.vel_ne_var, m.vel_ne_var, m.vel_d_var];
        let (mut vi2, mut vs) = (0.0, 0.0);
        for i in 0..3 {
            vi2 += (m.velocity[i] - v0[i]).powi(2);
            vs += self.variance(VEL + i) + vel_r[i];
        }
        let (mut pi2, mut ps) = (0.0, 0.0);
        for i in 0..2 {
            pi2 += (ne[i] - p0[i]).powi(2);
            ps += self.variance(POS + i) + m.pos_var;
        }
        let vel_ratio = vi2 / (cfg.vel_gate * cfg.vel_gate * vs);
        let pos_ratio = pi2 / (cfg.pos_gate * cfg.pos_gate * ps);
        let pos_var = self.variance(POS) + self.variance(POS + 1);
        let lost = stale(self.last_pos_pass, now, GPS_RETRY_S)
            || (cfg.glitch_radius > 0.0 && pos_var > cfg.glitch_radius * cfg.glitch_radius);
        if pos_ratio >= 1.0 && lost {
            // EKF3: refused for the retry time, or our own uncertainty past the glitch
            // radius: the GPS is right and we are not.
            self.counts.gps_rejected += 1;
            self.reset_to_gps(now, m, &ne);
            return;
        }
        self.ratios.velocity = vel_ratio.sqrt();
        self.ratios.pos_horiz = pos_ratio.sqrt();
        if vel_ratio < 1.0 {
            for (i, r) in vel_r.iter().enumerate() {
                let (_, v) = self.past(m.t_us);
                self.fuse(VEL + i, m.velocity[i] - v[i], *r);
            }
        }
        if pos_ratio < 1.0 {
            for i in 0..2 {
                let (p, _) = self.past(m.t_us);
                self.fuse(POS + i, ne[i] - p[i], m.pos_var);
            }
            self.last_pos_pass = Some(now);
            self.glitching = false;
        } else {
            self.glitching = true;
        }
        if vel_ratio < 1.0 || pos_ratio < 1.0 {
            self.last_gps_fused = Some(now);
        }
        if vel_ratio >= 1.0 || pos_ratio >= 1.0 {
            self.counts.gps_rejected += 1;
        } else {
            self.counts.gps_fused += 1;
        }
    }

    /// Horizontal position and velocity from the GPS (the first fix, after a loss, after a
    /// sustained glitch), the history rewritten to match.
    fn reset_to_gps(&mut self, now: Micros, m: &GpsMeasurement, ne: &Vector3<f64>) {
        let age = (now.0 as f64 - m.t_us) * 1e-6;
        let p = ne.xy() + m.velocity.xy() * age;
        if let Some(e) = self.ekf.as_mut() {
            e.reset_block(VEL, 3, m.velocity.as_slice(), m.vel_ne_var);
            e.reset_block(POS, 2, p.as_slice(), m.pos_var);
        }
        for k in 0..self.history_len {
            let h = &mut self.history[k];
            let back = (now.0 as f64 - h.t_us) * 1e-6;
            h.v = m.velocity;
            h.p.x = p.x - m.velocity.x * back;
            h.p.y = p.y - m.velocity.y * back;
        }
        self.aiding = true;
        self.glitching = false;
        self.last_pos_pass = Some(now);
        self.last_gps_fused = Some(now);
        self.ratios.velocity = 0.0;
        self.ratios.pos_horiz = 0.0;
        self.counts.gps_fused += 1;
    }

    fn publish(&mut self, now: Micros) {
        let x = self.state();
        let initialised = self.ekf.is_some();
        let [tilt, ..] = self.sigmas();
        let attitude = initialised && self.health.gyro && tilt < ATTITUDE_GOOD_RAD;
        let vertical = initialised && !stale(self.last_baro_fused, now, 1.0);
        let horizontal = initialised && self.aiding;
        self.solution = NavSolution {
            attitude: x.q,
            rates: self.rate,
            position_ned: x.p,
            velocity_ned: x.v,
            flags: NavFlags {
                attitude,
                velocity_horiz: horizontal,
                velocity_vert: vertical,
                pos_horiz_rel: horizontal,
                pos_horiz_abs: horizontal,
                pos_vert_abs: vertical,
                const_pos_mode: initialised && !self.aiding,
                pred_pos_horiz_rel: horizontal,
                pred_pos_horiz_abs: horizontal,
                gps_glitching: self.glitching,
            },
            test_ratios: self.ratios,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.0025;
    const P0: f64 = 101_325.0;

    /// A synthetic vehicle moving at constant velocity with a fixed attitude, and its sensors.
    struct World {
        cfg: NavConfig,
        q: UnitQuaternion<f64>,
        p0: Vector3<f64>,
        v: Vector3<f64>,
        gyro_bias: Vector3<f64>,
        accel_bias_z: f64,
        gps_delay: f64,
        /// Told to the filter as the delay (the receiver's own report).
        told_delay: f64,
        gps: bool,
        /// The barometer's true age and the age it reports, s.
        baro_age: f64,
        told_baro_age: f64,
        /// The barometer gives a sample every `baro_every` steps, at step `baro_phase` of them
        /// (1, 0: every step, as the physics link holds its sample).
        baro_every: u64,
        baro_phase: u64,
        k: u64,
        held: Option<GpsSample>,
    }

    impl World {
        fn new() -> World {
            World {
                cfg: NavConfig::from_params(&Params::default()),
                q: UnitQuaternion::from_euler_angles(0.05, -0.03, 1.0),
                p0: Vector3::new(0.0, 0.0, -10.0),
                v: Vector3::zeros(),
                gyro_bias: Vector3::zeros(),
                accel_bias_z: 0.0,
                gps_delay: 0.2,
                told_delay: 0.2,
                gps: true,
                baro_age: 0.0,
                told_baro_age: 0.0,
                baro_every: 1,
                baro_phase: 0,
                k: 0,
                held: None,
            }
        }

        fn t(&self) -> f64 {
            self.k as f64 * DT
        }

        fn position(&self, t: f64) -> Vector3<f64> {
            self.p0 + self.v * t
        }

        fn field(&self) -> Vector3<f64> {
            let d = self.cfg.declination;
            Vector3::new(0.24 * d.cos(), 0.24 * d.sin(), -0.5)
        }

        fn gps_sample(&self, t: f64) -> GpsSample {
            let here = GeoPoint::CMAC.offset(&(self.position(t - self.gps_delay)));
            let ms = (t * 1000.0).round() as u32;
            GpsSample {
                fix: GpsFixType::Fix3d,
                latitude_deg: here.latitude_deg,
                longitude_deg: here.longitude_deg,
                altitude_msl_m: here.altitude_m,
                velocity_ned: self.v,
                satellites: 12,
                hdop: 0.8,
                vdop: 1.2,
                horizontal_accuracy_m: 0.5,
                vertical_accuracy_m: 1.0,
                speed_accuracy_mps: 0.1,
                week: 2300,
                time_of_week_ms: 100_000 + ms,
                delay_s: self.told_delay,
            }
        }

        /// This step's inputs; `edit` may change the GPS epoch when one is new.
        fn inputs(&mut self, edit: &mut dyn FnMut(f64, &mut GpsSample)) -> SensorInputs {
            let t = self.t();
            let h = -self.position(t - self.baro_age).z;
            let baro_new = self.k % self.baro_every == self.baro_phase;
            if self.gps && self.k.is_multiple_of(40) {
                let mut g = self.gps_sample(t);
                edit(t, &mut g);
                self.held = Some(g);
            }
            if !self.gps {
                self.held = None;
            }
            SensorInputs {
                gyro: Some(self.gyro_bias),
                accel: Some(
                    self.q.inverse() * Vector3::new(0.0, 0.0, -self.cfg.gravity)
                        + Vector3::new(0.0, 0.0, self.accel_bias_z),
                ),
                mag: Some(self.q.inverse() * self.field()),
                baro_pressure_pa: baro_new
                    .then(|| P0 * (1.0 - (h - 10.0) / 44_330.77).powf(1.0 / 0.190_263)),
                baro_delay_s: self.told_baro_age,
                gps: self.held,
                truth: None,
            }
        }

        fn run(&mut self, nav: &mut NavFilter, seconds: f64) {
            self.run_with(nav, seconds, &mut |_, _| {});
        }

        fn run_with(
            &mut self,
            nav: &mut NavFilter,
            seconds: f64,
            edit: &mut dyn FnMut(f64, &mut GpsSample),
        ) {
            let end = self.k + (seconds / DT).round() as u64;
            while self.k < end {
                let s = self.inputs(edit);
                nav.update(&self.cfg, Micros(self.k * 2500), &s, DT);
                self.k += 1;
            }
        }

        /// Estimated position minus the truth, in the origin's frame (the origin is the first
        /// fix, so the truth is offset by where that fix put it).
        fn position_error(&self, nav: &NavFilter) -> Vector3<f64> {
            let est = nav.location().expect("an origin");
            let truth = GeoPoint::CMAC.offset(&self.position(self.t()));
            est.ned_from(&truth)
        }
    }

    #[test]
    fn at_rest_with_gps_it_converges_and_says_so() {
        let mut w = World::new();
        let mut nav = NavFilter::default();
        w.run(&mut nav, 30.0);
        let s = nav.solution();
        assert!(
            s.attitude.angle_to(&w.q).to_degrees() < 0.1,
            "{}",
            s.attitude.angle_to(&w.q).to_degrees()
        );
        assert!(
            w.position_error(&nav).norm() < 0.05,
            "{}",
            w.position_error(&nav)
        );
        assert!(s.velocity_ned.norm() < 0.01);
        let f = s.flags;
        assert!(f.attitude && f.pos_horiz_abs && f.velocity_horiz && f.pos_vert_abs);
        assert!(!f.const_pos_mode && !f.gps_glitching);
        assert!(nav.counts().gps_fused > 250 && nav.counts().gps_rejected == 0);
        // Origin at the first fix: the vehicle's own position then.
        let o = nav.origin().unwrap();
        assert!(GeoPoint::CMAC.offset(&w.p0).ned_from(&o).xy().norm() < 1e-6);
    }

    #[test]
    fn learns_the_gyro_and_vertical_accelerometer_biases() {
        let mut w = World::new();
        w.gyro_bias = Vector3::new(0.01, -0.008, 0.005);
        w.accel_bias_z = 0.3;
        let mut nav = NavFilter::default();
        w.run(&mut nav, 120.0);
        let bias_err = (nav.gyro_bias() - w.gyro_bias).norm();
        assert!(bias_err < 5e-4, "gyro bias {:?}", nav.gyro_bias());
        assert!(
            (nav.accel_bias_z() - 0.3).abs() < 0.03,
            "accel bias {}",
            nav.accel_bias_z()
        );
        let s = nav.solution();
        assert!(s.attitude.angle_to(&w.q).to_degrees() < 0.2);
        assert!(s.rates.norm() < 5e-4, "bias-corrected rates {:?}", s.rates);
        assert!(s.climb_rate().abs() < 0.02);
    }

    #[test]
    fn a_50_m_glitch_for_5_s_is_refused_and_reported() {
        let mut w = World::new();
        let mut nav = NavFilter::default();
        w.run(&mut nav, 20.0);
        let mut worst: f64 = 0.0;
        let mut glitching = false;
        let mut glitch = |t: f64, g: &mut GpsSample| {
            if (20.0..25.0).contains(&t) {
                g.latitude_deg += (50.0 / geo::EARTH_RADIUS_M).to_degrees();
            }
        };
        for _ in 0..(10 * 40) {
            w.run_with(&mut nav, 0.025, &mut glitch);
            worst = worst.max(w.position_error(&nav).norm());
            glitching |= nav.solution().flags.gps_glitching;
        }
        assert!(worst < 3.0, "moved {worst} m");
        assert!(glitching, "the glitch was flagged");
        assert!(!nav.solution().flags.gps_glitching, "and cleared");
        assert!(nav.counts().gps_rejected >= 45, "{:?}", nav.counts());
        assert!(w.position_error(&nav).norm() < 0.2);
    }

    #[test]
    fn a_position_refused_for_the_retry_time_resets_to_the_gps() {
        let mut w = World::new();
        let mut nav = NavFilter::default();
        w.run(&mut nav, 20.0);
        let north = (50.0 / geo::EARTH_RADIUS_M).to_degrees();
        let mut jump = |t: f64, g: &mut GpsSample| {
            if t >= 20.0 {
                g.latitude_deg += north;
            }
        };
        w.run_with(&mut nav, GPS_RETRY_S - 0.5, &mut jump);
        assert!(w.position_error(&nav).norm() < 3.0, "still refused");
        w.run_with(&mut nav, 1.5, &mut jump);
        let e = w.position_error(&nav);
        assert!(
            (e.x - 50.0).abs() < 0.5 && e.y.abs() < 0.5,
            "reset to the GPS: {e}"
        );
        assert!(!nav.solution().flags.gps_glitching);
        assert!(nav.solution().flags.pos_horiz_abs);
    }

    /// 5 m/s north, the receiver 0.2 s late and reporting `told` s of lag, `GPS_DELAY_MS`
    /// `param_ms`: the mean north error of the estimate over 1 s after 30 s, m, and the filter.
    fn north_error_at_5_m_s(told: f64, param_ms: f64) -> (f64, NavFilter) {
        let mut w = World::new();
        w.v = Vector3::new(5.0, 0.0, 0.0);
        w.told_delay = told;
        let mut p = Params::default();
        p.set("GPS_DELAY_MS", param_ms).unwrap();
        w.cfg = NavConfig::from_params(&p);
        let mut nav = NavFilter::default();
        w.run(&mut nav, 30.0);
        let mut sum = 0.0;
        for _ in 0..400 {
            w.run(&mut nav, DT);
            sum += w.position_error(&nav).x;
        }
        (sum / 400.0, nav)
    }

    #[test]
    fn a_delayed_gps_is_fused_at_its_measurement_time() {
        // Taken at arrival, the estimate would lag by a metre.
        let (aligned, nav) = north_error_at_5_m_s(0.2, 0.0);
        assert!(aligned.abs() < 0.1, "with the delay: {aligned} m");
        assert!(nav.solution().test_ratios.pos_horiz < 0.1);
        let (naive, _) = north_error_at_5_m_s(0.0, 0.0);
        assert!(naive < -0.6, "fused at arrival it lags: {naive} m");
    }

    #[test]
    fn gps_delay_ms_overrides_the_lag_the_receiver_reports() {
        // A driver that cannot tell its receiver's lag reports none: GPS_DELAY_MS 200 puts the
        // fix back at its measurement time; 0 keeps the report.
        let (overridden, _) = north_error_at_5_m_s(0.0, 200.0);
        assert!(overridden.abs() < 0.1, "GPS_DELAY_MS 200: {overridden} m");
        let (reported, _) = north_error_at_5_m_s(0.0, 0.0);
        assert!(
            reported < -0.6,
            "GPS_DELAY_MS 0 takes the report (0 s): {reported} m"
        );
    }

    #[test]
    fn without_gps_attitude_height_and_climb_come_from_the_imu_and_baro() {
        let mut w = World::new();
        w.gps = false;
        w.v = Vector3::new(0.0, 0.0, -1.0);
        let mut nav = NavFilter::default();
        w.run(&mut nav, 10.0);
        // The step to 1 m/s is not in the synthetic IMU: the baro alone must bring the
        // estimate to the climb.
        w.run(&mut nav, 20.0);
        let s = nav.solution();
        let truth_h = -w.position(w.t()).z;
        assert!(
            (s.height() - (truth_h - 10.0)).abs() < 0.5,
            "{} vs {}",
            s.height(),
            truth_h - 10.0
        );
        assert!((s.climb_rate() - 1.0).abs() < 0.1, "{}", s.climb_rate());
        let f = s.flags;
        assert!(f.attitude && f.pos_vert_abs && f.velocity_vert);
        assert!(f.const_pos_mode && !f.pos_horiz_abs && !f.velocity_horiz);
        assert!(nav.origin().is_none() && nav.location().is_none());
    }

    /// Height error (estimate − truth, m) averaged over 1 s of a 2 m/s climb without GPS, the
    /// barometer 20 ms late and reporting `told` as its age.
    fn climb_height_error(told: f64, every: u64, phase: u64) -> (f64, NavFilter) {
        let mut w = World::new();
        w.gps = false;
        w.baro_age = 0.02;
        w.told_baro_age = told;
        w.baro_every = every;
        w.baro_phase = phase;
        w.v = Vector3::new(0.0, 0.0, -2.0);
        let mut nav = NavFilter::default();
        w.run(&mut nav, 30.0);
        let mut sum = 0.0;
        for _ in 0..400 {
            w.run(&mut nav, DT);
            // The truth above the filter's datum, its first barometer sample.
            let h = -w.position(w.t()).z;
            let pa = P0 * (1.0 - (h - 10.0) / 44_330.77).powf(1.0 / 0.190_263);
            let truth = baro_height(pa, nav.baro_ref_pa.expect("a datum"));
            sum += nav.solution().height() - truth;
        }
        (sum / 400.0, nav)
    }

    #[test]
    fn a_delayed_barometer_is_fused_at_its_measurement_time() {
        // 2 m/s up, the pressure 20 ms old: fused at arrival the height lags by 4 cm.
        let (aligned, nav) = climb_height_error(0.02, 1, 0);
        let (naive, _) = climb_height_error(0.0, 1, 0);
        eprintln!("height error with the age {aligned} m, at arrival {naive} m");
        assert!(aligned.abs() < 0.01, "with its age: {aligned} m");
        assert!(naive < -0.03, "fused at arrival it lags: {naive} m");
        assert!((nav.solution().climb_rate() - 2.0).abs() < 0.05);
        assert_eq!(nav.counts().baro_malformed, 0);
    }

    #[test]
    fn a_barometer_sample_between_two_fusion_steps_is_fused_at_the_next() {
        // As the MS5611 driver gives them: once, on the step its conversion is read, every 4th
        // step at 400 Hz, two steps after the filter's fusion step.
        let (error, nav) = climb_height_error(0.02, 4, 2);
        assert!(error.abs() < 0.01, "{error} m");
        let f = nav.solution().flags;
        assert!(f.pos_vert_abs && f.velocity_vert, "{f:?}");
    }

    #[test]
    fn a_barometer_age_outside_the_buffer_loses_the_sample_and_counts_it() {
        for bad in [f64::NAN, -0.001, BARO_MAX_DELAY_S + 0.01, f64::INFINITY] {
            let mut w = World::new();
            w.gps = false;
            w.told_baro_age = bad;
            let mut nav = NavFilter::default();
            w.run(&mut nav, 2.0);
            assert_eq!(nav.counts().baro_malformed, 800, "age {bad}");
            assert!(!nav.solution().flags.pos_vert_abs, "age {bad}: no height");
        }
    }

    #[test]
    fn without_gps_the_attitude_holds_for_minutes() {
        let mut w = World::new();
        w.gps = false;
        w.gyro_bias = Vector3::new(0.004, -0.003, 0.002);
        let mut nav = NavFilter::default();
        w.run(&mut nav, 300.0);
        let s = nav.solution();
        assert!(
            s.attitude.angle_to(&w.q).to_degrees() < 0.5,
            "{}",
            s.attitude.angle_to(&w.q).to_degrees()
        );
        assert!(s.velocity_ned.norm() < 0.1, "{:?}", s.velocity_ned);
    }

    #[test]
    fn bad_gps_epochs_are_refused_and_counted() {
        let mut w = World::new();
        let mut nav = NavFilter::default();
        w.run(&mut nav, 10.0);
        let before = nav.counts();
        let mut n = 0;
        let mut bad = |_t: f64, g: &mut GpsSample| {
            match n {
                0 => g.latitude_deg = f64::NAN,
                1 => g.satellites = 0,
                2 => g.time_of_week_ms -= 5_000,
                3 => g.longitude_deg += 1.0, // 90 km in 0.1 s
                4 => g.velocity_ned.x = f64::INFINITY,
                _ => {}
            }
            n += 1;
        };
        w.run_with(&mut nav, 0.5, &mut bad);
        assert_eq!(
            nav.counts().gps_malformed - before.gps_malformed,
            5,
            "{:?}",
            nav.counts()
        );
        assert!(w.position_error(&nav).norm() < 0.05);
        assert!(nav.solution().flags.pos_horiz_abs);
        assert!(nav.gps().unwrap().latitude_deg.is_finite());
        w.run(&mut nav, 1.0);
        assert!(
            nav.counts().gps_fused > before.gps_fused + 5,
            "the good epochs after are fused"
        );
    }

    #[test]
    fn a_gps_loss_drops_the_horizontal_solution_and_the_return_resets_it() {
        let mut w = World::new();
        let mut nav = NavFilter::default();
        w.run(&mut nav, 10.0);
        w.gps = false;
        w.run(&mut nav, GPS_TIMEOUT_S + 0.5);
        assert!(nav.solution().flags.const_pos_mode && !nav.solution().flags.pos_horiz_abs);
        w.gps = true;
        w.run(&mut nav, 1.0);
        assert!(nav.solution().flags.pos_horiz_abs);
        assert!(w.position_error(&nav).norm() < 0.1);
    }

    #[test]
    fn the_same_inputs_give_the_same_bits() {
        let run = || {
            let mut w = World::new();
            w.v = Vector3::new(1.0, -2.0, 0.1);
            w.gyro_bias = Vector3::new(0.003, 0.0, -0.001);
            let mut nav = NavFilter::default();
            w.run(&mut nav, 5.0);
            let s = nav.solution();
            (
                s.position_ned.map(f64::to_bits),
                s.attitude.coords.map(f64::to_bits),
            )
        };
        assert_eq!(run(), run());
    }
}
