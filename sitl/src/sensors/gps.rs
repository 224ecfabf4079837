//! The GPS receiver: a u-blox M8/M9-like navigation solution (NAV-PVT) at the airframe's rate.
//!
//! Each epoch (`k / rate` s of plant time) the receiver measures the true position and velocity,
//! adds its errors and delivers the solution `delay` seconds later, reporting that age as
//! `delay_s`: the pending queue holds at most `delay · rate + 2` solutions. Errors per axis:
//! a first-order Gauss-Markov walk (σ, τ from the airframe; vertical larger than horizontal)
//! plus white noise on position, white noise on velocity. Every epoch draws the same nine
//! numbers from the receiver's own stream (see [`GPS_STREAM`]), with or without faults, so a
//! fault never shifts the noise of a later epoch and adding the GPS shifted no other sensor.
//! No fix (no sample) before the airframe's cold-start time, a 3-D fix after.
//!
//! Degraded fixes (`gps=sats:N`) follow u-blox's rules: with N satellites the dilution of
//! precision grows as `nominal / N` (HDOP, VDOP, the errors and the reported accuracies all
//! scale by it); 4 or more satellites give a 3-D fix, 3 a 2-D fix (the altitude held at the
//! last 3-D one, the vertical accuracy at least [`FIX_2D_VERTICAL_ACCURACY_M`]), fewer no fix.

use std::collections::VecDeque;

use autopilot_core::nav::GeoPoint;
use autopilot_core::sensors::{GpsFixType, GpsSample};
use nalgebra::Vector3;
use serde::Deserialize;

use super::SensorFailure;
use crate::airframe::GpsModel;
use crate::noise::Noise;

/// The receiver's stream of the run's seed (1-4: IMU, mag, baro; 5: wind).
pub const GPS_STREAM: u32 = 6;
/// GPS week at plant time 0: 2024-01-01 00:00:00 UTC, a fixed epoch so runs are reproducible.
pub const START_WEEK: u16 = 2295;
/// GPS time of week at plant time 0, ms (Monday 00:00:00 UTC + 18 leap seconds).
pub const START_TOW_MS: u64 = 86_418_000;
/// Milliseconds in a GPS week.
pub const WEEK_MS: u64 = 604_800_000;
/// Least satellites for a 3-D fix.
pub const MIN_SATS_3D: u8 = 4;
/// Least satellites for a 2-D fix.
pub const MIN_SATS_2D: u8 = 3;
/// Vertical accuracy a 2-D fix reports at least, m (its altitude is a held guess).
pub const FIX_2D_VERTICAL_ACCURACY_M: f64 = 50.0;

/// The site the plant's NED origin sits at (the ground under the vehicle at the start).
/// Default: ArduPilot's SITL home, CMAC.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Home {
    /// Latitude, degrees, north positive.
    pub latitude_deg: f64,
    /// Longitude, degrees, east positive.
    pub longitude_deg: f64,
    /// Ground altitude above mean sea level, m.
    pub altitude_m: f64,
}

impl Default for Home {
    fn default() -> Self {
        let c = GeoPoint::CMAC;
        Home {
            latitude_deg: c.latitude_deg,
            longitude_deg: c.longitude_deg,
            altitude_m: c.altitude_m,
        }
    }
}

impl Home {
    /// As a geodetic point.
    pub fn point(&self) -> GeoPoint {
        GeoPoint {
            latitude_deg: self.latitude_deg,
            longitude_deg: self.longitude_deg,
            altitude_m: self.altitude_m,
        }
    }

    /// Whether the values are a place on Earth (latitude within ±90°, short of the poles where
    /// the flat-earth offsets break down; longitude within ±180°; altitude −500..9000 m).
    pub fn is_valid(&self) -> bool {
        self.latitude_deg.is_finite()
            && self.latitude_deg.abs() <= 89.0
            && self.longitude_deg.is_finite()
            && self.longitude_deg.abs() <= 180.0
            && (-500.0..=9000.0).contains(&self.altitude_m)
    }
}

/// GPS faults acting at one instant.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GpsFaults {
    /// Silent (no solution) or stuck (the solution frozen, time still counting).
    pub failure: Option<SensorFailure>,
    /// A position jump north, m (0: none).
    pub glitch_north_m: f64,
    /// Satellites in view, when degraded.
    pub satellites: Option<u8>,
}

/// True kinematics the receiver measures.
#[derive(Debug, Clone, Copy)]
pub struct GpsTruth {
    /// Position NED from home, m.
    pub position_ned: Vector3<f64>,
    /// Velocity NED, m/s.
    pub velocity_ned: Vector3<f64>,
}

/// A solution measured, waiting for its delivery time.
#[derive(Debug, Clone, Copy)]
struct Pending {
    measured_s: f64,
    /// `None`: the epoch had no fix.
    sample: Option<GpsSample>,
}

/// The simulated receiver.
#[derive(Debug, Clone)]
pub struct Gps {
    /// Noise model in use (zeros with noise off).
    model: GpsModel,
    /// The model as the airframe states it: what the receiver claims as its accuracy.
    claimed: GpsModel,
    home: GeoPoint,
    rng: Noise,
    /// Gauss-Markov error, NED, m.
    walk: Vector3<f64>,
    period: f64,
    next_epoch: u64,
    pending: VecDeque<Pending>,
    capacity: usize,
    output: Option<GpsSample>,
    /// Last solution measured with no fault: what a stuck receiver repeats.
    last_good: Option<GpsSample>,
    /// Altitude of the last 3-D fix: what a 2-D fix holds.
    last_3d_altitude: Option<f64>,
}

impl Gps {
    /// A receiver at `home`; `noise = false` gives the exact (delayed) truth.
    pub fn new(model: &GpsModel, noise: bool, seed: u64, home: GeoPoint) -> Self {
        let claimed = *model;
        let mut model = *model;
        if !noise {
            model.horizontal_walk = 0.0;
            model.vertical_walk = 0.0;
            model.horizontal_noise = 0.0;
            model.vertical_noise = 0.0;
            model.velocity_noise = 0.0;
        }
        let mut rng = Noise::stream(seed, GPS_STREAM);
        // Start in the walk's stationary distribution.
        let w = rng.gaussian3();
        let walk = Vector3::new(
            w.x * model.horizontal_walk,
            w.y * model.horizontal_walk,
            w.z * model.vertical_walk,
        );
        let capacity = (model.delay * model.rate).ceil() as usize + 2;
        Gps {
            model,
            claimed,
            home,
            rng,
            walk,
            period: 1.0 / model.rate,
            next_epoch: 0,
            pending: VecDeque::with_capacity(capacity),
            capacity,
            output: None,
            last_good: None,
            last_3d_altitude: None,
        }
    }

    /// Measures every epoch due at `t` and delivers every solution whose delay has passed.
    pub fn update(&mut self, t: f64, truth: &GpsTruth, faults: &GpsFaults) {
        if faults.failure == Some(SensorFailure::Silent) {
            // Off the air: nothing measured, nothing delivered, nothing held.
            while self.epoch_time(self.next_epoch) <= t + 1e-9 {
                self.draw();
                self.next_epoch += 1;
            }
            self.pending.clear();
            self.output = None;
            return;
        }
        while self.epoch_time(self.next_epoch) <= t + 1e-9 {
            let (walk, white, vel) = self.draw();
            let sample = self.measure(t, truth, faults, walk + white, vel);
            // Bounded whatever the caller's step: a plant stepped in huge frames loses the
            // oldest pending solution rather than growing the queue.
            if self.pending.len() == self.capacity {
                self.pending.pop_front();
            }
            self.pending.push_back(Pending {
                measured_s: t,
                sample,
            });
            self.next_epoch += 1;
        }
        while let Some(p) = self.pending.front() {
            if t + 1e-9 < p.measured_s + self.model.delay {
                break;
            }
            let p = self.pending.pop_front().expect("front exists");
            self.output = p.sample.map(|mut s| {
                s.delay_s = t - p.measured_s;
                s
            });
        }
    }

    /// The latest delivered solution (held between epochs); `None` without a fix.
    pub fn sample(&self) -> Option<GpsSample> {
        self.output
    }

    fn epoch_time(&self, k: u64) -> f64 {
        k as f64 * self.period
    }

    /// One epoch's draws: the walk's step, white position noise, white velocity noise.
    fn draw(&mut self) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let m = &self.model;
        let a = (-self.period / m.walk_tau).exp();
        let k = (1.0 - a * a).sqrt();
        let w = self.rng.gaussian3();
        self.walk = self.walk * a
            + Vector3::new(
                w.x * m.horizontal_walk,
                w.y * m.horizontal_walk,
                w.z * m.vertical_walk,
            ) * k;
        let p = self.rng.gaussian3();
        let white = Vector3::new(
            p.x * m.horizontal_noise,
            p.y * m.horizontal_noise,
            p.z * m.vertical_noise,
        );
        let v = self.rng.gaussian3() * m.velocity_noise;
        (self.walk, white, v)
    }

    fn measure(
        &mut self,
        t: f64,
        truth: &GpsTruth,
        faults: &GpsFaults,
        position_error: Vector3<f64>,
        velocity_error: Vector3<f64>,
    ) -> Option<GpsSample> {
        if t + 1e-9 < self.model.cold_start {
            return None;
        }
        let ms = START_TOW_MS + (t * 1000.0).round() as u64;
        let (week, time_of_week_ms) = (START_WEEK + (ms / WEEK_MS) as u16, (ms % WEEK_MS) as u32);
        if faults.failure == Some(SensorFailure::Stuck) {
            // The navigation engine hangs while the time keeps counting.
            return self.last_good.map(|s| GpsSample {
                week,
                time_of_week_ms,
                ..s
            });
        }
        let nominal = self.claimed.satellites;
        let satellites = faults.satellites.unwrap_or(nominal);
        if satellites < MIN_SATS_2D {
            return None;
        }
        let dop = f64::from(nominal) / f64::from(satellites.max(1));
        let mut ned = truth.position_ned + position_error * dop;
        ned.x += faults.glitch_north_m;
        let point = self.home.offset(&ned);
        let c = &self.claimed;
        let h_acc = c.horizontal_walk.hypot(c.horizontal_noise) * dop;
        let mut v_acc = c.vertical_walk.hypot(c.vertical_noise) * dop;
        let (fix, altitude) = if satellites >= MIN_SATS_3D {
            self.last_3d_altitude = Some(point.altitude_m);
            (GpsFixType::Fix3d, point.altitude_m)
        } else {
            v_acc = v_acc.max(FIX_2D_VERTICAL_ACCURACY_M);
            (
                GpsFixType::Fix2d,
                self.last_3d_altitude.unwrap_or(self.home.altitude_m),
            )
        };
        let sample = GpsSample {
            fix,
            latitude_deg: point.latitude_deg,
            longitude_deg: point.longitude_deg,
            altitude_msl_m: altitude,
            velocity_ned: truth.velocity_ned + velocity_error * dop,
            satellites,
            hdop: c.hdop * dop,
            vdop: c.vdop * dop,
            horizontal_accuracy_m: h_acc,
            vertical_accuracy_m: v_acc,
            speed_accuracy_mps: c.velocity_noise * dop,
            week,
            time_of_week_ms,
            delay_s: 0.0,
        };
        if *faults == GpsFaults::default() {
            self.last_good = Some(sample);
        }
        Some(sample)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::airframe::Airframe;

    fn still() -> GpsTruth {
        GpsTruth {
            position_ned: Vector3::new(10.0, -5.0, -2.0),
            velocity_ned: Vector3::zeros(),
        }
    }

    fn run(gps: &mut Gps, from: u64, to: u64, faults: &GpsFaults) {
        for k in from..to {
            gps.update(k as f64 * 0.0025, &still(), faults);
        }
    }

    #[test]
    fn exact_truth_with_noise_off_after_cold_start() {
        let model = Airframe::default_quad().sensors.gps;
        let mut gps = Gps::new(&model, false, 1, GeoPoint::CMAC);
        let cold = (model.cold_start / 0.0025) as u64;
        run(&mut gps, 0, cold, &GpsFaults::default());
        assert_eq!(gps.sample(), None, "no fix during cold start");
        run(&mut gps, cold, cold + 400, &GpsFaults::default());
        let s = gps.sample().expect("a fix after cold start");
        assert_eq!(s.fix, GpsFixType::Fix3d);
        let ned = GeoPoint {
            latitude_deg: s.latitude_deg,
            longitude_deg: s.longitude_deg,
            altitude_m: s.altitude_msl_m,
        }
        .ned_from(&GeoPoint::CMAC);
        assert!((ned - still().position_ned).norm() < 1e-6, "{ned}");
        assert!(s.horizontal_accuracy_m > 0.0, "claims its accuracy anyway");
    }

    #[test]
    fn two_d_fix_holds_altitude_and_too_few_satellites_lose_the_fix() {
        let model = Airframe::default_quad().sensors.gps;
        let mut gps = Gps::new(&model, true, 2, GeoPoint::CMAC);
        run(&mut gps, 0, 2000, &GpsFaults::default());
        let alt = gps.sample().unwrap().altitude_msl_m;
        let three = GpsFaults {
            satellites: Some(3),
            ..Default::default()
        };
        run(&mut gps, 2000, 2400, &three);
        let s = gps.sample().unwrap();
        assert_eq!((s.fix, s.satellites), (GpsFixType::Fix2d, 3));
        assert!(s.vertical_accuracy_m >= FIX_2D_VERTICAL_ACCURACY_M);
        assert!((s.altitude_msl_m - alt).abs() < 5.0);
        let two = GpsFaults {
            satellites: Some(2),
            ..Default::default()
        };
        run(&mut gps, 2400, 2800, &two);
        assert_eq!(gps.sample(), None);
    }

    #[test]
    fn week_rolls_over() {
        // 2024-01-01 is Monday: the week ends 6 days (less 18 s of leap seconds) later.
        let to_end_s = (WEEK_MS - START_TOW_MS) as f64 / 1000.0;
        let model = Airframe::default_quad().sensors.gps;
        let mut gps = Gps::new(&model, false, 1, GeoPoint::CMAC);
        let mut t = to_end_s - 1.0;
        gps.next_epoch = (t * model.rate).round() as u64;
        while t < to_end_s + 1.0 {
            gps.update(t, &still(), &GpsFaults::default());
            t += 0.1;
        }
        let s = gps.sample().unwrap();
        assert_eq!(s.week, START_WEEK + 1);
        assert!(s.time_of_week_ms < 1000, "{}", s.time_of_week_ms);
    }
}
