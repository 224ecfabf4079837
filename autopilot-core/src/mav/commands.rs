//! The command protocol (docs/design.md §11): every COMMAND_LONG and COMMAND_INT addressed to
//! us is ACKed. Commands are read from the raw payload, so ids missing from the dialect (which
//! rust-mavlink refuses to parse) still get their MAV_RESULT_UNSUPPORTED.

use super::frame::{Frame, Payload};
use super::standard_modes::{AVAILABLE_MODES_ID, CURRENT_MODE_ID};
use super::{Services, telemetry, text};
use crate::{Micros, Mode};
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;

/// COMPONENT_ARM_DISARM param2 that skips the pre-arm checks.
const FORCE_MAGIC: f32 = 21196.0;

/// Highest NAV_TAKEOFF altitude taken, m above home (a higher or non-finite one is DENIED).
const TAKEOFF_MAX_M: f32 = 1000.0;

// The commands we act on, by the dialect's names (the raw id may be one MavCmd lacks).
const ARM_DISARM: u16 = MavCmd::MAV_CMD_COMPONENT_ARM_DISARM as u16;
const DO_SET_MODE: u16 = MavCmd::MAV_CMD_DO_SET_MODE as u16;
const SET_MESSAGE_INTERVAL: u16 = MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL as u16;
// Superseded by REQUEST_MESSAGE, but MAVProxy and older GCSs still send these two.
#[allow(deprecated)]
const GET_MESSAGE_INTERVAL: u16 = MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL as u16;
#[allow(deprecated)]
const REQUEST_AUTOPILOT_CAPABILITIES: u16 = MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES as u16;
const REQUEST_MESSAGE: u16 = MavCmd::MAV_CMD_REQUEST_MESSAGE as u16;
const NAV_TAKEOFF: u16 = MavCmd::MAV_CMD_NAV_TAKEOFF as u16;
const NAV_LAND: u16 = MavCmd::MAV_CMD_NAV_LAND as u16;
const DO_SET_HOME: u16 = MavCmd::MAV_CMD_DO_SET_HOME as u16;
const DO_SET_MISSION_CURRENT: u16 = MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT as u16;
const DO_REPOSITION: u16 = MavCmd::MAV_CMD_DO_REPOSITION as u16;
const CONDITION_YAW: u16 = MavCmd::MAV_CMD_CONDITION_YAW as u16;
const DO_CHANGE_SPEED: u16 = MavCmd::MAV_CMD_DO_CHANGE_SPEED as u16;
const NAV_RETURN_TO_LAUNCH: u16 = MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH as u16;
const DO_FENCE_ENABLE: u16 = MavCmd::MAV_CMD_DO_FENCE_ENABLE as u16;
const MISSION_START: u16 = MavCmd::MAV_CMD_MISSION_START as u16;
const DO_MOTOR_TEST: u16 = MavCmd::MAV_CMD_DO_MOTOR_TEST as u16;
const PREFLIGHT_REBOOT_SHUTDOWN: u16 = MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN as u16;
const RUN_PREARM_CHECKS: u16 = MavCmd::MAV_CMD_RUN_PREARM_CHECKS as u16;
const PREFLIGHT_CALIBRATION: u16 = MavCmd::MAV_CMD_PREFLIGHT_CALIBRATION as u16;
const ACCELCAL_VEHICLE_POS: u16 = MavCmd::MAV_CMD_ACCELCAL_VEHICLE_POS as u16;
// Superseded by REQUEST_MESSAGE 242; MAVProxy and QGC still send it.
#[allow(deprecated)]
const GET_HOME_POSITION: u16 = MavCmd::MAV_CMD_GET_HOME_POSITION as u16;

/// Longest SET_MESSAGE_INTERVAL taken, µs: what MESSAGE_INTERVAL's int32 can report back.
const INTERVAL_MAX_US: f64 = i32::MAX as f64;

/// `v` if it is a whole number in `lo..=hi`: parameters that carry integers (mode numbers,
/// message ids) are refused when they are not one, instead of cast (NaN and −1 to 0).
fn whole(v: f32, lo: f64, hi: f64) -> Option<f64> {
    let v = f64::from(v);
    (v.is_finite() && v.fract() == 0.0 && (lo..=hi).contains(&v)).then_some(v)
}

/// A message id parameter (24 bits in MAVLink 2).
fn message_id(v: f32) -> Option<u32> {
    whole(v, 0.0, f64::from((1u32 << 24) - 1)).map(|v| v as u32)
}

/// SET_MESSAGE_INTERVAL's param2 if it is one: −1 stops, 0 is the default rate, else an
/// interval of 1 µs to INTERVAL_MAX_US. NaN, infinities and absurd intervals are refused
/// (a cast reads them as the fastest rate).
fn interval_param(v: f32) -> Option<f32> {
    let ok = v == -1.0 || v == 0.0 || (v >= 1.0 && f64::from(v) <= INTERVAL_MAX_US);
    ok.then_some(v)
}

/// A command as both COMMAND_LONG and COMMAND_INT carry it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// MAV_CMD number.
    pub id: u16,
    /// param1…param7 (COMMAND_INT: x, y as numbers, z).
    pub params: [f32; 7],
    /// Addressed system.
    pub target_system: u8,
    /// Addressed component.
    pub target_component: u8,
    /// COMMAND_INT only: x and y exactly (degE7 for global frames; f32 params lose metres),
    /// and the frame.
    pub int: Option<(i32, i32, u8)>,
}

fn f32_at(p: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(p[at..at + 4].try_into().expect("4 bytes"))
}

impl Command {
    /// Decode COMMAND_LONG or COMMAND_INT from the raw payload (trimmed zeros read as 0).
    /// Both lay out seven 4-byte params (COMMAND_INT: param1-4, x, y, z) at 0..28, then
    /// command u16 at 28, target_system 30, target_component 31; byte 32 is COMMAND_INT's
    /// frame (COMMAND_LONG's confirmation).
    pub fn from_frame(f: &Frame) -> Command {
        let p = f.payload_padded(COMMAND_LONG_DATA::ENCODED_LEN.max(COMMAND_INT_DATA::ENCODED_LEN));
        let mut params = [0.0f32; 7];
        for (k, v) in params.iter_mut().enumerate() {
            *v = f32_at(&p, 4 * k);
        }
        let mut int = None;
        if f.msgid == COMMAND_INT_DATA::ID {
            // x (16..20) and y (20..24) are integers (degE7 or local units ×1e4); keep them
            // as numbers.
            let x = i32::from_le_bytes(p[16..20].try_into().expect("4 bytes"));
            let y = i32::from_le_bytes(p[20..24].try_into().expect("4 bytes"));
            params[4] = x as f32;
            params[5] = y as f32;
            int = Some((x, y, p[32]));
        }
        Command {
            id: u16::from_le_bytes([p[28], p[29]]),
            params,
            target_system: p[30],
            target_component: p[31],
            int,
        }
    }
}

/// COMMAND_ACK built raw: the command id may be one the dialect's MavCmd lacks. Layout:
/// command u16 at 0, result 2, progress 3, result_param2 i32 4..8, target_system 8,
/// target_component 9.
fn ack(command: u16, result: MavResult, to: (u8, u8)) -> Payload {
    let mut b = vec![0u8; COMMAND_ACK_DATA::ENCODED_LEN];
    b[0..2].copy_from_slice(&command.to_le_bytes());
    b[2] = result as u8;
    b[8] = to.0;
    b[9] = to.1;
    Payload {
        msgid: COMMAND_ACK_DATA::ID,
        bytes: b,
    }
}

impl Services {
    pub(super) fn on_command_frame(&mut self, now: Micros, link: usize, f: &Frame) {
        let c = Command::from_frame(f);
        if !self.for_us(Some(c.target_system), Some(c.target_component)) {
            self.links[link].counters.not_for_us += 1;
            return;
        }
        let result = self.command(now, link, &c);
        self.links[link].queue(ack(c.id, result, (f.sysid, f.compid)));
        // Replies that follow the ACK (REQUEST_MESSAGE and friends).
        if result == MavResult::MAV_RESULT_ACCEPTED {
            self.after_ack(now, link, &c);
        }
    }

    fn command(&mut self, now: Micros, link: usize, c: &Command) -> MavResult {
        use MavResult::*;
        let p = c.params;
        match c.id {
            ARM_DISARM => self.arm_disarm(p[0], p[1]),
            DO_SET_MODE => self.do_set_mode(p[0], p[1]),
            SET_MESSAGE_INTERVAL => {
                let stream = message_id(p[0]).and_then(telemetry::stream_of);
                match (stream, interval_param(p[1])) {
                    (Some(s), Some(interval)) => {
                        self.links[link]
                            .schedule
                            .set_interval_param(now, s, interval);
                        MAV_RESULT_ACCEPTED
                    }
                    _ => MAV_RESULT_DENIED,
                }
            }
            GET_MESSAGE_INTERVAL => match message_id(p[0]) {
                Some(_) => MAV_RESULT_ACCEPTED,
                None => MAV_RESULT_DENIED,
            },
            REQUEST_AUTOPILOT_CAPABILITIES => MAV_RESULT_ACCEPTED,
            REQUEST_MESSAGE => self.request_message(p[0], p[1]),
            GET_HOME_POSITION if self.home.is_none() => MAV_RESULT_FAILED,
            GET_HOME_POSITION => MAV_RESULT_ACCEPTED,
            DO_SET_HOME => self.do_set_home(c),
            DO_SET_MISSION_CURRENT => self.do_set_mission_current(p[0], p[1]),
            NAV_TAKEOFF => self.takeoff(p[6]),
            NAV_LAND => {
                self.set_mode(Mode::Land);
                MAV_RESULT_ACCEPTED
            }
            NAV_RETURN_TO_LAUNCH => self.return_to_launch(),
            DO_REPOSITION => self.do_reposition(now, c),
            CONDITION_YAW => self.condition_yaw(c),
            DO_CHANGE_SPEED => self.change_speed(c),
            DO_FENCE_ENABLE => self.do_fence_enable(p[0]),
            MISSION_START => self.mission_start(p[0], p[1]),
            DO_MOTOR_TEST => self.do_motor_test(now, &p),
            PREFLIGHT_REBOOT_SHUTDOWN => self.preflight_reboot(&p),
            RUN_PREARM_CHECKS => self.run_prearm_checks(),
            super::magcal::START => self.start_mag_cal(now, p),
            super::magcal::ACCEPT => self.accept_mag_cal(p),
            super::magcal::CANCEL => self.cancel_mag_cal(p),
            PREFLIGHT_CALIBRATION => self.preflight_calibration(now, link, p),
            ACCELCAL_VEHICLE_POS => self.accelcal_vehicle_pos(now, p[0]),
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }

    /// MAV_CMD_DO_SET_MODE: param1 carries MAV_MODE_FLAG_CUSTOM_MODE_ENABLED; param2 is the
    /// mode, an exact mode number (a cast would read −1 and NaN as 0, STABILIZE, and 2.9 as 2).
    fn do_set_mode(&mut self, flags: f32, mode: f32) -> MavResult {
        let flags = whole(flags, 0.0, 255.0).map(|f| MavModeFlag::from_bits_retain(f as u8));
        if flags.is_none_or(|f| !f.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)) {
            return MavResult::MAV_RESULT_DENIED;
        }
        let number = whole(mode, 0.0, f64::from(u32::MAX)).map(|n| n as u32);
        match number.map(Mode::try_from) {
            // ArduCopter's refusal of a mode it has but cannot fly now ("requires position").
            Some(Ok(m)) if !self.change_mode(m) => MavResult::MAV_RESULT_FAILED,
            Some(Ok(_)) => MavResult::MAV_RESULT_ACCEPTED,
            // ArduCopter's words ("Mode change to RTL failed: …", "No such mode 99"), whole
            // however long: the text goes out in chunks.
            _ => {
                let shown = number.map_or_else(|| mode.to_string(), |n| n.to_string());
                self.say(
                    MavSeverity::MAV_SEVERITY_WARNING,
                    &text::mode_refused(number, &shown),
                );
                MavResult::MAV_RESULT_DENIED
            }
        }
    }

    /// MAV_CMD_REQUEST_MESSAGE's verdict (the message itself follows the ACK).
    fn request_message(&self, msgid: f32, index: f32) -> MavResult {
        use MavResult::*;
        match message_id(msgid) {
            Some(AUTOPILOT_VERSION_DATA::ID) => MAV_RESULT_ACCEPTED,
            // param2: 0 every mode, else the 1-based index of one (past the last: DENIED).
            Some(AVAILABLE_MODES_ID) => {
                let n = text::modes().len() as f64;
                match whole(index, 0.0, n) {
                    Some(_) => MAV_RESULT_ACCEPTED,
                    None => MAV_RESULT_DENIED,
                }
            }
            Some(CURRENT_MODE_ID) => MAV_RESULT_ACCEPTED,
            // Known, but nothing to say yet (ArduPilot: FAILED, so a GCS asks again).
            Some(HOME_POSITION_DATA::ID) if self.home.is_none() => MAV_RESULT_FAILED,
            Some(GPS_GLOBAL_ORIGIN_DATA::ID) if self.vehicle.nav().origin().is_none() => {
                MAV_RESULT_FAILED
            }
            Some(id) if telemetry::can_build(id) => MAV_RESULT_ACCEPTED,
            _ => MAV_RESULT_UNSUPPORTED,
        }
    }

    fn after_ack(&mut self, now: Micros, link: usize, c: &Command) {
        // Only accepted commands get here, and those checked param1 as a message id.
        let msgid = message_id(c.params[0]).unwrap_or(0);
        match (c.id, msgid) {
            (REQUEST_AUTOPILOT_CAPABILITIES, _) | (REQUEST_MESSAGE, AUTOPILOT_VERSION_DATA::ID) => {
                let v = self.autopilot_version();
                self.reply(link, &v);
                // MAVProxy's `version` prints what comes back as text: the banner.
                self.tell_banner(link);
            }
            (REQUEST_MESSAGE, AVAILABLE_MODES_ID | CURRENT_MODE_ID) => {
                self.reply_modes(link, msgid, c.params[1] as u32);
            }
            (GET_MESSAGE_INTERVAL, _) => {
                let interval_us = match telemetry::stream_of(msgid) {
                    Some(s) => self.links[link]
                        .schedule
                        .interval(s)
                        .map_or(-1, |us| us.min(i32::MAX as u64) as i32),
                    None => 0,
                };
                self.reply(
                    link,
                    &MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                        interval_us,
                        message_id: msgid as u16,
                    }),
                );
            }
            (REQUEST_MESSAGE, id) => self.reply_message(now, link, id),
            (GET_HOME_POSITION, _) => self.reply_message(now, link, HOME_POSITION_DATA::ID),
            // The ACK is queued first: the shell sends it before it restarts.
            (PREFLIGHT_REBOOT_SHUTDOWN, _) => self.reboot_now(),
            _ => {}
        }
    }

    fn reply_message(&mut self, now: Micros, link: usize, msgid: u32) {
        let mut msgs = Vec::new();
        self.snapshot(now).build_message(msgid, &mut msgs);
        for m in &msgs {
            self.reply(link, m);
        }
    }

    /// MAV_CMD_DO_SET_HOME: param1 1 home here (needs a position), 0 home at the location
    /// given (COMMAND_LONG: param5/6 degrees, param7 m AMSL; COMMAND_INT: x/y degE7, z in its
    /// frame, AMSL or above the current home). Home set this way stays through arming.
    fn do_set_home(&mut self, c: &Command) -> MavResult {
        let p = c.params;
        match whole(p[0], 0.0, 1.0).map(|v| v == 1.0) {
            None => MavResult::MAV_RESULT_DENIED,
            Some(true) => match self.current_location() {
                Some(here) => {
                    self.set_home(here, true);
                    MavResult::MAV_RESULT_ACCEPTED
                }
                None => {
                    self.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        "Home not set: no position estimate yet",
                    );
                    MavResult::MAV_RESULT_FAILED
                }
            },
            Some(false) => {
                // The _INT frames are deprecated synonyms a GCS may still send.
                #[allow(deprecated)]
                const GLOBAL: [u8; 2] = [
                    MavFrame::MAV_FRAME_GLOBAL as u8,
                    MavFrame::MAV_FRAME_GLOBAL_INT as u8,
                ]; // AMSL
                #[allow(deprecated)]
                const RELATIVE: [u8; 2] = [
                    MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT as u8,
                    MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT as u8,
                ];
                let (lat, lon, alt) = match c.int {
                    None => (f64::from(p[4]), f64::from(p[5]), f64::from(p[6])),
                    Some((x, y, frame)) => {
                        let base = if GLOBAL.contains(&frame) {
                            0.0
                        } else if RELATIVE.contains(&frame) {
                            match self.home {
                                Some(h) => h.altitude_m,
                                None => return MavResult::MAV_RESULT_FAILED,
                            }
                        } else {
                            return MavResult::MAV_RESULT_DENIED;
                        };
                        (
                            f64::from(x) * 1e-7,
                            f64::from(y) * 1e-7,
                            base + f64::from(p[6]),
                        )
                    }
                };
                self.home_from_point(crate::nav::GeoPoint {
                    latitude_deg: lat,
                    longitude_deg: lon,
                    altitude_m: alt,
                })
            }
        }
    }

    pub(super) fn arm_disarm(&mut self, arm: f32, magic: f32) -> MavResult {
        let force = magic == FORCE_MAGIC;
        if arm == 0.0 {
            // As ArduCopter: a GCS may not stop the motors of a vehicle in the air unless it
            // says it means it (the force code): a stray or fuzzed disarm is a fall.
            if self.vehicle.is_armed() && !self.vehicle.is_landed() && !force {
                self.say(
                    MavSeverity::MAV_SEVERITY_CRITICAL,
                    "Disarm refused: not landed (param2 21196 forces it)",
                );
                return MavResult::MAV_RESULT_FAILED;
            }
            self.vehicle.disarm();
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if arm != 1.0 {
            // ArduPilot reads only 0 and 1.
            return MavResult::MAV_RESULT_UNSUPPORTED;
        }
        if self.failsafe.sensors_lost && !force {
            self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "PreArm: no sensor data");
            return MavResult::MAV_RESULT_FAILED;
        }
        if let Some(why) = self.services_prearm().into_iter().next().filter(|_| !force) {
            self.say(
                MavSeverity::MAV_SEVERITY_CRITICAL,
                &format!("PreArm: {why}"),
            );
            return MavResult::MAV_RESULT_FAILED;
        }
        match self.vehicle.arm(force) {
            Ok(()) => {
                self.home_at_arming();
                // A home the GCS locked is RTL's too, not the arming point.
                self.home_to_vehicle();
                MavResult::MAV_RESULT_ACCEPTED
            }
            // ArduCopter's wording ("PreArm: Need 3D Fix"), CRITICAL so every GCS shows it,
            // once per refused attempt; the ACK says FAILED as ArduCopter's does.
            Err(e) => {
                self.say(MavSeverity::MAV_SEVERITY_CRITICAL, &format!("PreArm: {e}"));
                MavResult::MAV_RESULT_FAILED
            }
        }
    }

    fn takeoff(&mut self, altitude: f32) -> MavResult {
        use crate::params::Id;
        let options = self.vehicle.params().get(Id::GuidOptions) as u32;
        let collective = options & crate::vehicle::GUID_OPTION_THRUST != 0;
        if !self.vehicle.is_armed() || !self.vehicle.mode().is_guided() || collective {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Takeoff needs GUIDED, armed, thrust as climb rate",
            );
            return MavResult::MAV_RESULT_DENIED;
        }
        if !(altitude > 0.0 && altitude <= TAKEOFF_MAX_M) {
            return MavResult::MAV_RESULT_DENIED;
        }
        // The altitude is above home (from the estimate); heights are up, home is NED.
        let height = f64::from(altitude) - self.home_down();
        if !self.vehicle.takeoff(height) {
            return MavResult::MAV_RESULT_DENIED;
        }
        self.takeoff = Some(super::Takeoff { height });
        MavResult::MAV_RESULT_ACCEPTED
    }

    // PARAM_FLOAT is deprecated in favour of the C-cast bit, but older clients read it.
    #[allow(deprecated)]
    fn autopilot_version(&self) -> MavMessage {
        use MavProtocolCapability as C;
        let caps = C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT
            // Fence and rally lists over the mission protocol (QGC's Plan view asks for these).
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
            | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | C::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST;
        // The git hash's 8 characters as bytes, as ArduPilot fills it (zeros without git).
        let mut custom = [0u8; 8];
        let hash = text::git_hash().as_bytes();
        custom[..hash.len().min(8)].copy_from_slice(&hash[..hash.len().min(8)]);
        let version = sw_version();
        MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
            capabilities: caps,
            flight_sw_version: version,
            // The MAVLink services are built with the core, from the same commit; there is no
            // RTOS under them (os_sw_version 0).
            middleware_sw_version: version,
            os_sw_version: 0,
            board_version: 0,
            flight_custom_version: custom,
            middleware_custom_version: custom,
            os_custom_version: [0; 8],
            // No USB hardware: no vendor or product id, as ArduPilot's SITL.
            vendor_id: 0,
            product_id: 0,
            uid: uid(self.sysid),
            ..Default::default()
        })
    }
}

/// The workspace version as ArduPilot encodes it: major, minor, patch and the
/// FIRMWARE_VERSION_TYPE in the low byte (a Cargo pre-release "alpha…", "beta…", "rc…" is
/// that type, "dev…" or any other pre-release DEV, none OFFICIAL).
pub fn sw_version() -> u32 {
    let v = |s: &str| s.parse::<u32>().unwrap_or(0).min(255);
    let pre = env!("CARGO_PKG_VERSION_PRE");
    let kind = if pre.is_empty() {
        FirmwareVersionType::FIRMWARE_VERSION_TYPE_OFFICIAL
    } else if pre.starts_with("alpha") {
        FirmwareVersionType::FIRMWARE_VERSION_TYPE_ALPHA
    } else if pre.starts_with("beta") {
        FirmwareVersionType::FIRMWARE_VERSION_TYPE_BETA
    } else if pre.starts_with("rc") {
        FirmwareVersionType::FIRMWARE_VERSION_TYPE_RC
    } else {
        FirmwareVersionType::FIRMWARE_VERSION_TYPE_DEV
    };
    (v(env!("CARGO_PKG_VERSION_MAJOR")) << 24)
        | (v(env!("CARGO_PKG_VERSION_MINOR")) << 16)
        | (v(env!("CARGO_PKG_VERSION_PATCH")) << 8)
        | kind as u32
}

/// A stable id for this vehicle: "KSTRL" and the system id (there is no board serial).
fn uid(sysid: u8) -> u64 {
    u64::from_be_bytes([b'K', b'S', b'T', b'R', b'L', 0, 0, sysid])
}
