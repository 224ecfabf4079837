//! The battery monitor and failsafe through the MAVLink services on vehicle time, without
//! sockets: a pack reported by the "plant" drains; what a GCS reads in BATTERY_STATUS,
//! SYS_STATUS, HEARTBEAT and STATUSTEXT is checked against hand figures.

use autopilot_core::mav::Services;
use autopilot_core::mav::frame::{self, Framer};
use autopilot_core::mav::telemetry::Power;
use autopilot_core::{Micros, Mode, Params};
use mavlink::Message;
use mavlink::dialects::ardupilotmega::*;

mod common;
use common::*;

const BATTERY_BIT: u32 = 0x200_0000;

struct Bench {
    s: Services,
    now: u64,
    framer: Framer,
    seen: Vec<(u64, MavMessage)>,
}

impl Bench {
    fn new() -> Bench {
        Bench {
            s: services(Params::default(), vec![datagram("test")]),
            now: 0,
            framer: Framer::default(),
            seen: Vec::new(),
        }
    }

    fn send(&mut self, msg: &MavMessage) {
        let bytes = frame::encode(&msg.into(), GCS, None);
        self.s.handle(Micros(self.now), 0, &bytes);
    }

    fn set(&mut self, name: &str, v: f32) {
        self.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: v,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }));
    }

    fn command(&mut self, id: MavCmd, p1: f32, p2: f32) {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            param1: p1,
            param2: p2,
            command: id,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }));
    }

    /// GUIDED_NOGPS, armed, fed a level attitude target every 0.5 s so no other failsafe runs.
    fn arm(&mut self) {
        self.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 20.0);
        self.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0);
        assert!(self.s.vehicle().is_armed());
    }

    /// Runs to `until` s with the pack reporting `power(t)`.
    fn run(&mut self, until: f64, power: impl Fn(f64) -> Power) {
        while (self.now as f64) * 1e-6 < until {
            self.now += STEP_US;
            if self.s.vehicle().is_armed() && self.now.is_multiple_of(500_000) {
                self.send(&MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                    q: [1.0, 0.0, 0.0, 0.0],
                    thrust: 0.5,
                    target_system: 1,
                    target_component: 1,
                    type_mask: AttitudeTargetTypemask::from_bits_retain(7),
                    ..Default::default()
                }));
            }
            let t = self.now as f64 * 1e-6;
            self.s.step(Micros(self.now), &at_rest(), Some(power(t)));
            for o in self.s.poll(Micros(self.now)) {
                self.framer.push(&o.bytes);
                while let Some(f) = self.framer.next_frame() {
                    let m = MavMessage::parse(f.version, f.msgid, &f.payload).unwrap();
                    self.seen.push((self.now, m));
                }
            }
        }
    }

    fn texts(&self) -> Vec<(f64, String)> {
        self.seen
            .iter()
            .filter_map(|(t, m)| match m {
                MavMessage::STATUSTEXT(s) => {
                    Some((*t as f64 * 1e-6, s.text.to_str().unwrap_or("").to_owned()))
                }
                _ => None,
            })
            .filter(|(_, s)| s.starts_with("Battery"))
            .collect()
    }

    fn batteries(&self) -> Vec<(f64, BATTERY_STATUS_DATA)> {
        self.seen
            .iter()
            .filter_map(|(t, m)| match m {
                MavMessage::BATTERY_STATUS(b) => Some((*t as f64 * 1e-6, b.clone())),
                _ => None,
            })
            .collect()
    }

    fn sys_status(&self) -> Vec<(f64, SYS_STATUS_DATA)> {
        self.seen
            .iter()
            .filter_map(|(t, m)| match m {
                MavMessage::SYS_STATUS(s) => Some((*t as f64 * 1e-6, s.clone())),
                _ => None,
            })
            .collect()
    }

    fn last_heartbeat(&self) -> HEARTBEAT_DATA {
        self.seen
            .iter()
            .rev()
            .find_map(|(_, m)| match m {
                MavMessage::HEARTBEAT(h) => Some(h.clone()),
                _ => None,
            })
            .unwrap()
    }
}

/// 36 A from a 100 mAh BATT_CAPACITY: 10 mAh per second, from the first sample at 2.5 ms.
fn drain(_: f64) -> Power {
    Power {
        voltage: 12.0,
        current: 36.0,
    }
}

fn consumed_at(t: f64) -> f64 {
    10.0 * (t - 0.0025)
}

#[test]
fn a_draining_pack_reports_mah_and_remaining_and_fails_safe_low_then_critical() {
    let mut b = Bench::new();
    b.set("BATT_CAPACITY", 100.0);
    b.set("BATT_LOW_MAH", 30.0);
    b.set("BATT_CRT_MAH", 10.0);
    b.set("BATT_FS_LOW_ACT", 0.0);
    b.set("BATT_FS_CRT_ACT", 1.0);
    // Where the ground helper's DISARM_DELAY exists, keep this armed bench from disarming.
    b.set("DISARM_DELAY", 0.0);
    b.run(0.5, drain);
    b.arm();
    b.run(11.0, drain);

    let statuses = b.batteries();
    assert!(statuses.len() >= 10, "{}", statuses.len());
    for (t, s) in &statuses {
        let used = consumed_at(*t);
        assert!(
            (f64::from(s.current_consumed) - used).abs() <= 0.51,
            "at {t:.3} s: {} mAh, expected {used:.1}",
            s.current_consumed
        );
        let pct = (100.0 - used).clamp(0.0, 100.0);
        assert!(
            (f64::from(s.battery_remaining) - pct).abs() <= 1.0,
            "at {t:.3} s: {} %, expected {pct:.1}",
            s.battery_remaining
        );
        // 12 V × 36 A over the time: Wh × 36 = hJ.
        let hj = 12.0 * 36.0 * (t - 0.0025) / 3600.0 * 36.0;
        assert!((f64::from(s.energy_consumed) - hj).abs() <= 1.0, "{t}");
        assert_eq!(s.voltages[0], 12_000);
        assert!(s.voltages[1..].iter().all(|&v| v == u16::MAX));
        assert_eq!(s.current_battery, 3_600);
        assert!(s.fault_bitmask.is_empty(), "{:?}", s.fault_bitmask);
        let want = if used > 90.0 {
            MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL
        } else if used > 70.1 {
            MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW
        } else if used < 69.9 {
            MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK
        } else {
            s.charge_state
        };
        assert_eq!(s.charge_state, want, "at {t:.3} s");
    }
    for (t, s) in b.sys_status() {
        let used = consumed_at(t);
        let pct = (100.0 - used).clamp(0.0, 100.0);
        assert!((f64::from(s.battery_remaining) - pct).abs() <= 1.0, "{t}");
        assert_eq!(s.voltage_battery, 12_000);
        assert_eq!(s.current_battery, 3_600);
        let healthy = s.onboard_control_sensors_health.bits() & BATTERY_BIT != 0;
        assert!(s.onboard_control_sensors_present.bits() & BATTERY_BIT != 0);
        if used < 69.9 {
            assert!(healthy, "battery unhealthy at {t:.3} s");
        } else if used > 70.1 {
            assert!(!healthy, "battery healthy in failsafe at {t:.3} s");
        }
    }

    // Low at 70 mAh used (7.0 s), announce only; critical at 90 mAh (9.0 s), LAND.
    let texts = b.texts();
    let names: Vec<&str> = texts.iter().map(|(_, s)| s.as_str()).collect();
    assert_eq!(
        names,
        [
            "Battery 1 is low 12.00V used 70 mAh",
            "Battery Failsafe",
            "Battery 1 is critical 12.00V used 90 mAh",
            "Battery Failsafe",
        ],
        "{texts:?}"
    );
    assert!((7.0..7.01).contains(&texts[0].0), "{texts:?}");
    assert!((9.0..9.01).contains(&texts[2].0), "{texts:?}");
    assert_eq!(b.s.vehicle().mode(), Mode::Land);
    let hb = b.last_heartbeat();
    assert_eq!(hb.system_status, MavState::MAV_STATE_CRITICAL);
    assert_eq!(hb.custom_mode, 9);
}

#[test]
fn low_voltage_must_hold_for_the_timer_and_lands() {
    let mut b = Bench::new();
    b.set("BATT_LOW_VOLT", 11.0);
    b.set("BATT_CRT_VOLT", 10.0);
    b.set("BATT_LOW_TIMER", 2.0);
    // Low announces only: a LAND at rest would land and disarm before the critical level.
    b.set("BATT_FS_LOW_ACT", 0.0);
    b.set("BATT_FS_CRT_ACT", 1.0);
    b.set("DISARM_DELAY", 0.0);
    let pack = |t: f64| Power {
        // 12.2 V; a 0.5 s dip below BATT_LOW_VOLT (too short); then 10.8 V from 3 s; 9.5 V from
        // 6 s.
        voltage: if (1.0..1.5).contains(&t) || (3.0..6.0).contains(&t) {
            10.8
        } else if t >= 6.0 {
            9.5
        } else {
            12.2
        },
        current: 10.0,
    };
    b.run(0.5, pack);
    b.arm();
    b.run(9.0, pack);
    let texts = b.texts();
    let names: Vec<&str> = texts.iter().map(|(_, s)| s.as_str()).collect();
    // 10 A: 2.78 mAh per second; the 10 Hz read lags the step by up to 0.1 s.
    assert_eq!(names.len(), 4, "{texts:?}");
    assert!(
        names[0].starts_with("Battery 1 is low 10.80V used "),
        "{texts:?}"
    );
    assert_eq!(names[1], "Battery Failsafe");
    assert!(
        names[2].starts_with("Battery 1 is critical 9.50V used "),
        "{texts:?}"
    );
    assert_eq!(names[3], "Battery Failsafe");
    assert!((5.0..5.15).contains(&texts[0].0), "{texts:?}");
    assert!((8.0..8.15).contains(&texts[2].0), "{texts:?}");
    let used: f64 = names[0]
        .trim_start_matches("Battery 1 is low 10.80V used ")
        .trim_end_matches(" mAh")
        .parse()
        .unwrap();
    assert!((used - 10.0 * texts[0].0 / 3.6).abs() <= 1.0, "{used}");
    assert_eq!(b.s.vehicle().mode(), Mode::Land);
}

#[test]
fn a_full_pack_has_no_fault_and_disarmed_never_fails_safe() {
    let mut b = Bench::new();
    b.set("BATT_LOW_VOLT", 13.0);
    b.set("BATT_LOW_TIMER", 1.0);
    let pack = |_: f64| Power {
        voltage: 12.57,
        current: 0.5,
    };
    b.run(3.0, pack);
    assert!(b.texts().is_empty(), "{:?}", b.texts());
    let (_, s) = b.batteries().pop().expect("BATTERY_STATUS streamed");
    assert!(s.fault_bitmask.is_empty(), "{:?}", s.fault_bitmask);
    assert_eq!(s.battery_remaining, 99);
    assert_eq!(s.voltages[0], 12_570);
    assert_eq!(
        s.charge_state,
        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK
    );
    let (_, sys) = b.sys_status().pop().unwrap();
    assert_eq!(sys.battery_remaining, 99);
    assert_ne!(sys.onboard_control_sensors_health.bits() & BATTERY_BIT, 0);
    // No capacity, no remaining: −1, as ArduPilot.
    b.set("BATT_CAPACITY", 0.0);
    b.run(5.0, pack);
    let (_, s) = b.batteries().pop().unwrap();
    assert_eq!(s.battery_remaining, -1);
}
