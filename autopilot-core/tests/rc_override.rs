//! RC_CHANNELS_OVERRIDE and MANUAL_CONTROL expire and release as in ArduCopter:
//! the real MAVLink path (`Services`, no sockets) on vehicle time. Seen: one override with
//! ch3 = 1700 in ALT_HOLD climbed for over 13 s, ch3 = 0 did not stop it, and a value left over
//! from one client made a later client's ALT_HOLD climb 4.5 m with no input.

use autopilot_core::mav::Services;
use autopilot_core::mav::frame::{self, Sender};
use autopilot_core::{Micros, Mode, Params, SensorInputs, Truth};
use mavlink::dialects::ardupilotmega::*;
use nalgebra::{UnitQuaternion, Vector3};

mod common;
use common::*;

/// VEH_GRAVITY's default, m/s².
const GRAVITY: f64 = 9.81;

/// Level at `height` m climbing at `climb` m/s with a specific force of `lift` m/s² up (the
/// barometer's ISA pressure there, and the simulator's truth, which the core flies on with
/// EST_TRUTH 1).
fn sensors(height: f64, climb: f64, lift: f64) -> SensorInputs {
    SensorInputs {
        gyro: Some(Vector3::zeros()),
        accel: Some(Vector3::new(0.0, 0.0, -lift)),
        mag: Some(Vector3::new(0.2, 0.0, 0.4)),
        baro_pressure_pa: Some(101_325.0 * (1.0 - height / 44_330.77).powf(1.0 / 0.190_263)),
        baro_delay_s: 0.0,
        gps: None,
        truth: Some(Truth {
            attitude: UnitQuaternion::identity(),
            rates: Vector3::zeros(),
            position_ned: Vector3::new(0.0, 0.0, -height),
            velocity_ned: Vector3::new(0.0, 0.0, -climb),
        }),
    }
}

fn tilt_deg(q: &UnitQuaternion<f64>) -> f64 {
    (q * Vector3::z()).z.clamp(-1.0, 1.0).acos().to_degrees()
}

/// The services at 400 Hz. With `follow`, the vehicle is a point mass on the core's collective
/// thrust, level, above a ground at 0 m: a climb demand shows as a rising height, and a
/// take-off from the ground lifts off as the thrust passes the weight (ArduCopter's take-off
/// then hands over to the height loop). The core flies on the truth (EST_TRUTH 1) so that the
/// land detector sees that plant, not a static IMU's estimate.
struct Bench {
    s: Services,
    now: u64,
    framer: frame::Framer,
    texts: Vec<String>,
    height: f64,
    climb: f64,
    /// VEH_MASS, kg.
    mass: f64,
    follow: bool,
}

impl Bench {
    fn armed(mode: Mode, mut params: Params) -> Bench {
        params.set("EST_TRUTH", 1.0).unwrap();
        let mass = params.get_by_name("VEH_MASS").unwrap();
        let s = services(params, vec![datagram("test")]);
        let mut b = Bench {
            s,
            now: 0,
            framer: frame::Framer::default(),
            texts: vec![],
            height: 0.0,
            climb: 0.0,
            mass,
            follow: false,
        };
        b.run(1.0);
        b.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, mode.number() as f32]);
        b.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0]);
        assert!(b.s.vehicle().is_armed(), "{:?}", b.texts);
        b
    }

    fn send_from(&mut self, sysid: u8, msg: &MavMessage) {
        let gcs = Sender {
            sysid,
            compid: 190,
            seq: 0,
        };
        let bytes = frame::encode(&msg.into(), gcs, None);
        self.s.handle(Micros(self.now), 0, &bytes);
    }

    fn send(&mut self, msg: &MavMessage) {
        self.send_from(255, msg);
    }

    fn command(&mut self, id: MavCmd, p: [f32; 2]) {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            command: id,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
        self.run(0.01);
    }

    fn run(&mut self, secs: f64) {
        let end = self.now + (secs * 1e6) as u64;
        while self.now < end {
            self.now += STEP_US;
            let mut lift = GRAVITY;
            if self.follow {
                let dt = STEP_US as f64 * 1e-6;
                lift = self.s.vehicle().status().thrust / self.mass;
                self.climb += (lift - GRAVITY) * dt;
                self.height += self.climb * dt;
                if self.height <= 0.0 {
                    // The ground at 0 m holds it up.
                    (self.height, self.climb, lift) = (0.0, self.climb.max(0.0), GRAVITY);
                }
            }
            self.s.step(
                Micros(self.now),
                &sensors(self.height, self.climb, lift),
                None,
            );
            for o in self.s.poll(Micros(self.now)) {
                self.framer.push(&o.bytes);
                while let Some(f) = self.framer.next_frame() {
                    if let Ok(MavMessage::STATUSTEXT(t)) =
                        mavlink::Message::parse(f.version, f.msgid, &f.payload)
                    {
                        self.texts
                            .push(t.text.to_str().unwrap_or("").trim_end_matches('\0').into());
                    }
                }
            }
        }
    }

    /// The (followed) height's change over `secs`, m.
    fn climbed(&mut self, secs: f64) -> f64 {
        let before = self.height;
        self.run(secs);
        self.height - before
    }

    fn lean(&self) -> f64 {
        tilt_deg(&self.s.vehicle().status().attitude_target)
    }
}

/// Channels 1-4; the rest left alone (UINT16_MAX).
fn rc(ch1: u16, ch3: u16) -> MavMessage {
    MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
        chan1_raw: ch1,
        chan2_raw: u16::MAX,
        chan3_raw: ch3,
        chan4_raw: u16::MAX,
        chan5_raw: u16::MAX,
        chan6_raw: u16::MAX,
        chan7_raw: u16::MAX,
        chan8_raw: u16::MAX,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

fn manual(z: i16) -> MavMessage {
    MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x: 0,
        y: 0,
        z,
        r: 0,
        target: 1,
        ..Default::default()
    })
}

fn alt_hold() -> Bench {
    let mut b = Bench::armed(Mode::AltHold, Params::default());
    b.follow = true;
    b
}

#[test]
fn one_override_in_alt_hold_climbs_and_leans_only_until_rc_override_time() {
    let mut b = alt_hold();
    b.send(&rc(1800, 1700));
    // From the ground: the thrust ramps over TKOFF_SLEW_TIME until lift-off, then it climbs.
    let climbed = b.climbed(2.0);
    assert!(climbed > 0.3, "ch3 = 1700 climbs: {climbed:.2} m in 2 s");
    assert!(b.lean() > 10.0, "ch1 = 1800 leans: {:.1}°", b.lean());
    // RC_OVERRIDE_TIME 3 s after the one frame (1 s of slowing down at PILOT_ACCEL_Z).
    b.run(2.0);
    let after = b.climbed(3.0);
    assert!(
        after.abs() < 0.05,
        "still climbing {after:.2} m in 3 s after RC_OVERRIDE_TIME"
    );
    assert!(b.lean() < 0.5, "still leaning {:.1}°", b.lean());
    assert!(b.s.vehicle().is_armed() && b.s.vehicle().mode() == Mode::AltHold);
}

#[test]
fn ch3_zero_releases_the_throttle_at_once() {
    let mut b = alt_hold();
    for _ in 0..10 {
        b.send(&rc(u16::MAX, 1700));
        b.run(0.2);
    }
    b.send(&rc(u16::MAX, 0));
    b.run(1.2);
    let after = b.climbed(1.0);
    assert!(
        after.abs() < 0.05,
        "ch3 = 0 did not release: {after:.2} m climbed in the next second"
    );
}

#[test]
fn a_leftover_override_from_one_client_does_not_climb_a_later_alt_hold() {
    // A first client flies GUIDED_NOGPS up (climb-rate thrust), leaves ch3 = 1700 (which
    // GUIDED_NOGPS ignores) and goes.
    let mut b = Bench::armed(Mode::GuidedNoGps, Params::default());
    b.follow = true;
    for thrust in [0.8; 20].into_iter().chain([0.5; 10]) {
        b.send(&MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            q: [1.0, 0.0, 0.0, 0.0],
            type_mask: AttitudeTargetTypemask::from_bits_truncate(7),
            thrust,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
        b.run(0.1);
    }
    assert!(
        b.height > 1.5 && !b.s.vehicle().is_landed(),
        "up: {:.2} m",
        b.height
    );
    b.send(&rc(1800, 1700));
    b.run(4.0);
    // A later client switches to ALT_HOLD and sends nothing.
    b.command(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, Mode::AltHold.number() as f32],
    );
    b.run(1.0);
    let climbed = b.climbed(3.0);
    assert!(climbed.abs() < 0.05, "climbed {climbed:.2} m on a leftover");
    assert!(b.lean() < 0.5, "leaning {:.1}° on a leftover", b.lean());
}

#[test]
fn overrides_from_another_system_than_sysid_mygcs_are_refused() {
    let mut b = alt_hold();
    b.send_from(42, &rc(2000, 1900));
    b.send_from(42, &manual(1000));
    let climbed = b.climbed(2.0);
    assert!(climbed.abs() < 0.05, "sysid 42 climbed {climbed:.2} m");
    assert_eq!(b.s.pilot_counters().not_my_gcs, 2);
    // SYSID_MYGCS 42 takes it.
    b.s.vehicle();
    let mut p = Params::default();
    p.set("SYSID_MYGCS", 42.0).unwrap();
    let mut b = Bench::armed(Mode::AltHold, p);
    b.follow = true;
    b.send_from(42, &rc(u16::MAX, 1900));
    assert!(b.climbed(2.0) > 1.0);
}

#[test]
fn out_of_range_pulses_are_refused_and_counted() {
    let mut b = alt_hold();
    b.send(&rc(2500, 1500));
    b.send(&rc(700, u16::MAX));
    b.run(0.5);
    assert!(b.lean() < 0.5, "a 2500 µs roll leaned {:.1}°", b.lean());
    assert_eq!(b.s.pilot_counters().out_of_range, 2);
}

#[test]
fn rc_override_time_minus_one_never_expires_and_zero_turns_overrides_off() {
    let mut p = Params::default();
    p.set("RC_OVERRIDE_TIME", -1.0).unwrap();
    let mut b = Bench::armed(Mode::AltHold, p);
    b.follow = true;
    b.send(&rc(u16::MAX, 1700));
    b.run(10.0);
    assert!(b.climbed(1.0) > 0.5, "RC_OVERRIDE_TIME -1 expired");
    let mut p = Params::default();
    p.set("RC_OVERRIDE_TIME", 0.0).unwrap();
    let mut b = Bench::armed(Mode::AltHold, p);
    b.follow = true;
    b.send(&rc(u16::MAX, 1700));
    assert!(
        b.climbed(1.0).abs() < 0.05,
        "RC_OVERRIDE_TIME 0 took an override"
    );
}

/// STABILIZE flying on MANUAL_CONTROL at 10 Hz, 3 m up.
fn stabilize_flying(params: Params) -> Bench {
    let mut b = Bench::armed(Mode::Stabilize, params);
    for i in 0..30 {
        b.send(&manual(600));
        b.height = 0.1 * f64::from(i);
        b.run(0.1);
    }
    assert!(!b.s.vehicle().is_landed(), "flying");
    b
}

#[test]
fn stabilize_without_throttle_input_lands_by_the_radio_failsafe_until_input_returns() {
    // FS_THR_ENABLE 3: always LAND (1, the default, comes home: below).
    let mut p = Params::default();
    p.set("FS_THR_ENABLE", 3.0).unwrap();
    let mut b = stabilize_flying(p);
    b.run(2.8);
    assert_eq!(b.s.vehicle().mode(), Mode::Stabilize, "{:?}", b.texts);
    b.run(1.0);
    assert_eq!(b.s.vehicle().mode(), Mode::Land);
    assert!(b.s.vehicle().is_armed(), "landing, not dropped");
    assert!(
        b.texts.iter().any(|t| t == "Radio Failsafe"),
        "{:?}",
        b.texts
    );
    assert!(b.s.radio_failsafe());
    b.send(&manual(600));
    b.run(0.1);
    assert!(
        b.texts.iter().any(|t| t == "Radio Failsafe Cleared"),
        "{:?}",
        b.texts
    );
    assert!(!b.s.radio_failsafe());
    assert_eq!(b.s.vehicle().mode(), Mode::Land, "the mode stays LAND");
}

/// FS_THR_ENABLE 1 (the default) is ArduCopter's RTL: this vehicle has a position (the truth,
/// EST_TRUTH 1) and a home (where it armed), so it comes home instead of landing.
#[test]
fn the_default_radio_failsafe_comes_home_with_a_position() {
    let mut b = stabilize_flying(Params::default());
    b.run(3.8);
    assert_eq!(b.s.vehicle().mode(), Mode::Rtl, "{:?}", b.texts);
    assert!(
        b.texts.iter().any(|t| t == "Radio Failsafe"),
        "{:?}",
        b.texts
    );
}

#[test]
fn fs_thr_enable_zero_leaves_stabilize_alone() {
    let mut p = Params::default();
    p.set("FS_THR_ENABLE", 0.0).unwrap();
    let mut b = stabilize_flying(p);
    b.run(5.0);
    assert_eq!(b.s.vehicle().mode(), Mode::Stabilize);
    assert!(!b.texts.iter().any(|t| t.starts_with("Radio")));
}

#[test]
fn on_the_ground_the_radio_failsafe_disarms() {
    let mut b = Bench::armed(Mode::Stabilize, Params::default());
    b.send(&manual(0));
    b.run(3.5);
    assert!(!b.s.vehicle().is_armed());
    assert!(
        b.texts.iter().any(|t| t == "Radio Failsafe - Disarming"),
        "{:?}",
        b.texts
    );
}
