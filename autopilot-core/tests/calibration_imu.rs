//! The IMU and barometer calibrations through the services, without sockets: a scripted GCS
//! drives MAV_CMD_PREFLIGHT_CALIBRATION and the 6-position ACCELCAL_VEHICLE_POS exchange over an
//! IMU with offsets and scale errors held in each position.

use autopilot_core::calibration::{GRAVITY, ImuCorrection};
use autopilot_core::mav::frame;
use autopilot_core::mav::{Event, Services};
use autopilot_core::{Micros, Params, SensorInputs};
use mavlink::dialects::ardupilotmega::*;
use nalgebra::{UnitQuaternion, Vector3};

mod common;
use common::*;

const OFFSET: [f64; 3] = [0.5, -0.4, 0.3];
const SCALE_ERR: [f64; 3] = [1.03, 0.97, 1.04];
const POS_SUCCESS: u32 = 16_777_215;
const POS_FAILED: u32 = 16_777_216;
/// Roll, pitch of the six positions, degrees (ACCELCAL_VEHICLE_POS order).
const POSES: [(f64, f64); 6] = [
    (0.0, 0.0),
    (-90.0, 0.0),
    (90.0, 0.0),
    (0.0, -90.0),
    (0.0, 90.0),
    (180.0, 0.0),
];
use MavCmd::MAV_CMD_ACCELCAL_VEHICLE_POS as POS;
use MavCmd::MAV_CMD_PREFLIGHT_CALIBRATION as CAL;
use MavResult::*;

/// Services on one link stepped at 400 Hz, the IMU held in `pose`.
struct Bench {
    s: Services,
    now: u64,
    pose: UnitQuaternion<f64>,
    seen: Vec<MavMessage>,
}

impl Bench {
    fn new() -> Bench {
        Bench {
            s: services(Params::default(), vec![datagram("gcs")]),
            now: 0,
            pose: UnitQuaternion::identity(),
            seen: Vec::new(),
        }
    }

    fn inputs(&self) -> SensorInputs {
        let f = self.pose.inverse() * Vector3::new(0.0, 0.0, -GRAVITY);
        SensorInputs {
            gyro: Some(Vector3::new(0.01, -0.02, 0.005)),
            accel: Some(f.component_mul(&Vector3::from(SCALE_ERR)) + Vector3::from(OFFSET)),
            baro_pressure_pa: Some(101_000.0),
            ..SensorInputs::default()
        }
    }

    fn run(&mut self, secs: f64) {
        let end = self.now + (secs * 1e6) as u64;
        while self.now < end {
            self.now += STEP_US;
            let i = self.inputs();
            self.s.step(Micros(self.now), &i, None);
            let out = self.s.poll(Micros(self.now));
            self.seen.extend(messages_in(&out));
        }
    }

    fn command(&mut self, cmd: MavCmd, p: [f32; 7]) -> MavResult {
        let bytes = frame::encode(&(&command_long(cmd, p)).into(), GCS, None);
        self.seen.clear();
        self.s.handle(Micros(self.now), 0, &bytes);
        self.run(0.01);
        self.seen
            .iter()
            .find_map(|m| match m {
                MavMessage::COMMAND_ACK(a) if a.command == cmd => Some(a.result),
                _ => None,
            })
            .expect("an ACK")
    }

    fn asked(&self, position: u32) -> bool {
        self.seen.iter().any(|m| {
            matches!(m, MavMessage::COMMAND_LONG(c)
                if c.command == POS && c.param1 == position as f32)
        })
    }

    fn said(&self, text: &str) -> bool {
        self.seen.iter().any(|m| {
            matches!(m, MavMessage::STATUSTEXT(t) if t.text.to_str().is_ok_and(|s| s.contains(text)))
        })
    }

    fn param(&self, name: &str) -> f64 {
        self.s.vehicle().params().get_by_name(name).unwrap()
    }
}

fn p5(v: f32) -> [f32; 7] {
    [0.0, 0.0, 0.0, 0.0, v, 0.0, 0.0]
}

fn p1(v: f32) -> [f32; 7] {
    [v, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
}

#[test]
fn the_six_positions_through_accelcal_vehicle_pos_find_offsets_and_scales() {
    let mut b = Bench::new();
    b.run(2.0);
    assert!(
        b.s.take_events().is_empty(),
        "the boot gyro calibration is not written"
    );
    assert!(
        (b.param("INS_GYROFFS_Y") + 0.02).abs() < 1e-6,
        "set at boot"
    );
    assert_eq!(b.command(CAL, p5(1.0)), MAV_RESULT_ACCEPTED);
    assert!(b.said("Place vehicle level and press any key."));
    for (n, (roll, pitch)) in POSES.iter().enumerate() {
        let pos = n as f32 + 1.0;
        b.run(1.0);
        assert!(n == 0 || b.asked(pos as u32), "position {pos} asked for");
        b.pose = UnitQuaternion::from_euler_angles(roll.to_radians(), pitch.to_radians(), 0.0);
        assert_eq!(b.command(POS, p1(pos)), MAV_RESULT_ACCEPTED);
        assert_eq!(
            b.command(POS, p1(pos + 2.0)),
            MAV_RESULT_FAILED,
            "only the one asked for"
        );
        b.run(1.5);
    }
    assert!(b.said("Calibration successful"), "no success");
    assert!(b.asked(POS_SUCCESS));
    for (k, axis) in ["X", "Y", "Z"].iter().enumerate() {
        let o = b.param(&format!("INS_ACCOFFS_{axis}"));
        let s = b.param(&format!("INS_ACCSCAL_{axis}"));
        assert!((o - OFFSET[k]).abs() < 1e-4, "{axis}: {o}");
        assert!((s - 1.0 / SCALE_ERR[k]).abs() < 1e-5, "{axis}: {s}");
    }
    assert_eq!(b.s.take_events(), vec![Event::ParamsChanged]);
    // Corrected, the IMU reads one g straight down.
    let cal = ImuCorrection::from_params(b.s.vehicle().params());
    b.pose = UnitQuaternion::identity();
    let a = cal.accel(b.inputs().accel.unwrap());
    assert!((a - Vector3::new(0.0, 0.0, -GRAVITY)).norm() < 1e-3, "{a}");
}

#[test]
fn mavproxys_command_ack_confirms_a_position_after_the_prompt() {
    let mut b = Bench::new();
    b.run(2.0);
    assert_eq!(b.command(CAL, p5(1.0)), MAV_RESULT_ACCEPTED);
    // MAVProxy 1.8's answer to "Place vehicle level …": COMMAND_ACK command 1, result 1.
    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        result: MAV_RESULT_TEMPORARILY_REJECTED,
        ..Default::default()
    });
    // The command field carries the position (1), which MavCmd has no name for: set raw.
    let mut payload: frame::Payload = (&ack).into();
    payload.bytes[0..2].copy_from_slice(&1u16.to_le_bytes());
    let bytes = frame::encode(&payload, GCS, None);
    b.s.handle(Micros(b.now), 0, &bytes);
    b.seen.clear();
    b.run(1.5);
    assert!(
        b.said("Place vehicle on its LEFT side"),
        "the next position after the ACK"
    );
}

#[test]
fn a_cancel_or_a_silent_gcs_leaves_the_parameters_and_writes_nothing() {
    let mut b = Bench::new();
    b.run(2.0);
    b.s.take_events();
    let before = b.s.vehicle().params().clone();
    assert_eq!(b.command(CAL, p5(1.0)), MAV_RESULT_ACCEPTED);
    assert_eq!(b.command(POS, p1(1.0)), MAV_RESULT_ACCEPTED);
    b.run(1.5);
    assert_eq!(b.command(CAL, [0.0; 7]), MAV_RESULT_ACCEPTED);
    assert!(b.said("Calibration cancelled"));
    assert_eq!(
        b.command(CAL, [0.0; 7]),
        MAV_RESULT_DENIED,
        "nothing left to cancel"
    );
    // Started again and left unanswered: the timeout fails it.
    assert_eq!(b.command(CAL, p5(1.0)), MAV_RESULT_ACCEPTED);
    b.run(31.0);
    assert!(b.said("Calibration FAILED") && b.asked(POS_FAILED));
    assert_eq!(b.s.vehicle().params(), &before);
    assert!(b.s.take_events().is_empty());
}

#[test]
fn level_simple_and_baro_answer_at_once_and_armed_is_refused() {
    let mut b = Bench::new();
    b.run(2.0);
    assert_eq!(b.command(CAL, p5(4.0)), MAV_RESULT_ACCEPTED);
    // Level and scale 1 assumed: z's scale error lands in its offset.
    assert!((b.param("INS_ACCOFFS_X") - OFFSET[0]).abs() < 1e-6);
    assert!((b.param("INS_ACCOFFS_Z") - (OFFSET[2] - 0.04 * GRAVITY)).abs() < 1e-6);
    assert_eq!(
        b.command(CAL, [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]),
        MAV_RESULT_ACCEPTED
    );
    assert_eq!(b.param("BARO1_GND_PRESS"), 101_000.0);
    assert!(b.said("Barometer calibration complete"));
    b.pose = UnitQuaternion::from_euler_angles(0.03, -0.02, 0.0);
    b.run(1.5);
    assert_eq!(b.command(CAL, p5(2.0)), MAV_RESULT_ACCEPTED);
    assert!(b.said("Trim OK: roll=1."), "{:?}", b.seen);
    assert!(b.param("AHRS_TRIM_X") > 0.025);
    let force = [1.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    assert_eq!(
        b.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, force),
        MAV_RESULT_ACCEPTED
    );
    assert_eq!(b.command(CAL, p1(1.0)), MAV_RESULT_TEMPORARILY_REJECTED);
    assert!(b.said("Disarm to allow calibration"));
}
