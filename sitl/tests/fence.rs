//! The geofence and rally points flown closed-loop: the sitl `Plant` and the MAVLink services
//! stepped together at 400 Hz in process, on the vehicle's own sensors (GPS noise on,
//! EST_TRUTH 0), judged against the plant's truth. Lists go up over the mission protocol as a
//! GCS sends them.
//!
//! "One control period" is one step of the core (1/SCHED_LOOP_RATE, 2.5 ms): the fence is
//! judged after every step's navigation update, and the step after a breach already flies the
//! breach action (the position loop itself runs at 100 Hz inside it).
// The *_INT frames are deprecated in the XML; QGC and MAVProxy still send them.
#![allow(deprecated)]

mod common;

use autopilot_core::mav::Services;
use autopilot_core::mav::frame;
use autopilot_core::nav::GeoPoint;
use autopilot_core::{Micros, Mode, Params};
use mavlink::dialects::ardupilotmega::*;
use nalgebra::Vector3;
use sitl::environment::WindConfig;
use sitl::{Airframe, Plant, PlantOptions};

const RATE_HZ: f64 = 400.0;
const STEP_S: f64 = 1.0 / RATE_HZ;

/// The services over a plant, and everything they said.
struct Flight {
    s: Services,
    plant: Plant,
    seen: Vec<MavMessage>,
}

impl Flight {
    /// On the ground, disarmed, in calm air.
    fn new(params: Params, seed: u64) -> Flight {
        let options = PlantOptions {
            wind: WindConfig::default(),
            ..PlantOptions::default()
        };
        let plant = Plant::new(&Airframe::default_quad(), options, seed).expect("valid options");
        let s = common::services_one_gcs(params);
        Flight {
            s,
            plant,
            seen: Vec::new(),
        }
    }

    /// Taken off as a GCS does it: on the ground until the filter has a position (the GPS's
    /// cold start), armed in GUIDED (home there), NAV_TAKEOFF to 10 m, hovering.
    fn flying(params: Params, seed: u64) -> Flight {
        let mut f = Flight::new(params, seed);
        f.fly(20.0);
        assert!(f.s.vehicle().position_ok());
        f.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 4.0]);
        assert_eq!(f.s.vehicle().mode(), Mode::Guided);
        let armed = f.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0]);
        assert_eq!(armed, MavResult::MAV_RESULT_ACCEPTED, "{:?}", f.texts());
        let up = f.command7(
            MavCmd::MAV_CMD_NAV_TAKEOFF,
            [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0],
        );
        assert_eq!(up, MavResult::MAV_RESULT_ACCEPTED, "{:?}", f.texts());
        f.fly(12.0);
        let height = -f.plant.state().position[2];
        assert!((height - 10.0).abs() < 1.0, "took off to {height} m");
        assert!(!f.s.vehicle().is_landed());
        f
    }

    fn now(&self) -> Micros {
        Micros((self.plant.time() * 1e6).round() as u64)
    }

    fn send(&mut self, msg: MavMessage) {
        let t = self.now();
        common::send_gcs(&mut self.s, t, msg);
    }

    /// A COMMAND_LONG with param1 and param2; its result.
    fn command(&mut self, command: MavCmd, p: [f32; 2]) -> MavResult {
        self.command7(command, [p[0], p[1], 0.0, 0.0, 0.0, 0.0, 0.0])
    }

    /// A COMMAND_LONG; its result.
    fn command7(&mut self, command: MavCmd, p: [f32; 7]) -> MavResult {
        self.send(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p[0],
            param2: p[1],
            param3: p[2],
            param4: p[3],
            param5: p[4],
            param6: p[5],
            param7: p[6],
            command,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
        let from = self.seen.len();
        self.step();
        self.seen[from..]
            .iter()
            .find_map(|m| match m {
                MavMessage::COMMAND_ACK(a) if a.command == command => Some(a.result),
                _ => None,
            })
            .expect("an ACK")
    }

    /// One step of services and plant; what the services sent is kept.
    fn step(&mut self) {
        let t = self.now();
        let inputs = sitl::scenario::runner::sensor_inputs(&self.plant);
        let out = self.s.step(t, &inputs, None);
        for o in self.s.poll(t) {
            let mut f = frame::Framer::default();
            f.push(&o.bytes);
            while let Some(fr) = f.next_frame() {
                if let Ok(m) = mavlink::Message::parse(fr.version, fr.msgid, &fr.payload) {
                    self.seen.push(m);
                }
            }
        }
        self.plant.step(&out.pwm_us, STEP_S);
    }

    fn fly(&mut self, seconds: f64) {
        for _ in 0..(seconds * RATE_HZ).round() as usize {
            self.step();
        }
    }

    fn texts(&self) -> Vec<String> {
        self.seen
            .iter()
            .filter_map(|m| match m {
                MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_owned()),
                _ => None,
            })
            .collect()
    }

    /// Arming is accepted (`force`: with the force code); then disarmed on the ground.
    fn arms(&mut self, force: bool) {
        let magic = if force { 21196.0 } else { 0.0 };
        let r = self.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, magic]);
        assert_eq!(r, MavResult::MAV_RESULT_ACCEPTED, "{:?}", self.texts());
        self.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [0.0, 0.0]);
        assert!(!self.s.vehicle().is_armed());
    }

    /// Arming (not forced) is refused with `PreArm: {why}`.
    fn arm_refused(&mut self, why: &str) {
        assert_eq!(
            self.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0]),
            MavResult::MAV_RESULT_FAILED
        );
        assert!(!self.s.vehicle().is_armed());
        let want = format!("PreArm: {why}");
        assert!(self.texts().contains(&want), "{want}: {:?}", self.texts());
    }

    /// The newest SYS_STATUS sent.
    fn last_sys_status(&self) -> SYS_STATUS_DATA {
        self.seen
            .iter()
            .rev()
            .find_map(|m| match m {
                MavMessage::SYS_STATUS(s) => Some(s.clone()),
                _ => None,
            })
            .expect("SYS_STATUS")
    }

    /// The newest FENCE_STATUS sent, if any.
    fn last_fence_status(&self) -> Option<FENCE_STATUS_DATA> {
        self.seen.iter().rev().find_map(|m| match m {
            MavMessage::FENCE_STATUS(s) => Some(s.clone()),
            _ => None,
        })
    }

    /// Where the plant's truth is on Earth (its NED frame is anchored at CMAC).
    fn truth(&self) -> GeoPoint {
        GeoPoint::CMAC.offset(&self.plant.state().position)
    }

    /// Home as the vehicle holds it.
    fn home(&self) -> GeoPoint {
        let origin = self.s.vehicle().nav().origin().expect("an origin");
        origin.offset(&self.s.vehicle().home_ned().expect("home"))
    }

    /// Where the vehicle's filter says it is.
    fn estimate(&self) -> GeoPoint {
        self.s.vehicle().nav().location().expect("a location")
    }

    /// Uploads `points` as `kind` over the mission protocol (MISSION_COUNT, then each item the
    /// vehicle asks for); the MISSION_ACK's result and the texts said meanwhile.
    fn upload(
        &mut self,
        kind: MavMissionType,
        items: &[(MavCmd, f32, GeoPoint)],
    ) -> MavMissionResult {
        self.send(MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            target_component: 1,
            mission_type: kind,
            ..Default::default()
        }));
        for _ in 0..(5.0 * RATE_HZ) as usize {
            let from = self.seen.len();
            self.step();
            let mut ack = None;
            let asked: Vec<u16> = self.seen[from..]
                .iter()
                .filter_map(|m| match m {
                    MavMessage::MISSION_REQUEST_INT(r) => Some(r.seq),
                    MavMessage::MISSION_ACK(a) => {
                        ack = Some(a.mavtype);
                        None
                    }
                    _ => None,
                })
                .collect();
            if let Some(r) = ack {
                return r;
            }
            for seq in asked {
                let (command, p1, at) = items[usize::from(seq)];
                let (x, y, _) = at.to_mavlink();
                self.send(MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                    param1: p1,
                    x,
                    y,
                    z: 0.0,
                    seq,
                    command,
                    target_system: 1,
                    target_component: 1,
                    frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                    autocontinue: 1,
                    mission_type: kind,
                    ..Default::default()
                }));
            }
        }
        panic!("no MISSION_ACK: {:?}", self.texts());
    }

    /// GUIDED: fly to `north` m north of where the filter is.
    fn go_north(&mut self, north: f32) {
        self.send(MavMessage::SET_POSITION_TARGET_LOCAL_NED(
            SET_POSITION_TARGET_LOCAL_NED_DATA {
                x: north,
                type_mask: PositionTargetTypemask::from_bits_truncate(0b0000_1111_1111_1000),
                target_system: 1,
                target_component: 1,
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_OFFSET_NED,
                ..Default::default()
            },
        ));
    }

    /// Steps until disarmed (at most `seconds`); how long it took.
    fn until_disarmed(&mut self, seconds: f64) -> f64 {
        let start = self.plant.time();
        while self.s.vehicle().is_armed() && self.plant.time() < start + seconds {
            self.step();
        }
        assert!(
            !self.s.vehicle().is_armed(),
            "still armed after {seconds} s: {:?}",
            self.texts()
        );
        self.plant.time() - start
    }
}

fn fence_params(radius: f64) -> Params {
    let mut p = Params::default();
    p.set("FENCE_ENABLE", 1.0).unwrap();
    p.set("FENCE_TYPE", 2.0).unwrap();
    p.set("FENCE_RADIUS", radius).unwrap();
    p
}

/// GUIDED flies out 80 m toward a 50 m circle fence: the step on which the filter's position
/// crosses the circle is the step RTL takes over (one control period), announced, with
/// FENCE_STATUS and SYS_STATUS saying breached; it comes home and lands within 2.5 m of home.
#[test]
fn a_circle_fence_breach_turns_guided_into_rtl_within_one_step_and_it_lands_home() {
    let mut f = Flight::flying(fence_params(50.0), 21);
    let home = f.home();
    f.go_north(80.0);
    let (mut est_cross, mut truth_cross, mut rtl_at) = (None, None, None);
    let mut step = 0usize;
    while rtl_at.is_none() && step < (30.0 * RATE_HZ) as usize {
        f.step();
        step += 1;
        let est = f.estimate().ned_from(&home).xy().norm();
        let truth = f.truth().ned_from(&home).xy().norm();
        if est_cross.is_none() && est >= 50.0 {
            est_cross = Some(step);
        }
        if truth_cross.is_none() && truth >= 50.0 {
            truth_cross = Some(step);
        }
        if f.s.vehicle().mode() == Mode::Rtl {
            rtl_at = Some(step);
        }
    }
    let est_cross = est_cross.expect("the estimate crossed the fence");
    let rtl_at = rtl_at.unwrap_or_else(|| {
        panic!(
            "no RTL: {:.1} m out, mode {:?}: {:?}",
            f.estimate().ned_from(&home).xy().norm(),
            f.s.vehicle().mode(),
            f.texts()
        )
    });
    let truth_cross = truth_cross.unwrap_or(step);
    let lag_s = (rtl_at as f64 - truth_cross as f64) * STEP_S;
    eprintln!(
        "fence 50 m: estimate crossed at step {est_cross}, RTL at step {rtl_at}; the truth \
         crossed {lag_s:+.3} s before RTL (the filter's error at speed)"
    );
    // The step the filter's position crosses, or the next (its flat-earth offsets and the
    // test's may round either side of 50 m).
    assert!(
        rtl_at >= est_cross && rtl_at <= est_cross + 1,
        "RTL at step {rtl_at}, the estimate crossed at step {est_cross}"
    );
    // Against the truth: within the filter's error at 10 m/s (about a metre: 0.1 s).
    assert!(lag_s.abs() < 0.3, "RTL {lag_s} s after the truth crossed");
    let texts = f.texts();
    assert!(
        texts.iter().any(|t| t == "Circle fence breached"),
        "{texts:?}"
    );
    // FENCE_STATUS says breached (a boundary), and SYS_STATUS's geofence health is clear.
    f.fly(1.0);
    let status = f
        .last_fence_status()
        .expect("FENCE_STATUS while the fence is enabled");
    assert_eq!(status.breach_status, 1);
    assert_eq!(status.breach_count, 1);
    assert_eq!(status.breach_type, FenceBreach::FENCE_BREACH_BOUNDARY);
    let geofence = MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE;
    let sys = f.last_sys_status();
    assert!(sys.onboard_control_sensors_present.contains(geofence));
    assert!(sys.onboard_control_sensors_enabled.contains(geofence));
    assert!(!sys.onboard_control_sensors_health.contains(geofence));
    let took = f.until_disarmed(150.0);
    let landed = f.truth().ned_from(&home).xy().norm();
    eprintln!("fence RTL: landed {landed:.2} m from home after {took:.1} s");
    assert!(landed <= 2.5, "landed {landed} m from home");
    let texts = f.texts();
    assert!(
        texts.iter().any(|t| t == "Fence breach cleared"),
        "{texts:?}"
    );
    // Back inside on the ground: healthy again.
    f.fly(1.0);
    let sys = f.last_sys_status();
    assert!(sys.onboard_control_sensors_health.contains(geofence));
}

/// On the ground with a polygon fence uploaded 200 m away: arming is refused in ArduCopter's
/// words; with a polygon around the vehicle it arms; forced, it arms anyway. Enabled with no
/// fence, or with the circle and no position yet: refused as ArduCopter refuses.
#[test]
fn arming_outside_the_fence_or_without_a_position_is_refused() {
    let mut p = Params::default();
    p.set("FENCE_ENABLE", 1.0).unwrap();
    p.set("FENCE_TYPE", 4.0).unwrap();
    let mut f = Flight::new(p, 5);
    f.fly(1.0);
    // Enabled, but FENCE_TYPE 4 with no zone uploaded: no fence at all.
    f.arm_refused("Fences enabled, but none selected");
    f.fly(20.0);
    assert!(f.s.vehicle().position_ok());
    let square = |centre: GeoPoint, half: f64| -> Vec<(MavCmd, f32, GeoPoint)> {
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(n, e)| {
                (
                    MavCmd::MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                    4.0,
                    centre.offset(&Vector3::new(n * half, e * half, 0.0)),
                )
            })
            .collect()
    };
    let here = f.truth();
    let away = here.offset(&Vector3::new(200.0, 0.0, 0.0));
    assert_eq!(
        f.upload(MavMissionType::MAV_MISSION_TYPE_FENCE, &square(away, 50.0)),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    f.fly(0.5);
    f.arm_refused("Vehicle breaching Polygon fence");
    // A polygon around the vehicle: it arms.
    assert_eq!(
        f.upload(MavMissionType::MAV_MISSION_TYPE_FENCE, &square(here, 50.0)),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    f.fly(0.5);
    f.arms(false);
    // Outside again, the force code arms anyway (as ArduCopter's).
    f.upload(MavMissionType::MAV_MISSION_TYPE_FENCE, &square(away, 50.0));
    f.fly(0.5);
    f.arms(true);
    // MAV_CMD_DO_FENCE_ENABLE 0 switches the fence off (FENCE_ENABLE stays 1): it arms; 1 back
    // on: refused again.
    assert_eq!(
        f.command(MavCmd::MAV_CMD_DO_FENCE_ENABLE, [0.0, 0.0]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    f.fly(0.5);
    f.arms(false);
    assert_eq!(
        f.command(MavCmd::MAV_CMD_DO_FENCE_ENABLE, [1.0, 0.0]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    f.fly(0.5);
    f.arm_refused("Vehicle breaching Polygon fence");
    assert_eq!(
        f.command(MavCmd::MAV_CMD_DO_FENCE_ENABLE, [2.0, 0.0]),
        MavResult::MAV_RESULT_DENIED
    );
    // The circle about home without a position: ArduCopter's "Fence requires position".
    let mut f = Flight::new(fence_params(100.0), 6);
    f.fly(1.0);
    f.arm_refused("Fence requires position");
}

/// A rally point 10 m from where the vehicle is and 60 m from home: RTL goes there, not home,
/// and lands within 2.5 m of it; with RALLY_INCL_HOME 1 a rally point farther than home is not
/// taken.
#[test]
fn rtl_lands_at_a_rally_point_nearer_than_home() {
    let mut f = Flight::flying(Params::default(), 31);
    let home = f.home();
    f.go_north(60.0);
    f.fly(15.0);
    let out = f.estimate().ned_from(&home).xy().norm();
    assert!(out > 55.0, "only {out} m out");
    let rally = home.offset(&Vector3::new(50.0, 0.0, 0.0));
    let behind = home.offset(&Vector3::new(-80.0, 0.0, 0.0));
    assert_eq!(
        f.upload(
            MavMissionType::MAV_MISSION_TYPE_RALLY,
            &[
                (MavCmd::MAV_CMD_NAV_RALLY_POINT, 0.0, behind),
                (MavCmd::MAV_CMD_NAV_RALLY_POINT, 0.0, rally),
            ]
        ),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    assert_eq!(
        f.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 6.0]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    f.step();
    let origin = f.s.vehicle().nav().origin().unwrap();
    let dest = f.s.vehicle().rtl_destination().expect("an RTL destination");
    let off = origin.offset(&dest).ned_from(&rally).xy().norm();
    assert!(off < 0.01, "RTL goes {off} m from the rally point");
    let took = f.until_disarmed(150.0);
    let landed = f.truth().ned_from(&rally).xy().norm();
    let from_home = f.truth().ned_from(&home).xy().norm();
    eprintln!(
        "rally RTL: landed {landed:.2} m from the rally point ({from_home:.1} m from home) after {took:.1} s"
    );
    assert!(landed <= 2.5, "landed {landed} m from the rally point");
}
