//! Validation of state replies, done once, here, for every reader.
//!
//! A reply is plant data from outside the process: every field is checked for finite and
//! physical range, the quaternion for unit norm, the timestamp for a plausible step. A bad
//! optional sensor field is dropped (the reader treats it as a lost sample of that sensor); a
//! bad timestamp, attitude, position or velocity drops the whole sample. Nothing non-finite or
//! out of range ever comes out of [`ReplyChecker::check`].

use crate::StateReply;

/// Largest body rate a real IMU reports: ±2000 °/s ≈ 34.9 rad/s.
pub const GYRO_MAX_RAD_S: f64 = 35.0;
/// Largest specific force: ±16 g.
pub const ACCEL_MAX_M_S2: f64 = 16.0 * 9.806_65;
/// Largest magnetometer component, gauss (Earth's field is under 0.7; sensors saturate at 4-16).
pub const MAG_MAX_GAUSS: f64 = 16.0;
/// Static pressure range, Pa: from about 16 km up to below the Dead Sea.
pub const PRESSURE_RANGE_PA: std::ops::RangeInclusive<f64> = 10_000.0..=120_000.0;
/// Air temperature range, °C.
pub const TEMPERATURE_RANGE_C: std::ops::RangeInclusive<f64> = -90.0..=150.0;
/// Battery terminal voltage range, V.
pub const VOLTAGE_RANGE_V: std::ops::RangeInclusive<f64> = 0.0..=100.0;
/// Battery current magnitude, A.
pub const CURRENT_MAX_A: f64 = 1_000.0;
/// Largest rotor speed, rpm, and the most rotors a reply may list.
pub const RPM_MAX: f64 = 100_000.0;
/// Most rotors a reply may list (a 32-channel servo packet).
pub const MOTORS_MAX: usize = 32;
/// Largest distance from the origin, m (a SITL flight, not a satellite).
pub const POSITION_MAX_M: f64 = 100_000.0;
/// Largest vehicle or wind speed, m/s.
pub const VELOCITY_MAX_M_S: f64 = 200.0;
/// Largest plant time, s (115 days): far past any flight, far below what µs in an i64 hold.
pub const TIMESTAMP_MAX_S: f64 = 1e7;
/// The quaternion's norm may be off by this much (rounding in the JSON text); it is then
/// normalised. Further off (a zero quaternion) it is not an attitude.
pub const QUATERNION_NORM_TOLERANCE: f64 = 0.01;
/// A plant restart is recognised only at a time this close to 0, s.
pub const RESTART_MAX_S: f64 = 1.0;
/// GPS altitude range, m AMSL: below the Dead Sea shore to far above any multirotor.
pub const GPS_ALTITUDE_RANGE_M: std::ops::RangeInclusive<f64> = -1_000.0..=50_000.0;
/// Largest dilution of precision (u-blox reports up to 99.99).
pub const GPS_DOP_MAX: f64 = 100.0;
/// Largest position accuracy a receiver reports, m.
pub const GPS_ACCURACY_MAX_M: f64 = 10_000.0;
/// Largest speed accuracy, m/s.
pub const GPS_SPEED_ACCURACY_MAX_M_S: f64 = 100.0;
/// Largest solution age, s (older is not a navigation solution).
pub const GPS_DELAY_MAX_S: f64 = 2.0;
/// Most RC channels a reply may carry (MAVLink's RC_CHANNELS has 18).
pub const RC_CHANNELS_MAX: usize = 18;
/// Longest pulse a reply may carry, µs (the plant's transmitter sends up to 3000 so the
/// autopilot's own range check is tried; past that it is not a pulse but a broken plant).
pub const RC_US_MAX: u16 = 3000;

/// Milliseconds in a GPS week: a time of week is below it.
pub const GPS_WEEK_MS: u32 = 604_800_000;
/// Highest MAVLink GPS_FIX_TYPE a reply may give (6 = RTK fixed).
pub const GPS_FIX_TYPE_MAX: u8 = 6;

/// What was wrong with a reply, one kind per field. Counted and warned about by kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Fault {
    /// Timestamp not finite, negative or past [`TIMESTAMP_MAX_S`].
    Timestamp,
    /// Timestamp back in time (not a plant restart).
    TimeBack,
    /// Timestamp ahead by more than a plausible step.
    TimeJump,
    /// Quaternion not finite or not of unit norm.
    Quaternion,
    /// Position not finite or too far.
    Position,
    /// Velocity not finite or too fast.
    Velocity,
    /// Gyro not finite or beyond ±2000 °/s.
    Gyro,
    /// Accelerometer not finite or beyond ±16 g.
    Accel,
    /// Magnetometer not finite or out of range.
    Mag,
    /// Barometer pressure or temperature not finite or out of range.
    Baro,
    /// Battery voltage or current not finite or out of range.
    Battery,
    /// Rotor speeds not finite, negative, too fast or too many.
    Motor,
    /// Wind not finite or too fast.
    Wind,
    /// Airspeed not finite, negative or too fast.
    Airspeed,
    /// GPS solution malformed, not finite, out of range, or a fix with too few satellites.
    Gps,
    /// GPS time of week behind the last accepted one (same week), or the week behind.
    GpsTime,
    /// RC receiver block malformed, more than [`RC_CHANNELS_MAX`] channels or a pulse past
    /// [`RC_US_MAX`].
    Rc,
}

impl Fault {
    /// Every kind, for counters.
    pub const ALL: [Fault; 17] = [
        Fault::Timestamp,
        Fault::TimeBack,
        Fault::TimeJump,
        Fault::Quaternion,
        Fault::Position,
        Fault::Velocity,
        Fault::Gyro,
        Fault::Accel,
        Fault::Mag,
        Fault::Baro,
        Fault::Battery,
        Fault::Motor,
        Fault::Wind,
        Fault::Airspeed,
        Fault::Gps,
        Fault::GpsTime,
        Fault::Rc,
    ];

    /// A short stable name for counters, logs and STATUSTEXT.
    pub fn kind(self) -> &'static str {
        match self {
            Fault::Timestamp => "timestamp",
            Fault::TimeBack => "time_back",
            Fault::TimeJump => "time_jump",
            Fault::Quaternion => "quaternion",
            Fault::Position => "position",
            Fault::Velocity => "velocity",
            Fault::Gyro => "gyro",
            Fault::Accel => "accel",
            Fault::Mag => "mag",
            Fault::Baro => "baro",
            Fault::Battery => "battery",
            Fault::Motor => "motor",
            Fault::Wind => "wind",
            Fault::Airspeed => "airspeed",
            Fault::Gps => "gps",
            Fault::GpsTime => "gps_time",
            Fault::Rc => "rc",
        }
    }

    /// Whether this fault costs the whole sample (time, attitude, position, velocity are
    /// required) rather than one sensor's field.
    pub fn drops_sample(self) -> bool {
        matches!(
            self,
            Fault::Timestamp
                | Fault::TimeBack
                | Fault::TimeJump
                | Fault::Quaternion
                | Fault::Position
                | Fault::Velocity
        )
    }
}

/// The checker's verdict on one reply.
// One verdict at a time, moved straight out: boxing the sample would only add an allocation.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// A usable sample: every remaining field is finite and in range, the quaternion unit.
    /// `faults` lists the fields that were dropped (empty for a clean reply).
    Sample(StateReply, Vec<Fault>),
    /// The same timestamp as the last accepted sample: a duplicate answer to a resent frame.
    /// Not a fault; skip it and keep waiting for the fresh one.
    Stale,
    /// Not a sample (the first fault says why, the others were also found).
    Dropped(Vec<Fault>),
}

/// Checks replies in order. Its state is the last accepted timestamp and how many samples were
/// dropped since, which widens the plausible step (the plant stepped while we dropped).
#[derive(Debug, Clone)]
pub struct ReplyChecker {
    period_s: f64,
    last: Option<f64>,
    dropped_since: u32,
    counts: [u64; Fault::ALL.len()],
    stale: u64,
    /// GPS time (week, ms of week) of the last accepted GPS solution.
    last_gps: Option<(u16, u32)>,
}

/// Whether a GPS block is a plausible navigation solution (the time order is checked apart).
pub fn gps_valid(g: &crate::Gps) -> bool {
    let sats_for_fix = match g.fix_type {
        0 | 1 => 0,
        2 => 3,
        _ => 4,
    };
    g.fix_type <= GPS_FIX_TYPE_MAX
        && g.sats >= sats_for_fix
        && (-90.0..=90.0).contains(&g.lat)
        && (-180.0..=180.0).contains(&g.lon)
        && GPS_ALTITUDE_RANGE_M.contains(&g.alt)
        && finite3(&g.vel_ned, VELOCITY_MAX_M_S)
        && norm3(&g.vel_ned) <= VELOCITY_MAX_M_S
        && (0.0..=GPS_DOP_MAX).contains(&g.hdop)
        && (0.0..=GPS_DOP_MAX).contains(&g.vdop)
        && (0.0..=GPS_ACCURACY_MAX_M).contains(&g.h_acc)
        && (0.0..=GPS_ACCURACY_MAX_M).contains(&g.v_acc)
        && (0.0..=GPS_SPEED_ACCURACY_MAX_M_S).contains(&g.s_acc)
        && g.tow_ms < GPS_WEEK_MS
        && (0.0..=GPS_DELAY_MAX_S).contains(&g.delay)
}

fn finite3(a: &[f64; 3], max: f64) -> bool {
    a.iter().all(|x| x.is_finite() && x.abs() <= max)
}

fn norm3(a: &[f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt()
}

impl ReplyChecker {
    /// A checker for a link stepping `frame_rate_hz` frames per simulated second (one frame
    /// advances the plant `1 / frame_rate_hz`). A rate of 0 is taken as 1 Hz.
    pub fn new(frame_rate_hz: u16) -> Self {
        ReplyChecker {
            period_s: 1.0 / f64::from(frame_rate_hz.max(1)),
            last: None,
            dropped_since: 0,
            counts: [0; Fault::ALL.len()],
            stale: 0,
            last_gps: None,
        }
    }

    /// Checks one reply. `after_silence`: the plant did not answer for a while (the reader
    /// resent its frame), so a restart of the plant (time back near 0) is plausible.
    pub fn check(&mut self, mut r: StateReply, after_silence: bool) -> Verdict {
        let mut faults = Vec::new();
        let t = r.timestamp;
        let mut restarted = false;
        if !(t.is_finite() && (0.0..=TIMESTAMP_MAX_S).contains(&t)) {
            faults.push(Fault::Timestamp);
        } else if let Some(last) = self.last {
            // One frame steps one period; each dropped sample was a step too. Half a period of
            // slack for rounding in the JSON text.
            let max_step = self.period_s * (1.5 + f64::from(self.dropped_since));
            // After silence the frame was resent because its answer never came, so an answer
            // at the last sample's own time is not a duplicate but a new plant that reached
            // that time again: killed in its first frames and restarted, its first step lands
            // on the time the old one last sent (seen: 179 "duplicates", the link never back).
            let restart = after_silence && t <= RESTART_MAX_S;
            if t == last && !restart {
                self.stale += 1;
                return Verdict::Stale;
            } else if t <= last {
                if restart {
                    restarted = true;
                } else {
                    faults.push(Fault::TimeBack);
                }
            } else if t - last > max_step {
                faults.push(Fault::TimeJump);
            }
        }
        let q = r.quaternion;
        let qn = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
        if q.iter().all(|x| x.is_finite())
            && qn.is_finite()
            && (qn - 1.0).abs() <= QUATERNION_NORM_TOLERANCE
        {
            r.quaternion = q.map(|x| x / qn);
        } else {
            faults.push(Fault::Quaternion);
        }
        if !(finite3(&r.position, POSITION_MAX_M) && norm3(&r.position) <= POSITION_MAX_M) {
            faults.push(Fault::Position);
        }
        if !(finite3(&r.velocity, VELOCITY_MAX_M_S) && norm3(&r.velocity) <= VELOCITY_MAX_M_S) {
            faults.push(Fault::Velocity);
        }
        // Optional fields: a bad one is dropped, the sample kept.
        let mut drop_if = |bad: bool, fault: Fault| {
            if bad {
                faults.push(fault);
            }
            bad
        };
        if r.imu
            .gyro
            .is_some_and(|g| drop_if(!finite3(&g, GYRO_MAX_RAD_S), Fault::Gyro))
        {
            r.imu.gyro = None;
        }
        if r.imu
            .accel_body
            .is_some_and(|a| drop_if(!finite3(&a, ACCEL_MAX_M_S2), Fault::Accel))
        {
            r.imu.accel_body = None;
        }
        if r.mag
            .is_some_and(|m| drop_if(!finite3(&m, MAG_MAX_GAUSS), Fault::Mag))
        {
            r.mag = None;
        }
        if r.baro.is_some_and(|b| {
            drop_if(
                !(PRESSURE_RANGE_PA.contains(&b.pressure)
                    && TEMPERATURE_RANGE_C.contains(&b.temperature)),
                Fault::Baro,
            )
        }) {
            r.baro = None;
        }
        if r.battery.is_some_and(|b| {
            drop_if(
                !(VOLTAGE_RANGE_V.contains(&b.voltage)
                    && b.current.is_finite()
                    && b.current.abs() <= CURRENT_MAX_A),
                Fault::Battery,
            )
        }) {
            r.battery = None;
        }
        if r.motor.as_ref().is_some_and(|m| {
            drop_if(
                m.rpm.len() > MOTORS_MAX || !m.rpm.iter().all(|x| (0.0..=RPM_MAX).contains(x)),
                Fault::Motor,
            )
        }) {
            r.motor = None;
        }
        if r.velocity_wind.is_some_and(|w| {
            drop_if(
                !(finite3(&w, VELOCITY_MAX_M_S) && norm3(&w) <= VELOCITY_MAX_M_S),
                Fault::Wind,
            )
        }) {
            r.velocity_wind = None;
        }
        if r.airspeed
            .is_some_and(|a| drop_if(!(0.0..=VELOCITY_MAX_M_S).contains(&a), Fault::Airspeed))
        {
            r.airspeed = None;
        }
        if r.rc.as_ref().is_some_and(|rc| {
            drop_if(
                rc.channels.len() > RC_CHANNELS_MAX || rc.channels.iter().any(|&us| us > RC_US_MAX),
                Fault::Rc,
            )
        }) {
            r.rc = None;
        }
        let gps_time = match r.gps {
            Some(g) if drop_if(!gps_valid(&g), Fault::Gps) => {
                r.gps = None;
                None
            }
            Some(g) => {
                let now = (g.week, g.tow_ms);
                let last = if restarted { None } else { self.last_gps };
                if last.is_some_and(|l| now < l) {
                    faults.push(Fault::GpsTime);
                    r.gps = None;
                    None
                } else {
                    Some(now)
                }
            }
            None => None,
        };
        for f in &faults {
            self.counts[*f as usize] += 1;
        }
        if faults.iter().any(|f| f.drops_sample()) {
            // Required fields first, so the first fault is the reason.
            faults.sort_by_key(|f| !f.drops_sample());
            self.dropped_since = self.dropped_since.saturating_add(1);
            return Verdict::Dropped(faults);
        }
        self.last = Some(t);
        self.dropped_since = 0;
        if restarted {
            self.last_gps = None;
        }
        if gps_time.is_some() {
            self.last_gps = gps_time;
        }
        Verdict::Sample(r, faults)
    }

    /// How many replies had `fault` so far.
    pub fn count(&self, fault: Fault) -> u64 {
        self.counts[fault as usize]
    }

    /// Duplicate answers skipped so far.
    pub fn stale(&self) -> u64 {
        self.stale
    }

    /// The faults seen so far with their counts, in [`Fault::ALL`] order.
    pub fn counts(&self) -> impl Iterator<Item = (Fault, u64)> + '_ {
        Fault::ALL
            .iter()
            .map(|&f| (f, self.count(f)))
            .filter(|&(_, n)| n > 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Baro, Battery, Imu, Motors};

    const RATE: u16 = 400;
    const DT: f64 = 1.0 / 400.0;

    fn reply(t: f64) -> StateReply {
        StateReply {
            timestamp: t,
            imu: Imu {
                gyro: Some([0.01, -0.02, 0.0]),
                accel_body: Some([0.0, 0.0, -9.81]),
            },
            position: [0.0, 0.0, -1.0],
            velocity: [0.0; 3],
            quaternion: [1.0, 0.0, 0.0, 0.0],
            velocity_wind: Some([1.0, 0.0, 0.0]),
            airspeed: Some(1.0),
            battery: Some(Battery {
                voltage: 16.0,
                current: 10.0,
            }),
            motor: Some(Motors {
                rpm: vec![5000.0; 4],
            }),
            mag: Some([0.2, 0.0, 0.4]),
            baro: Some(Baro {
                pressure: 101_300.0,
                temperature: 15.0,
            }),
            gps: None,
            rc: None,
        }
    }

    /// A checker that has accepted samples up to `t`.
    fn at(t: f64) -> ReplyChecker {
        let mut c = ReplyChecker::new(RATE);
        assert!(matches!(c.check(reply(t), false), Verdict::Sample(_, f) if f.is_empty()));
        c
    }

    fn faults(v: &Verdict) -> Vec<Fault> {
        match v {
            Verdict::Sample(_, f) | Verdict::Dropped(f) => f.clone(),
            Verdict::Stale => vec![],
        }
    }

    #[test]
    fn a_clean_reply_passes_unchanged() {
        let mut c = at(1.0);
        assert_eq!(
            c.check(reply(1.0 + DT), false),
            Verdict::Sample(reply(1.0 + DT), vec![])
        );
    }

    #[test]
    fn seen_timestamp_1e300_drops_the_sample_and_the_next_good_one_is_taken() {
        // Seen: one such reply stopped telemetry and heartbeats for good.
        let mut c = at(6.1);
        assert_eq!(
            c.check(reply(1e300), false),
            Verdict::Dropped(vec![Fault::Timestamp])
        );
        for bad in [f64::NAN, f64::INFINITY, -1.0, 1e8] {
            assert!(matches!(c.check(reply(bad), false), Verdict::Dropped(_)));
        }
        // The plant stepped once per frame meanwhile; the window widened with the drops.
        assert!(matches!(
            c.check(reply(6.1 + 6.0 * DT), false),
            Verdict::Sample(..)
        ));
        assert_eq!(c.count(Fault::Timestamp), 5);
    }

    #[test]
    fn seen_timestamp_1e6_is_a_time_jump_not_the_new_time() {
        // Seen: time_boot_ms jumped to 1,000,006,100 and stayed there.
        let mut c = at(6.1);
        assert_eq!(
            c.check(reply(1e6), false),
            Verdict::Dropped(vec![Fault::TimeJump])
        );
        assert_eq!(
            c.check(reply(6.1 + 10.0 * DT), false),
            Verdict::Dropped(vec![Fault::TimeJump]),
            "ten frames ahead after one drop"
        );
        assert!(matches!(
            c.check(reply(6.1 + 3.0 * DT), false),
            Verdict::Sample(..)
        ));
    }

    #[test]
    fn time_back_is_refused_unless_the_plant_restarted_after_silence() {
        let mut c = at(6.1);
        assert_eq!(
            c.check(reply(6.1 - DT), false),
            Verdict::Dropped(vec![Fault::TimeBack])
        );
        assert_eq!(
            c.check(reply(DT), false),
            Verdict::Dropped(vec![Fault::TimeBack]),
            "a restart needs silence first"
        );
        assert!(matches!(c.check(reply(DT), true), Verdict::Sample(..)));
        assert!(
            matches!(c.check(reply(3.0), true), Verdict::Dropped(_)),
            "not near 0: not a restart"
        );
    }

    #[test]
    fn a_plant_restarted_onto_the_last_time_is_a_restart_after_silence() {
        // The old plant answered its first frame at DT and died; the new one's first step is DT.
        let mut c = at(DT);
        assert_eq!(
            c.check(reply(DT), false),
            Verdict::Stale,
            "no silence: a duplicate"
        );
        assert!(matches!(c.check(reply(DT), true), Verdict::Sample(..)));
        assert!(matches!(
            c.check(reply(2.0 * DT), false),
            Verdict::Sample(..)
        ));
    }

    #[test]
    fn a_duplicate_answer_is_stale_not_a_fault() {
        let mut c = at(1.0);
        assert_eq!(c.check(reply(1.0), false), Verdict::Stale);
        assert_eq!(c.stale(), 1);
        assert_eq!(c.counts().count(), 0);
    }

    #[test]
    fn seen_gyro_and_accel_1e308_are_dropped_fields_not_truth() {
        // Seen: four such replies made ATTITUDE NaN and the vehicle crashed.
        let mut c = at(1.0);
        let mut r = reply(1.0 + DT);
        r.imu.gyro = Some([1e308, 0.0, 0.0]);
        r.imu.accel_body = Some([0.0, -1e308, 0.0]);
        let Verdict::Sample(s, f) = c.check(r, false) else {
            panic!("the sample is kept")
        };
        assert_eq!(f, vec![Fault::Gyro, Fault::Accel]);
        assert_eq!((s.imu.gyro, s.imu.accel_body), (None, None));
        assert_eq!(s.position, [0.0, 0.0, -1.0]);
        // Just past a real IMU's range too.
        let mut r = reply(1.0 + 2.0 * DT);
        r.imu.gyro = Some([0.0, 36.0, 0.0]);
        r.imu.accel_body = Some([0.0, 0.0, -17.0 * 9.81]);
        assert_eq!(faults(&c.check(r, false)), vec![Fault::Gyro, Fault::Accel]);
    }

    #[test]
    fn seen_zero_quaternion_drops_the_sample_and_a_near_unit_one_is_normalised() {
        // Seen: a zero quaternion flipped the vehicle 136°.
        let mut c = at(1.0);
        let mut r = reply(1.0 + DT);
        r.quaternion = [0.0; 4];
        assert_eq!(c.check(r, false), Verdict::Dropped(vec![Fault::Quaternion]));
        for q in [
            [2.0, 0.0, 0.0, 0.0],
            [f64::NAN, 0.0, 0.0, 0.0],
            [1e300, 1e300, 0.0, 0.0],
        ] {
            let mut r = reply(1.0 + DT);
            r.quaternion = q;
            assert!(matches!(c.check(r, false), Verdict::Dropped(_)), "{q:?}");
        }
        let mut r = reply(1.0 + DT);
        r.quaternion = [0.7072, 0.7072, 0.0, 0.0];
        let Verdict::Sample(s, f) = c.check(r, false) else {
            panic!("near unit is rounding")
        };
        assert!(f.is_empty());
        let n: f64 = s.quaternion.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-12);
    }

    #[test]
    fn an_rc_block_past_the_pulse_range_or_malformed_is_dropped_alone() {
        let mut c = ReplyChecker::new(RATE);
        let mut t = 0.5;
        for (rc, kept) in [
            (
                crate::Rc {
                    link: crate::RcLink::Up,
                    channels: vec![800, 2200, 3000, 0],
                },
                true,
            ),
            (
                crate::Rc {
                    link: crate::RcLink::Up,
                    channels: vec![1500, 3001],
                },
                false,
            ),
            (
                crate::Rc {
                    link: crate::RcLink::Up,
                    channels: vec![1500; RC_CHANNELS_MAX + 1],
                },
                false,
            ),
            (crate::Rc::malformed(), false),
        ] {
            let mut r = reply(t);
            t += DT;
            r.rc = Some(rc.clone());
            let Verdict::Sample(s, f) = c.check(r, false) else {
                panic!("kept")
            };
            assert_eq!(s.rc.is_some(), kept, "{rc:?}");
            assert_eq!(f.is_empty(), kept, "{rc:?}");
            assert!(kept || f == vec![Fault::Rc]);
        }
        assert_eq!(c.count(Fault::Rc), 3);
    }

    #[test]
    fn every_optional_field_out_of_range_is_dropped_alone() {
        let mut c = ReplyChecker::new(RATE);
        let mut r = reply(0.5);
        r.mag = Some([0.0, f64::NAN, 0.0]);
        r.baro = Some(Baro {
            pressure: 0.0,
            temperature: 15.0,
        });
        r.battery = Some(Battery {
            voltage: 16.0,
            current: f64::INFINITY,
        });
        r.motor = Some(Motors {
            rpm: vec![-1.0, 0.0, 0.0, 0.0],
        });
        r.velocity_wind = Some([1e9, 0.0, 0.0]);
        r.airspeed = Some(-3.0);
        let Verdict::Sample(s, f) = c.check(r, false) else {
            panic!("kept")
        };
        assert_eq!(
            f,
            vec![
                Fault::Mag,
                Fault::Baro,
                Fault::Battery,
                Fault::Motor,
                Fault::Wind,
                Fault::Airspeed
            ]
        );
        assert!(s.mag.is_none() && s.baro.is_none() && s.battery.is_none());
        assert!(s.motor.is_none() && s.velocity_wind.is_none() && s.airspeed.is_none());
        assert!(s.imu.gyro.is_some());
        for (pos, vel) in [
            ([f64::NAN, 0.0, 0.0], [0.0; 3]),
            ([2e5, 0.0, 0.0], [0.0; 3]),
            ([0.0; 3], [0.0, 0.0, 1e3]),
        ] {
            let mut r = reply(0.5 + DT);
            r.position = pos;
            r.velocity = vel;
            assert!(matches!(c.check(r, false), Verdict::Dropped(_)));
        }
    }
}
