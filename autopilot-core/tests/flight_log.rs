//! The on-board log's content: the services stepped at 400 Hz on vehicle time, the recorder's
//! bytes read back with kestrel-dataflash's reader.

mod common;

use autopilot_core::Micros;
use autopilot_core::flight_log::{FlightLog, LogOutput, event};
use autopilot_core::mav::{Services, frame};
use autopilot_core::params::{Params, TABLE};
use common::*;
use kestrel_dataflash::{Reader, Record};
use mavlink::dialects::ardupilotmega::*;
use std::collections::HashMap;

const STEP_US: u64 = 2_500;

struct Rig {
    s: Services,
    log: FlightLog,
    now: u64,
    outputs: Vec<LogOutput>,
    /// Estimated roll (deg) after each step, by time.
    roll: HashMap<u64, f64>,
}

impl Rig {
    fn new(set: &[(&str, f64)]) -> Rig {
        let mut p = Params::default();
        for (n, v) in set {
            p.set(n, *v).unwrap();
        }
        let log = FlightLog::new(&p);
        Rig {
            s: services(p, vec![datagram("gcs")]),
            log,
            now: 0,
            outputs: Vec::new(),
            roll: HashMap::new(),
        }
    }

    fn send(&mut self, msg: &MavMessage) {
        let bytes = frame::encode(&msg.into(), GCS, None);
        self.s.handle(Micros(self.now), 0, &bytes);
    }

    fn arm(&mut self, arm: bool) {
        let p1 = if arm { 1.0 } else { 0.0 };
        let cmd = command_long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [p1, 21196.0, 0., 0., 0., 0., 0.],
        );
        self.send(&cmd);
    }

    fn run(&mut self, secs: f64) {
        let end = self.now + (secs * 1e6) as u64;
        while self.now < end {
            self.now += STEP_US;
            let out = self.s.step(Micros(self.now), &at_rest(), None);
            self.s.poll(Micros(self.now));
            let rec = self.log.step(Micros(self.now), &mut self.s, &out, None);
            let (r, _, _) = self.s.vehicle().status().estimate.euler_angles();
            self.roll.insert(self.now, r.to_degrees());
            self.outputs.push(rec);
        }
    }

    /// Every file's bytes, in order (a file: from a `start` to its `stop`).
    fn files(&self) -> Vec<Vec<u8>> {
        let mut files: Vec<Vec<u8>> = Vec::new();
        let mut open = false;
        for o in &self.outputs {
            if o.start.is_some() {
                files.push(Vec::new());
                open = true;
            }
            assert!(open || o.bytes.is_empty(), "records with no file open");
            if let Some(f) = files.last_mut() {
                f.extend_from_slice(&o.bytes);
            }
            if o.stop {
                open = false;
            }
        }
        files
    }
}

fn records(bytes: &[u8]) -> Vec<Record> {
    let mut r = Reader::new(bytes);
    let all: Vec<Record> = r.by_ref().collect();
    assert_eq!(r.skipped(), 0, "bytes that were not a declared record");
    assert!(!r.cut_off());
    all
}

fn named<'a>(all: &'a [Record], name: &str) -> Vec<&'a Record> {
    all.iter().filter(|r| r.name() == name).collect()
}

fn per_second(all: &[Record], name: &str, second: u64) -> usize {
    named(all, name)
        .iter()
        .filter(|r| (r.f64("TimeUS").unwrap() as u64) / 1_000_000 == second)
        .count()
}

#[test]
fn logging_from_boot_has_the_header_every_parameter_and_the_documented_rates() {
    let mut rig = Rig::new(&[("LOG_DISARMED", 1.0)]);
    rig.run(4.0);
    assert!(
        rig.outputs[0].start.is_some(),
        "LOG_DISARMED 1 logs from boot"
    );
    let files = rig.files();
    assert_eq!(files.len(), 1);
    let all = records(&files[0]);
    let parms = named(&all, "PARM");
    assert!(parms.len() >= TABLE.len());
    for def in TABLE {
        assert!(
            parms
                .iter()
                .any(|r| r.get("Name").and_then(|v| v.as_str()) == Some(def.name)),
            "no PARM for {}",
            def.name
        );
    }
    // The default LOG_BITMASK: ATTITUDE_MED (10 Hz) and IMU (25 Hz).
    for s in 1..3 {
        assert_eq!(per_second(&all, "ATT", s), 10);
        assert_eq!(per_second(&all, "RATE", s), 10);
        assert_eq!(per_second(&all, "IMU", s), 25);
        assert_eq!(per_second(&all, "CTUN", s), 10);
        assert_eq!(per_second(&all, "RCOU", s), 10);
        assert_eq!(per_second(&all, "PIDR", s), 0, "PID is off by default");
    }
    for att in named(&all, "ATT") {
        let t = att.f64("TimeUS").unwrap() as u64;
        let roll = att.f64("Roll").unwrap();
        assert!((roll - rig.roll[&t]).abs() < 1e-4, "ATT.Roll at {t}");
    }
    assert!(
        named(&all, "MODE").len() == 1,
        "the mode at the file's start"
    );
    assert!(
        named(&all, "MSG").iter().any(|r| r
            .get("Message")
            .and_then(|v| v.as_str())
            .is_some_and(|m| m.contains("Kestrel") || m.contains("Frame"))),
        "the boot banner's STATUSTEXTs"
    );
}

#[test]
fn log_bitmask_bits_switch_messages_on_and_off() {
    let fast = 1 | (1 << 12) | (1 << 18);
    let mut rig = Rig::new(&[("LOG_DISARMED", 1.0), ("LOG_BITMASK", fast as f64)]);
    rig.run(2.5);
    let all = records(&rig.files()[0]);
    assert_eq!(per_second(&all, "ATT", 1), 400);
    assert_eq!(per_second(&all, "IMU", 1), 400);
    assert_eq!(per_second(&all, "PIDR", 1), 400);
    assert_eq!(per_second(&all, "CTUN", 1), 0);
    assert_eq!(per_second(&all, "RCOU", 1), 0, "RCOUT off");
    // RCOUT with ATTITUDE_FAST: the loop's PWM beside the attitude, for `sitl validate`.
    let mut out = Rig::new(&[
        ("LOG_DISARMED", 1.0),
        ("LOG_BITMASK", (fast | 1 << 10) as f64),
    ]);
    out.run(2.5);
    assert_eq!(per_second(&records(&out.files()[0]), "RCOU", 1), 400);
    let mut none = Rig::new(&[("LOG_DISARMED", 1.0), ("LOG_BITMASK", 0.0)]);
    none.run(2.5);
    let all = records(&none.files()[0]);
    for n in ["ATT", "IMU", "RATE", "CTUN", "RCOU", "RCIN", "BARO"] {
        assert!(named(&all, n).is_empty(), "{n} with LOG_BITMASK 0");
    }
}

#[test]
fn arming_opens_a_file_and_dsrmrot_closes_it_after_the_persist_time() {
    let mut rig = Rig::new(&[("LOG_FILE_DSRMROT", 1.0)]);
    rig.run(2.0);
    assert!(
        rig.outputs
            .iter()
            .all(|o| o.start.is_none() && o.bytes.is_empty())
    );
    rig.arm(true);
    rig.run(1.0);
    assert!(rig.s.vehicle().is_armed());
    let mode = command_long(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 2.0, 0., 0., 0., 0., 0.]);
    rig.send(&mode);
    rig.run(1.0);
    rig.arm(false);
    let disarmed_at = rig.now;
    rig.run(14.0);
    assert!(
        rig.outputs.iter().all(|o| !o.stop),
        "records go on 15 s after disarming"
    );
    rig.run(2.0);
    let stop = rig.outputs.iter().filter(|o| o.stop).count();
    assert_eq!(stop, 1, "the file closes once");
    rig.arm(true);
    rig.run(1.0);
    let files = rig.files();
    assert_eq!(files.len(), 2, "the next arming starts a new file");
    let all = records(&files[0]);
    let ev: Vec<u8> = named(&all, "EV")
        .iter()
        .map(|r| r.f64("Id").unwrap() as u8)
        .collect();
    assert_eq!(&ev[..1], [event::ARMED]);
    assert!(ev.contains(&event::DISARMED));
    let modes: Vec<(u8, u8)> = named(&all, "MODE")
        .iter()
        .map(|r| (r.f64("ModeNum").unwrap() as u8, r.f64("Rsn").unwrap() as u8))
        .collect();
    assert_eq!(
        modes,
        [(0, 0), (2, 2)],
        "STABILIZE at the start, ALT_HOLD by the GCS"
    );
    let last = named(&all, "ATT").last().unwrap().f64("TimeUS").unwrap() as u64;
    assert!(
        last >= disarmed_at + 14_000_000 && last < disarmed_at + 15_100_000,
        "last ATT at {last}, disarmed at {disarmed_at}"
    );
}

#[test]
fn without_dsrmrot_one_file_holds_every_arming() {
    let mut rig = Rig::new(&[]);
    rig.arm(true);
    rig.run(1.0);
    rig.arm(false);
    rig.run(20.0);
    rig.arm(true);
    rig.run(1.0);
    assert_eq!(rig.files().len(), 1);
    assert!(rig.outputs.iter().all(|o| !o.stop));
}

#[test]
fn backend_type_zero_stops_logging() {
    let mut rig = Rig::new(&[("LOG_DISARMED", 1.0)]);
    rig.run(1.0);
    let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 0.0,
        target_system: 1,
        target_component: 1,
        param_id: mavlink::types::CharArray::from("LOG_BACKEND_TYPE"),
        param_type: MavParamType::MAV_PARAM_TYPE_INT8,
    });
    rig.send(&set);
    rig.run(1.0);
    assert_eq!(rig.outputs.iter().filter(|o| o.stop).count(), 1);
    assert!(rig.outputs.last().unwrap().bytes.is_empty());
}

#[test]
fn the_same_steps_give_the_same_bytes() {
    let run = || {
        let mut rig = Rig::new(&[("LOG_DISARMED", 1.0)]);
        rig.arm(true);
        rig.run(3.0);
        rig.files()
    };
    assert_eq!(run(), run());
}
