//! What ground stations read about position, the GPS and the navigation filter, through the
//! real MAVLink services (no sockets) on vehicle time: a scripted GCS, and a synthetic world
//! that gives the vehicle IMU, compass, barometer and a u-blox-like GPS (5 Hz epochs, held
//! between them). Every figure must come from the receiver or the estimate, never from the
//! simulator's truth.

use autopilot_core::mav::frame::{self, Framer};
use autopilot_core::mav::{Outgoing, Services};
use autopilot_core::nav::GeoPoint;
use autopilot_core::{GpsSample, Micros, Params, SensorInputs, Truth};
use mavlink::Message;
use mavlink::dialects::ardupilotmega::*;
use nalgebra::{UnitQuaternion, Vector3};

mod common;
use common::*;

/// GPS week and time of week at boot: 2026-01-01 00:00:00 UTC (00:00:18 GPS).
const WEEK: u16 = 2399;
const TOW0_MS: u32 = 345_618_000;
const UNIX_AT_TOW0_US: u64 = 1_767_225_600_000_000;
const GPS_PERIOD_US: u64 = 200_000;
const GPS_DELAY_S: f64 = 0.12;
// Superseded by REQUEST_MESSAGE 242, but MAVProxy and QGC still send it.
#[allow(deprecated)]
const GET_HOME: MavCmd = MavCmd::MAV_CMD_GET_HOME_POSITION;

/// Not ArduPilot's default home, so nothing hard-coded passes: PX4's Zürich field.
const START: GeoPoint = GeoPoint {
    latitude_deg: 47.397_742,
    longitude_deg: 8.545_594,
    altitude_m: 488.0,
};

/// What the simulator's truth says, for the tests that prove it is not read.
#[derive(Debug, Clone, Copy, PartialEq)]
enum TruthKind {
    Right,
    Wrong,
    Absent,
}

/// The synthetic world: the vehicle level, heading north, moving at a constant velocity (so
/// a still IMU agrees with the GPS), the GPS on from `gps_from_us` until `gps_until_us`.
#[derive(Debug, Clone, Copy)]
struct World {
    velocity_ne: (f64, f64),
    gps_from_us: u64,
    gps_until_us: u64,
    truth: TruthKind,
}

impl Default for World {
    fn default() -> Self {
        World {
            velocity_ne: (0.0, 0.0),
            gps_from_us: 0,
            gps_until_us: u64::MAX,
            truth: TruthKind::Right,
        }
    }
}

impl World {
    fn position(&self, t_us: u64) -> Vector3<f64> {
        let t = t_us as f64 * 1e-6;
        Vector3::new(self.velocity_ne.0 * t, self.velocity_ne.1 * t, 0.0)
    }

    /// The receiver's latest epoch at `t_us` (measured `GPS_DELAY_S` before it arrives).
    fn gps(&self, t_us: u64) -> Option<GpsSample> {
        if t_us < self.gps_from_us || t_us >= self.gps_until_us {
            return None;
        }
        let k = t_us / GPS_PERIOD_US;
        let measured = (k * GPS_PERIOD_US).saturating_sub((GPS_DELAY_S * 1e6) as u64);
        let p = START.offset(&self.position(measured));
        Some(GpsSample {
            fix: autopilot_core::GpsFixType::Fix3d,
            latitude_deg: p.latitude_deg,
            longitude_deg: p.longitude_deg,
            altitude_msl_m: p.altitude_m,
            velocity_ned: Vector3::new(self.velocity_ne.0, self.velocity_ne.1, 0.0),
            satellites: 14,
            hdop: 0.74,
            vdop: 1.21,
            horizontal_accuracy_m: 0.83,
            vertical_accuracy_m: 1.42,
            speed_accuracy_mps: 0.11,
            week: WEEK,
            time_of_week_ms: TOW0_MS + (measured / 1000) as u32,
            delay_s: GPS_DELAY_S,
        })
    }

    fn sensors(&self, t_us: u64) -> SensorInputs {
        let right = Truth {
            attitude: UnitQuaternion::identity(),
            rates: Vector3::zeros(),
            position_ned: self.position(t_us),
            velocity_ned: Vector3::new(self.velocity_ne.0, self.velocity_ne.1, 0.0),
        };
        let truth = match self.truth {
            TruthKind::Right => Some(right),
            // A plant whose truth keys lie: a kilometre away, flying fast, rolled 40°.
            TruthKind::Wrong => Some(Truth {
                attitude: UnitQuaternion::from_euler_angles(0.7, -0.3, 2.0),
                rates: Vector3::new(0.5, -0.2, 0.1),
                position_ned: right.position_ned + Vector3::new(1000.0, -700.0, -50.0),
                velocity_ned: right.velocity_ned + Vector3::new(-8.0, 5.0, -3.0),
            }),
            TruthKind::Absent => None,
        };
        SensorInputs {
            gyro: Some(Vector3::zeros()),
            accel: Some(Vector3::new(0.0, 0.0, -9.81)),
            mag: Some(Vector3::new(0.2, 0.0, 0.4)),
            baro_pressure_pa: Some(101_325.0),
            baro_delay_s: 0.0,
            gps: self.gps(t_us),
            truth,
        }
    }
}

struct Bench {
    s: Services,
    world: World,
    now: u64,
    framer: Framer,
    /// (vehicle time µs, message)
    seen: Vec<(u64, MavMessage)>,
}

impl Bench {
    fn new(world: World) -> Bench {
        let s = services(Params::default(), vec![datagram("test")]);
        Bench {
            s,
            world,
            now: 0,
            framer: Framer::default(),
            seen: Vec::new(),
        }
    }

    fn collect(&mut self, out: Vec<Outgoing>) {
        for o in out {
            self.framer.push(&o.bytes);
            while let Some(f) = self.framer.next_frame() {
                let m =
                    MavMessage::parse(f.version, f.msgid, &f.payload).expect("our frames parse");
                self.seen.push((self.now, m));
            }
        }
    }

    fn run(&mut self, secs: f64) {
        let end = self.now + (secs * 1e6) as u64;
        while self.now < end {
            self.now += STEP_US;
            let sensors = self.world.sensors(self.now);
            self.s.step(Micros(self.now), &sensors, None);
            let out = self.s.poll(Micros(self.now));
            self.collect(out);
        }
    }

    /// Deliver a message and poll without stepping (the answer reflects this instant).
    fn send(&mut self, msg: &MavMessage) {
        let bytes = frame::encode(&msg.into(), GCS, None);
        self.s.handle(Micros(self.now), 0, &bytes);
        let out = self.s.poll(Micros(self.now));
        self.collect(out);
    }

    fn command(&mut self, id: MavCmd, p: [f32; 7]) -> MavResult {
        self.send(&command_long(id, p));
        self.last_ack(id)
    }

    fn command_int(&mut self, id: MavCmd, frame: MavFrame, x: i32, y: i32, z: f32) -> MavResult {
        self.send(&MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            param1: 0.0,
            x,
            y,
            z,
            command: id,
            target_system: 1,
            target_component: 1,
            frame,
            ..Default::default()
        }));
        self.last_ack(id)
    }

    fn last_ack(&self, id: MavCmd) -> MavResult {
        self.seen
            .iter()
            .rev()
            .find_map(|(_, m)| match m {
                MavMessage::COMMAND_ACK(a) if a.command == id => Some(a.result),
                _ => None,
            })
            .expect("every command is ACKed")
    }

    /// The message `msgid` as REQUEST_MESSAGE gives it now (None when the request fails).
    fn request(&mut self, msgid: u32) -> Option<MavMessage> {
        let n = self.seen.len();
        let r = self.command(
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            [msgid as f32, 0., 0., 0., 0., 0., 0.],
        );
        let reply = self.seen[n..]
            .iter()
            .find(|(_, m)| m.message_id() == msgid)
            .map(|(_, m)| m.clone());
        assert_eq!(
            r == MavResult::MAV_RESULT_ACCEPTED,
            reply.is_some(),
            "{r:?}"
        );
        reply
    }

    fn texts(&self) -> Vec<String> {
        self.seen
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap_or("").to_owned()),
                _ => None,
            })
            .collect()
    }

    fn arm(&mut self) -> MavResult {
        self.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0., 0., 0., 0., 0., 0.],
        )
    }
}

fn gps_raw(m: &MavMessage) -> Option<GPS_RAW_INT_DATA> {
    match m {
        MavMessage::GPS_RAW_INT(g) => Some(g.clone()),
        _ => None,
    }
}

fn global(m: &MavMessage) -> Option<GLOBAL_POSITION_INT_DATA> {
    match m {
        MavMessage::GLOBAL_POSITION_INT(g) => Some(g.clone()),
        _ => None,
    }
}

fn home(m: &MavMessage) -> Option<HOME_POSITION_DATA> {
    match m {
        MavMessage::HOME_POSITION(h) => Some(h.clone()),
        _ => None,
    }
}

fn all<T>(seen: &[(u64, MavMessage)], f: impl Fn(&MavMessage) -> Option<T>) -> Vec<T> {
    seen.iter().filter_map(|(_, m)| f(m)).collect()
}

/// Metres between two degE7 positions (flat earth, fine for metres).
fn metres_between(a: (i32, i32), b: GeoPoint) -> f64 {
    let p = GeoPoint {
        latitude_deg: f64::from(a.0) * 1e-7,
        longitude_deg: f64::from(a.1) * 1e-7,
        altitude_m: b.altitude_m,
    };
    p.ned_from(&b).xy().norm()
}

fn sys_status_gps(seen: &[(u64, MavMessage)]) -> (bool, bool, bool) {
    let s = all(seen, |m| match m {
        MavMessage::SYS_STATUS(s) => Some(s.clone()),
        _ => None,
    });
    let s = s.last().expect("SYS_STATUS streams at 1 Hz");
    let gps = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS;
    (
        s.onboard_control_sensors_present.contains(gps),
        s.onboard_control_sensors_enabled.contains(gps),
        s.onboard_control_sensors_health.contains(gps),
    )
}

#[test]
fn gps_raw_int_is_the_receivers_own_numbers_no_gps_then_fix_then_no_fix() {
    let mut b = Bench::new(World {
        velocity_ne: (0.0, 2.0),
        gps_from_us: 3_000_000,
        gps_until_us: 12_000_000,
        ..World::default()
    });
    b.run(2.9);
    let raw = all(&b.seen, gps_raw);
    assert!(raw.len() >= 4, "GPS_RAW_INT streams at 2 Hz: {}", raw.len());
    assert!(
        raw.iter()
            .all(|g| g.fix_type == GpsFixType::GPS_FIX_TYPE_NO_GPS && g.lat == 0),
        "no receiver yet: NO_GPS"
    );
    assert_eq!(sys_status_gps(&b.seen), (false, false, false));
    b.seen.clear();

    b.run(6.0);
    let g = b.world.gps(b.now).unwrap();
    let m = gps_raw(&b.request(24).unwrap()).unwrap();
    let (lat, lon, alt) = GeoPoint {
        latitude_deg: g.latitude_deg,
        longitude_deg: g.longitude_deg,
        altitude_m: g.altitude_msl_m,
    }
    .to_mavlink();
    assert_eq!(m.fix_type, GpsFixType::GPS_FIX_TYPE_3D_FIX);
    assert_eq!(
        (m.lat, m.lon, m.alt),
        (lat, lon, alt),
        "the receiver's position"
    );
    assert_eq!((m.eph, m.epv), (74, 121), "HDOP, VDOP × 100");
    assert_eq!((m.vel, m.cog), (200, 9000), "2 m/s, course east");
    assert_eq!(m.satellites_visible, 14);
    assert_eq!((m.h_acc, m.v_acc, m.vel_acc), (830, 1420, 110), "mm, mm/s");
    assert_eq!(
        m.time_usec,
        UNIX_AT_TOW0_US + u64::from(g.time_of_week_ms - TOW0_MS) * 1000,
        "the epoch's Unix time"
    );
    assert_eq!(sys_status_gps(&b.seen), (true, true, true));
    let detected = b
        .texts()
        .iter()
        .filter(|t| *t == "GPS 1: detected u-blox")
        .count();
    assert_eq!(detected, 1, "{:?}", b.texts());

    // The receiver goes quiet: NO_FIX (it was seen), SYS_STATUS GPS present, not healthy.
    b.run(5.0);
    b.seen.clear();
    b.run(2.0);
    let raw = all(&b.seen, gps_raw);
    assert!(
        raw.iter()
            .all(|g| g.fix_type == GpsFixType::GPS_FIX_TYPE_NO_FIX && g.satellites_visible == 0),
        "{raw:?}"
    );
    assert_eq!(sys_status_gps(&b.seen), (true, true, false));
    assert!(
        !b.texts().iter().any(|t| t.contains("detected")),
        "once only"
    );
}

#[test]
fn global_position_is_the_filters_origin_plus_its_estimate() {
    let mut b = Bench::new(World {
        velocity_ne: (1.5, -0.5),
        ..World::default()
    });
    // Before any GPS epoch there is no origin to ask for.
    assert!(b.request(49).is_none());
    b.run(30.0);
    let nav = b.s.vehicle().nav();
    let origin = nav.origin().expect("origin set at the first good fix");
    let est = nav.solution().position_ned;
    let vel = nav.solution().velocity_ned;
    let truth = START.offset(&b.world.position(b.now));

    let m = global(&b.request(33).unwrap()).unwrap();
    let (lat, lon, alt) = origin.offset(&est).to_mavlink();
    assert_eq!((m.lat, m.lon, m.alt), (lat, lon, alt), "origin + estimate");
    let err = metres_between((m.lat, m.lon), truth);
    assert!(err < 2.0, "{err:.2} m from where the vehicle is");
    assert_eq!(
        (m.vx, m.vy, m.vz),
        (
            (vel.x * 100.0).round() as i16,
            (vel.y * 100.0).round() as i16,
            (vel.z * 100.0).round() as i16
        )
    );
    assert!((m.vx - 150).abs() <= 10 && (m.vy + 50).abs() <= 10, "{m:?}");
    assert!(m.hdg < 300 || m.hdg > 35_700, "heading north: {}", m.hdg);

    let MavMessage::LOCAL_POSITION_NED(l) = b.request(32).unwrap() else {
        unreachable!()
    };
    assert_eq!((l.x, l.y, l.z), (est.x as f32, est.y as f32, est.z as f32));

    let MavMessage::GPS_GLOBAL_ORIGIN(o) = b.request(49).unwrap() else {
        unreachable!()
    };
    assert_eq!((o.latitude, o.longitude, o.altitude), origin.to_mavlink());
    // It was also sent on its own when the filter set it, announced as ArduPilot does.
    assert!(
        b.seen
            .iter()
            .filter(|(_, m)| matches!(m, MavMessage::GPS_GLOBAL_ORIGIN(_)))
            .count()
            >= 2
    );
    let texts = b.texts();
    for t in ["EKF3 IMU0 origin set", "EKF3 IMU0 is using GPS"] {
        assert_eq!(texts.iter().filter(|x| *x == t).count(), 1, "{texts:?}");
    }

    let MavMessage::VFR_HUD(h) = b.request(74).unwrap() else {
        unreachable!()
    };
    assert!(
        (h.alt - (origin.altitude_m - est.z) as f32).abs() < 1e-3,
        "AMSL"
    );
    assert!((h.groundspeed - vel.xy().norm() as f32).abs() < 1e-4);
}

#[test]
fn home_is_set_from_the_estimate_at_the_first_position_and_again_at_arming() {
    let mut b = Bench::new(World {
        velocity_ne: (1.0, 0.0),
        gps_from_us: 2_000_000,
        ..World::default()
    });
    b.run(1.5);
    assert!(b.request(242).is_none(), "no home before a position");
    assert_eq!(b.command(GET_HOME, [0.0; 7]), MavResult::MAV_RESULT_FAILED);
    b.run(20.0);
    let (t_first, first) = b
        .seen
        .iter()
        .find_map(|(t, m)| home(m).map(|h| (*t, h)))
        .expect("HOME_POSITION sent when home was set");
    assert!(
        t_first < 2_500_000,
        "home at the first position: {t_first} µs"
    );

    b.run(10.0);
    assert_eq!(b.arm(), MavResult::MAV_RESULT_ACCEPTED);
    let here = b.s.vehicle().nav().location().unwrap();
    let at_arming = all(&b.seen, home).last().cloned().unwrap();
    assert_eq!(
        (at_arming.latitude, at_arming.longitude, at_arming.altitude),
        here.to_mavlink(),
        "home is the estimate at arming"
    );
    // At 1 m/s north the vehicle moved on between the first home and arming.
    let moved = f64::from(at_arming.latitude - first.latitude) * 1e-7 * 111_318.0;
    let expect = (b.now - t_first) as f64 * 1e-6;
    assert!(
        (moved - expect).abs() < 0.5,
        "{moved:.2} m, not {expect:.2}"
    );
    let origin = b.s.vehicle().nav().origin().unwrap();
    let local = here.ned_from(&origin);
    assert!((f64::from(at_arming.x) - local.x).abs() < 1e-3);

    let n = b.seen.len();
    assert_eq!(
        b.command(GET_HOME, [0.0; 7]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(all(&b.seen[n..], home), vec![at_arming.clone()]);
    let m = global(&b.request(33).unwrap()).unwrap();
    assert!(
        m.relative_alt.abs() < 50,
        "at home's height: {} mm",
        m.relative_alt
    );
}

#[test]
fn do_set_home_here_or_at_a_location_checked() {
    let mut b = Bench::new(World {
        gps_from_us: 1_000_000,
        ..World::default()
    });
    let lat = START.latitude_deg as f32;
    let lon = START.longitude_deg as f32;
    let set = MavCmd::MAV_CMD_DO_SET_HOME;
    assert_eq!(
        b.command(set, [0.0, 0., 0., 0., lat, lon, 500.0]),
        MavResult::MAV_RESULT_FAILED,
        "no origin yet"
    );
    assert_eq!(
        b.command(set, [1.0, 0., 0., 0., 0., 0., 0.]),
        MavResult::MAV_RESULT_FAILED,
        "no position yet"
    );
    assert!(b.texts().iter().any(|t| t.starts_with("Home not set")));
    b.run(20.0);

    // COMMAND_INT: degE7 exactly, altitude AMSL in MAV_FRAME_GLOBAL.
    let (x, y) = (473_981_234, 85_461_234);
    assert_eq!(
        b.command_int(set, MavFrame::MAV_FRAME_GLOBAL, x, y, 512.5),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let h = all(&b.seen, home).last().cloned().unwrap();
    assert_eq!((h.latitude, h.longitude, h.altitude), (x, y, 512_500));
    let origin = b.s.vehicle().nav().origin().unwrap();
    assert!(
        (f64::from(h.z) - (origin.altitude_m - 512.5)).abs() < 1e-3,
        "{h:?}"
    );
    // Relative to that home: 10 m above it.
    assert_eq!(
        b.command_int(set, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT, x, y, 10.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(all(&b.seen, home).last().unwrap().altitude, 522_500);

    // A locked home stays through arming.
    assert_eq!(b.arm(), MavResult::MAV_RESULT_ACCEPTED);
    let h = gps_home(&mut b);
    assert_eq!((h.latitude, h.longitude, h.altitude), (x, y, 522_500));
    // And the altitude the GCS shows is above that home: 522.5 m AMSL vs the ground.
    let m = global(&b.request(33).unwrap()).unwrap();
    assert_eq!(m.relative_alt, m.alt - 522_500);

    // param1 1: here, from the estimate.
    assert_eq!(
        b.command(set, [1.0, 0., 0., 0., 0., 0., 0.]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let here = b.s.vehicle().nav().location().unwrap();
    let h = gps_home(&mut b);
    assert_eq!((h.latitude, h.longitude, h.altitude), here.to_mavlink());

    // Hostile or clumsy: refused, home unchanged.
    for p in [
        [0.0, 0., 0., 0., f32::NAN, lon, 500.0],
        [0.0, 0., 0., 0., 91.0, lon, 500.0],
        [0.0, 0., 0., 0., lat, f32::INFINITY, 500.0],
        [0.0, 0., 0., 0., 0.0, 0.0, 0.0],
        [0.0, 0., 0., 0., lat, lon, f32::NAN],
        [0.5, 0., 0., 0., lat, lon, 500.0],
        [f32::NAN, 0., 0., 0., lat, lon, 500.0],
    ] {
        assert_eq!(b.command(set, p), MavResult::MAV_RESULT_DENIED, "{p:?}");
    }
    assert_eq!(
        b.command(set, [0.0, 0., 0., 0., lat + 1.0, lon, 500.0]),
        MavResult::MAV_RESULT_FAILED,
        "111 km from the origin"
    );
    assert_eq!(
        b.command_int(set, MavFrame::MAV_FRAME_LOCAL_NED, 0, 0, 0.0),
        MavResult::MAV_RESULT_DENIED
    );
    let h = gps_home(&mut b);
    assert_eq!((h.latitude, h.longitude, h.altitude), here.to_mavlink());
}

fn gps_home(b: &mut Bench) -> HOME_POSITION_DATA {
    home(&b.request(242).unwrap()).unwrap()
}

#[test]
fn ekf_status_report_is_the_filters_flags_and_test_ratios() {
    let mut b = Bench::new(World {
        gps_from_us: 5_000_000,
        ..World::default()
    });
    b.run(4.0);
    let MavMessage::EKF_STATUS_REPORT(r) = b.request(193).unwrap() else {
        unreachable!()
    };
    let s = *b.s.vehicle().nav().solution();
    assert_eq!(r.flags.bits(), s.flags.bits());
    let flags = EkfStatusFlags::from_bits_retain(s.flags.bits());
    assert!(
        flags.contains(EkfStatusFlags::EKF_ATTITUDE),
        "attitude without GPS"
    );
    assert!(
        !flags.contains(EkfStatusFlags::EKF_POS_HORIZ_ABS),
        "no absolute position without GPS: {flags:?}"
    );
    b.run(25.0);
    let MavMessage::EKF_STATUS_REPORT(r) = b.request(193).unwrap() else {
        unreachable!()
    };
    let s = *b.s.vehicle().nav().solution();
    assert_eq!(r.flags.bits(), s.flags.bits());
    let t = s.test_ratios;
    assert_eq!(
        (
            r.velocity_variance,
            r.pos_horiz_variance,
            r.pos_vert_variance,
            r.compass_variance
        ),
        (
            t.velocity as f32,
            t.pos_horiz as f32,
            t.pos_vert as f32,
            t.compass as f32
        )
    );
    for want in [
        EkfStatusFlags::EKF_ATTITUDE,
        EkfStatusFlags::EKF_VELOCITY_HORIZ,
        EkfStatusFlags::EKF_POS_HORIZ_ABS,
    ] {
        assert!(
            r.flags.contains(want),
            "{want:?} after 25 s of fix: {:?}",
            r.flags
        );
    }
    // It streams on its own (EXTRA3, 1 Hz) too.
    let n = b
        .seen
        .iter()
        .filter(|(t, m)| *t > 10_000_000 && matches!(m, MavMessage::EKF_STATUS_REPORT(_)))
        .count();
    assert!((18..=22).contains(&n), "{n} in 20 s");
}

#[test]
fn system_time_comes_from_the_gps_once_it_has_a_fix() {
    let mut b = Bench::new(World {
        gps_from_us: 4_000_000,
        ..World::default()
    });
    b.run(1.0);
    // Before the fix a GCS's clock is taken, as before.
    let gcs_unix = 1_900_000_000_000_000u64;
    b.send(&MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
        time_unix_usec: gcs_unix,
        time_boot_ms: 0,
    }));
    let at = b.now;
    let MavMessage::SYSTEM_TIME(t) = b.request(2).unwrap() else {
        unreachable!()
    };
    assert_eq!(t.time_unix_usec, gcs_unix + b.now - at);

    b.run(6.0);
    // The first epoch arrived at 4.0 s, measured GPS_DELAY_S before.
    let first = b.world.gps(4_000_000).unwrap();
    let unix_first = UNIX_AT_TOW0_US + u64::from(first.time_of_week_ms - TOW0_MS) * 1000;
    let expect = unix_first + (GPS_DELAY_S * 1e6) as u64 + (b.now - 4_000_000);
    let MavMessage::SYSTEM_TIME(t) = b.request(2).unwrap() else {
        unreachable!()
    };
    assert_eq!(t.time_unix_usec, expect, "GPS time, leap seconds out");
    // A GCS (or anyone) can no longer move a GPS-set clock.
    b.send(&MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
        time_unix_usec: gcs_unix,
        time_boot_ms: 0,
    }));
    let MavMessage::SYSTEM_TIME(t) = b.request(2).unwrap() else {
        unreachable!()
    };
    assert_eq!(t.time_unix_usec, expect);
}

/// Every message a GCS reads about where the vehicle is and how it is, in order.
fn position_telemetry(seen: &[(u64, MavMessage)]) -> Vec<(u64, MavMessage)> {
    seen.iter()
        .filter(|(_, m)| {
            matches!(
                m,
                MavMessage::GPS_RAW_INT(_)
                    | MavMessage::GLOBAL_POSITION_INT(_)
                    | MavMessage::LOCAL_POSITION_NED(_)
                    | MavMessage::GPS_GLOBAL_ORIGIN(_)
                    | MavMessage::HOME_POSITION(_)
                    | MavMessage::VFR_HUD(_)
                    | MavMessage::EKF_STATUS_REPORT(_)
                    | MavMessage::SYS_STATUS(_)
                    | MavMessage::ATTITUDE(_)
                    | MavMessage::SYSTEM_TIME(_)
                    | MavMessage::SERVO_OUTPUT_RAW(_)
                    | MavMessage::STATUSTEXT(_)
            )
        })
        .cloned()
        .collect()
}

#[test]
fn nothing_reported_comes_from_the_simulators_truth() {
    let fly = |truth| {
        let mut b = Bench::new(World {
            velocity_ne: (0.8, 0.3),
            truth,
            ..World::default()
        });
        b.run(25.0);
        // GUIDED, armed, a take-off: its height above home and the motor outputs it gives
        // come from the estimate too.
        let guided = [1.0, 4.0, 0., 0., 0., 0., 0.];
        assert_eq!(
            b.command(MavCmd::MAV_CMD_DO_SET_MODE, guided),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(b.arm(), MavResult::MAV_RESULT_ACCEPTED, "{:?}", b.texts());
        let _ = b.command(MavCmd::MAV_CMD_DO_SET_HOME, [1.0, 0., 0., 0., 0., 0., 0.]);
        let takeoff = [0.0, 0., 0., 0., 0., 0., 5.0];
        assert_eq!(
            b.command(MavCmd::MAV_CMD_NAV_TAKEOFF, takeoff),
            MavResult::MAV_RESULT_ACCEPTED
        );
        b.run(3.0);
        position_telemetry(&b.seen)
    };
    let right = fly(TruthKind::Right);
    assert!(right.len() > 300, "{}", right.len());
    // The take-off asked for a climb: the motors went above idle.
    let pwm = right.iter().filter_map(|(_, m)| match m {
        MavMessage::SERVO_OUTPUT_RAW(s) => Some(s.servo1_raw),
        _ => None,
    });
    assert!(pwm.max().unwrap() > 1300, "no climb commanded");
    assert!(
        right
            .iter()
            .any(|(_, m)| matches!(m, MavMessage::HOME_POSITION(_)))
    );
    assert!(
        right
            .iter()
            .any(|(_, m)| global(m).is_some_and(|g| g.lat != 0))
    );
    assert_eq!(
        fly(TruthKind::Wrong),
        right,
        "a lying truth changed the telemetry"
    );
    assert_eq!(
        fly(TruthKind::Absent),
        right,
        "no truth changed the telemetry"
    );
}

#[test]
fn guided_arming_without_a_fix_is_refused_with_one_prearm_text_stabilize_is_not() {
    let mut b = Bench::new(World {
        gps_from_us: 20_000_000,
        ..World::default()
    });
    b.run(5.0);
    let guided = |b: &mut Bench, mode: f32| {
        b.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, mode, 0., 0., 0., 0., 0.])
    };
    assert_eq!(guided(&mut b, 4.0), MavResult::MAV_RESULT_ACCEPTED);
    b.seen.clear();
    assert_eq!(b.arm(), MavResult::MAV_RESULT_FAILED, "as ArduCopter");
    b.run(1.0);
    let prearm: Vec<(MavSeverity, String)> = b
        .seen
        .iter()
        .filter_map(|(_, m)| match m {
            MavMessage::STATUSTEXT(s) => Some((s.severity, s.text.to_str().unwrap().to_owned())),
            _ => None,
        })
        .filter(|(_, t)| t.starts_with("PreArm"))
        .collect();
    assert_eq!(
        prearm,
        vec![(
            MavSeverity::MAV_SEVERITY_CRITICAL,
            "PreArm: Need 3D Fix".to_owned()
        )],
        "once per attempt"
    );
    assert!(!b.s.vehicle().is_armed());

    // STABILIZE needs no position.
    assert_eq!(guided(&mut b, 0.0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(b.arm(), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(
        b.command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [0.0, 0., 0., 0., 0., 0., 0.]
        ),
        MavResult::MAV_RESULT_ACCEPTED
    );

    // With a fix and a converged filter, GUIDED arms; home is then where it armed.
    b.run(30.0);
    assert_eq!(guided(&mut b, 4.0), MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(b.arm(), MavResult::MAV_RESULT_ACCEPTED, "{:?}", b.texts());
    let h = gps_home(&mut b);
    let here = b.s.vehicle().nav().location().unwrap();
    assert_eq!((h.latitude, h.longitude, h.altitude), here.to_mavlink());
}
