//! The pilot's radio as ArduCopter reads it: the calibration (`RCn_MIN`, `RCn_TRIM`,
//! `RCn_MAX`, `RCn_REVERSED`, `RCn_DZ`) and channel map (`RCMAP_*`) the sticks are scaled by
//! (RC_Channel's pwm_to_angle_dz_trim and pwm_to_range_dz), the flight-mode switch
//! (`FLTMODE_CH`, `FLTMODE1..6`: RC_Channel::read_mode_switch with its 200 ms debounce),
//! arming and disarming from the sticks (`ARMING_RUDDER`: Copter::arm_motors_check), the RC
//! pre-arm checks (`ARMING_CHECK`'s RC bit), and RC_CHANNELS / RC_CHANNELS_SCALED.
//!
//! The state machines here are pure, on vehicle time; [`super::Services`] feeds them from the
//! pilot's channels (a live RC override, else the board's receiver) at every poll.

use mavlink::dialects::ardupilotmega::{
    MavMessage, MavResult, MavSeverity, RC_CHANNELS_DATA, RC_CHANNELS_SCALED_DATA,
};

use super::Services;
use super::pilot::CHANNELS;
use crate::Micros;
use crate::params::{Id, Params};

/// Channels with `RCn_*` parameters (ArduCopter's 16).
pub const CAL_CHANNELS: usize = 16;
/// `RCn_*` parameters per channel, in table order: MIN, TRIM, MAX, REVERSED, DZ.
const FIELDS: usize = 5;

/// ArduPilot's RC_CALIB_MIN_LIMIT_PWM / RC_CALIB_MAX_LIMIT_PWM: a stick whose calibrated travel
/// does not reach past these was never calibrated.
pub const CALIB_MIN_LIMIT: u16 = 1300;
/// See [`CALIB_MIN_LIMIT`].
pub const CALIB_MAX_LIMIT: u16 = 1700;

/// ArduPilot's SWITCH_DEBOUNCE_TIME_MS: a switch position must hold this long, µs.
pub const SWITCH_DEBOUNCE_US: u64 = 200_000;
/// Copter's ARM_DELAY / DISARM_DELAY (20 ticks at 10 Hz): how long the sticks are held, µs.
pub const STICK_HOLD_US: u64 = 2_000_000;
/// Yaw beyond this share of full stick arms or disarms (ArduCopter's 4000 of 4500 cd).
pub const STICK_YAW_FULL: f64 = 4000.0 / 4500.0;

/// How often the receiver's refused pulses are announced at most, µs of vehicle time.
pub const SAY_REFUSED_EVERY_US: u64 = 10_000_000;

/// ARMING_CHECK's bits (ArduCopter's): all, RC.
const ARMING_CHECK_ALL: u32 = 1;
const ARMING_CHECK_RC: u32 = 1 << 6;

/// One channel's calibration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelCal {
    /// RCn_MIN, µs.
    pub min: u16,
    /// RCn_TRIM, µs.
    pub trim: u16,
    /// RCn_MAX, µs.
    pub max: u16,
    /// RCn_REVERSED.
    pub reversed: bool,
    /// RCn_DZ, µs.
    pub dz: u16,
}

impl ChannelCal {
    /// ArduCopter's defaults for a channel without a dead zone.
    pub const DEFAULT: ChannelCal = ChannelCal {
        min: 1100,
        trim: 1500,
        max: 1900,
        reversed: false,
        dz: 0,
    };

    /// The pulse held within RCn_MIN..=RCn_MAX (ArduPilot's "don't allow out of range values").
    fn constrained(&self, pwm: u16) -> i32 {
        i32::from(pwm)
            .max(i32::from(self.min))
            .min(i32::from(self.max))
    }

    /// Whether `pwm` lies outside RCn_MIN..=RCn_MAX (it is read as the end of the travel).
    pub fn clamps(&self, pwm: u16) -> bool {
        pwm < self.min || pwm > self.max
    }

    /// A centred stick, −1..=1: 0 within the dead zone about the trim, the rest scaled to
    /// MIN and MAX on either side (pwm_to_angle_dz_trim / norm_input_dz).
    pub fn centred(&self, pwm: u16) -> f64 {
        let r = self.constrained(pwm);
        let (min, max) = (i32::from(self.min), i32::from(self.max));
        let high = i32::from(self.trim) + i32::from(self.dz);
        let low = i32::from(self.trim) - i32::from(self.dz);
        let v = if r > high && max > high {
            f64::from(r - high) / f64::from(max - high)
        } else if r < low && low > min {
            f64::from(r - low) / f64::from(low - min)
        } else {
            0.0
        };
        let v = if self.reversed { -v } else { v };
        v.clamp(-1.0, 1.0)
    }

    /// A throttle-like stick, 0..=1 from MIN plus the dead zone to MAX (pwm_to_range_dz).
    pub fn range(&self, pwm: u16) -> f64 {
        let r = self.constrained(pwm);
        let (min, max) = (i32::from(self.min), i32::from(self.max));
        let r = if self.reversed { max - (r - min) } else { r };
        let low = min + i32::from(self.dz);
        if r > low && max > low {
            (f64::from(r - low) / f64::from(max - low)).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }
}

/// The RCMAP channels (0-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChannelMap {
    /// RCMAP_ROLL − 1.
    pub roll: usize,
    /// RCMAP_PITCH − 1.
    pub pitch: usize,
    /// RCMAP_THROTTLE − 1.
    pub throttle: usize,
    /// RCMAP_YAW − 1.
    pub yaw: usize,
}

impl Default for ChannelMap {
    fn default() -> Self {
        ChannelMap {
            roll: 0,
            pitch: 1,
            throttle: 2,
            yaw: 3,
        }
    }
}

/// The radio calibration of every channel and the stick map.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RadioCal {
    /// Channels 1..=16's calibration (0-based).
    pub ch: [ChannelCal; CAL_CHANNELS],
    /// Which channel is which stick.
    pub map: ChannelMap,
}

impl Default for RadioCal {
    /// ArduCopter's defaults: 1100..1900 µs about 1500, dead zones 20/20/30/20 µs on roll,
    /// pitch, throttle and yaw (Copter::init_rc_in).
    fn default() -> Self {
        let mut ch = [ChannelCal::DEFAULT; CAL_CHANNELS];
        for (c, dz) in ch.iter_mut().zip([20, 20, 30, 20]) {
            c.dz = dz;
        }
        RadioCal {
            ch,
            map: ChannelMap::default(),
        }
    }
}

/// The parameter-table index of channel `ch`'s (0-based) `RCn_*` field `k` (MIN, TRIM, MAX,
/// REVERSED, DZ).
pub fn param_index(ch: usize, k: usize) -> usize {
    Id::Rc1Min as usize + ch * FIELDS + k
}

impl RadioCal {
    /// From the parameters.
    pub fn of(p: &Params) -> RadioCal {
        let get = |i: usize| p.by_index(i).map_or(0.0, |(_, v)| v);
        let mut ch = [ChannelCal::DEFAULT; CAL_CHANNELS];
        for (n, c) in ch.iter_mut().enumerate() {
            let f = |k| get(param_index(n, k)) as u16;
            *c = ChannelCal {
                min: f(0),
                trim: f(1),
                max: f(2),
                reversed: f(3) != 0,
                dz: f(4),
            };
        }
        let map = |id| (p.get(id) as usize).clamp(1, CAL_CHANNELS) - 1;
        RadioCal {
            ch,
            map: ChannelMap {
                roll: map(Id::RcmapRoll),
                pitch: map(Id::RcmapPitch),
                throttle: map(Id::RcmapThrottle),
                yaw: map(Id::RcmapYaw),
            },
        }
    }

    /// Channel `ch`'s (0-based) calibration; channels past 16 (RC override only) take the
    /// defaults.
    pub fn channel(&self, ch: usize) -> ChannelCal {
        self.ch.get(ch).copied().unwrap_or(ChannelCal::DEFAULT)
    }
}

/// The flight-mode switch position (0..=5) of a pulse, ArduCopter's bands; None for a pulse
/// ArduPilot takes for an error (≤ 900 or ≥ 2200 µs).
pub fn switch_position(pwm: u16) -> Option<u8> {
    if pwm <= 900 || pwm >= 2200 {
        return None;
    }
    // The upper edge of each of the first five bands.
    const EDGES: [u16; 5] = [1230, 1360, 1490, 1620, 1749];
    Some(EDGES.iter().take_while(|&&edge| pwm > edge).count() as u8)
}

/// The mode switch with ArduPilot's debounce: a new position counts once held
/// [`SWITCH_DEBOUNCE_US`]; only a change of position acts, so a switch that stays where it is
/// never fights a mode the GCS chose.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ModeSwitch {
    current: Option<u8>,
    debounce: Option<u8>,
    edge: Micros,
}

impl ModeSwitch {
    /// The switch's pulse at `now` (None: no live input); the position it settled in, once.
    pub fn update(&mut self, now: Micros, pwm: Option<u16>) -> Option<u8> {
        let position = switch_position(pwm?)?;
        if self.current == Some(position) {
            self.debounce = Some(position);
            return None;
        }
        if self.debounce != Some(position) {
            self.debounce = Some(position);
            self.edge = now;
            return None;
        }
        if now.0.saturating_sub(self.edge.0) >= SWITCH_DEBOUNCE_US {
            self.current = Some(position);
            return Some(position);
        }
        None
    }
}

/// What the sticks ask for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gesture {
    /// Throttle down, yaw full right.
    Arm,
    /// Throttle down, yaw full left.
    Disarm,
}

/// The sticks held in a gesture: it fires once, [`STICK_HOLD_US`] after it began.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StickArming {
    held: Option<(Gesture, Micros, bool)>,
}

impl StickArming {
    /// The gesture at `now` (None: sticks elsewhere); the gesture to act on, once per hold.
    pub fn update(&mut self, now: Micros, gesture: Option<Gesture>) -> Option<Gesture> {
        let Some(g) = gesture else {
            self.held = None;
            return None;
        };
        let (since, fired) = match self.held {
            Some((h, since, fired)) if h == g => (since, fired),
            _ => (now, false),
        };
        let fire = !fired && now.0.saturating_sub(since.0) >= STICK_HOLD_US;
        self.held = Some((g, since, fired || fire));
        fire.then_some(g)
    }

    /// The action failed (arming refused): as ArduCopter's counter reset, the sticks must be
    /// held another [`STICK_HOLD_US`] to try again.
    pub fn restart(&mut self, now: Micros) {
        if let Some((g, _, _)) = self.held {
            self.held = Some((g, now, false));
        }
    }
}

/// The gesture of the sticks: `throttle` and `yaw` scaled (0..=1, −1..=1), per
/// ARMING_RUDDER (0 off, 1 arm only, 2 both); a disarm only where ArduCopter allows it (a
/// manual-throttle mode, or landed).
pub fn gesture(rudder: u8, throttle: f64, yaw: f64, disarm_allowed: bool) -> Option<Gesture> {
    if rudder == 0 || throttle > 0.0 {
        return None;
    }
    if yaw > STICK_YAW_FULL {
        Some(Gesture::Arm)
    } else if yaw < -STICK_YAW_FULL && rudder == 2 && disarm_allowed {
        Some(Gesture::Disarm)
    } else {
        None
    }
}

/// The RC pre-arm checks on a receiver's calibration and state, ArduCopter's words without the
/// "PreArm: " prefix; the first failure. `channels`: how many the receiver sends;
/// `throttle_us`: the throttle channel's pulse; `fs_thr_value`: FS_THR_VALUE when the radio
/// failsafe is enabled.
pub fn rc_checks(
    cal: &RadioCal,
    channels: usize,
    receiver_lost: bool,
    throttle_us: Option<u16>,
    fs_thr_value: Option<u16>,
) -> Option<String> {
    if receiver_lost {
        return Some("Radio failsafe on".into());
    }
    for (i, c) in cal.ch.iter().enumerate().take(channels) {
        let n = i + 1;
        if c.min > c.trim {
            return Some(format!("RC{n}_MIN is greater than RC{n}_TRIM"));
        }
        if c.max < c.trim {
            return Some(format!("RC{n}_MAX is less than RC{n}_TRIM"));
        }
    }
    let m = cal.map;
    for (ch, name) in [
        (m.roll, "Roll"),
        (m.pitch, "Pitch"),
        (m.throttle, "Throttle"),
        (m.yaw, "Yaw"),
    ] {
        let c = cal.channel(ch);
        if c.min > CALIB_MIN_LIMIT {
            return Some(format!("{name} radio min too high"));
        }
        if c.max < CALIB_MAX_LIMIT {
            return Some(format!("{name} radio max too low"));
        }
    }
    if let (Some(floor), Some(t)) = (fs_thr_value, throttle_us)
        && t < floor
    {
        return Some("Throttle below failsafe".into());
    }
    None
}

/// The radio's state in the services.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Radio {
    /// The mode switch.
    pub switch: ModeSwitch,
    /// Arming from the sticks.
    pub sticks: StickArming,
    /// The receiver's refused pulses last announced: their count, and when.
    said_refused: (u64, Option<Micros>),
}

/// What RC_CHANNELS and RC_CHANNELS_SCALED report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RcView {
    /// Each channel's pulse (a live override, else the receiver's), µs; None: none.
    pub pulses: [Option<u16>; CHANNELS],
    /// Channels in use: the receiver's, or up to the highest live override.
    pub chancount: u8,
    /// 254 while a receiver is live, 0 when it is lost, 255 (unknown) without one.
    pub rssi: u8,
    /// Channels 1..=8 scaled (−1..=1, the dead zone about the trim).
    pub scaled: [Option<f64>; 8],
}

impl Default for RcView {
    fn default() -> Self {
        RcView {
            pulses: [None; CHANNELS],
            chancount: 0,
            rssi: u8::MAX,
            scaled: [None; 8],
        }
    }
}

/// RC_CHANNELS: every channel's pulse, UINT16_MAX where there is none (MAVLink's "unused").
pub fn rc_channels(time_boot_ms: u32, v: &RcView) -> MavMessage {
    let c = v.pulses.map(|p| p.unwrap_or(u16::MAX));
    MavMessage::RC_CHANNELS(RC_CHANNELS_DATA {
        time_boot_ms,
        chan1_raw: c[0],
        chan2_raw: c[1],
        chan3_raw: c[2],
        chan4_raw: c[3],
        chan5_raw: c[4],
        chan6_raw: c[5],
        chan7_raw: c[6],
        chan8_raw: c[7],
        chan9_raw: c[8],
        chan10_raw: c[9],
        chan11_raw: c[10],
        chan12_raw: c[11],
        chan13_raw: c[12],
        chan14_raw: c[13],
        chan15_raw: c[14],
        chan16_raw: c[15],
        chan17_raw: c[16],
        chan18_raw: c[17],
        chancount: v.chancount,
        rssi: v.rssi,
    })
}

/// RC_CHANNELS_SCALED: channels 1-8 as −10000..=10000 (ArduPilot's norm_input_dz × 10000),
/// INT16_MAX where there is none.
pub fn rc_channels_scaled(time_boot_ms: u32, v: &RcView) -> MavMessage {
    let c = v
        .scaled
        .map(|s| s.map_or(i16::MAX, |x| (x * 10_000.0).round() as i16));
    MavMessage::RC_CHANNELS_SCALED(RC_CHANNELS_SCALED_DATA {
        time_boot_ms,
        chan1_scaled: c[0],
        chan2_scaled: c[1],
        chan3_scaled: c[2],
        chan4_scaled: c[3],
        chan5_scaled: c[4],
        chan6_scaled: c[5],
        chan7_scaled: c[6],
        chan8_scaled: c[7],
        port: 0,
        rssi: v.rssi,
    })
}

impl Services {
    /// The calibration from the parameters to the pilot's sticks (a PARAM_SET of RCn_* or
    /// RCMAP_* takes effect at the next step).
    pub(super) fn apply_radio_calibration(&mut self) {
        let cal = RadioCal::of(self.vehicle.params());
        if *self.pilot.calibration() != cal {
            self.pilot.set_calibration(cal);
        }
    }

    /// What RC_CHANNELS reports at `now`.
    pub(super) fn rc_view(&self, now: Micros) -> RcView {
        let timeout = self.override_timeout();
        let cal = self.pilot.calibration();
        let pulses: [Option<u16>; CHANNELS] =
            std::array::from_fn(|ch| self.pilot.channel(ch, now, timeout));
        let overridden = pulses
            .iter()
            .rposition(|p| p.is_some())
            .map_or(0, |i| i as u8 + 1);
        let receiver = self.pilot.receiver_channels(now);
        let chancount = if receiver > 0 { receiver } else { overridden };
        let rssi = if !self.pilot.receiver_seen() {
            u8::MAX
        } else if self.pilot.receiver_lost(now) {
            0
        } else {
            254
        };
        RcView {
            pulses,
            chancount,
            rssi,
            scaled: std::array::from_fn(|ch| pulses[ch].map(|p| cal.channel(ch).centred(p))),
        }
    }

    /// The RC pre-arm checks (ARMING_CHECK's RC bit), for a vehicle with a board receiver (one
    /// flown from a GCS alone has no radio to check: ArduCopter's "RC not found" would keep it
    /// on the ground). ArduCopter's words without the "PreArm: " prefix.
    pub(crate) fn rc_prearm(&self, now: Micros) -> Option<String> {
        let p = self.vehicle.params();
        let bits = p.get(Id::ArmingCheck) as u32;
        if bits & (ARMING_CHECK_ALL | ARMING_CHECK_RC) == 0 || !self.pilot.receiver_seen() {
            return None;
        }
        let cal = self.pilot.calibration();
        let floor = (p.get(Id::FsThrEnable) != 0.0).then(|| p.get(Id::FsThrValue) as u16);
        let throttle = self
            .pilot
            .channel(cal.map.throttle, now, self.override_timeout());
        rc_checks(
            cal,
            usize::from(self.pilot.receiver_channels(now)),
            self.pilot.receiver_lost(now),
            throttle,
            floor,
        )
    }

    /// The radio's poll: the mode switch, the sticks' arming and disarming, the receiver's
    /// refused pulses announced.
    pub(super) fn radio_poll(&mut self, now: Micros) {
        self.apply_radio_calibration();
        self.read_mode_switch(now);
        self.read_arming_sticks(now);
        self.say_refused_pulses(now);
    }

    fn read_mode_switch(&mut self, now: Micros) {
        let p = self.vehicle.params();
        let ch = p.get(Id::FltmodeCh) as usize;
        if ch == 0 {
            return;
        }
        let pwm = self.pilot.channel(ch - 1, now, self.override_timeout());
        let Some(position) = self.radio.switch.update(now, pwm) else {
            return;
        };
        let id = [
            Id::Fltmode1,
            Id::Fltmode2,
            Id::Fltmode3,
            Id::Fltmode4,
            Id::Fltmode5,
            Id::Fltmode6,
        ][usize::from(position)];
        let number = self.vehicle.params().get(id) as u32;
        match crate::Mode::try_from(number) {
            Ok(mode) if mode != self.vehicle.mode() => {
                // The GCS's path: ArduCopter's refusal, or the change announced.
                if self.change_mode(mode) {
                    self.mode_reason = super::mode_reason::RC_COMMAND;
                }
            }
            Ok(_) => {}
            Err(_) => self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                &super::text::mode_refused(Some(number), &number.to_string()),
            ),
        }
    }

    fn read_arming_sticks(&mut self, now: Micros) {
        let timeout = self.override_timeout();
        let cal = *self.pilot.calibration();
        let m = cal.map;
        let sticks = self
            .pilot
            .channel(m.throttle, now, timeout)
            .zip(self.pilot.channel(m.yaw, now, timeout));
        let rudder = self.vehicle.params().get(Id::ArmingRudder) as u8;
        let disarm_allowed =
            self.vehicle.mode() == crate::Mode::Stabilize || self.vehicle.is_landed();
        let g = sticks.and_then(|(t, y)| {
            gesture(
                rudder,
                cal.channel(m.throttle).range(t),
                cal.channel(m.yaw).centred(y),
                disarm_allowed,
            )
        });
        match self.radio.sticks.update(now, g) {
            Some(Gesture::Arm) if !self.vehicle.is_armed() => {
                if self.vehicle.mode().is_guided() || self.vehicle.mode() == crate::Mode::Auto {
                    // ArduCopter's GUIDED and AUTO arm from a GCS only (allows_arming).
                    self.say(MavSeverity::MAV_SEVERITY_CRITICAL, "Arm: Mode not armable");
                    self.radio.sticks.restart(now);
                } else if self.arm_disarm(1.0, 0.0) != MavResult::MAV_RESULT_ACCEPTED {
                    self.radio.sticks.restart(now);
                }
            }
            Some(Gesture::Disarm) if self.vehicle.is_armed() => self.vehicle.disarm(),
            _ => {}
        }
    }

    fn say_refused_pulses(&mut self, now: Micros) {
        let count = self.pilot.counters.receiver_out_of_range;
        let (said, at) = self.radio.said_refused;
        let due = at.is_none_or(|t| now.0 >= t.0 + SAY_REFUSED_EVERY_US);
        if count == said || !due {
            return;
        }
        self.radio.said_refused = (count, Some(now));
        if let Some((ch, us)) = self.pilot.last_refused {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!(
                    "RC{} pulse {us} us out of range, refused ({count} since boot)",
                    ch + 1
                ),
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_channel_has_its_five_parameters_under_ardupilots_names() {
        let p = Params::default();
        for ch in 0..CAL_CHANNELS {
            for (k, field) in ["MIN", "TRIM", "MAX", "REVERSED", "DZ"].iter().enumerate() {
                let (def, _) = p.by_index(param_index(ch, k)).unwrap();
                assert_eq!(def.name, format!("RC{}_{field}", ch + 1));
            }
        }
        assert_eq!(RadioCal::of(&p), RadioCal::default());
    }
}
