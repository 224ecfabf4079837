//! The compass calibration through the services, no sockets: MAV_CMD_DO_START_MAG_CAL, the
//! vehicle turned (the raw field of a magnetometer with hard and soft iron, as the plant
//! models it), MAG_CAL_PROGRESS and MAG_CAL_REPORT on the stream, the result saved to
//! COMPASS_OFS/DIA/ODI only on accept and applied at once; a cancel leaves everything as it was.

use autopilot_core::mav::frame::{self, Sender};
use autopilot_core::mav::{Event, Services};
use autopilot_core::{Micros, Params, SensorInputs};
use mavlink::dialects::ardupilotmega::*;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};

mod common;
use common::*;

/// The plant's errors (mGauss) and the field (gauss, NED).
const OFFSETS: [f64; 3] = [150.0, -220.0, 120.0];
const FIELD: [f64; 3] = [0.27, -0.01, 0.04];

fn soft_iron() -> Matrix3<f64> {
    Matrix3::new(1.05, 0.03, -0.02, 0.03, 0.95, 0.04, -0.02, 0.04, 1.02)
}

struct Bench {
    s: Services,
    now: u64,
    q: UnitQuaternion<f64>,
    msgs: Vec<MavMessage>,
    changed: usize,
}

impl Bench {
    fn new() -> Bench {
        let mut b = Bench {
            s: services(Params::default(), vec![datagram("test")]),
            now: 0,
            q: UnitQuaternion::identity(),
            msgs: vec![],
            changed: 0,
        };
        b.run(1.0, Vector3::zeros());
        b
    }

    /// The raw field the magnetometer reads at the current attitude (ArduPilot SITL's model).
    fn raw(&self) -> Vector3<f64> {
        let body = self.q.inverse() * Vector3::from(FIELD);
        soft_iron().try_inverse().unwrap() * body - Vector3::from(OFFSETS) / 1000.0
    }

    fn command(&mut self, id: MavCmd, p: [f32; 4]) -> MavResult {
        let msg = command_long(id, [p[0], p[1], p[2], p[3], 0.0, 0.0, 0.0]);
        let gcs = Sender {
            sysid: 255,
            compid: 190,
            seq: 0,
        };
        self.s.handle(
            Micros(self.now),
            0,
            &frame::encode(&(&msg).into(), gcs, None),
        );
        self.run(0.01, Vector3::zeros());
        self.msgs
            .iter()
            .rev()
            .find_map(|m| match m {
                MavMessage::COMMAND_ACK(a) if a.command == id => Some(a.result),
                _ => None,
            })
            .expect("an ACK")
    }

    /// `secs` of 400 Hz steps turning at `rate` (rad/s, body).
    fn run(&mut self, secs: f64, rate: Vector3<f64>) {
        let end = self.now + (secs * 1e6) as u64;
        while self.now < end {
            self.now += STEP_US;
            self.q *= UnitQuaternion::from_scaled_axis(rate * STEP_US as f64 * 1e-6);
            let sensors = SensorInputs {
                mag: Some(self.raw()),
                truth: None,
                ..at_rest()
            };
            self.s.step(Micros(self.now), &sensors, None);
            let frames = self.s.poll(Micros(self.now));
            self.msgs.extend(messages_in(&frames));
            self.changed += self
                .s
                .take_events()
                .iter()
                .filter(|e| **e == Event::ParamsChanged)
                .count();
        }
    }

    /// Tumble about changing axes until a MAG_CAL_REPORT arrives (or 120 s).
    fn tumble(&mut self) -> MAG_CAL_REPORT_DATA {
        for k in 0..60 {
            let k = f64::from(k);
            let rate = Vector3::new((k * 1.7).sin(), (k * 2.3).cos(), (k * 0.9).sin()) * 1.5;
            self.run(2.0, rate);
            if let Some(r) = self.report() {
                return r;
            }
        }
        panic!("no MAG_CAL_REPORT in 120 s");
    }

    /// Tumble for `secs` whatever happens.
    fn tumble_for(&mut self, secs: f64) {
        for k in 0..(secs / 2.0) as u32 {
            let k = f64::from(k);
            self.run(
                2.0,
                Vector3::new((k * 1.7).sin(), (k * 2.3).cos(), (k * 0.9).sin()) * 1.5,
            );
        }
    }

    fn report(&self) -> Option<MAG_CAL_REPORT_DATA> {
        self.msgs.iter().rev().find_map(|m| match m {
            MavMessage::MAG_CAL_REPORT(r) => Some(r.clone()),
            _ => None,
        })
    }

    fn param(&self, name: &str) -> f64 {
        self.s.vehicle().params().get_by_name(name).unwrap()
    }
}

#[test]
fn a_calibration_is_saved_only_on_accept_and_corrects_the_field_at_once() {
    let mut b = Bench::new();
    assert_eq!(
        b.command(MavCmd::MAV_CMD_DO_START_MAG_CAL, [0.0, 0.0, 0.0, 0.0]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    let report = b.tumble();
    let progress: Vec<u8> = b
        .msgs
        .iter()
        .filter_map(|m| match m {
            MavMessage::MAG_CAL_PROGRESS(p) => Some(p.completion_pct),
            _ => None,
        })
        .collect();
    assert!(
        progress.len() > 10 && progress.windows(2).all(|w| w[0] <= w[1]),
        "{progress:?}"
    );
    assert_eq!(report.cal_status, MagCalStatus::MAG_CAL_SUCCESS);
    assert_eq!(report.autosaved, 0);
    assert!(report.fitness < 1.0, "{report:?}");
    for (got, want) in [report.ofs_x, report.ofs_y, report.ofs_z]
        .iter()
        .zip(OFFSETS)
    {
        assert!((f64::from(*got) - want).abs() < 1.0, "{report:?}");
    }
    // Not saved before the accept; the heading is the distorted field's.
    assert_eq!((b.param("COMPASS_OFS_X"), b.changed), (0.0, 0));
    b.q = UnitQuaternion::identity();
    b.run(0.5, Vector3::zeros());
    let yaw = |b: &Bench| {
        b.s.vehicle()
            .status()
            .attitude
            .euler_angles()
            .2
            .to_degrees()
    };
    assert!(yaw(&b).abs() > 20.0, "uncalibrated heading {}", yaw(&b));
    assert_eq!(
        b.command(MavCmd::MAV_CMD_DO_ACCEPT_MAG_CAL, [0.0; 4]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(b.changed, 1, "one parameter file write");
    assert!((b.param("COMPASS_OFS_Y") - OFFSETS[1]).abs() < 1.0);
    let saved: Vec<String> = b
        .msgs
        .iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(p) => Some(p.param_id.to_str().unwrap().to_string()),
            _ => None,
        })
        // The boot's gyro offsets (INS_GYR_CAL) are announced too; the compass's are these.
        .filter(|name| name.starts_with("COMPASS_"))
        .collect();
    assert_eq!(saved.len(), 9, "{saved:?}");
    // The filter's heading is aligned to the corrected field at once (facing north).
    b.run(0.1, Vector3::zeros());
    assert!(yaw(&b).abs() < 1.0, "calibrated heading {}", yaw(&b));
    // Applied at once: the corrected field has the plant's strength in every orientation
    // (the matrix up to the radius's scale).
    let strength = Vector3::from(FIELD).norm();
    for k in 0..20 {
        b.q =
            UnitQuaternion::from_euler_angles(f64::from(k) * 0.7, f64::from(k) * 0.3, f64::from(k));
        let raw = SensorInputs {
            mag: Some(b.raw()),
            ..at_rest()
        };
        let corrected = b.s.vehicle().corrected(&raw).mag.unwrap().norm();
        assert!(
            (corrected / strength - 1.0).abs() < 0.02,
            "{corrected} vs {strength}"
        );
    }
    // Stopped: no more progress or reports.
    b.msgs.clear();
    b.run(3.0, Vector3::zeros());
    assert!(!b.msgs.iter().any(|m| matches!(
        m,
        MavMessage::MAG_CAL_REPORT(_) | MavMessage::MAG_CAL_PROGRESS(_)
    )));
}

#[test]
fn a_cancelled_calibration_changes_nothing() {
    let mut b = Bench::new();
    let before = b.s.params_file();
    assert_eq!(
        b.command(MavCmd::MAV_CMD_DO_START_MAG_CAL, [0.0, 0.0, 1.0, 0.0]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    b.run(10.0, Vector3::new(1.0, 0.5, 0.2));
    assert!(b.s.vehicle().params().get_by_name("COMPASS_OFS_X") == Some(0.0));
    assert_eq!(
        b.command(MavCmd::MAV_CMD_DO_CANCEL_MAG_CAL, [0.0; 4]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    b.run(100.0, Vector3::new(1.0, 0.5, 0.2));
    assert_eq!(b.changed, 0);
    assert_eq!(b.s.params_file(), before);
    // A mask naming only a compass we lack is refused.
    assert_eq!(
        b.command(MavCmd::MAV_CMD_DO_START_MAG_CAL, [2.0, 0.0, 0.0, 0.0]),
        MavResult::MAV_RESULT_FAILED
    );
}

#[test]
fn the_gcs_lost_while_it_runs_cancels_it_and_saves_nothing() {
    let mut b = Bench::new();
    let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    });
    let gcs = Sender {
        sysid: 255,
        compid: 190,
        seq: 0,
    };
    b.s.handle(
        Micros(b.now),
        0,
        &frame::encode(&(&heartbeat).into(), gcs, None),
    );
    // Autosave on: a GCS that went away must not have a result written behind its back.
    assert_eq!(
        b.command(MavCmd::MAV_CMD_DO_START_MAG_CAL, [0.0, 0.0, 1.0, 0.0]),
        MavResult::MAV_RESULT_ACCEPTED
    );
    b.run(6.0, Vector3::new(1.0, 0.5, 0.2));
    let texts: Vec<String> = b
        .msgs
        .iter()
        .filter_map(|m| match m {
            MavMessage::STATUSTEXT(t) => {
                Some(t.text.to_str().unwrap().trim_end_matches('\0').to_string())
            }
            _ => None,
        })
        .collect();
    assert!(
        texts
            .iter()
            .any(|t| t == "Compass calibration cancelled: GCS lost"),
        "{texts:?}"
    );
    b.msgs.clear();
    b.tumble_for(60.0);
    assert!(b.report().is_none(), "no calibration runs after the cancel");
    assert_eq!((b.changed, b.param("COMPASS_OFS_X")), (0, 0.0));
}
