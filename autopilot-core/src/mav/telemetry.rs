//! Telemetry streams: what each stream message says, its default rate, ArduPilot's legacy stream
//! groups (REQUEST_DATA_STREAM), and the per-link schedule stepped on vehicle time.

use super::navtelem::{self, GpsView};
use crate::estimator::Health;
use crate::nav::{GeoPoint, NavFilter};
use crate::{Axis, Micros, Mode, SensorInputs, Status};
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;
use nalgebra::Vector3;

/// ArduPilot's stream groups, in the order of its per-link `SRn_*` rate parameters
/// (`GCS_MAVLINK::streams`; members as in its GCS_MAVLink_Parameters.cpp where Kestrel builds
/// the message).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StreamGroup {
    /// RAW_SENS: HIGHRES_IMU.
    RawSens,
    /// EXT_STAT: SYS_STATUS, EXTENDED_SYS_STATE, GPS_RAW_INT, MISSION_CURRENT, FENCE_STATUS.
    ExtStat,
    /// RC_CHAN: SERVO_OUTPUT_RAW, RC_CHANNELS.
    RcChan,
    /// RAW_CTRL: no messages (none in ArduCopter either).
    RawCtrl,
    /// POSITION: GLOBAL_POSITION_INT, LOCAL_POSITION_NED.
    Position,
    /// EXTRA1: ATTITUDE.
    Extra1,
    /// EXTRA2: VFR_HUD.
    Extra2,
    /// EXTRA3: BATTERY_STATUS, SYSTEM_TIME, EKF_STATUS_REPORT.
    Extra3,
    /// PARAMS: no messages here (a parameter download runs at the link's budget).
    Params,
    /// ADSB: no messages (no ADS-B receiver).
    Adsb,
}

/// Number of stream groups (rate parameters per link).
pub const GROUPS: usize = 10;

impl StreamGroup {
    /// Every group, in parameter order.
    pub const ALL: [StreamGroup; GROUPS] = [
        StreamGroup::RawSens,
        StreamGroup::ExtStat,
        StreamGroup::RcChan,
        StreamGroup::RawCtrl,
        StreamGroup::Position,
        StreamGroup::Extra1,
        StreamGroup::Extra2,
        StreamGroup::Extra3,
        StreamGroup::Params,
        StreamGroup::Adsb,
    ];

    /// The parameter name after `SRn_`.
    pub fn suffix(self) -> &'static str {
        match self {
            StreamGroup::RawSens => "RAW_SENS",
            StreamGroup::ExtStat => "EXT_STAT",
            StreamGroup::RcChan => "RC_CHAN",
            StreamGroup::RawCtrl => "RAW_CTRL",
            StreamGroup::Position => "POSITION",
            StreamGroup::Extra1 => "EXTRA1",
            StreamGroup::Extra2 => "EXTRA2",
            StreamGroup::Extra3 => "EXTRA3",
            StreamGroup::Params => "PARAMS",
            StreamGroup::Adsb => "ADSB",
        }
    }

    /// Rate at boot, Hz: Kestrel's rates from before they were parameters (ArduCopter's own
    /// defaults are all 0 and wait for the GCS's REQUEST_DATA_STREAM; scripts here expect
    /// telemetry without asking). EXT_STAT takes GPS_RAW_INT's 2 Hz, so SYS_STATUS and
    /// EXTENDED_SYS_STATE now also come at 2 Hz.
    pub fn default_hz(self) -> f64 {
        match self {
            StreamGroup::ExtStat | StreamGroup::RcChan => 2.0,
            StreamGroup::Position | StreamGroup::Extra2 => 4.0,
            StreamGroup::Extra1 => 10.0,
            StreamGroup::Extra3 => 1.0,
            StreamGroup::RawSens
            | StreamGroup::RawCtrl
            | StreamGroup::Params
            | StreamGroup::Adsb => 0.0,
        }
    }

    /// The group of a REQUEST_DATA_STREAM stream id (MAV_DATA_STREAM); None for ALL (0) and
    /// ids that name no group.
    // MAV_DATA_STREAM is deprecated for MESSAGE_INTERVAL; REQUEST_DATA_STREAM still uses it.
    #[allow(deprecated)]
    pub fn of_data_stream(id: u8) -> Option<StreamGroup> {
        use MavDataStream as D;
        const BY_STREAM: [(MavDataStream, StreamGroup); 8] = [
            (D::MAV_DATA_STREAM_RAW_SENSORS, StreamGroup::RawSens),
            (D::MAV_DATA_STREAM_EXTENDED_STATUS, StreamGroup::ExtStat),
            (D::MAV_DATA_STREAM_RC_CHANNELS, StreamGroup::RcChan),
            (D::MAV_DATA_STREAM_RAW_CONTROLLER, StreamGroup::RawCtrl),
            (D::MAV_DATA_STREAM_POSITION, StreamGroup::Position),
            (D::MAV_DATA_STREAM_EXTRA1, StreamGroup::Extra1),
            (D::MAV_DATA_STREAM_EXTRA2, StreamGroup::Extra2),
            (D::MAV_DATA_STREAM_EXTRA3, StreamGroup::Extra3),
        ];
        BY_STREAM
            .iter()
            .find(|(stream, _)| *stream as u32 == u32::from(id))
            .map(|&(_, group)| group)
    }
}

/// Where a stream's rate comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// Its group's rate on the link (`SRn_*`, REQUEST_DATA_STREAM).
    Group(StreamGroup),
    /// Its own rate, Hz (0: off), changed only by SET_MESSAGE_INTERVAL: messages ArduPilot
    /// streams in no group (HOME_POSITION, ATTITUDE_QUATERNION, ATTITUDE_TARGET), or only for
    /// the axes of GCS_PID_MASK, which Kestrel lacks (PID_TUNING).
    Own(f64),
}

/// One telemetry stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamDef {
    /// The message id (SET_MESSAGE_INTERVAL's param1).
    pub msgid: u32,
    /// Where its rate comes from until SET_MESSAGE_INTERVAL sets it.
    pub rate: Rate,
}

const fn grouped(msgid: u32, group: StreamGroup) -> StreamDef {
    StreamDef {
        msgid,
        rate: Rate::Group(group),
    }
}

const fn own(msgid: u32, hz: f64) -> StreamDef {
    StreamDef {
        msgid,
        rate: Rate::Own(hz),
    }
}

/// Every stream, in the order a byte-limited link serves them (most useful first).
pub const STREAMS: &[StreamDef] = &[
    grouped(SYS_STATUS_DATA::ID, StreamGroup::ExtStat),
    grouped(EXTENDED_SYS_STATE_DATA::ID, StreamGroup::ExtStat),
    grouped(GPS_RAW_INT_DATA::ID, StreamGroup::ExtStat),
    // ArduPilot's EXTENDED_STATUS group carries MISSION_CURRENT (MSG_CURRENT_WAYPOINT).
    grouped(MISSION_CURRENT_DATA::ID, StreamGroup::ExtStat),
    // As ArduCopter's EXTENDED_STATUS, sent only while a position mode flies a target.
    grouped(NAV_CONTROLLER_OUTPUT_DATA::ID, StreamGroup::ExtStat),
    grouped(POSITION_TARGET_GLOBAL_INT_DATA::ID, StreamGroup::ExtStat),
    // ArduPilot's EXTENDED_STATUS carries FENCE_STATUS, sent only while a fence is enabled.
    grouped(FENCE_STATUS_DATA::ID, StreamGroup::ExtStat),
    grouped(ATTITUDE_DATA::ID, StreamGroup::Extra1),
    own(ATTITUDE_QUATERNION_DATA::ID, 0.0),
    own(ATTITUDE_TARGET_DATA::ID, 0.0),
    grouped(GLOBAL_POSITION_INT_DATA::ID, StreamGroup::Position),
    grouped(LOCAL_POSITION_NED_DATA::ID, StreamGroup::Position),
    grouped(VFR_HUD_DATA::ID, StreamGroup::Extra2),
    grouped(SERVO_OUTPUT_RAW_DATA::ID, StreamGroup::RcChan),
    // ArduCopter's RC_CHANNELS group (its RC_CHANNELS_RAW goes to MAVLink 1 links only).
    grouped(RC_CHANNELS_DATA::ID, StreamGroup::RcChan),
    // Not in an ArduCopter group: by SET_MESSAGE_INTERVAL or REQUEST_MESSAGE.
    own(RC_CHANNELS_SCALED_DATA::ID, 0.0),
    grouped(BATTERY_STATUS_DATA::ID, StreamGroup::Extra3),
    grouped(SYSTEM_TIME_DATA::ID, StreamGroup::Extra3),
    grouped(EKF_STATUS_REPORT_DATA::ID, StreamGroup::Extra3),
    own(HOME_POSITION_DATA::ID, 0.2),
    grouped(HIGHRES_IMU_DATA::ID, StreamGroup::RawSens),
    // Three messages, one per axis.
    own(PID_TUNING_DATA::ID, 0.0),
    // ArduCopter's EXTRA3 carries the compass calibration's, sent only while one runs or has
    // a result (`mav/magcal.rs`).
    grouped(MAG_CAL_PROGRESS_DATA::ID, StreamGroup::Extra3),
    grouped(MAG_CAL_REPORT_DATA::ID, StreamGroup::Extra3),
];

/// The stream of a message id.
pub fn stream_of(msgid: u32) -> Option<usize> {
    STREAMS.iter().position(|s| s.msgid == msgid)
}

/// The streams of a group.
pub fn members(group: StreamGroup) -> impl Iterator<Item = usize> {
    STREAMS
        .iter()
        .enumerate()
        .filter(move |(_, s)| s.rate == Rate::Group(group))
        .map(|(i, _)| i)
}

/// Rates of every group, Hz, in [`StreamGroup::ALL`] order.
pub type GroupRates = [f64; GROUPS];

/// The boot rates of every group.
pub fn default_rates() -> GroupRates {
    StreamGroup::ALL.map(StreamGroup::default_hz)
}

/// One link's stream rates and due times, on vehicle time.
#[derive(Debug, Clone)]
pub struct Schedule {
    interval_us: Vec<Option<u64>>,
    next_due: Vec<u64>,
    /// Each group's rate on this link now, Hz.
    group_hz: GroupRates,
    /// The configured (`SRn_*`) rates last applied: only a change is applied again, so a
    /// REQUEST_DATA_STREAM holds until the parameter itself changes.
    configured: GroupRates,
}

impl Default for Schedule {
    fn default() -> Self {
        let rates = default_rates();
        let mut s = Schedule {
            interval_us: vec![None; STREAMS.len()],
            next_due: vec![0; STREAMS.len()],
            group_hz: rates,
            configured: rates,
        };
        for k in 0..STREAMS.len() {
            s.interval_us[k] = s.default_interval(k);
        }
        s
    }
}

fn interval_of_hz(hz: f64) -> Option<u64> {
    (hz > 0.0).then(|| (1e6 / hz).round().max(1.0) as u64)
}

impl Schedule {
    /// The interval of a stream (None: off).
    pub fn interval(&self, stream: usize) -> Option<u64> {
        self.interval_us[stream]
    }

    /// A group's rate on this link now, Hz.
    pub fn group_rate(&self, group: StreamGroup) -> f64 {
        self.group_hz[group as usize]
    }

    /// A stream's interval from its group's rate now, or its own default.
    fn default_interval(&self, stream: usize) -> Option<u64> {
        match STREAMS[stream].rate {
            Rate::Group(g) => interval_of_hz(self.group_hz[g as usize]),
            Rate::Own(hz) => interval_of_hz(hz),
        }
    }

    /// Set a stream's interval (None: off), due one interval from `now`.
    pub fn set_interval(&mut self, now: Micros, stream: usize, interval_us: Option<u64>) {
        self.interval_us[stream] = interval_us;
        self.next_due[stream] = now.0 + interval_us.unwrap_or(0);
    }

    /// SET_MESSAGE_INTERVAL's param2: 0 the default (the group's rate on this link), −1 off,
    /// otherwise µs.
    pub fn set_interval_param(&mut self, now: Micros, stream: usize, param: f32) {
        let interval = if param == 0.0 {
            self.default_interval(stream)
        } else if param < 0.0 {
            None
        } else {
            Some(param.round().max(1.0) as u64)
        };
        self.set_interval(now, stream, interval);
    }

    /// Set a group's rate and every member's interval to it (0 stops them); the latest of
    /// this and SET_MESSAGE_INTERVAL wins, as in ArduPilot.
    pub fn set_group_rate(&mut self, now: Micros, group: StreamGroup, hz: f64) {
        self.group_hz[group as usize] = hz;
        for s in members(group) {
            self.set_interval(now, s, interval_of_hz(hz));
        }
    }

    /// REQUEST_DATA_STREAM as ArduPilot takes it: start_stop 1 sets the group (0, ALL: every
    /// group but PARAMS) to the rate, 0 stops it, other values and unknown ids do nothing. It
    /// lasts until the link's `SRn_*` parameter changes or the next start: ArduCopter does not
    /// save it (persist_streamrates is Plane's only).
    #[allow(deprecated)]
    pub fn request_data_stream(&mut self, now: Micros, stream_id: u8, start_stop: u8, hz: u16) {
        let hz = match start_stop {
            0 => 0.0,
            1 => f64::from(hz),
            _ => return,
        };
        if stream_id == MavDataStream::MAV_DATA_STREAM_ALL as u8 {
            for g in StreamGroup::ALL {
                if g != StreamGroup::Params {
                    self.set_group_rate(now, g, hz);
                }
            }
        } else if let Some(g) = StreamGroup::of_data_stream(stream_id) {
            self.set_group_rate(now, g, hz);
        }
    }

    /// Apply the link's configured (`SRn_*`) rates: each group whose parameter changed since
    /// the last call takes the new rate at once.
    pub fn configure(&mut self, now: Micros, rates: &GroupRates) {
        for g in StreamGroup::ALL {
            let k = g as usize;
            if rates[k] != self.configured[k] {
                self.configured[k] = rates[k];
                self.set_group_rate(now, g, rates[k]);
            }
        }
    }

    /// Whether a stream is due at `now`.
    pub fn is_due(&self, now: Micros, stream: usize) -> bool {
        self.interval_us[stream].is_some() && now.0 >= self.next_due[stream]
    }

    /// Mark a stream sent at `now`. The due time advances by whole intervals so the average
    /// rate is exact on vehicle time; after a long stall it restarts from now.
    pub fn sent(&mut self, now: Micros, stream: usize) {
        if let Some(iv) = self.interval_us[stream] {
            let next = self.next_due[stream] + iv;
            self.next_due[stream] = if next <= now.0 { now.0 + iv } else { next };
        }
    }
}

/// Battery state from the plant, when it reports one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Power {
    /// Terminal voltage, V.
    pub voltage: f64,
    /// Current, A.
    pub current: f64,
}

/// BATTERY_STATUS as ArduPilot fills it for a monitor without cell voltages: the pack's
/// voltage in `voltages[0]` (in 65 534 mV pieces over the next cells past that), UINT16_MAX in
/// the rest; mAh and hJ consumed; remaining −1 without BATT_CAPACITY; time remaining 0
/// (unknown to an analog monitor); the charge state from the failsafe level; no fault bits
/// (an analog monitor knows of none).
fn battery_status(b: &super::battery::Reading) -> MavMessage {
    use super::battery::Level;
    let mut voltages = [u16::MAX; 10];
    let mut mv = (b.voltage * 1000.0).round().max(0.0);
    for cell in &mut voltages {
        if mv < 1.0 {
            break;
        }
        *cell = mv.min(65_534.0) as u16;
        mv -= 65_534.0;
    }
    MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
        current_consumed: b.consumed_mah.round() as i32,
        energy_consumed: (b.consumed_wh * 36.0).round() as i32,
        temperature: i16::MAX,
        voltages,
        current_battery: (b.current * 100.0).clamp(-f64::from(i16::MAX), f64::from(i16::MAX))
            as i16,
        battery_remaining: b.remaining_pct.map_or(-1, |p| p as i8),
        battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_UNKNOWN,
        mavtype: MavBatteryType::MAV_BATTERY_TYPE_UNKNOWN,
        time_remaining: 0,
        charge_state: match b.level {
            Level::None => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
            Level::Low => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW,
            Level::Critical => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL,
        },
        // Explicitly empty: the dialect's Default for a bitmask is its first flag, which is
        // how DEEP_DISCHARGE went out on a full pack.
        fault_bitmask: MavBatteryFault::empty(),
        ..Default::default()
    })
}

/// The last setpoint received by SET_ATTITUDE_TARGET, echoed by ATTITUDE_TARGET.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TargetEcho {
    /// The type_mask as received.
    pub type_mask: u8,
    /// Body rates as received, rad/s.
    pub body_rates: [f32; 3],
    /// Thrust as received.
    pub thrust: f32,
}

/// Everything the stream messages are built from.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Vehicle time.
    pub now: Micros,
    /// The core's status of the last step.
    pub status: &'a Status,
    /// Mode and armed state now.
    pub mode: Mode,
    /// Armed now.
    pub armed: bool,
    /// The last step's sensor samples.
    pub sensors: &'a SensorInputs,
    /// The navigation filter: every position and velocity reported.
    pub nav: &'a NavFilter,
    /// The GPS receiver as the services saw it (ever reported, age of its epoch).
    pub gps: GpsView,
    /// The battery monitor's reading, once the plant reported a battery.
    pub battery: Option<super::battery::Reading>,
    /// The plant is silent: sensors unhealthy.
    pub sensors_lost: bool,
    /// Unix time at boot, µs: from the GPS once it has a fix, else from a GCS's SYSTEM_TIME.
    pub unix_at_boot_us: Option<u64>,
    /// The attitude-target echo.
    pub target: TargetEcho,
    /// Home (None until set: at arming, at the first position, or by DO_SET_HOME).
    pub home: Option<GeoPoint>,
    /// Down (m, NED about the filter's datum) of what relative altitudes are measured from:
    /// home's, or before home is set the take-off point's, else the datum's own 0.
    pub home_down: f64,
    /// Frames dropped by the links (framing, signing, queues), for SYS_STATUS.
    pub link_errors: u64,
    /// The flight loop's busy share, permille (SYS_STATUS.load).
    pub load_permille: u16,
    /// MISSION_CURRENT as the mission store has it: seq, total, mission_state, mission_mode.
    pub mission_current: (u16, u16, MissionState, u8),
    /// The plan ids of MISSION, FENCE and RALLY (MISSION_CURRENT's mission_id, fence_id,
    /// rally_points_id).
    pub plan_ids: [u32; 3],
    /// The geofence: SYS_STATUS's geofence bits and FENCE_STATUS.
    pub fence: super::geofence::Report,
    /// SYS_STATUS's pre-arm bit: (enabled, healthy); present always (`mav::setup`).
    pub prearm: (bool, bool),
    /// The compass calibration: MAG_CAL_PROGRESS and MAG_CAL_REPORT.
    pub magcal: &'a super::magcal::MagCal,
    /// The pilot's channels for RC_CHANNELS and RC_CHANNELS_SCALED.
    pub rc: super::radio::RcView,
}

fn ms(now: Micros) -> u32 {
    (now.0 / 1000) as u32
}

/// Latitude, longitude (degE7) and altitude (mm AMSL) of a local NED position: zeros until
/// the filter has an origin (as ArduPilot sends before it has a position).
fn global(nav: &NavFilter, p: &Vector3<f64>) -> (i32, i32, i32) {
    nav.origin().map_or((0, 0, 0), |o| o.offset(p).to_mavlink())
}

/// `v × scale` into an i16 field, saturating (NaN reads 0).
fn i16_of(v: f64, scale: f64) -> i16 {
    (v * scale).round() as i16
}

/// The NAMED_VALUE_FLOAT names of a loop-statistics window, in the order sent, after
/// ArduPilot's PM log fields where it has one: loops, overruns (NLon), longest and mean period
/// (µs), jitter p50, p99 and max (|period − nominal|, µs), and the window's load (permille).
pub const LOOP_VALUES: [&str; 8] = [
    "PM_NLoop", "PM_NLon", "PM_MaxT", "PM_MeanT", "PM_J50", "PM_J99", "PM_JMax", "PM_Load",
];

/// A loop-statistics window as NAMED_VALUE_FLOATs (names: [`LOOP_VALUES`]). MAVLink has no
/// message for loop timing (ArduPilot keeps it in its PM log message and says it only as a
/// STATUSTEXT under SCHED_DEBUG); NAMED_VALUE_FLOAT carries each figure as a number a GCS
/// graphs and a script reads without parsing text, and keeps the message list quiet.
pub fn loop_values(now: Micros, w: &crate::loop_stats::LoopWindow) -> Vec<MavMessage> {
    let values = [
        f64::from(w.loops),
        f64::from(w.overruns),
        w.max_period_us as f64,
        w.mean_period_us,
        w.jitter_p50_us as f64,
        w.jitter_p99_us as f64,
        w.jitter_max_us as f64,
        (w.load * 1000.0).round(),
    ];
    LOOP_VALUES
        .iter()
        .zip(values)
        .map(|(name, value)| {
            let mut n = [0u8; 10];
            n[..name.len()].copy_from_slice(name.as_bytes());
            MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
                time_boot_ms: ms(now),
                value: value as f32,
                name: n.into(),
            })
        })
        .collect()
}

/// The message ids [`Snapshot::build_message`] answers besides the streams (REQUEST_MESSAGE).
pub const ON_REQUEST: &[u32] = &[GPS_GLOBAL_ORIGIN_DATA::ID];

/// Whether REQUEST_MESSAGE can be answered for `msgid`.
pub fn can_build(msgid: u32) -> bool {
    stream_of(msgid).is_some() || ON_REQUEST.contains(&msgid)
}

impl Snapshot<'_> {
    fn euler(&self) -> (f64, f64, f64) {
        self.status.attitude.euler_angles()
    }

    fn rates(&self) -> Vector3<f64> {
        self.sensors.gyro.unwrap_or_else(Vector3::zeros)
    }

    /// The estimate's position and velocity, NED about the filter's origin (never the
    /// simulator's truth).
    fn position(&self) -> (Vector3<f64>, Vector3<f64>) {
        let s = self.nav.solution();
        (s.position_ned, s.velocity_ned)
    }

    /// Heading of the estimate, rad (the attitude the vehicle reports).
    fn heading(&self) -> f64 {
        self.nav.solution().attitude.euler_angles().2
    }

    /// SYS_STATUS sensor bits: present, and healthy from the estimator and the plant link.
    fn sensor_bits(&self) -> (MavSysStatusSensor, MavSysStatusSensor) {
        use MavSysStatusSensor as S;
        let gyro = S::MAV_SYS_STATUS_SENSOR_3D_GYRO;
        let accel = S::MAV_SYS_STATUS_SENSOR_3D_ACCEL;
        let mag = S::MAV_SYS_STATUS_SENSOR_3D_MAG;
        let baro = S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE;
        let gps = S::MAV_SYS_STATUS_SENSOR_GPS;
        let ahrs = S::MAV_SYS_STATUS_AHRS;
        let battery = S::MAV_SYS_STATUS_SENSOR_BATTERY;
        // The control loops: present and healthy whenever the core runs.
        let loops = S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
            | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION
            | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
            | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
        let mut present = gyro | accel | mag | baro | loops | ahrs | battery;
        if self.gps.seen {
            present |= gps;
        }
        let h: Health = self.status.health;
        let attitude_ok = h.ok() && self.nav.solution().flags.attitude;
        let s = self.sensors;
        // The geofence as ArduPilot reports it: present when a fence exists, healthy unless
        // breached (no fence is "healthy", so MAVProxy's fence view says no fence rather than a
        // breach); enabled is [`Snapshot::sys_status`]'s.
        let fence = S::MAV_SYS_STATUS_GEOFENCE;
        if self.fence.present {
            present |= fence;
        }
        let mut healthy = loops;
        if !self.fence.breached {
            healthy |= fence;
        }
        // ArduPilot's pre-arm bit: always present, healthy when armed or the checks pass.
        let prearm = S::MAV_SYS_STATUS_PREARM_CHECK;
        present |= prearm;
        if self.prearm.1 {
            healthy |= prearm;
        }
        if !self.sensors_lost {
            for (ok, bit) in [
                (h.gyro, gyro),
                (h.accel, accel),
                (h.mag, mag),
                (s.baro_pressure_pa.is_some(), baro),
                (attitude_ok, ahrs),
                (
                    navtelem::live_fix(self.sensors.gps.as_ref(), self.gps, self.now).is_some(),
                    gps,
                ),
                // Healthy while reporting and not in failsafe (ArduPilot's has_failsafed).
                (
                    self.battery
                        .is_some_and(|b| b.level == super::battery::Level::None),
                    battery,
                ),
            ] {
                if ok {
                    healthy |= bit;
                }
            }
        }
        (present, healthy)
    }

    /// The messages of one stream (PID_TUNING gives one per axis).
    pub fn build(&self, stream: usize, out: &mut Vec<MavMessage>) {
        self.build_message(STREAMS[stream].msgid, out);
    }

    /// The messages for one message id: a stream's, or one of [`ON_REQUEST`]. Nothing for a
    /// position that is not known yet (HOME_POSITION before home, GPS_GLOBAL_ORIGIN before
    /// the origin), as ArduPilot.
    pub fn build_message(&self, msgid: u32, out: &mut Vec<MavMessage>) {
        let now = self.now;
        match msgid {
            SYS_STATUS_DATA::ID => out.push(self.sys_status()),
            MISSION_CURRENT_DATA::ID => {
                let (seq, total, mission_state, mission_mode) = self.mission_current;
                let [mission_id, fence_id, rally_points_id] = self.plan_ids;
                out.push(MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                    seq,
                    total,
                    mission_state,
                    mission_mode,
                    mission_id,
                    fence_id,
                    rally_points_id,
                }))
            }
            EXTENDED_SYS_STATE_DATA::ID => out.push(self.extended_sys_state()),
            ATTITUDE_DATA::ID => out.push(self.attitude()),
            ATTITUDE_QUATERNION_DATA::ID => out.push(self.attitude_quaternion()),
            ATTITUDE_TARGET_DATA::ID => out.push(self.attitude_target()),
            GPS_RAW_INT_DATA::ID => out.push(navtelem::gps_raw_int(
                self.sensors.gps.as_ref(),
                self.gps,
                now,
            )),
            EKF_STATUS_REPORT_DATA::ID => {
                out.push(navtelem::ekf_status_report(self.nav.solution()))
            }
            GPS_GLOBAL_ORIGIN_DATA::ID => out.extend(navtelem::gps_global_origin(self.nav, now)),
            GLOBAL_POSITION_INT_DATA::ID => out.push(self.global_position_int()),
            LOCAL_POSITION_NED_DATA::ID => out.push(self.local_position_ned()),
            VFR_HUD_DATA::ID => out.push(self.vfr_hud()),
            SERVO_OUTPUT_RAW_DATA::ID => out.push(self.servo_output_raw()),
            BATTERY_STATUS_DATA::ID => out.extend(self.battery.as_ref().map(battery_status)),
            SYSTEM_TIME_DATA::ID => out.push(self.system_time()),
            HOME_POSITION_DATA::ID => out.extend(self.home_position()),
            HIGHRES_IMU_DATA::ID => out.push(self.highres_imu()),
            PID_TUNING_DATA::ID => out.extend(self.pid_tuning()),
            NAV_CONTROLLER_OUTPUT_DATA::ID => out.extend(self.nav_controller_output()),
            POSITION_TARGET_GLOBAL_INT_DATA::ID => out.extend(self.position_target_global_int()),
            FENCE_STATUS_DATA::ID => {
                out.extend(self.fence.status.map(|s| s.message()));
            }
            MAG_CAL_PROGRESS_DATA::ID => out.extend(self.magcal.progress()),
            MAG_CAL_REPORT_DATA::ID => out.extend(self.magcal.report()),
            RC_CHANNELS_DATA::ID => out.push(super::radio::rc_channels(ms(now), &self.rc)),
            RC_CHANNELS_SCALED_DATA::ID => {
                out.push(super::radio::rc_channels_scaled(ms(now), &self.rc))
            }
            other => unreachable!("stream table has no builder for message {other}"),
        }
    }

    fn sys_status(&self) -> MavMessage {
        let (present, healthy) = self.sensor_bits();
        let (mv, ca, pct) = self.battery.map_or((u16::MAX, -1, -1), |b| {
            (
                (b.voltage * 1000.0).round() as u16,
                (b.current * 100.0) as i16,
                b.remaining_pct.map_or(-1, |p| p as i8),
            )
        });
        let mut enabled = if self.fence.enabled {
            present
        } else {
            present - MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE
        };
        // The pre-arm bit is enabled when any check is (ARMING_CHECK not 0).
        if !self.prearm.0 {
            enabled -= MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
        }
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: present,
            // Everything present is enabled but a fence that is off or only reports, and the
            // pre-arm bit with ARMING_CHECK 0.
            onboard_control_sensors_enabled: enabled,
            onboard_control_sensors_health: healthy,
            voltage_battery: mv,
            current_battery: ca,
            battery_remaining: pct,
            errors_comm: self.link_errors.min(u16::MAX as u64) as u16,
            // ArduPilot's scheduler load_average × 1000: the loop's busy share.
            load: self.load_permille,
            ..Default::default()
        })
    }

    fn extended_sys_state(&self) -> MavMessage {
        MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
            landed_state: match (self.armed, self.mode) {
                (false, _) => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                (true, Mode::Land) => MavLandedState::MAV_LANDED_STATE_LANDING,
                (true, _) => MavLandedState::MAV_LANDED_STATE_IN_AIR,
            },
        })
    }

    fn attitude(&self) -> MavMessage {
        let (roll, pitch, yaw) = self.euler();
        let w = self.rates();
        MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: ms(self.now),
            roll: roll as f32,
            pitch: pitch as f32,
            yaw: yaw as f32,
            rollspeed: w.x as f32,
            pitchspeed: w.y as f32,
            yawspeed: w.z as f32,
        })
    }

    fn attitude_quaternion(&self) -> MavMessage {
        let q = self.status.attitude.quaternion();
        let w = self.rates();
        MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: ms(self.now),
            q1: q.w as f32,
            q2: q.i as f32,
            q3: q.j as f32,
            q4: q.k as f32,
            rollspeed: w.x as f32,
            pitchspeed: w.y as f32,
            yawspeed: w.z as f32,
            repr_offset_q: [1.0, 0.0, 0.0, 0.0],
        })
    }

    fn attitude_target(&self) -> MavMessage {
        let q = self.status.attitude_target.quaternion();
        MavMessage::ATTITUDE_TARGET(ATTITUDE_TARGET_DATA {
            time_boot_ms: ms(self.now),
            q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            body_roll_rate: self.target.body_rates[0],
            body_pitch_rate: self.target.body_rates[1],
            body_yaw_rate: self.target.body_rates[2],
            thrust: self.target.thrust,
            type_mask: AttitudeTargetTypemask::from_bits_retain(self.target.type_mask),
        })
    }

    fn global_position_int(&self) -> MavMessage {
        let (pos, vel) = self.position();
        let (lat, lon, alt) = global(self.nav, &pos);
        let hdg = self.heading().to_degrees().rem_euclid(360.0);
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: ms(self.now),
            lat,
            lon,
            alt,
            relative_alt: ((self.home_down - pos.z) * 1000.0).round() as i32,
            vx: i16_of(vel.x, 100.0),
            vy: i16_of(vel.y, 100.0),
            vz: i16_of(vel.z, 100.0),
            hdg: ((hdg * 100.0).round() as u16).min(35_999),
        })
    }

    /// NAV_CONTROLLER_OUTPUT while a position mode flies toward a goal (GUIDED target, RTL):
    /// the lean asked, the bearing and distance to the goal, the height and cross-track error.
    fn nav_controller_output(&self) -> Option<MavMessage> {
        let s = self.status;
        let dist = s.wp_distance?;
        let (roll, pitch, yaw) = s.attitude_target.euler_angles();
        let (pos, _) = self.position();
        let bearing = s.position_target.map_or(yaw, |t| {
            let d = t.xy() - pos.xy();
            d.y.atan2(d.x)
        });
        let deg = |r: f64| (r.to_degrees().rem_euclid(360.0)).round() as i16;
        Some(MavMessage::NAV_CONTROLLER_OUTPUT(
            NAV_CONTROLLER_OUTPUT_DATA {
                nav_roll: roll.to_degrees() as f32,
                nav_pitch: pitch.to_degrees() as f32,
                nav_bearing: deg(yaw),
                target_bearing: deg(bearing),
                wp_dist: dist.round().clamp(0.0, f64::from(u16::MAX)) as u16,
                alt_error: s.height_target.map_or(0.0, |h| h - s.height) as f32,
                aspd_error: 0.0,
                xtrack_error: s.xtrack_error as f32,
            },
        ))
    }

    /// POSITION_TARGET_GLOBAL_INT while the position controller flies a target (ArduCopter
    /// sends the point it is flying to; here the shaped target, AMSL, position only).
    // MAV_FRAME_GLOBAL_INT is deprecated for its synonym GLOBAL, but it is what ArduPilot sends.
    #[allow(deprecated)]
    fn position_target_global_int(&self) -> Option<MavMessage> {
        let t = self.status.position_target?;
        let origin = self.nav.origin()?;
        let (lat_int, lon_int, _) = origin.offset(&t).to_mavlink();
        use PositionTargetTypemask as M;
        let ignore = M::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M::POSITION_TARGET_TYPEMASK_YAW_IGNORE
            | M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE;
        Some(MavMessage::POSITION_TARGET_GLOBAL_INT(
            POSITION_TARGET_GLOBAL_INT_DATA {
                time_boot_ms: ms(self.now),
                lat_int,
                lon_int,
                alt: (origin.altitude_m - t.z) as f32,
                type_mask: ignore,
                coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
                ..Default::default()
            },
        ))
    }

    fn local_position_ned(&self) -> MavMessage {
        let (pos, vel) = self.position();
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: ms(self.now),
            x: pos.x as f32,
            y: pos.y as f32,
            z: pos.z as f32,
            vx: vel.x as f32,
            vy: vel.y as f32,
            vz: vel.z as f32,
        })
    }

    fn vfr_hud(&self) -> MavMessage {
        let (pos, vel) = self.position();
        let pwm = self.status.pwm_us;
        let mean = pwm.iter().sum::<f64>() / 4.0;
        // Altitude AMSL once there is an origin; before, above the boot datum (the
        // filter's height from the barometer), rather than a made-up sea level.
        let alt = self.nav.origin().map_or(-pos.z, |o| o.altitude_m - pos.z);
        MavMessage::VFR_HUD(VFR_HUD_DATA {
            // No airspeed sensor and no wind estimate: airspeed reads as groundspeed.
            airspeed: vel.xy().norm() as f32,
            groundspeed: vel.xy().norm() as f32,
            alt: alt as f32,
            climb: -vel.z as f32,
            heading: (self.heading().to_degrees().rem_euclid(360.0) as i16).min(359),
            throttle: ((mean - 1000.0) / 10.0).clamp(0.0, 100.0) as u16,
        })
    }

    fn servo_output_raw(&self) -> MavMessage {
        let p = self
            .status
            .pwm_us
            .map(|v| v.round().clamp(0.0, 65535.0) as u16);
        MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
            time_usec: self.now.0 as u32,
            servo1_raw: p[0],
            servo2_raw: p[1],
            servo3_raw: p[2],
            servo4_raw: p[3],
            ..Default::default()
        })
    }

    /// Unix time from the GPS (or a GCS's SYSTEM_TIME before the first fix).
    fn system_time(&self) -> MavMessage {
        MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: self.unix_at_boot_us.map_or(0, |b| b + self.now.0),
            time_boot_ms: ms(self.now),
        })
    }

    /// Nothing until home is set, as ArduPilot.
    fn home_position(&self) -> Option<MavMessage> {
        let home = self.home?;
        let (latitude, longitude, altitude) = home.to_mavlink();
        let local = self
            .nav
            .origin()
            .map_or_else(Vector3::zeros, |o| home.ned_from(&o));
        Some(MavMessage::HOME_POSITION(HOME_POSITION_DATA {
            latitude,
            longitude,
            altitude,
            x: local.x as f32,
            y: local.y as f32,
            z: local.z as f32,
            q: [1.0, 0.0, 0.0, 0.0],
            time_usec: self.now.0,
            ..Default::default()
        }))
    }

    fn highres_imu(&self) -> MavMessage {
        use HighresImuUpdatedFlags as F;
        let s = self.sensors;
        let a = s.accel.unwrap_or_else(Vector3::zeros);
        let w = self.rates();
        let m = s.mag.unwrap_or_else(Vector3::zeros);
        let mut fields = F::empty();
        for (present, bits) in [
            (
                s.accel.is_some(),
                F::HIGHRES_IMU_UPDATED_XACC
                    | F::HIGHRES_IMU_UPDATED_YACC
                    | F::HIGHRES_IMU_UPDATED_ZACC,
            ),
            (
                s.gyro.is_some(),
                F::HIGHRES_IMU_UPDATED_XGYRO
                    | F::HIGHRES_IMU_UPDATED_YGYRO
                    | F::HIGHRES_IMU_UPDATED_ZGYRO,
            ),
            (
                s.mag.is_some(),
                F::HIGHRES_IMU_UPDATED_XMAG
                    | F::HIGHRES_IMU_UPDATED_YMAG
                    | F::HIGHRES_IMU_UPDATED_ZMAG,
            ),
            (
                s.baro_pressure_pa.is_some(),
                F::HIGHRES_IMU_UPDATED_ABS_PRESSURE,
            ),
        ] {
            if present {
                fields |= bits;
            }
        }
        MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
            time_usec: self.now.0,
            xacc: a.x as f32,
            yacc: a.y as f32,
            zacc: a.z as f32,
            xgyro: w.x as f32,
            ygyro: w.y as f32,
            zgyro: w.z as f32,
            xmag: m.x as f32,
            ymag: m.y as f32,
            zmag: m.z as f32,
            abs_pressure: (s.baro_pressure_pa.unwrap_or(0.0) / 100.0) as f32,
            fields_updated: fields,
            ..Default::default()
        })
    }

    /// One PID_TUNING per axis.
    fn pid_tuning(&self) -> impl Iterator<Item = MavMessage> + '_ {
        let (roll, pitch, yaw) = self.euler();
        let achieved = [roll, pitch, yaw];
        Axis::ALL
            .into_iter()
            .zip([
                PidTuningAxis::PID_TUNING_ROLL,
                PidTuningAxis::PID_TUNING_PITCH,
                PidTuningAxis::PID_TUNING_YAW,
            ])
            .map(move |(axis, id)| {
                let k = axis as usize;
                let t = self.status.pid[k];
                // PID_TUNING has no D2 field: PDmod carries the −Kd2·ÿ term (docs).
                MavMessage::PID_TUNING(PID_TUNING_DATA {
                    desired: self.status.reference[k] as f32,
                    achieved: achieved[k] as f32,
                    FF: t.ff as f32,
                    P: t.p as f32,
                    I: t.i as f32,
                    D: t.d as f32,
                    axis: id,
                    SRate: 0.0,
                    PDmod: t.d2 as f32,
                })
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_hold_their_average_on_vehicle_time() {
        let mut s = Schedule::default();
        let att = stream_of(ATTITUDE_DATA::ID).unwrap();
        s.set_interval_param(Micros(0), att, 20_000.0);
        let mut sent = 0;
        // 400 Hz polling for 10 s: a 50 Hz stream sends 500 times.
        for k in 0..4000u64 {
            let now = Micros(k * 2500);
            if s.is_due(now, att) {
                s.sent(now, att);
                sent += 1;
            }
        }
        assert!((499..=501).contains(&sent), "{sent}");
        s.set_interval_param(Micros(0), att, -1.0);
        assert!(!s.is_due(Micros(1 << 40), att));
        s.set_interval_param(Micros(0), att, 0.0);
        assert_eq!(s.interval(att), Some(100_000));
    }

    #[test]
    #[allow(deprecated)]
    fn groups_follow_ardupilot() {
        let extra1: Vec<u32> = members(StreamGroup::Extra1)
            .map(|i| STREAMS[i].msgid)
            .collect();
        assert_eq!(extra1, [ATTITUDE_DATA::ID]);
        assert_eq!(members(StreamGroup::RawCtrl).count(), 0);
        assert_eq!(
            StreamGroup::of_data_stream(MavDataStream::MAV_DATA_STREAM_EXTRA1 as u8),
            Some(StreamGroup::Extra1)
        );
        for (k, g) in StreamGroup::ALL.into_iter().enumerate() {
            assert_eq!(g as usize, k);
        }
    }
}
