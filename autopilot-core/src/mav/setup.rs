//! Vehicle setup commands as ArduCopter answers them (QGroundControl's Setup pages, MAVProxy's
//! `motortest`, `reboot`, `arm prearms`): MAV_CMD_DO_MOTOR_TEST (ArduCopter's `motor_test.cpp`),
//! ESC calibration at boot (`ESC_CALIBRATION`, `esc_calibration.cpp`),
//! MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (`GCS_MAVLINK::handle_preflight_reboot`: the decision is
//! here, [`super::Event::Reboot`]; the restart is the shell's) and MAV_CMD_RUN_PREARM_CHECKS.
//!
//! The motor test and the ESC calibration drive the outputs while the vehicle is disarmed
//! through [`crate::vehicle::TestOutputs`], the only outputs the flight loop's disarmed guard
//! lets through; arming is refused while they are set.

use super::Services;
use crate::Micros;
use crate::params::Id;
use crate::vehicle::TestOutputs;
use mavlink::dialects::ardupilotmega::{MavResult, MavSeverity};

/// Lowest and highest pulse a motor test may ask for, µs (ArduCopter's MOTOR_TEST_PWM_MIN/MAX);
/// the flight loop then holds it within MOT_PWM_MIN..=MOT_PWM_MAX.
pub const MOTOR_TEST_PWM: std::ops::RangeInclusive<f64> = 800.0..=2200.0;
/// Longest motor test, s (ArduCopter's MOTOR_TEST_TIMEOUT_SEC).
pub const MOTOR_TEST_TIMEOUT_S: f64 = 600.0;
/// ArduCopter's test order for a quad X (AP_MotorsMatrix): test 1 front right, 2 rear right,
/// 3 rear left, 4 front left (clockwise from the front right) as servo channel indices
/// (channels 1 front-right, 2 rear-left, 3 front-left, 4 rear-right: `mixer.rs`).
pub const TEST_ORDER: [usize; 4] = [0, 3, 1, 2];
/// PREFLIGHT_REBOOT_SHUTDOWN param6 that reboots an armed vehicle (pymavlink's and MAVProxy's
/// `reboot force`, ArduPilot's magic_force_reboot_value).
pub const FORCE_REBOOT_MAGIC: f32 = 20_190_226.0;
/// How long ESC_CALIBRATION 3 holds every output at MOT_PWM_MAX, µs (ArduCopter: 5 s).
pub const ESC_CAL_HIGH_US: u64 = 5_000_000;
/// How long ESC_CALIBRATION 1 waits for the pilot's throttle at boot, µs (ArduCopter: 2 s).
pub const ESC_CAL_RADIO_WAIT_US: u64 = 2_000_000;
/// Pilot throttle (0…1) that counts as high for ESC_CALIBRATION 1 (ArduCopter: 950 of 1000).
pub const ESC_CAL_HIGH_THROTTLE: f64 = 0.95;

/// What names the motor test to the arming refusal ("PreArm: Motor Test running").
const MOTOR_TEST: &str = "Motor Test";
/// What names the ESC calibration to the arming refusal.
const ESC_CALIBRATION: &str = "ESC calibration";

/// MAV_CMD_DO_MOTOR_TEST's throttle (param2 type, param3 value).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Throttle {
    /// 0 MOTOR_TEST_THROTTLE_PERCENT: percent of MOT_PWM_MIN..MOT_PWM_MAX.
    Percent(f64),
    /// 1 MOTOR_TEST_THROTTLE_PWM: µs.
    Pwm(f64),
    /// 2 MOTOR_TEST_THROTTLE_PILOT: the pilot's throttle channel passed through.
    Pilot,
}

/// One motor test as the GCS asked for it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorTestRequest {
    /// Position in ArduCopter's test order (0-based) of the first motor.
    pub seq: usize,
    /// The throttle.
    pub throttle: Throttle,
    /// How long each motor spins, µs.
    pub timeout_us: u64,
    /// Motors in sequence (1: this one only).
    pub count: u8,
}

/// Why a motor test command was refused before the vehicle's state was looked at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadRequest {
    /// param1 is not a motor of this frame (1…4), or param5 runs past the last one.
    Motor,
    /// param2 is a type not built (3, compass calibration) or no type at all.
    ThrottleType,
    /// param3 or param4 is not a finite number, or the timeout is negative.
    Value,
}

impl MotorTestRequest {
    /// The command's params 1-5 checked (ArduCopter casts them; NaN and absurd values are
    /// refused here instead of read as 0). Param6, the test order, is not read, as
    /// ArduCopter's handler does not read it: QGroundControl sends 2 (MOTOR_TEST_ORDER_BOARD)
    /// and means ArduCopter's test order.
    pub fn parse(p: &[f32; 7]) -> Result<MotorTestRequest, BadRequest> {
        let whole = |v: f32| (v.is_finite() && v.fract() == 0.0).then_some(v);
        let seq = whole(p[0])
            .filter(|s| (1.0..=4.0).contains(s))
            .ok_or(BadRequest::Motor)? as usize;
        // 0 counts as 1 (ArduCopter); a sequence may not run past the last motor.
        let count = whole(p[4])
            .filter(|c| (0.0..=4.0).contains(c))
            .ok_or(BadRequest::Motor)?
            .max(1.0) as u8;
        if seq + usize::from(count) - 1 > TEST_ORDER.len() {
            return Err(BadRequest::Motor);
        }
        let (value, timeout) = (f64::from(p[2]), f64::from(p[3]));
        if !value.is_finite() || !timeout.is_finite() || timeout < 0.0 {
            return Err(BadRequest::Value);
        }
        let throttle = match whole(p[1]) {
            Some(0.0) => Throttle::Percent(value),
            Some(1.0) => Throttle::Pwm(value),
            Some(2.0) => Throttle::Pilot,
            _ => return Err(BadRequest::ThrottleType),
        };
        Ok(MotorTestRequest {
            seq: seq - 1,
            throttle,
            timeout_us: (timeout.min(MOTOR_TEST_TIMEOUT_S) * 1e6) as u64,
            count,
        })
    }

    /// A request that only asks for the motor to stop: zero throttle (QGroundControl's and
    /// MAVProxy's way to end a test early). It ends the test at once.
    pub fn is_stop(&self, pwm_min: f64) -> bool {
        match self.throttle {
            Throttle::Percent(v) => v <= 0.0,
            Throttle::Pwm(v) => v <= pwm_min,
            Throttle::Pilot => false,
        }
    }
}

/// A motor test running: ArduCopter's `motor_test_output` as a clock-free state machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotorTest {
    request: MotorTestRequest,
    /// When the current motor started.
    started: Micros,
    /// Which motor of the sequence (0: the first).
    index: usize,
}

/// What the motor test does this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MotorTestStep {
    /// Drive these outputs (servo order, µs).
    Drive([f64; 4]),
    /// The test is over: every output back to MOT_PWM_MIN, "finished motor test".
    Finished,
}

impl MotorTest {
    /// A test starting at `now`.
    pub fn start(request: MotorTestRequest, now: Micros) -> MotorTest {
        MotorTest {
            request,
            started: now,
            index: 0,
        }
    }

    /// The servo channel spinning now.
    pub fn channel(&self) -> usize {
        TEST_ORDER[(self.request.seq + self.index) % TEST_ORDER.len()]
    }

    /// The outputs at `now` within `min..=max` (MOT_PWM_MIN/MAX), given the pilot's throttle
    /// channel (µs) for a pass-through test. A sequence rests every motor at `min` for half a
    /// timeout between two motors, as ArduCopter does.
    pub fn step(
        &mut self,
        now: Micros,
        pilot_us: Option<f64>,
        min: f64,
        max: f64,
    ) -> MotorTestStep {
        let r = self.request;
        let elapsed = now.0.saturating_sub(self.started.0);
        let mut out = [min; 4];
        if elapsed >= r.timeout_us {
            if self.index + 1 >= usize::from(r.count) {
                return MotorTestStep::Finished;
            }
            if elapsed < r.timeout_us + r.timeout_us / 2 {
                return MotorTestStep::Drive(out);
            }
            self.index += 1;
            self.started = now;
        }
        let pwm = match r.throttle {
            // Beyond 100 % ArduCopter outputs nothing valid and stops.
            Throttle::Percent(v) if (0.0..=100.0).contains(&v) => min + (max - min) * v / 100.0,
            Throttle::Percent(_) => return MotorTestStep::Finished,
            Throttle::Pwm(v) => v,
            Throttle::Pilot => match pilot_us {
                Some(v) => v,
                None => return MotorTestStep::Finished,
            },
        };
        if !MOTOR_TEST_PWM.contains(&pwm) {
            return MotorTestStep::Finished;
        }
        out[self.channel()] = pwm.clamp(min, max);
        MotorTestStep::Drive(out)
    }
}

/// ESC_CALIBRATION's values (ArduCopter's ESCCalibrationModes).
pub mod esc_mode {
    /// Normal start.
    pub const NONE: f64 = 0.0;
    /// Pass the pilot's throttle through at the next boot if it is high then.
    pub const PASSTHROUGH_IF_THROTTLE_HIGH: f64 = 1.0;
    /// Pass the pilot's throttle through at the next boot.
    pub const PASSTHROUGH_ALWAYS: f64 = 2.0;
    /// Every output at MOT_PWM_MAX, then at MOT_PWM_MIN, at the next boot.
    pub const AUTO: f64 = 3.0;
    /// Never calibrate.
    pub const DISABLED: f64 = 9.0;
}

/// An ESC calibration at boot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum EscCalibration {
    /// ESC_CALIBRATION 1: waiting (at most [`ESC_CAL_RADIO_WAIT_US`]) for the pilot's throttle.
    WaitingForThrottle {
        /// Boot.
        since: Micros,
    },
    /// The pilot's throttle to every ESC until the next boot.
    Passthrough,
    /// Every output at MOT_PWM_MAX since `since`, then MOT_PWM_MIN until the next boot.
    Auto {
        /// When the outputs went to MOT_PWM_MAX.
        since: Micros,
        /// "Restart board" said.
        low_said: bool,
    },
}

/// The setup procedures' state in the services.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct State {
    /// The motor test running.
    pub motor_test: Option<MotorTest>,
    /// The ESC calibration of this boot.
    pub esc: Option<EscCalibration>,
    /// ESC_CALIBRATION was looked at (once, at the first step).
    pub esc_checked: bool,
    /// A reboot was accepted: the shell restarts the autopilot.
    pub rebooting: bool,
}

impl Services {
    /// MAV_CMD_DO_MOTOR_TEST (QGroundControl's Motors page, MAVProxy's `motortest`).
    pub(super) fn do_motor_test(&mut self, now: Micros, p: &[f32; 7]) -> MavResult {
        let request = match MotorTestRequest::parse(p) {
            Ok(r) => r,
            Err(BadRequest::ThrottleType) => {
                self.say(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Motor Test: throttle type not supported (0 percent, 1 PWM, 2 pilot)",
                );
                return MavResult::MAV_RESULT_UNSUPPORTED;
            }
            Err(_) => return MavResult::MAV_RESULT_DENIED,
        };
        let (min, _) = self.pwm_range();
        if self.setup.motor_test.is_some() && request.is_stop(min) {
            self.stop_motor_test();
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if self.setup.motor_test.is_none() {
            if let Some(why) = self.motor_test_refusal(request) {
                self.say(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    &format!("{MOTOR_TEST}: {why}"),
                );
                return MavResult::MAV_RESULT_FAILED;
            }
            self.say(MavSeverity::MAV_SEVERITY_INFO, "starting motor test");
        }
        // A test while one runs replaces it (ArduCopter: new motor, throttle and timeout).
        self.setup.motor_test = Some(MotorTest::start(request, now));
        self.setup_outputs(now);
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// ArduCopter's `mavlink_motor_control_check`, in its words, and ours: not while armed or
    /// during an ESC calibration.
    fn motor_test_refusal(&self, request: MotorTestRequest) -> Option<&'static str> {
        if self.last_step.is_none() || self.failsafe.sensors_lost {
            Some("Board initialising")
        } else if self.vehicle.is_armed() {
            Some("vehicle armed")
        } else if self.setup.esc.is_some() {
            Some("ESC calibration running")
        } else if !self.vehicle.is_landed() {
            Some("vehicle not landed")
        } else if request.throttle == Throttle::Pilot && self.pilot_throttle_us().is_none() {
            // The pass-through needs a pilot throttle (ArduCopter checks the RC calibration for
            // every type but PWM).
            Some("RC not calibrated")
        } else {
            None
        }
    }

    fn stop_motor_test(&mut self) {
        if self.setup.motor_test.take().is_some() {
            self.vehicle.set_test_outputs(None);
            self.say(MavSeverity::MAV_SEVERITY_INFO, "finished motor test");
        }
    }

    fn pwm_range(&self) -> (f64, f64) {
        let p = self.vehicle.params();
        (p.get(Id::MotPwmMin), p.get(Id::MotPwmMax))
    }

    /// The pilot's throttle now, µs (an override or the receiver's; None without one).
    fn pilot_throttle_us(&self) -> Option<f64> {
        let timeout = self.override_timeout();
        self.pilot
            .has_throttle(self.now, timeout)
            .then(|| 1000.0 + 1000.0 * self.pilot.input(self.now, timeout, 0.0).throttle)
    }

    /// Before each step: the ESC calibration of this boot and the motor test set the outputs
    /// the vehicle drives while disarmed (or clear them).
    pub(super) fn setup_outputs(&mut self, now: Micros) {
        if !self.setup.esc_checked {
            self.setup.esc_checked = true;
            self.esc_calibration_at_boot(now);
        }
        let (min, max) = self.pwm_range();
        if self.vehicle.is_armed() {
            // Armed through a forced path (or airborne): no test drives an armed vehicle.
            self.stop_motor_test();
        }
        if let Some(esc) = self.setup.esc {
            self.esc_outputs(now, esc, min, max);
            return;
        }
        let pilot = self.pilot_throttle_us();
        let Some(test) = self.setup.motor_test.as_mut() else {
            return;
        };
        match test.step(now, pilot, min, max) {
            MotorTestStep::Drive(pwm_us) => self.vehicle.set_test_outputs(Some(TestOutputs {
                pwm_us,
                what: MOTOR_TEST,
            })),
            MotorTestStep::Finished => self.stop_motor_test(),
        }
    }

    /// ArduCopter's `esc_calibration_startup_check`, run at the first step: the parameter is
    /// cleared (and saved) before the outputs move, so a crash mid-calibration does not
    /// calibrate again.
    fn esc_calibration_at_boot(&mut self, now: Micros) {
        let mode = self.vehicle.params().get(Id::EscCalibration);
        self.setup.esc = if mode == esc_mode::AUTO {
            self.say(
                MavSeverity::MAV_SEVERITY_INFO,
                "ESC calibration: Auto calibration",
            );
            self.say(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                "ESC calibration: all motors at MOT_PWM_MAX for 5 s, then MOT_PWM_MIN",
            );
            Some(EscCalibration::Auto {
                since: now,
                low_said: false,
            })
        } else if mode == esc_mode::PASSTHROUGH_ALWAYS {
            self.start_passthrough();
            Some(EscCalibration::Passthrough)
        } else if mode == esc_mode::PASSTHROUGH_IF_THROTTLE_HIGH {
            Some(EscCalibration::WaitingForThrottle { since: now })
        } else {
            None
        };
        if self.setup.esc.is_some() {
            self.clear_esc_calibration();
        }
    }

    fn start_passthrough(&mut self) {
        self.say(
            MavSeverity::MAV_SEVERITY_INFO,
            "ESC calibration: Passing pilot throttle to ESCs",
        );
    }

    /// ESC_CALIBRATION back to 0, saved (ArduCopter's `set_and_save(ESCCAL_NONE)`).
    fn clear_esc_calibration(&mut self) {
        if self
            .vehicle
            .set_param("ESC_CALIBRATION", esc_mode::NONE)
            .is_ok()
        {
            self.events.push(super::Event::ParamsChanged);
            if let Some((index, _)) = crate::Params::lookup("ESC_CALIBRATION")
                && let Some(msg) = super::params::value(self.vehicle.params(), index)
            {
                self.broadcast(&msg);
            }
        }
    }

    fn esc_outputs(&mut self, now: Micros, esc: EscCalibration, min: f64, max: f64) {
        let throttle = self
            .pilot_throttle_us()
            .map(|us| ((us - 1000.0) / 1000.0).clamp(0.0, 1.0));
        let pwm = match esc {
            EscCalibration::WaitingForThrottle { since } => match throttle {
                Some(t) if t >= ESC_CAL_HIGH_THROTTLE => {
                    self.start_passthrough();
                    self.setup.esc = Some(EscCalibration::Passthrough);
                    min + (max - min) * t
                }
                // Low, or no radio within the wait: a normal start.
                Some(_) => return self.end_esc_wait(),
                None if now.0.saturating_sub(since.0) >= ESC_CAL_RADIO_WAIT_US => {
                    return self.end_esc_wait();
                }
                None => min,
            },
            // No pilot throttle: the ESCs see the bottom of the range.
            EscCalibration::Passthrough => min + (max - min) * throttle.unwrap_or(0.0),
            EscCalibration::Auto { since, low_said } => {
                if now.0.saturating_sub(since.0) < ESC_CAL_HIGH_US {
                    max
                } else {
                    if !low_said {
                        self.setup.esc = Some(EscCalibration::Auto {
                            since,
                            low_said: true,
                        });
                        // ArduCopter blocks at the bottom of the range until it is restarted.
                        self.say(
                            MavSeverity::MAV_SEVERITY_CRITICAL,
                            "ESC calibration: Restart board",
                        );
                    }
                    min
                }
            }
        };
        self.vehicle.set_test_outputs(Some(TestOutputs {
            pwm_us: [pwm; 4],
            what: ESC_CALIBRATION,
        }));
    }

    fn end_esc_wait(&mut self) {
        self.setup.esc = None;
        self.vehicle.set_test_outputs(None);
    }

    /// PARAM_SET of ESC_CALIBRATION: only its values, and not while armed (an ESC calibration
    /// is set up on the bench; ArduCopter would act on it only at the next boot).
    pub(super) fn setup_param_refusal(&self, name: &str, value: f64) -> Option<String> {
        if name != "ESC_CALIBRATION" {
            return None;
        }
        let valid = [
            esc_mode::NONE,
            esc_mode::PASSTHROUGH_IF_THROTTLE_HIGH,
            esc_mode::PASSTHROUGH_ALWAYS,
            esc_mode::AUTO,
            esc_mode::DISABLED,
        ];
        if !valid.contains(&value) {
            Some(format!(
                "Param ESC_CALIBRATION: {value} is not one of 0, 1, 2, 3, 9"
            ))
        } else if self.vehicle.is_armed() && value != esc_mode::NONE {
            Some("Param ESC_CALIBRATION: refused while armed".to_owned())
        } else {
            None
        }
    }

    /// MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN as ArduPilot's `handle_preflight_reboot`: FAILED while
    /// armed unless param6 is the force code; param1 1 (reboot) and 3 (reboot to the
    /// bootloader: there is none, so a reboot) ACCEPTED, anything else (0, 2 shutdown)
    /// UNSUPPORTED.
    pub(super) fn preflight_reboot(&mut self, p: &[f32; 7]) -> MavResult {
        if self.vehicle.is_armed() && p[5] != FORCE_REBOOT_MAGIC {
            return MavResult::MAV_RESULT_FAILED;
        }
        if p[0] != 1.0 && p[0] != 3.0 {
            return MavResult::MAV_RESULT_UNSUPPORTED;
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// After the ACK of an accepted reboot: motors to MOT_PWM_MIN, the test outputs dropped,
    /// and the shell told to restart the process.
    pub(super) fn reboot_now(&mut self) {
        self.vehicle.disarm();
        self.setup.motor_test = None;
        self.vehicle.set_test_outputs(None);
        self.setup.rebooting = true;
        self.say(MavSeverity::MAV_SEVERITY_WARNING, "Rebooting");
        self.events.push(super::Event::Reboot);
    }

    /// A reboot was accepted (the shell is restarting the autopilot).
    pub fn rebooting(&self) -> bool {
        self.setup.rebooting
    }

    /// MAV_CMD_RUN_PREARM_CHECKS as ArduPilot's `handle_command_run_prearm_checks`: armed,
    /// TEMPORARILY_REJECTED; else every pre-arm check runs and each failure is reported
    /// (`PreArm: …`), and the answer is ACCEPTED whatever they found.
    pub(super) fn run_prearm_checks(&mut self) -> MavResult {
        if self.vehicle.is_armed() {
            return MavResult::MAV_RESULT_TEMPORARILY_REJECTED;
        }
        for why in self.prearm_failures() {
            self.say(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!("PreArm: {why}"),
            );
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// Every pre-arm failure now, in words: what arming would meet (sensors, the fence's
    /// checks, the core's).
    pub(super) fn prearm_failures(&self) -> Vec<String> {
        let mut out = Vec::new();
        if self.failsafe.sensors_lost || self.last_step.is_none() {
            out.push("no sensor data".to_owned());
        }
        out.extend(self.services_prearm());
        out.extend(
            self.vehicle
                .pre_arm_failures()
                .into_iter()
                .map(|e| e.to_string()),
        );
        out
    }

    /// The services' own pre-arm checks (the radio's, the fence's, a compass calibration
    /// running), in the order arming meets them; the core's are `Vehicle::arm`'s.
    pub(super) fn services_prearm(&self) -> Vec<String> {
        [
            self.rc_prearm(self.now),
            self.fence_prearm(),
            self.magcal_prearm().map(str::to_owned),
        ]
        .into_iter()
        .flatten()
        .collect()
    }

    /// SYS_STATUS's MAV_SYS_STATUS_PREARM_CHECK as ArduPilot sets it: (enabled: ARMING_CHECK
    /// is not 0, healthy: armed or the checks pass); it is always present.
    pub(super) fn prearm_bits(&self) -> (bool, bool) {
        let enabled = self.vehicle.params().get(Id::ArmingCheck) != 0.0;
        let healthy = self.vehicle.is_armed() || self.prearm_failures().is_empty();
        (enabled, healthy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn req(p: [f32; 7]) -> MotorTestRequest {
        MotorTestRequest::parse(&p).unwrap()
    }

    #[test]
    fn test_order_is_clockwise_from_the_front_right() {
        // Test 1 front right (ch1), 2 rear right (ch4), 3 rear left (ch2), 4 front left (ch3),
        // whatever param6 says (QGroundControl's 2 included).
        let ch: Vec<usize> = (1..=4)
            .flat_map(|s| [0.0, 2.0].map(|order| (s, order)))
            .map(|(s, order)| {
                MotorTest::start(req([s as f32, 0., 50., 1., 1., order, 0.]), Micros(0)).channel()
            })
            .collect();
        assert_eq!(ch, [0, 0, 3, 3, 1, 1, 2, 2]);
    }

    #[test]
    fn bad_requests_are_refused_not_cast() {
        use BadRequest::*;
        let bad = |p: [f32; 7]| MotorTestRequest::parse(&p).unwrap_err();
        assert_eq!(bad([0., 0., 50., 1., 1., 0., 0.]), Motor);
        assert_eq!(bad([5., 0., 50., 1., 1., 0., 0.]), Motor);
        assert_eq!(bad([1.5, 0., 50., 1., 1., 0., 0.]), Motor);
        assert_eq!(bad([f32::NAN, 0., 50., 1., 1., 0., 0.]), Motor);
        assert_eq!(bad([3., 0., 50., 1., 3., 0., 0.]), Motor);
        assert_eq!(bad([1., 3., 50., 1., 1., 0., 0.]), ThrottleType);
        assert_eq!(bad([1., 0., f32::NAN, 1., 1., 0., 0.]), Value);
        assert_eq!(bad([1., 0., 50., -1., 1., 0., 0.]), Value);
        // A timeout beyond ArduCopter's 600 s is capped, not refused.
        assert_eq!(req([1., 0., 50., 1e6, 1., 0., 0.]).timeout_us, 600_000_000);
    }

    #[test]
    fn a_test_drives_one_motor_then_finishes_at_its_timeout() {
        let mut t = MotorTest::start(req([2., 0., 50., 1., 1., 0., 0.]), Micros(0));
        assert_eq!(
            t.step(Micros(500_000), None, 1000.0, 2000.0),
            MotorTestStep::Drive([1000.0, 1000.0, 1000.0, 1500.0])
        );
        assert_eq!(
            t.step(Micros(1_000_000), None, 1000.0, 2000.0),
            MotorTestStep::Finished
        );
    }

    #[test]
    fn a_sequence_rests_half_a_timeout_between_motors() {
        let mut t = MotorTest::start(req([1., 1., 1300., 2., 2., 0., 0.]), Micros(0));
        let at = |t: &mut MotorTest, s: f64| t.step(Micros((s * 1e6) as u64), None, 1000.0, 2000.0);
        assert_eq!(
            at(&mut t, 1.0),
            MotorTestStep::Drive([1300.0, 1000.0, 1000.0, 1000.0])
        );
        assert_eq!(at(&mut t, 2.5), MotorTestStep::Drive([1000.0; 4]));
        assert_eq!(
            at(&mut t, 3.1),
            MotorTestStep::Drive([1000.0, 1000.0, 1000.0, 1300.0])
        );
        assert_eq!(at(&mut t, 5.2), MotorTestStep::Finished);
    }

    #[test]
    fn pwm_outside_the_test_range_or_past_100_percent_stops_and_max_bounds_it() {
        let mut t = MotorTest::start(req([1., 1., 2500., 1., 1., 0., 0.]), Micros(0));
        assert_eq!(
            t.step(Micros(1), None, 1000.0, 2000.0),
            MotorTestStep::Finished
        );
        let mut t = MotorTest::start(req([1., 0., 150., 1., 1., 0., 0.]), Micros(0));
        assert_eq!(
            t.step(Micros(1), None, 1000.0, 2000.0),
            MotorTestStep::Finished
        );
        // 2100 µs is a valid test pulse but above MOT_PWM_MAX: held to it.
        let mut t = MotorTest::start(req([1., 1., 2100., 1., 1., 0., 0.]), Micros(0));
        assert_eq!(
            t.step(Micros(1), None, 1000.0, 2000.0),
            MotorTestStep::Drive([2000.0, 1000.0, 1000.0, 1000.0])
        );
        // Pass-through without a pilot throttle ends.
        let mut t = MotorTest::start(req([1., 2., 0., 1., 1., 0., 0.]), Micros(0));
        assert_eq!(
            t.step(Micros(1), None, 1000.0, 2000.0),
            MotorTestStep::Finished
        );
        assert_eq!(
            t.step(Micros(1), Some(1200.0), 1000.0, 2000.0),
            MotorTestStep::Drive([1200.0, 1000.0, 1000.0, 1000.0])
        );
    }
}
