//! The flight loop on a scripted board and a scripted ground: vehicle time from the board's
//! samples (monotonic over a plant restart, one period per lost sample, the board's wall
//! clock through silence), a sensor that goes silent, a board that fails or panics (motors
//! off, every time), and a board's RC receiver reaching the core, its loss tripping FS_THR.

use autopilot_core::board::{Board, RcInput, Reading, Sample};
use autopilot_core::flight_loop::{Delivery, FlightLoop, Ground, Inbound};
use autopilot_core::mav::frame;
use autopilot_core::mav::pilot::CHANNELS;
use autopilot_core::mav::telemetry::Power;
use autopilot_core::{Micros, Mode, MotorOutputs, Params};
use mavlink::dialects::ardupilotmega::*;
use std::collections::{BTreeMap, VecDeque};

mod common;
use common::*;

/// What the scripted board does at one read.
// A script is a few thousand steps at most: boxing the reading would buy nothing.
#[allow(clippy::large_enum_variant)]
enum Step {
    /// This reading, with the board's wall clock at `mono` µs.
    Read(u64, Reading),
    /// The hardware fails for good.
    Fail,
    /// A driver panics.
    Panic,
}

/// One event at the board, in order.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Out {
    Motors([f64; 4]),
    Off,
}

#[derive(Default)]
struct Script {
    steps: VecDeque<Step>,
    mono: u64,
    outs: Vec<Out>,
    complaints: VecDeque<String>,
}

impl Script {
    fn motors(&self) -> Vec<[f64; 4]> {
        self.outs
            .iter()
            .filter_map(|o| match o {
                Out::Motors(m) => Some(*m),
                Out::Off => None,
            })
            .collect()
    }

    fn offs(&self) -> usize {
        self.outs.iter().filter(|o| **o == Out::Off).count()
    }
}

impl Board for Script {
    type Error = std::io::Error;

    fn monotonic(&mut self) -> Micros {
        Micros(self.mono)
    }

    fn read(&mut self) -> std::io::Result<Reading> {
        match self.steps.pop_front() {
            Some(Step::Read(mono, r)) => {
                self.mono = mono;
                Ok(r)
            }
            Some(Step::Fail) => Err(std::io::Error::other("i2c-1: no ACK from 0x68")),
            Some(Step::Panic) => panic!("driver bug"),
            None => Ok(Reading::Silent),
        }
    }

    fn write_motors(&mut self, out: &MotorOutputs) -> std::io::Result<()> {
        self.outs.push(Out::Motors(out.pwm_us));
        Ok(())
    }

    fn motors_off(&mut self) -> std::io::Result<()> {
        self.outs.push(Out::Off);
        Ok(())
    }

    fn source(&self) -> String {
        "the script".into()
    }

    fn take_complaint(&mut self) -> Option<String> {
        self.complaints.pop_front()
    }
}

/// The ground: frames (and the shell's notices) to hand in at a given step, every delivery
/// kept, a stop after `steps`.
struct Gcs {
    send_at: BTreeMap<usize, Vec<Inbound>>,
    deliveries: Vec<Delivery>,
    steps: usize,
}

impl Gcs {
    fn new(steps: usize) -> Gcs {
        Gcs {
            send_at: BTreeMap::new(),
            deliveries: Vec::new(),
            steps,
        }
    }

    /// `msg` from the GCS, handed in at step `step`.
    fn send(&mut self, step: usize, msg: &MavMessage) {
        let bytes = frame::encode(&msg.into(), GCS, None);
        self.hand_in(
            step,
            Inbound::Bytes {
                link: 0,
                peer: 0,
                bytes,
            },
        );
    }

    /// `item` handed in at step `step`.
    fn hand_in(&mut self, step: usize, item: Inbound) {
        self.send_at.entry(step).or_default().push(item);
    }

    /// Every message the vehicle sent, with the vehicle time of its step, s.
    fn messages(&self) -> Vec<(f64, MavMessage)> {
        self.deliveries
            .iter()
            .flat_map(|d| {
                messages_in(&d.frames)
                    .into_iter()
                    .map(|m| (d.now.as_secs_f64(), m))
            })
            .collect()
    }

    /// The STATUSTEXTs, with the vehicle time they went out at, s.
    fn texts(&self) -> Vec<(f64, String)> {
        self.messages()
            .into_iter()
            .filter_map(|(t, m)| match m {
                MavMessage::STATUSTEXT(s) => Some((
                    t,
                    s.text
                        .to_str()
                        .unwrap_or("")
                        .trim_end_matches('\0')
                        .to_owned(),
                )),
                _ => None,
            })
            .collect()
    }

    fn times(&self) -> Vec<u64> {
        self.deliveries.iter().map(|d| d.now.0).collect()
    }
}

impl Ground for Gcs {
    fn receive(&mut self) -> Option<Inbound> {
        let step = self.deliveries.len();
        let list = self.send_at.get_mut(&step)?;
        if list.is_empty() {
            return None;
        }
        Some(list.remove(0))
    }

    fn deliver(&mut self, d: Delivery) {
        self.deliveries.push(d);
    }

    fn stop_requested(&self) -> bool {
        self.deliveries.len() >= self.steps
    }
}

/// A sample of a vehicle at rest at board time `t_us`.
fn sample(t_us: u64) -> Reading {
    Reading::Sample(Sample {
        time: Micros(t_us),
        sensors: at_rest(),
        power: None,
        pilot: None,
    })
}

/// The loop at 400 Hz around vehicle 1 with `params` (EST_TRUTH 1: the core flies the
/// scripted rest, so arming needs no estimator settling).
fn flight(mut params: Params) -> FlightLoop {
    params.set("EST_TRUTH", 1.0).unwrap();
    FlightLoop::new(services(params, vec![datagram("gcs")]), 400)
}

fn script(steps: Vec<Step>) -> Script {
    Script {
        steps: steps.into(),
        ..Script::default()
    }
}

#[test]
fn vehicle_time_is_the_boards_made_monotonic_and_a_lost_sample_is_one_period() {
    let steps = vec![
        Step::Read(0, sample(1_000_000)),
        Step::Read(2_500, sample(1_002_500)),
        Step::Read(5_000, Reading::Lost),
        Step::Read(7_500, Reading::Lost),
        Step::Read(10_000, sample(1_010_000)),
        // The plant restarted at 0: time goes on one period later, then at the plant's pace.
        Step::Read(12_500, sample(0)),
        Step::Read(15_000, sample(2_500)),
    ];
    let (mut board, mut gcs) = (script(steps), Gcs::new(7));
    flight(Params::default())
        .run(&mut board, &mut gcs)
        .expect("stopped");
    // The last delivery is the final flush after the stop, on the board's unmoved clock.
    assert_eq!(
        gcs.times(),
        [
            1_000_000, 1_002_500, 1_005_000, 1_007_500, 1_010_000, 1_012_500, 1_015_000, 1_015_000
        ]
    );
    // Every step wrote its outputs, lost ones too (disarmed: MOT_PWM_MIN), then the motors
    // went off once, after the last.
    assert_eq!(board.motors(), vec![[1000.0; 4]; 7]);
    assert_eq!(board.outs.last(), Some(&Out::Off));
    assert_eq!(board.offs(), 1);
}

#[test]
fn silence_runs_on_the_boards_clock_serves_the_links_and_trips_sensor_loss() {
    let mut steps = Vec::new();
    // Nothing from the board for 2.5 s after boot: "waiting" once per second of its clock.
    for k in 0..25 {
        steps.push(Step::Read(k * 100_000, Reading::Silent));
    }
    steps.push(Step::Read(2_500_000, sample(5_000_000)));
    // Then 1 s of silence, 50 ms a wait.
    for k in 1..=20 {
        steps.push(Step::Read(2_500_000 + k * 50_000, Reading::Silent));
    }
    steps.push(Step::Read(3_550_000, sample(5_002_500)));
    let n = steps.len();
    let (mut board, mut gcs) = (script(steps), Gcs::new(n));
    flight(Params::default()).run(&mut board, &mut gcs).unwrap();
    let texts = gcs.texts();
    let waiting: Vec<f64> = texts
        .iter()
        .filter(|(_, t)| t == "Waiting for the plant on the script")
        .map(|(t, _)| *t)
        .collect();
    assert_eq!(waiting.len(), 3, "{texts:?}");
    // Vehicle time stood at 0 before the first sample, then followed the board's clock
    // through the silence: 5 s + 50 ms a wait.
    let times = gcs.times();
    assert!(times[..25].iter().all(|&t| t == 0));
    assert_eq!(times[25], 5_000_000);
    assert_eq!(times[26], 5_050_000);
    assert_eq!(times[45], 6_000_000);
    // The sample after the silence is later than the silence ran: one period on.
    assert_eq!(times[46], 6_002_500);
    // No step and no output while silent: two samples, two writes.
    assert_eq!(board.motors().len(), 2);
    let lost = texts
        .iter()
        .find(|(_, t)| t == "Sensors lost: no data from the plant")
        .expect("sensor loss");
    assert!(lost.0 > 5.25 && lost.0 <= 5.30, "{lost:?}");
    assert!(texts.iter().any(|(t, s)| s == "Sensors back" && *t > 6.0));
    // Heartbeats went on through the silence, once a vehicle second.
    let beats = gcs
        .messages()
        .into_iter()
        .filter(|(t, m)| *t > 5.0 && matches!(m, MavMessage::HEARTBEAT(_)))
        .count();
    assert!(beats >= 1, "no heartbeat while silent");
}

/// SYS_STATUS's (healthy bits, battery mV) over time.
fn sys_status(gcs: &Gcs) -> Vec<(f64, MavSysStatusSensor, u16)> {
    gcs.messages()
        .into_iter()
        .filter_map(|(t, m)| match m {
            MavMessage::SYS_STATUS(s) => {
                Some((t, s.onboard_control_sensors_health, s.voltage_battery))
            }
            _ => None,
        })
        .collect()
}

#[test]
fn a_barometer_that_goes_silent_is_unhealthy_while_the_loop_flies_on() {
    let mut steps = Vec::new();
    for k in 0..1600u64 {
        let mut s = at_rest();
        if k >= 800 {
            // From 2 s the barometer sends nothing; the IMU and the battery go on.
            s.baro_pressure_pa = None;
        }
        steps.push(Step::Read(
            k * 2_500,
            Reading::Sample(Sample {
                time: Micros(k * 2_500),
                sensors: s,
                power: Some(Power {
                    voltage: 16.2,
                    current: 1.0,
                }),
                pilot: None,
            }),
        ));
    }
    let (mut board, mut gcs) = (script(steps), Gcs::new(1600));
    flight(Params::default()).run(&mut board, &mut gcs).unwrap();
    let baro = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE;
    let gyro = MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO;
    let st = sys_status(&gcs);
    assert!(st.len() >= 6, "{st:?}");
    for (t, health, mv) in &st {
        assert!(health.contains(gyro), "gyro healthy at {t}");
        assert_eq!(health.contains(baro), *t < 2.0, "barometer health at {t}");
        // The battery sample reached the core.
        if *t > 0.5 {
            assert_eq!(*mv, 16_200, "battery at {t}");
        }
    }
    assert_eq!(board.motors().len(), 1600, "every sample stepped");
}

#[test]
fn a_board_error_ends_the_loop_with_the_motors_off_and_the_error() {
    let steps = vec![
        Step::Read(0, sample(0)),
        Step::Read(2_500, sample(2_500)),
        Step::Fail,
        Step::Read(7_500, sample(7_500)),
    ];
    let (mut board, mut gcs) = (script(steps), Gcs::new(100));
    let e = flight(Params::default())
        .run(&mut board, &mut gcs)
        .expect_err("the board failed");
    assert!(e.to_string().contains("no ACK from 0x68"), "{e}");
    assert_eq!(
        board.outs,
        [Out::Motors([1000.0; 4]), Out::Motors([1000.0; 4]), Out::Off]
    );
    // The step after the failure never ran.
    assert_eq!(board.steps.len(), 1);
}

#[test]
fn a_panic_in_a_driver_switches_the_motors_off_before_it_unwinds() {
    let steps = vec![Step::Read(0, sample(0)), Step::Panic];
    let (mut board, mut gcs) = (script(steps), Gcs::new(100));
    let mut f = flight(Params::default());
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| f.run(&mut board, &mut gcs)));
    assert!(r.is_err(), "the panic goes on up");
    assert_eq!(board.outs, [Out::Motors([1000.0; 4]), Out::Off]);
}

#[test]
fn the_boards_complaints_reach_the_gcs_at_most_every_five_seconds() {
    let mut steps = Vec::new();
    let mut complaints = VecDeque::new();
    for k in 0..4800u64 {
        steps.push(Step::Read(k * 2_500, sample(k * 2_500)));
    }
    let mut board = script(steps);
    for _ in 0..4800 {
        complaints.push_back("Bad plant data: gyro, field dropped".to_owned());
    }
    board.complaints = complaints;
    let mut gcs = Gcs::new(4800);
    flight(Params::default()).run(&mut board, &mut gcs).unwrap();
    let said: Vec<f64> = gcs
        .texts()
        .into_iter()
        .filter(|(_, t)| t == "Bad plant data: gyro, field dropped")
        .map(|(t, _)| t)
        .collect();
    assert_eq!(said, [0.0, 5.0, 10.0], "12 s of complaints");
}

/// Channels 1-4 (roll, pitch, throttle, yaw) from the receiver; the rest not sent.
fn sticks(throttle: u16) -> RcInput {
    let mut us = [0u16; CHANNELS];
    us[..4].copy_from_slice(&[1500, 1500, throttle, 1500]);
    RcInput::Channels(us)
}

/// A vehicle at rest for `secs` at 400 Hz, its receiver sending `pilot(step)` every 20 ms.
fn with_receiver(secs: f64, pilot: impl Fn(u64) -> Option<RcInput>) -> Vec<Step> {
    let n = (secs * 400.0) as u64;
    (0..n)
        .map(|k| {
            let t = k * 2_500;
            Step::Read(
                t,
                Reading::Sample(Sample {
                    time: Micros(t),
                    sensors: at_rest(),
                    power: None,
                    pilot: if k.is_multiple_of(8) { pilot(k) } else { None },
                }),
            )
        })
        .collect()
}

/// Armed at 1 s in `mode` (by the GCS); returns the loop run and the board.
fn fly_receiver(
    mode: Mode,
    secs: f64,
    pilot: impl Fn(u64) -> Option<RcInput>,
) -> (FlightLoop, Script, Gcs) {
    fly_receiver_with(Params::default(), mode, secs, pilot)
}

/// As [`fly_receiver`], with `params`.
fn fly_receiver_with(
    params: Params,
    mode: Mode,
    secs: f64,
    pilot: impl Fn(u64) -> Option<RcInput>,
) -> (FlightLoop, Script, Gcs) {
    let steps = with_receiver(secs, pilot);
    let n = steps.len();
    let (mut board, mut gcs) = (script(steps), Gcs::new(n));
    gcs.send(
        390,
        &command_long(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, mode.number() as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
    );
    gcs.send(
        400,
        &command_long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ),
    );
    let mut f = flight(params);
    f.run(&mut board, &mut gcs).unwrap();
    (f, board, gcs)
}

/// The first radio failsafe text the GCS got: (vehicle time s, text).
fn radio_failsafe(gcs: &Gcs) -> (f64, String) {
    let texts = gcs.texts();
    texts
        .iter()
        .find(|(_, t)| t.starts_with("Radio Failsafe"))
        .cloned()
        .unwrap_or_else(|| panic!("no radio failsafe: {texts:?}"))
}

#[test]
fn the_receivers_throttle_reaches_the_motors() {
    // Throttle down until 1.5 s, then 60 %: the motors spool up from ground idle.
    let (f, board, gcs) = fly_receiver(Mode::Stabilize, 2.5, |k| {
        Some(sticks(if k < 600 { 1000 } else { 1600 }))
    });
    let texts = gcs.texts();
    assert!(f.services().vehicle().is_armed(), "{texts:?}");
    let m = board.motors();
    // Armed at ground idle with the throttle down (MOT_PWM_IDLE 1071 µs).
    assert!(
        m[590].iter().all(|&p| (p - 1071.0).abs() < 1.0),
        "{:?}",
        m[590]
    );
    let last = m.last().unwrap();
    assert!(last.iter().all(|&p| p > 1300.0), "60 % throttle: {last:?}");
    assert!(
        !texts.iter().any(|(_, t)| t.starts_with("Radio Failsafe")),
        "{texts:?}"
    );
}

#[test]
fn the_receivers_loss_is_the_radio_failsafe_in_any_mode() {
    // ALT_HOLD, where a lapsed GCS override only holds: a receiver that says "lost" at 2 s is
    // FS_THR's failsafe (on the ground: disarm).
    let (f, board, gcs) = fly_receiver(Mode::AltHold, 3.0, |k| {
        Some(if k < 800 { sticks(1000) } else { RcInput::Lost })
    });
    let fs = radio_failsafe(&gcs);
    assert_eq!(fs.1, "Radio Failsafe - Disarming");
    assert!(fs.0 >= 2.0 && fs.0 < 2.01, "{fs:?}");
    assert!(!f.services().vehicle().is_armed());
    assert!(board.motors().last().unwrap().iter().all(|&p| p == 1000.0));
}

#[test]
fn a_receiver_that_cuts_the_throttle_below_fs_thr_value_is_lost() {
    // STABILIZE at 1000 µs until 2 s, then the receiver's own "failsafe" output: throttle 900 µs
    // (under FS_THR_VALUE 975) with everything else held. The third such frame (every 20 ms)
    // is the radio failsafe; on the ground, disarm.
    let (f, _, gcs) = fly_receiver(Mode::Stabilize, 3.0, |k| {
        Some(sticks(if k < 800 { 1000 } else { 900 }))
    });
    let fs = radio_failsafe(&gcs);
    assert_eq!(fs.1, "Radio Failsafe - Disarming");
    assert!(fs.0 >= 2.04 && fs.0 < 2.05, "{fs:?}");
    assert!(!f.services().vehicle().is_armed());
}

#[test]
fn a_throttle_glitch_under_fs_thr_value_or_fs_thr_enable_off_is_no_failsafe() {
    // Two low frames in a row at 2 s, then normal: not a lost link.
    let (f, _, gcs) = fly_receiver(Mode::Stabilize, 3.0, |k| {
        Some(sticks(if (800..816).contains(&k) { 900 } else { 1000 }))
    });
    assert!(f.services().vehicle().is_armed(), "{:?}", gcs.texts());
    // FS_THR_ENABLE 0: the low throttle is just the throttle.
    let mut params = Params::default();
    params.set("FS_THR_ENABLE", 0.0).unwrap();
    let (_, _, gcs) = fly_receiver_with(params, Mode::Stabilize, 3.0, |k| {
        Some(sticks(if k < 800 { 1000 } else { 900 }))
    });
    assert!(
        !gcs.texts()
            .iter()
            .any(|(_, t)| t.starts_with("Radio Failsafe")),
        "{:?}",
        gcs.texts()
    );
}

#[test]
fn a_receiver_that_stops_sending_is_lost_after_rc_fs_timeout() {
    // Frames until 1.5 s, then nothing from the receiver while the IMU goes on.
    let (f, _, gcs) = fly_receiver(Mode::Stabilize, 3.0, |k| (k < 600).then(|| sticks(1000)));
    let fs = radio_failsafe(&gcs);
    // The last frame came at step 592 (1.48 s): lost 1 s later.
    assert!(fs.0 >= 2.48 && fs.0 < 2.49, "{fs:?}");
    assert!(f.services().radio_failsafe());
}

// The setup commands (`mav::setup`): what reaches the board's motors while disarmed.

/// `secs` of samples at 400 Hz from board time 0.
fn samples(secs: f64) -> Vec<Step> {
    let n = (secs * 400.0) as u64;
    (0..n)
        .map(|k| Step::Read(k * 2_500, sample(1_000_000 + k * 2_500)))
        .collect()
}

/// COMMAND_ACK results of `id` the vehicle sent, in order.
fn acks_of(gcs: &Gcs, id: MavCmd) -> Vec<MavResult> {
    gcs.messages()
        .into_iter()
        .filter_map(|(_, m)| match m {
            MavMessage::COMMAND_ACK(a) if a.command == id => Some(a.result),
            _ => None,
        })
        .collect()
}

fn said(gcs: &Gcs, text: &str) -> bool {
    gcs.texts().iter().any(|(_, t)| t == text)
}

/// Runs the loop for `secs` with these commands at their steps; (board, ground).
fn fly_commands(params: Params, secs: f64, at: &[(usize, MavMessage)]) -> (Script, Gcs) {
    let steps = samples(secs);
    let (mut board, mut gcs) = (script(steps), Gcs::new((secs * 400.0) as usize));
    for (step, m) in at {
        gcs.send(*step, m);
    }
    flight(params).run(&mut board, &mut gcs).expect("stopped");
    (board, gcs)
}

fn motor_test(p: [f32; 7]) -> MavMessage {
    command_long(MavCmd::MAV_CMD_DO_MOTOR_TEST, p)
}

fn arm() -> MavMessage {
    command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0., 0., 0., 0., 0., 0.],
    )
}

#[test]
fn a_motor_test_spins_only_the_named_motor_through_the_disarmed_guard_until_its_timeout() {
    // Test motor 2 (rear right, servo channel 4) at 50 % for 0.5 s, from step 40 (0.1 s).
    let (board, gcs) = fly_commands(
        Params::default(),
        1.0,
        &[(40, motor_test([2.0, 0.0, 50.0, 0.5, 1.0, 0.0, 0.0]))],
    );
    assert_eq!(
        acks_of(&gcs, MavCmd::MAV_CMD_DO_MOTOR_TEST),
        [MavResult::MAV_RESULT_ACCEPTED]
    );
    let m = board.motors();
    assert!(m[..40].iter().all(|o| *o == [1000.0; 4]), "nothing before");
    // 50 % of MOT_PWM_MIN..MAX on channel 4 only, for 0.5 s (200 steps), then all at MIN.
    assert!(
        m[40..239]
            .iter()
            .all(|o| *o == [1000.0, 1000.0, 1000.0, 1500.0])
    );
    assert!(
        m[241..].iter().all(|o| *o == [1000.0; 4]),
        "stopped at the timeout"
    );
    assert!(said(&gcs, "starting motor test") && said(&gcs, "finished motor test"));
}

#[test]
fn a_motor_test_is_refused_armed_and_blocks_arming_while_it_runs_until_cancelled() {
    let (board, gcs) = fly_commands(
        Params::default(),
        1.0,
        &[
            (40, motor_test([1.0, 1.0, 1300.0, 10.0, 1.0, 0.0, 0.0])),
            // Arming while it runs: refused, forced or not.
            (80, arm()),
            (
                100,
                command_long(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 21196.0, 0., 0., 0., 0., 0.],
                ),
            ),
            // QGroundControl's stop: the same motor at 0 % ends the test at once.
            (120, motor_test([1.0, 0.0, 0.0, 10.0, 1.0, 0.0, 0.0])),
            (160, arm()),
            // Armed: a new test is refused in ArduCopter's pattern.
            (200, motor_test([1.0, 0.0, 20.0, 1.0, 1.0, 0.0, 0.0])),
            // Compass-calibration throttle (3) is not built; pass-through (2) needs a throttle.
            (210, motor_test([1.0, 3.0, 20.0, 1.0, 1.0, 0.0, 0.0])),
            (220, motor_test([5.0, 0.0, 20.0, 1.0, 1.0, 0.0, 0.0])),
        ],
    );
    use MavResult::*;
    assert_eq!(
        acks_of(&gcs, MavCmd::MAV_CMD_DO_MOTOR_TEST),
        [
            MAV_RESULT_ACCEPTED,
            MAV_RESULT_ACCEPTED,
            MAV_RESULT_FAILED,
            MAV_RESULT_UNSUPPORTED,
            MAV_RESULT_DENIED
        ]
    );
    assert_eq!(
        acks_of(&gcs, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        [MAV_RESULT_FAILED, MAV_RESULT_FAILED, MAV_RESULT_ACCEPTED]
    );
    assert!(
        said(&gcs, "PreArm: Motor Test running"),
        "{:?}",
        gcs.texts()
    );
    assert!(said(&gcs, "Motor Test: vehicle armed"), "{:?}", gcs.texts());
    let m = board.motors();
    assert!(
        m[41..119]
            .iter()
            .all(|o| *o == [1300.0, 1000.0, 1000.0, 1000.0])
    );
    assert_eq!(
        m[121..160],
        vec![[1000.0; 4]; 39],
        "cancelled: all at MOT_PWM_MIN"
    );
}

#[test]
fn a_pass_through_motor_test_needs_the_pilots_throttle() {
    let (_, gcs) = fly_commands(
        Params::default(),
        0.3,
        &[(40, motor_test([1.0, 2.0, 0.0, 1.0, 1.0, 0.0, 0.0]))],
    );
    assert_eq!(
        acks_of(&gcs, MavCmd::MAV_CMD_DO_MOTOR_TEST),
        [MavResult::MAV_RESULT_FAILED]
    );
    assert!(
        said(&gcs, "Motor Test: RC not calibrated"),
        "{:?}",
        gcs.texts()
    );
}

#[test]
fn esc_calibration_3_at_boot_drives_max_then_min_clears_itself_and_blocks_arming() {
    let mut p = Params::default();
    p.set("ESC_CALIBRATION", 3.0).unwrap();
    let (board, gcs) = fly_commands(p, 6.0, &[(400, arm())]);
    let m = board.motors();
    // 5 s at MOT_PWM_MAX from the first step, then MOT_PWM_MIN.
    assert!(m[..1999].iter().all(|o| *o == [2000.0; 4]));
    assert!(m[2001..].iter().all(|o| *o == [1000.0; 4]));
    assert_eq!(
        acks_of(&gcs, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        [MavResult::MAV_RESULT_FAILED]
    );
    assert!(said(&gcs, "ESC calibration: Auto calibration"));
    assert!(said(&gcs, "ESC calibration: Restart board"));
    assert!(said(&gcs, "PreArm: ESC calibration running"));
    // Cleared and saved before the outputs moved.
    let file = gcs
        .deliveries
        .iter()
        .find_map(|d| d.params.clone())
        .expect("saved");
    assert!(file.contains("ESC_CALIBRATION 0"), "{file}");
}

#[test]
fn a_reboot_is_acked_then_ends_the_loop_with_the_motors_off_and_is_refused_armed() {
    let reboot = |p6: f32| {
        command_long(
            MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
            [1.0, 0., 0., 0., 0., p6, 0.],
        )
    };
    // Armed: FAILED; shutdown (2) UNSUPPORTED... after disarming; then a reboot.
    let disarm = command_long(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0, 0., 0., 0., 0., 0., 0.],
    );
    let shutdown = command_long(
        MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
        [2.0, 0., 0., 0., 0., 0., 0.],
    );
    let (board, gcs) = fly_commands(
        Params::default(),
        2.0,
        &[
            (40, arm()),
            (60, reboot(0.0)),
            (80, disarm),
            (100, shutdown),
            (120, reboot(0.0)),
        ],
    );
    use MavResult::*;
    assert_eq!(
        acks_of(&gcs, MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN),
        [
            MAV_RESULT_FAILED,
            MAV_RESULT_UNSUPPORTED,
            MAV_RESULT_ACCEPTED
        ]
    );
    // The loop ended at the reboot's step (not after 2 s), the ACK in that delivery, the
    // motors off last.
    let last = gcs
        .deliveries
        .iter()
        .position(|d| d.reboot)
        .expect("reboot");
    assert!(last <= 122, "{last}");
    assert!(gcs.deliveries.len() <= last + 2);
    assert_eq!(board.outs.last(), Some(&Out::Off));
}

#[test]
fn run_prearm_checks_reports_every_failure_and_is_rejected_armed() {
    let prearms = command_long(MavCmd::MAV_CMD_RUN_PREARM_CHECKS, [0.0; 7]);
    let guided = command_long(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 4.0, 0., 0., 0., 0., 0.]);
    let (_, gcs) = fly_commands(
        Params::default(),
        1.6,
        &[
            (40, guided),
            (60, prearms.clone()),
            (
                250,
                command_long(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 0.0, 0., 0., 0., 0., 0.]),
            ),
            (300, arm()),
            (320, prearms),
        ],
    );
    use MavResult::*;
    assert_eq!(
        acks_of(&gcs, MavCmd::MAV_CMD_RUN_PREARM_CHECKS),
        [MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED],
        "{:?}",
        gcs.texts()
    );
    let texts: Vec<String> = gcs.texts().into_iter().map(|(_, t)| t).collect();
    assert!(
        texts.iter().any(|t| t == "PreArm: Need 3D Fix"),
        "{texts:?}"
    );
    // SYS_STATUS's pre-arm bit: present and enabled always, healthy only once armed here.
    let prearm = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
    let bits: Vec<(f64, bool, bool, bool)> = gcs
        .messages()
        .into_iter()
        .filter_map(|(t, m)| match m {
            MavMessage::SYS_STATUS(s) => Some((
                t,
                s.onboard_control_sensors_present.contains(prearm),
                s.onboard_control_sensors_enabled.contains(prearm),
                s.onboard_control_sensors_health.contains(prearm),
            )),
            _ => None,
        })
        .collect();
    assert!(bits.iter().all(|b| b.1 && b.2), "{bits:?}");
    assert!(
        bits.iter().any(|b| b.0 == 1.5 && !b.3),
        "GUIDED without a fix: {bits:?}"
    );
    assert!(bits.last().unwrap().3, "{bits:?}");
}

#[test]
fn esc_calibration_2_passes_the_pilots_throttle_and_1_without_a_high_throttle_starts_normally() {
    let throttle = |pwm: u16| {
        MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
            chan3_raw: pwm,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    };
    let mut p = Params::default();
    p.set("ESC_CALIBRATION", 2.0).unwrap();
    let (board, gcs) = fly_commands(p, 0.5, &[(40, throttle(1700)), (100, arm())]);
    let m = board.motors();
    assert!(
        m[..40].iter().all(|o| *o == [1000.0; 4]),
        "no throttle yet: MOT_PWM_MIN"
    );
    // The pilot's throttle as ArduPilot reads it (RC3_MIN 1100, RC3_MAX 1900, RC3_DZ 30: from
    // 1130 up), onto MOT_PWM_MIN..MAX.
    let passed = 1000.0 + (1700.0 - 1130.0) / (1900.0 - 1130.0) * 1000.0;
    assert!(
        m[41..]
            .iter()
            .all(|o| o.iter().all(|v| (v - passed).abs() < 1e-9)),
        "{:?}",
        &m[41..43]
    );
    assert!(said(
        &gcs,
        "ESC calibration: Passing pilot throttle to ESCs"
    ));
    assert_eq!(
        acks_of(&gcs, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        [MavResult::MAV_RESULT_FAILED]
    );
    // 1: no pilot throttle within 2 s, a normal start (cleared, armable).
    let mut p = Params::default();
    p.set("ESC_CALIBRATION", 1.0).unwrap();
    let (board, gcs) = fly_commands(p, 2.5, &[(900, arm())]);
    assert!(board.motors()[..800].iter().all(|o| *o == [1000.0; 4]));
    assert_eq!(
        acks_of(&gcs, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        [MavResult::MAV_RESULT_ACCEPTED]
    );
    assert!(!said(
        &gcs,
        "ESC calibration: Passing pilot throttle to ESCs"
    ));
}

#[test]
fn the_shell_stopping_the_on_board_log_is_said_and_the_vehicle_flies_on() {
    use autopilot_core::flight_loop::LogStopped;
    let steps = 400;
    let (mut board, mut gcs) = (script(samples(1.0)), Gcs::new(steps));
    gcs.send(10, &arm());
    gcs.hand_in(100, Inbound::LogStopped(LogStopped::OutOfSpace));
    gcs.hand_in(200, Inbound::LogStopped(LogStopped::Failed));
    flight(Params::default())
        .run(&mut board, &mut gcs)
        .expect("stopped");
    let texts = gcs.texts();
    let at = |text: &str| texts.iter().find(|(_, t)| t == text).map(|(t, _)| *t);
    // ArduPilot's words, at the step the shell said it.
    assert_eq!(at("Out of space for logging"), Some(1.0 + 100.0 / 400.0));
    assert_eq!(at("Logging failed"), Some(1.0 + 200.0 / 400.0));
    // Every step still drove the motors, armed to the end.
    let m = board.motors();
    assert_eq!(m.len(), steps);
    assert!(
        m[300..].iter().all(|o| o.iter().all(|v| *v > 1000.0)),
        "{:?}",
        m[399]
    );
}
