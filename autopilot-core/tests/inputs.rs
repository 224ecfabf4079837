//! Hostile and clumsy inputs at the core's edge: attitude targets, pilot input and command
//! parameters from a hostile or clumsy GCS, each seen input sent to `Services` (the real
//! MAVLink path, no sockets) or to the `Vehicle` core, on vehicle time.

use autopilot_core::mav::Services;
use autopilot_core::mav::frame::{self};
use autopilot_core::{
    AttitudeTarget, GpsFixType, GpsSample, Micros, Mode, Params, SensorInputs, Truth, Vehicle,
};
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

mod common;
use common::*;

const ANGLE_MAX_DEG: f64 = 30.0;

/// Level and still at `height` m: the barometer's pressure there (ISA) and the truth the plant
/// would give (which the vehicle does not read).
fn sensors(height: f64) -> SensorInputs {
    SensorInputs {
        gyro: Some(Vector3::zeros()),
        accel: Some(Vector3::new(0.0, 0.0, -9.81)),
        mag: Some(Vector3::new(0.2, 0.0, 0.4)),
        baro_pressure_pa: Some(101_325.0 * (1.0 - height / 44_330.77).powf(1.0 / 0.190_263)),
        baro_delay_s: 0.0,
        gps: None,
        truth: Some(Truth {
            attitude: UnitQuaternion::identity(),
            rates: Vector3::zeros(),
            position_ned: Vector3::new(0.0, 0.0, -height),
            velocity_ned: Vector3::zeros(),
        }),
    }
}

fn tilt_deg(q: &UnitQuaternion<f64>) -> f64 {
    (q * Vector3::z()).z.clamp(-1.0, 1.0).acos().to_degrees()
}

/// The services stepped at 400 Hz; what they send is decoded and kept.
struct Bench {
    s: Services,
    now: u64,
    framer: frame::Framer,
    seen: Vec<MavMessage>,
    height: f64,
    /// A GPS at rest over CMAC, 10 Hz, when set; `gps_edit` may spoil its epochs.
    gps: bool,
    gps_edit: fn(&mut GpsSample),
}

/// A 10 Hz GPS epoch at rest over ArduPilot's CMAC home for vehicle time `t_us`.
fn gps_at(t_us: u64) -> GpsSample {
    GpsSample {
        fix: GpsFixType::Fix3d,
        latitude_deg: -35.363_261,
        longitude_deg: 149.165_230,
        altitude_msl_m: 584.0,
        velocity_ned: Vector3::zeros(),
        satellites: 10,
        hdop: 0.9,
        vdop: 1.3,
        horizontal_accuracy_m: 0.6,
        vertical_accuracy_m: 1.0,
        speed_accuracy_mps: 0.1,
        week: 2300,
        time_of_week_ms: (t_us / 100_000 * 100) as u32,
        delay_s: 0.1,
    }
}

impl Bench {
    fn new() -> Bench {
        Bench::with(Params::default())
    }

    fn with(params: Params) -> Bench {
        let s = services(params, vec![datagram("test")]);
        let mut b = Bench {
            s,
            now: 0,
            framer: frame::Framer::default(),
            seen: vec![],
            height: 0.0,
            gps: false,
            gps_edit: |_| {},
        };
        b.run(0.1);
        b
    }

    /// Armed in `mode` with the motors running: a hover in GUIDED, idle on the ground otherwise.
    fn armed(mode: Mode) -> Bench {
        // These tests are about what a GCS sends, not the GPS pre-arm checks (the vehicle's
        // own tests have those): there is no GPS here, so GUIDED arms with ARMING_CHECK 0.
        let mut params = Params::default();
        params.set("ARMING_CHECK", 0.0).unwrap();
        let mut b = Bench::with(params);
        b.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, mode.number() as f32]);
        b.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0]);
        assert!(b.s.vehicle().is_armed(), "{:?}", b.texts());
        b
    }

    fn send(&mut self, msg: &MavMessage) {
        let bytes = frame::encode(&msg.into(), GCS, None);
        self.s.handle(Micros(self.now), 0, &bytes);
    }

    fn command(&mut self, id: MavCmd, p: [f32; 2]) {
        self.command7(id, [p[0], p[1], 0.0, 0.0, 0.0, 0.0, 0.0]);
    }

    fn command7(&mut self, id: MavCmd, p: [f32; 7]) {
        self.send(&command_long(id, p));
        self.run(0.01);
    }

    fn target(&mut self, q: [f32; 4], type_mask: u8) {
        self.send(&MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            q,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(type_mask),
            thrust: 0.5,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
    }

    /// Run for `secs`; the largest target tilt and reference lean seen, degrees.
    fn run(&mut self, secs: f64) -> (f64, f64) {
        let end = self.now + (secs * 1e6) as u64;
        let (mut target, mut reference) = (0.0f64, 0.0f64);
        while self.now < end {
            self.now += STEP_US;
            let mut s = sensors(self.height);
            if self.gps {
                let mut g = gps_at(self.now);
                (self.gps_edit)(&mut g);
                s.gps = Some(g);
            }
            self.s.step(Micros(self.now), &s, None);
            for o in self.s.poll(Micros(self.now)) {
                self.framer.push(&o.bytes);
                while let Some(f) = self.framer.next_frame() {
                    if let Ok(m) = mavlink::Message::parse(f.version, f.msgid, &f.payload) {
                        self.seen.push(m);
                    }
                }
            }
            let st = self.s.vehicle().status();
            target = target.max(tilt_deg(&st.attitude_target));
            let [r, p, _] = st.reference;
            reference = reference.max(r.abs().max(p.abs()).to_degrees());
        }
        (target, reference)
    }

    fn acks(&mut self) -> Vec<(MavCmd, MavResult)> {
        self.seen
            .iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_ACK(a) => Some((a.command, a.result)),
                _ => None,
            })
            .collect()
    }

    fn last_ack(&mut self) -> (MavCmd, MavResult) {
        *self.acks().last().expect("an ACK")
    }

    fn texts(&self) -> Vec<String> {
        self.seen
            .iter()
            .filter_map(|m| match m {
                MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap_or("").to_owned()),
                _ => None,
            })
            .collect()
    }

    fn count(&self, f: impl Fn(&MavMessage) -> bool) -> usize {
        self.seen.iter().filter(|m| f(m)).count()
    }
}

fn level_q(yaw: f64) -> [f32; 4] {
    let c = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw).into_inner();
    [c.w as f32, c.i as f32, c.j as f32, c.k as f32]
}

/// The sweep's input: level targets at 20 Hz, one of them q = [0, 1, 0, 0] (a half turn about
/// roll), type_mask 7. The level targets' roll is exactly 0, so the old wrap measured the
/// return from +π as wrap_pi(−π) = +π: a second half turn the same way, and the reference led
/// the vehicle round a whole roll (174° into the ground in the sweep; a level target with any
/// roll at all made the two half turns cancel, which is why the later tries did not see it).
#[test]
fn a_half_turn_target_between_level_targets_leans_no_more_than_angle_max() {
    for mode in [Mode::Guided, Mode::GuidedNoGps] {
        for yaw_deg in [0.0f64, 100.0, 180.0, -90.0] {
            let mut b = Bench::armed(mode);
            let level = level_q(yaw_deg.to_radians());
            for _ in 0..10 {
                b.target(level, 7);
                b.run(0.05);
            }
            b.target([0.0, 1.0, 0.0, 0.0], 7);
            let (t1, r1) = b.run(0.05);
            let (mut t2, mut r2) = (0.0f64, 0.0f64);
            for _ in 0..40 {
                b.target(level, 7);
                let (t, r) = b.run(0.05);
                t2 = t2.max(t);
                r2 = r2.max(r);
            }
            let (target, reference) = (t1.max(t2), r1.max(r2));
            assert!(
                target <= ANGLE_MAX_DEG + 1e-6 && reference <= ANGLE_MAX_DEG + 1e-6,
                "{mode:?} facing {yaw_deg}°: target tilt {target:.1}°, reference lean {reference:.1}°"
            );
        }
    }
}

#[test]
fn guided_targets_are_limited_to_angle_max_with_the_heading_kept() {
    let mut v = Vehicle::new(Params::default());
    v.set_mode(Mode::GuidedNoGps);
    v.step(Micros(0), &sensors(0.0));
    v.arm(false).unwrap();
    for (roll, pitch, yaw) in [(80.0, 0.0, 100.0), (0.0, -60.0, -170.0), (45.0, 45.0, 30.0)] {
        let q = UnitQuaternion::from_euler_angles(
            f64::to_radians(roll),
            f64::to_radians(pitch),
            f64::to_radians(yaw),
        );
        assert!(v.set_attitude_target(
            Micros(2500),
            AttitudeTarget {
                attitude: q,
                body_rates: None,
                thrust: 0.5
            }
        ));
        v.step(Micros(2500), &sensors(0.0));
        let got = v.status().attitude_target;
        assert!(
            (tilt_deg(&got) - ANGLE_MAX_DEG).abs() < 1e-6,
            "{roll}/{pitch}/{yaw}: {}",
            tilt_deg(&got)
        );
        // The lean keeps its direction and the nose its heading: a pure roll or pitch stays one.
        let (r, p, y) = got.euler_angles();
        if pitch == 0.0 {
            assert!(p.abs() < 1e-9 && r > 0.0, "{r} {p}");
        }
        if roll == 0.0 {
            assert!(r.abs() < 1e-9 && p < 0.0, "{r} {p}");
        }
        if roll == 0.0 || pitch == 0.0 {
            assert!(
                (y.to_degrees() - yaw).abs() < 1e-6,
                "yaw {}",
                y.to_degrees()
            );
        }
    }
}

#[test]
fn non_finite_and_zero_attitude_targets_are_refused_and_the_last_one_kept() {
    let mut b = Bench::armed(Mode::GuidedNoGps);
    let lean = UnitQuaternion::from_euler_angles(0.2, 0.0, 0.0).into_inner();
    b.target([lean.w as f32, lean.i as f32, lean.j as f32, 0.0], 7);
    b.run(0.05);
    let before = b.s.vehicle().status().attitude_target;
    for q in [
        [f32::NAN, 0.0, 0.0, 0.0],
        [f32::INFINITY, 0.0, 0.0, 0.0],
        [0.0; 4],
        [1e-30, 0.0, 0.0, 0.0],
    ] {
        b.target(q, 7);
        b.run(0.01);
        assert!(
            b.s.vehicle().status().attitude_target.angle_to(&before) < 1e-6,
            "{q:?} was taken"
        );
    }
    // Straight into the core too.
    let mut v = Vehicle::new(Params::default());
    v.set_mode(Mode::Guided);
    let nan = UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    let t = |attitude, thrust| AttitudeTarget {
        attitude,
        body_rates: None,
        thrust,
    };
    assert!(!v.set_attitude_target(Micros(0), t(nan, 0.5)));
    assert!(!v.set_attitude_target(Micros(0), t(UnitQuaternion::identity(), f64::NAN)));
    assert!(v.set_attitude_target(Micros(0), t(UnitQuaternion::identity(), 0.5)));
}

#[test]
fn extreme_body_rates_in_a_target_are_bounded() {
    let rate_terms = |rates: [f32; 3]| {
        let mut b = Bench::armed(Mode::GuidedNoGps);
        b.send(&MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            q: level_q(0.0),
            body_roll_rate: rates[0],
            body_pitch_rate: rates[1],
            body_yaw_rate: rates[2],
            type_mask: AttitudeTargetTypemask::empty(),
            thrust: 0.5,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
        b.run(0.01);
        b.s.vehicle().status().pid.map(|t| t.d)
    };
    let huge = rate_terms([1e30, -1e30, 1e30]);
    let bounded = rate_terms([0.5, -0.5, 90f32.to_radians()]);
    for k in 0..3 {
        assert!(huge[k].is_finite(), "axis {k}: {huge:?}");
        assert!(
            (huge[k] - bounded[k]).abs() < 1e-9,
            "{huge:?} vs {bounded:?}"
        );
    }
    // Not finite reads as no rate at all.
    assert_eq!(rate_terms([f32::NAN; 3]), rate_terms([0.0; 3]));
}

/// A yaw target half a turn from the heading and straight back: the reference returns the
/// way it went instead of carrying on round a full circle.
#[test]
fn a_yaw_target_half_a_turn_away_and_back_does_not_turn_a_full_circle() {
    let mut b = Bench::armed(Mode::GuidedNoGps);
    for _ in 0..4 {
        b.target(level_q(0.0), 7);
        b.run(0.05);
    }
    b.target(level_q(std::f64::consts::PI), 7);
    b.run(0.05);
    let mut furthest = 0.0f64;
    for _ in 0..60 {
        b.target(level_q(0.0), 7);
        for _ in 0..20 {
            b.run(0.0025);
            furthest = furthest.max(b.s.vehicle().status().reference[2].abs());
        }
    }
    assert!(
        furthest.to_degrees() < 90.0,
        "the yaw reference went {:.0}° round",
        furthest.to_degrees()
    );
}

/// Full roll and pitch stick together: 37-40° of lean with ANGLE_MAX 30° before; now the
/// combined lean is held to ANGLE_MAX as ArduCopter does.
#[test]
fn full_roll_and_pitch_stick_lean_no_more_than_angle_max() {
    for mode in [Mode::Stabilize, Mode::AltHold] {
        let mut b = Bench::armed(mode);
        b.send(&MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            x: 1000,
            y: 1000,
            z: 500,
            r: 0,
            target: 1,
            ..Default::default()
        }));
        let (manual, _) = b.run(0.1);
        b.send(&MavMessage::RC_CHANNELS_OVERRIDE(
            RC_CHANNELS_OVERRIDE_DATA {
                chan1_raw: 1000,
                chan2_raw: 2000,
                chan3_raw: 1500,
                chan4_raw: 1500,
                target_system: 1,
                target_component: 1,
                ..Default::default()
            },
        ));
        let (rc, _) = b.run(0.1);
        for (what, tilt) in [("MANUAL_CONTROL", manual), ("RC_CHANNELS_OVERRIDE", rc)] {
            assert!(
                (tilt - ANGLE_MAX_DEG).abs() < 0.5,
                "{mode:?} {what}: full stick leans {tilt:.1}°"
            );
        }
    }
}

/// DO_SET_MODE's param2 −1 and NaN were cast to 0 (STABILIZE) and 2.9 to 2 (ALT_HOLD).
#[test]
fn do_set_mode_with_a_mode_number_that_is_not_one_is_denied() {
    let mut b = Bench::new();
    b.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 4.0]);
    assert_eq!(b.s.vehicle().mode(), Mode::Guided);
    for p2 in [
        -1.0,
        f32::NAN,
        2.9,
        0.5,
        f32::INFINITY,
        -f32::INFINITY,
        1e30,
        4.0e9 + 20.0,
    ] {
        b.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, p2]);
        assert_eq!(
            b.last_ack(),
            (MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_DENIED),
            "p2 {p2}"
        );
        assert_eq!(b.s.vehicle().mode(), Mode::Guided, "p2 {p2}");
    }
    for p1 in [f32::NAN, 1.5, -1.0, 1e30] {
        b.command(MavCmd::MAV_CMD_DO_SET_MODE, [p1, 0.0]);
        assert_eq!(b.last_ack().1, MavResult::MAV_RESULT_DENIED, "p1 {p1}");
    }
    b.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 2.0]);
    assert_eq!(b.s.vehicle().mode(), Mode::AltHold);
}

/// SET_MESSAGE_INTERVAL with inf, 1e30 or NaN gave ATTITUDE at 400 Hz.
#[test]
fn set_message_interval_with_an_absurd_interval_is_denied_and_the_rate_kept() {
    let attitude = ATTITUDE_DATA::ID as f32;
    for interval in [
        f32::INFINITY,
        1e30,
        f32::NAN,
        -2.0,
        0.5,
        -f32::INFINITY,
        3e9,
    ] {
        let mut b = Bench::new();
        b.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [attitude, 100_000.0]);
        b.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [attitude, interval]);
        assert_eq!(
            b.last_ack(),
            (
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                MavResult::MAV_RESULT_DENIED
            ),
            "{interval}"
        );
        b.seen.clear();
        b.run(2.0);
        let n = b.count(|m| matches!(m, MavMessage::ATTITUDE(_)));
        assert!((19..=21).contains(&n), "{interval}: {n} ATTITUDE in 2 s");
    }
    // The message id is checked too: NaN is not message 0 (HEARTBEAT).
    let mut b = Bench::new();
    b.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [f32::NAN, 100_000.0]);
    assert_eq!(b.last_ack().1, MavResult::MAV_RESULT_DENIED);
    b.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [attitude + 0.5, 100_000.0],
    );
    assert_eq!(b.last_ack().1, MavResult::MAV_RESULT_DENIED);
}

/// COMPONENT_ARM_DISARM p1 = 0 disarmed in flight without the force code.
#[test]
fn disarm_in_flight_needs_the_force_code_as_in_arducopter() {
    let mut b = Bench::armed(Mode::Guided);
    b.height = 5.0;
    b.target(level_q(0.0), 7);
    b.run(1.0);
    assert!(!b.s.vehicle().is_landed(), "hovering");
    b.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 0.0]);
    assert_eq!(
        b.last_ack(),
        (
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            MavResult::MAV_RESULT_FAILED
        )
    );
    assert!(b.s.vehicle().is_armed());
    assert!(
        b.texts().iter().any(|t| t.contains("Disarm refused")),
        "{:?}",
        b.texts()
    );
    // A p1 that is neither 0 nor 1 does nothing.
    b.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [f32::NAN, 21196.0]);
    assert!(b.s.vehicle().is_armed());
    b.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 21196.0]);
    assert_eq!(b.last_ack().1, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!b.s.vehicle().is_armed());
    // On the ground (armed, idle) a plain disarm is taken.
    let mut b = Bench::armed(Mode::Stabilize);
    b.run(0.5);
    b.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 0.0]);
    assert_eq!(b.last_ack().1, MavResult::MAV_RESULT_ACCEPTED);
    assert!(!b.s.vehicle().is_armed());
}

#[test]
fn armed_on_the_ground_in_guided_a_plain_disarm_is_taken() {
    // GUIDED asks for hover thrust from the moment it is armed; sitting on the ground it is
    // still landed (ArduCopter's land_complete), so a GCS disarm needs no force code.
    for mode in [Mode::Guided, Mode::GuidedNoGps] {
        let mut b = Bench::armed(mode);
        b.run(1.0);
        assert!(b.s.vehicle().is_landed(), "{mode:?}");
        b.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 0.0]);
        assert_eq!(b.last_ack().1, MavResult::MAV_RESULT_ACCEPTED, "{mode:?}");
        assert!(!b.s.vehicle().is_armed());
    }
}

#[test]
fn takeoff_to_an_absurd_altitude_is_denied() {
    for alt in [f32::NAN, f32::INFINITY, 1e30, -5.0, 0.0] {
        let mut b = Bench::armed(Mode::Guided);
        b.command7(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt],
        );
        assert_eq!(b.last_ack().1, MavResult::MAV_RESULT_DENIED, "{alt}");
    }
}

/// GUIDED with a GPS, hovering: the GPS goes silent; once the filter has lost its position
/// (GPS_TIMEOUT_S) and the EKF check has seen it for a second, FS_EKF_ACTION's LAND follows,
/// announced, and the descent stays level.
#[test]
fn a_gps_loss_in_guided_lands_by_the_ekf_failsafe_level() {
    for (action, mode) in [(1.0, Mode::Land), (2.0, Mode::AltHold)] {
        let mut params = Params::default();
        params.set("FS_EKF_ACTION", action).unwrap();
        let mut b = Bench::with(params);
        b.gps = true;
        b.run(3.0);
        b.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, Mode::Guided.number() as f32],
        );
        b.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0]);
        assert!(
            b.s.vehicle().is_armed(),
            "armed on the GPS: {:?}",
            b.texts()
        );
        b.height = 10.0;
        b.target(level_q(0.0), 7);
        b.run(2.0);
        assert_eq!(b.s.vehicle().mode(), Mode::Guided);
        b.gps = false;
        b.run(2.0);
        assert_eq!(
            b.s.vehicle().mode(),
            Mode::Guided,
            "not yet: the filter's timeout"
        );
        let (target, _) = b.run(2.5);
        assert_eq!(b.s.vehicle().mode(), mode, "{:?}", b.texts());
        assert!(target < 1.0, "leaned {target}°");
        let expected = format!("EKF Failsafe: changed to {} mode", mode.name());
        assert!(b.texts().contains(&expected), "{:?}", b.texts());
    }
}

/// Bad GPS epochs (NaN position) are refused, announced once, and the vehicle flies on.
#[test]
fn bad_gps_data_is_announced_once() {
    let mut b = Bench::new();
    b.gps = true;
    b.gps_edit = |g| {
        if g.time_of_week_ms % 300 == 0 {
            g.latitude_deg = f64::NAN;
        }
    };
    b.run(3.0);
    let said = b
        .texts()
        .iter()
        .filter(|t| *t == "GPS: bad data refused")
        .count();
    assert_eq!(said, 1, "{:?}", b.texts());
    let nav = b.s.vehicle().nav();
    assert!(nav.counts().gps_malformed >= 9, "{:?}", nav.counts());
    assert!(nav.solution().flags.pos_horiz_abs);
}
