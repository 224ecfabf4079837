//! The pilot's radio as ArduCopter reads it, on the real services path (`Services::rc_input`
//! as a board's receiver hands frames on, MAVLink for the GCS) on vehicle time: the RCn_*
//! scaling, RC_CHANNELS, the flight-mode switch's bands and debounce, arming and disarming
//! from the sticks, and the RC pre-arm checks.

use autopilot_core::mav::Services;
use autopilot_core::mav::frame;
use autopilot_core::mav::pilot::{CHANNELS, RcInput};
use autopilot_core::mav::radio::{
    ChannelCal, Gesture, ModeSwitch, StickArming, gesture, switch_position,
};
use autopilot_core::{Micros, Mode, Params};
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;

mod common;
use common::*;

/// Sticks centred, throttle low, the mode switch (ch5) at `ch5`.
fn sticks(throttle: u16, yaw: u16, ch5: u16) -> [u16; CHANNELS] {
    let mut us = [0u16; CHANNELS];
    us[..8].copy_from_slice(&[1500, 1500, throttle, yaw, ch5, 1500, 1500, 1500]);
    us
}

struct Bench {
    s: Services,
    now: u64,
    /// What the receiver sends each step (None: nothing).
    rx: Option<RcInput>,
    texts: Vec<String>,
    rc_channels: Vec<RC_CHANNELS_DATA>,
    scaled: Vec<RC_CHANNELS_SCALED_DATA>,
}

impl Bench {
    fn new(params: Params) -> Bench {
        Bench {
            s: services(params, vec![datagram("test")]),
            now: 0,
            rx: None,
            texts: vec![],
            rc_channels: vec![],
            scaled: vec![],
        }
    }

    fn secs(&self) -> f64 {
        self.now as f64 * 1e-6
    }

    fn send(&mut self, msg: &MavMessage) {
        let bytes = frame::encode(&msg.into(), GCS, None);
        self.s.handle(Micros(self.now), 0, &bytes);
    }

    fn command(&mut self, id: MavCmd, p: [f32; 7]) {
        self.send(&command_long(id, p));
        self.run(0.01);
    }

    fn set_mode(&mut self, mode: Mode) {
        self.command(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, mode.number() as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
    }

    fn param_set(&mut self, name: &str, value: f32) {
        let mut id = [0u8; 16];
        id[..name.len()].copy_from_slice(name.as_bytes());
        self.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 1,
            target_component: 1,
            param_id: id.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        }));
    }

    fn run(&mut self, secs: f64) {
        let end = self.now + (secs * 1e6) as u64;
        while self.now < end {
            self.now += STEP_US;
            let now = Micros(self.now);
            if let Some(rx) = self.rx {
                self.s.rc_input(now, &rx);
            }
            self.s.step(now, &at_rest(), None);
            let out = self.s.poll(now);
            for m in messages_in(&out) {
                match m {
                    MavMessage::STATUSTEXT(t) => self
                        .texts
                        .push(t.text.to_str().unwrap_or("").trim_end_matches('\0').into()),
                    MavMessage::RC_CHANNELS(c) => self.rc_channels.push(c),
                    MavMessage::RC_CHANNELS_SCALED(c) => self.scaled.push(c),
                    _ => {}
                }
            }
        }
    }

    /// Runs until the vehicle is armed (or `limit` s pass); the time it took, s.
    fn time_until(&mut self, limit: f64, armed: bool) -> Option<f64> {
        let start = self.secs();
        while self.secs() - start < limit {
            self.run(0.01);
            if self.s.vehicle().is_armed() == armed {
                return Some(self.secs() - start);
            }
        }
        None
    }
}

#[test]
fn sticks_scale_about_the_trim_with_the_dead_zone_and_the_throttle_from_min_to_max() {
    let c = ChannelCal {
        min: 1100,
        trim: 1500,
        max: 1900,
        reversed: false,
        dz: 20,
    };
    assert_eq!(c.centred(1500), 0.0);
    assert_eq!(c.centred(1520), 0.0, "inside the dead zone");
    assert_eq!(c.centred(1900), 1.0);
    assert_eq!(c.centred(1100), -1.0);
    assert!((c.centred(1710) - 0.5).abs() < 1e-12);
    assert!((c.centred(1290) + 0.5).abs() < 1e-12);
    // Past MIN or MAX: the end of the travel, and counted as clamped.
    assert_eq!(c.centred(2100), 1.0);
    assert!(c.clamps(2100) && c.clamps(1000) && !c.clamps(1900));
    let reversed = ChannelCal {
        reversed: true,
        ..c
    };
    assert_eq!(reversed.centred(1900), -1.0);
    let throttle = ChannelCal { dz: 30, ..c };
    assert_eq!(throttle.range(1000), 0.0);
    assert_eq!(throttle.range(1130), 0.0, "the dead zone above MIN");
    assert!((throttle.range(1515) - 0.5).abs() < 1e-12);
    assert_eq!(throttle.range(1900), 1.0);
    assert_eq!(throttle.range(2000), 1.0);
    assert_eq!(
        ChannelCal {
            reversed: true,
            ..throttle
        }
        .range(1100),
        1.0
    );
    // An inconsistent calibration (MIN above MAX) reads as no input rather than dividing by 0.
    let broken = ChannelCal {
        min: 1900,
        max: 1100,
        ..c
    };
    assert!(broken.centred(1500).is_finite() && broken.range(1500).is_finite());
}

#[test]
fn the_mode_switch_bands_are_arducopters_and_a_position_holds_200_ms_before_it_counts() {
    let bands: Vec<Option<u8>> = [
        900, 901, 1230, 1231, 1360, 1361, 1490, 1491, 1620, 1621, 1749, 1750, 2199, 2200,
    ]
    .iter()
    .map(|&us| switch_position(us))
    .collect();
    assert_eq!(
        bands,
        [
            None,
            Some(0),
            Some(0),
            Some(1),
            Some(1),
            Some(2),
            Some(2),
            Some(3),
            Some(3),
            Some(4),
            Some(4),
            Some(5),
            Some(5),
            None
        ]
    );
    let ms = |t: u64| Micros(t * 1000);
    let mut s = ModeSwitch::default();
    assert_eq!(s.update(ms(0), Some(1100)), None);
    assert_eq!(s.update(ms(199), Some(1100)), None);
    assert_eq!(s.update(ms(200), Some(1100)), Some(0), "held 200 ms");
    assert_eq!(
        s.update(ms(5000), Some(1100)),
        None,
        "a still switch acts once"
    );
    // A bounce through another band shorter than the debounce is no change.
    assert_eq!(s.update(ms(5001), Some(1800)), None);
    assert_eq!(s.update(ms(5150), Some(1800)), None);
    assert_eq!(s.update(ms(5160), Some(1100)), None);
    assert_eq!(s.update(ms(6000), Some(1100)), None);
    assert_eq!(s.update(ms(6001), Some(1800)), None);
    assert_eq!(s.update(ms(6201), Some(1800)), Some(5));
    // No input or an error pulse leaves the position as it is.
    assert_eq!(s.update(ms(7000), None), None);
    assert_eq!(s.update(ms(7300), Some(2300)), None);
}

#[test]
fn a_gesture_fires_once_two_seconds_after_it_began_and_again_after_a_restart() {
    let ms = |t: u64| Micros(t * 1000);
    let mut a = StickArming::default();
    assert_eq!(a.update(ms(0), Some(Gesture::Arm)), None);
    assert_eq!(a.update(ms(1999), Some(Gesture::Arm)), None);
    assert_eq!(a.update(ms(2000), Some(Gesture::Arm)), Some(Gesture::Arm));
    assert_eq!(
        a.update(ms(9000), Some(Gesture::Arm)),
        None,
        "once per hold"
    );
    a.restart(ms(9000));
    assert_eq!(a.update(ms(11_000), Some(Gesture::Arm)), Some(Gesture::Arm));
    // Letting go (or changing gesture) starts the count again.
    assert_eq!(a.update(ms(12_000), None), None);
    assert_eq!(a.update(ms(12_001), Some(Gesture::Disarm)), None);
    assert_eq!(a.update(ms(13_000), Some(Gesture::Arm)), None);
    assert_eq!(a.update(ms(15_000), Some(Gesture::Arm)), Some(Gesture::Arm));
    // ARMING_RUDDER: 0 off, 1 arm only, 2 both; never with the throttle up.
    assert_eq!(gesture(2, 0.0, 1.0, true), Some(Gesture::Arm));
    assert_eq!(gesture(2, 0.0, -1.0, true), Some(Gesture::Disarm));
    assert_eq!(gesture(2, 0.0, -1.0, false), None, "flying, not STABILIZE");
    assert_eq!(gesture(1, 0.0, -1.0, true), None);
    assert_eq!(gesture(1, 0.0, 1.0, true), Some(Gesture::Arm));
    assert_eq!(gesture(0, 0.0, 1.0, true), None);
    assert_eq!(gesture(2, 0.01, 1.0, true), None);
    assert_eq!(gesture(2, 0.0, 0.85, true), None, "not full right");
}

#[test]
fn the_sticks_arm_after_two_seconds_and_disarm_on_the_ground() {
    let mut b = Bench::new(Params::default());
    b.rx = Some(RcInput::Channels(sticks(1000, 1500, 1500)));
    b.run(1.0);
    assert!(!b.s.vehicle().is_armed());
    b.rx = Some(RcInput::Channels(sticks(1000, 2000, 1500)));
    let t = b.time_until(3.0, true).expect("armed from the sticks");
    assert!((1.99..=2.05).contains(&t), "armed after {t:.3} s");
    b.rx = Some(RcInput::Channels(sticks(1000, 1500, 1500)));
    b.run(0.5);
    b.rx = Some(RcInput::Channels(sticks(1000, 1000, 1500)));
    let t = b.time_until(3.0, false).expect("disarmed from the sticks");
    assert!((1.99..=2.05).contains(&t), "disarmed after {t:.3} s");
    // ARMING_RUDDER 1 arms but never disarms; 0 does neither.
    b.param_set("ARMING_RUDDER", 1.0);
    b.rx = Some(RcInput::Channels(sticks(1000, 2000, 1500)));
    assert!(b.time_until(3.0, true).is_some());
    b.rx = Some(RcInput::Channels(sticks(1000, 1000, 1500)));
    assert_eq!(
        b.time_until(4.0, false),
        None,
        "ARMING_RUDDER 1 does not disarm"
    );
    b.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    b.param_set("ARMING_RUDDER", 0.0);
    b.rx = Some(RcInput::Channels(sticks(1000, 2000, 1500)));
    assert_eq!(b.time_until(4.0, true), None, "ARMING_RUDDER 0");
}

#[test]
fn a_refused_stick_arming_says_why_and_the_throttle_up_never_arms() {
    let mut b = Bench::new(Params::default());
    b.rx = Some(RcInput::Channels(sticks(1000, 1500, 1500)));
    b.run(0.5);
    // An uncalibrated throttle: RC3_MIN above 1300.
    b.param_set("RC3_MIN", 1350.0);
    b.rx = Some(RcInput::Channels(sticks(1000, 2000, 1500)));
    assert_eq!(b.time_until(2.5, true), None);
    assert!(
        b.texts
            .iter()
            .any(|t| t == "PreArm: Throttle radio min too high"),
        "{:?}",
        b.texts
    );
    b.param_set("RC3_MIN", 1100.0);
    b.param_set("RC3_TRIM", 1000.0);
    b.run(2.5);
    assert!(
        b.texts
            .iter()
            .any(|t| t == "PreArm: RC3_MIN is greater than RC3_TRIM"),
        "{:?}",
        b.texts
    );
    assert!(!b.s.vehicle().is_armed());
    b.param_set("RC3_TRIM", 1500.0);
    assert!(b.time_until(2.5, true).is_some(), "{:?}", b.texts);
    b.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    // Throttle above the dead zone: yaw right does nothing.
    b.rx = Some(RcInput::Channels(sticks(1200, 2000, 1500)));
    assert_eq!(b.time_until(3.0, true), None);
    // A throttle under FS_THR_VALUE (a receiver that cuts it): refused in ArduCopter's words.
    b.param_set("FS_THR_VALUE", 1050.0);
    b.rx = Some(RcInput::Channels(sticks(1000, 1500, 1500)));
    b.run(0.1);
    b.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert!(!b.s.vehicle().is_armed());
    assert!(
        b.texts
            .iter()
            .any(|t| t == "PreArm: Radio failsafe on" || t == "PreArm: Throttle below failsafe"),
        "{:?}",
        b.texts
    );
}

#[test]
fn a_gcs_only_vehicle_arms_from_the_gcs_with_an_uncalibrated_radio() {
    let mut b = Bench::new(Params::default());
    b.param_set("RC3_MIN", 1400.0);
    b.run(1.0);
    b.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert!(b.s.vehicle().is_armed(), "{:?}", b.texts);
}

#[test]
fn the_switch_changes_modes_on_a_move_only_and_says_why_it_cannot() {
    let mut p = Params::default();
    // STABILIZE, ALT_HOLD, LOITER (needs a position), STABILIZE, ALT_HOLD, FLIP (not built).
    for (n, mode) in [0.0, 2.0, 5.0, 0.0, 2.0, 14.0].iter().enumerate() {
        p.set(&format!("FLTMODE{}", n + 1), *mode).unwrap();
    }
    let mut b = Bench::new(p);
    b.rx = Some(RcInput::Channels(sticks(1000, 1500, 1300)));
    b.run(0.19);
    assert_eq!(b.s.vehicle().mode(), Mode::Stabilize);
    b.run(0.1);
    assert_eq!(
        b.s.vehicle().mode(),
        Mode::AltHold,
        "position 2 after 200 ms"
    );
    // The GCS changes the mode: the switch that stays where it is does not fight it.
    b.set_mode(Mode::Stabilize);
    b.run(2.0);
    assert_eq!(b.s.vehicle().mode(), Mode::Stabilize);
    // Armed, a move to LOITER without a position: ArduCopter's refusal, the mode kept.
    b.command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert!(b.s.vehicle().is_armed(), "{:?}", b.texts);
    b.rx = Some(RcInput::Channels(sticks(1000, 1500, 1400)));
    b.run(0.3);
    assert_eq!(b.s.vehicle().mode(), Mode::Stabilize);
    assert!(
        b.texts
            .iter()
            .any(|t| t.starts_with("Mode change to LOITER failed")),
        "{:?}",
        b.texts
    );
    b.rx = Some(RcInput::Channels(sticks(1000, 1500, 1800)));
    b.run(0.3);
    assert!(
        b.texts
            .iter()
            .any(|t| t.starts_with("Mode change to FLIP failed: not built")),
        "an unbuilt mode refused: {:?}",
        b.texts
    );
    assert_eq!(b.s.vehicle().mode(), Mode::Stabilize);
    // FLTMODE_CH 0: no switch.
    b.param_set("FLTMODE_CH", 0.0);
    b.rx = Some(RcInput::Channels(sticks(1000, 1500, 1300)));
    b.run(0.5);
    assert_eq!(b.s.vehicle().mode(), Mode::Stabilize);
}

#[test]
fn rc_channels_carries_the_receiver_and_a_param_set_recalibrates_at_once() {
    let mut b = Bench::new(Params::default());
    b.run(1.0);
    let gcs_only = b
        .rc_channels
        .last()
        .cloned()
        .expect("RC_CHANNELS streams at 2 Hz");
    assert_eq!((gcs_only.chancount, gcs_only.rssi), (0, 255));
    assert_eq!(gcs_only.chan1_raw, u16::MAX);
    let mut us = sticks(1000, 1500, 1500);
    us[0] = 1800;
    us[6] = 2500; // out of range: refused, counted, announced
    b.rx = Some(RcInput::Channels(us));
    b.command(
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [
            RC_CHANNELS_SCALED_DATA::ID as f32,
            100_000.0,
            0.0,
            0.0,
            0.0,
            0.0,
            0.0,
        ],
    );
    b.run(1.0);
    let c = b.rc_channels.last().cloned().unwrap();
    assert_eq!((c.chan1_raw, c.chan3_raw, c.chan5_raw), (1800, 1000, 1500));
    assert_eq!(
        c.chan7_raw,
        u16::MAX,
        "the refused pulse is not a stick position"
    );
    assert_eq!((c.chancount, c.rssi), (8, 254));
    let s = b
        .scaled
        .last()
        .cloned()
        .expect("RC_CHANNELS_SCALED on request");
    assert_eq!(s.chan1_scaled, 7368, "(1800 - 1520) / (1900 - 1520)");
    assert!(b.s.pilot_counters().receiver_out_of_range > 0);
    assert!(
        b.texts
            .iter()
            .any(|t| t.starts_with("RC7 pulse 2500 us out of range, refused")),
        "{:?}",
        b.texts
    );
    // QGC's radio calibration writes RCn_*: applied at the next step.
    b.param_set("RC1_REVERSED", 1.0);
    b.run(0.2);
    assert_eq!(b.scaled.last().unwrap().chan1_scaled, -7368);
    // The receiver lost: RSSI 0.
    b.rx = Some(RcInput::Lost);
    b.run(1.0);
    assert_eq!(b.rc_channels.last().unwrap().rssi, 0);
}
