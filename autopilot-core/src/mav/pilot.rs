//! Pilot input from a GCS as ArduPilot keeps it: RC channels overridden one by one
//! (RC_CHANNELS_OVERRIDE, and MANUAL_CONTROL mapped onto channels 1-4), each override expiring
//! `RC_OVERRIDE_TIME` after its last refresh. Pure state on vehicle time: the services feed it
//! frames and read the sticks each step.
//!
//! A board's RC receiver ([`Pilot::receiver`], through `Services::rc_input`) sits behind the
//! overrides, as in ArduPilot: a live override wins on its channel, the receiver gives the rest.
//! The receiver is live while its last frame was not "lost" and is younger than
//! [`RECEIVER_TIMEOUT_S`]. A channel with neither behind it centres and the throttle "holds"
//! (see [`Pilot::input`]); the radio failsafe (`failsafe::RadioFailsafe`) judges the rest.

use super::radio::RadioCal;
use crate::{Micros, PilotInput};

/// RC_CHANNELS_OVERRIDE carries 18 channels.
pub const CHANNELS: usize = 18;
/// ArduPilot's RC_MIN_LIMIT_PWM / RC_MAX_LIMIT_PWM: pulses outside are not a stick position.
pub const PWM_MIN: u16 = 800;
/// See [`PWM_MIN`].
pub const PWM_MAX: u16 = 2200;

/// A receiver silent this long is lost, s (ArduPilot's RC_FS_TIMEOUT default): the board's
/// driver normally says so first (an SBUS failsafe flag, a CRSF link down), this catches a
/// driver that just stops delivering.
pub const RECEIVER_TIMEOUT_S: f64 = 1.0;

/// Receiver frames in a row with the throttle under FS_THR_VALUE that make the link lost
/// (ArduCopter's FS_COUNTER): one glitched frame is not a lost transmitter.
pub const LOW_THROTTLE_FRAMES: u32 = 3;

/// What a board's RC receiver gave: channels 1..=[`CHANNELS`] in µs (0: the receiver does not
/// send that channel), or "lost" (the receiver's own failsafe: no transmitter, frames lost).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RcInput {
    /// One frame of channels, µs; 0 means not sent.
    Channels([u16; CHANNELS]),
    /// The receiver lost the transmitter.
    Lost,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Receiver {
    /// The last frame's channels (None: not sent, or out of range).
    channels: [Option<u16>; CHANNELS],
    /// When the last frame (or loss) arrived.
    at: Micros,
    lost: bool,
    /// Channels the last frame sent (the highest one not 0), RC_CHANNELS's chancount.
    sent: u8,
}

/// What was refused, since boot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PilotCounters {
    /// Channel values (or MANUAL_CONTROL axes) outside [`PWM_MIN`]..=[`PWM_MAX`], and
    /// MANUAL_CONTROL frames with a negative z (ArduCopter drops those whole).
    pub out_of_range: u64,
    /// Frames from a system other than SYSID_MYGCS.
    pub not_my_gcs: u64,
    /// Of `out_of_range`, the board receiver's pulses (announced by the services).
    pub receiver_out_of_range: u64,
    /// Receiver pulses inside [`PWM_MIN`]..=[`PWM_MAX`] but outside their channel's
    /// RCn_MIN..=RCn_MAX: read as the end of the stick's travel (ArduPilot's constrain).
    pub clamped: u64,
}

/// How `RC_OVERRIDE_TIME` reads (ArduPilot's RC_Channel::has_override).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Timeout {
    /// 0: overrides are switched off.
    Disabled,
    /// Positive: an override lasts this long after its last refresh, s.
    After(f64),
    /// Negative: overrides last until released.
    Never,
}

impl Timeout {
    /// From the parameter's value, s.
    pub fn from_param(secs: f64) -> Timeout {
        if secs < 0.0 {
            Timeout::Never
        } else if secs == 0.0 {
            Timeout::Disabled
        } else {
            Timeout::After(secs)
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Override {
    pwm: u16,
    at: Micros,
}

/// The overridden channels.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Pilot {
    channels: [Option<Override>; CHANNELS],
    receiver: Option<Receiver>,
    seen: bool,
    /// FS_THR_VALUE while the radio failsafe is on: a receiver throttle below it is a lost link.
    throttle_floor: Option<u16>,
    /// Receiver frames in a row with the throttle below the floor.
    low_throttle_frames: u32,
    /// The radio calibration and channel map (RCn_*, RCMAP_*) the sticks are read with.
    cal: RadioCal,
    /// The last receiver pulse refused: channel (0-based) and µs.
    pub last_refused: Option<(usize, u16)>,
    /// What was refused.
    pub counters: PilotCounters,
}

impl Pilot {
    /// RC_CHANNELS_OVERRIDE's channels at `now`, as MAVLink says: channels 1-8, 0 releases and
    /// UINT16_MAX leaves the channel; channels 9-18, 0 and UINT16_MAX leave it and
    /// UINT16_MAX − 1 releases.
    pub fn rc_override(&mut self, now: Micros, raw: &[u16; CHANNELS]) {
        for (i, &v) in raw.iter().enumerate() {
            let release = if i < 8 { v == 0 } else { v == u16::MAX - 1 };
            let leave = v == u16::MAX || (i >= 8 && v == 0);
            if release {
                self.channels[i] = None;
            } else if !leave {
                self.set(i, i32::from(v), now);
            }
        }
    }

    /// MANUAL_CONTROL's axes at `now` onto the RCMAP channels as ArduCopter maps them
    /// (GCS_MAVLINK::manual_override: x, y, r −1000..1000 and z 0..1000 onto the channel's
    /// RCn_MIN..RCn_MAX; x reversed: forward is nose down). INT16_MAX leaves an axis's channel
    /// as it is.
    pub fn manual_control(&mut self, now: Micros, x: i16, y: i16, z: i16, r: i16) {
        if z < 0 {
            // ArduCopter's handle_manual_control_axes: no negative thrust, the frame dropped.
            self.counters.out_of_range += 1;
            return;
        }
        let m = self.cal.map;
        for (ch, v, centred, reversed) in [
            (m.roll, y, true, false),
            (m.pitch, x, true, true),
            (m.throttle, z, false, false),
            (m.yaw, r, true, false),
        ] {
            if v == i16::MAX {
                continue;
            }
            let v = i32::from(v) * if reversed { -1 } else { 1 };
            let c = self.cal.channel(ch);
            let (min, max) = (i32::from(c.min), i32::from(c.max));
            let pwm = if centred {
                min + (max - min) * (v + 1000) / 2000
            } else {
                min + (max - min) * v / 1000
            };
            self.set(ch, pwm, now);
        }
    }

    /// The radio calibration and channel map the sticks are read with from now on.
    pub fn set_calibration(&mut self, cal: RadioCal) {
        self.cal = cal;
    }

    /// The calibration in use.
    pub fn calibration(&self) -> &RadioCal {
        &self.cal
    }

    /// FS_THR_VALUE (µs) when the radio failsafe is enabled, else None: see [`Pilot::receiver`].
    pub fn set_throttle_floor(&mut self, floor: Option<u16>) {
        self.throttle_floor = floor;
    }

    /// A frame (or the loss) from the board's RC receiver at `now`. Channels outside
    /// [`PWM_MIN`]..=[`PWM_MAX`] are refused (counted) and read as not sent. A throttle below
    /// the floor ([`Pilot::set_throttle_floor`]) [`LOW_THROTTLE_FRAMES`] frames running makes
    /// the receiver lost, as ArduCopter's FS_THR_VALUE does: the receiver that cuts the
    /// throttle when it loses the transmitter instead of flagging it.
    pub fn receiver(&mut self, now: Micros, rc: &RcInput) {
        let mut r = Receiver {
            channels: [None; CHANNELS],
            at: now,
            lost: true,
            sent: 0,
        };
        if let RcInput::Channels(us) = rc {
            r.lost = false;
            for (i, (c, &v)) in r.channels.iter_mut().zip(us).enumerate() {
                if v != 0 {
                    r.sent = i as u8 + 1;
                }
                if (PWM_MIN..=PWM_MAX).contains(&v) {
                    *c = Some(v);
                    if self.cal.channel(i).clamps(v) {
                        self.counters.clamped += 1;
                    }
                } else if v != 0 {
                    self.counters.out_of_range += 1;
                    self.counters.receiver_out_of_range += 1;
                    self.last_refused = Some((i, v));
                }
            }
            self.seen = true;
            let low = match (self.throttle_floor, us.get(self.cal.map.throttle)) {
                (Some(floor), Some(&t)) => t != 0 && t < floor,
                _ => false,
            };
            self.low_throttle_frames = if low {
                self.low_throttle_frames.saturating_add(1)
            } else {
                0
            };
            r.lost = self.low_throttle_frames >= LOW_THROTTLE_FRAMES;
        }
        self.receiver = Some(r);
    }

    /// A board's receiver was heard since boot (its frames or its failsafe).
    pub fn receiver_seen(&self) -> bool {
        self.receiver.is_some()
    }

    /// Channels the receiver's last frame sent (0 while none, or lost).
    pub fn receiver_channels(&self, now: Micros) -> u8 {
        self.receiver
            .filter(|_| !self.receiver_lost(now))
            .map_or(0, |r| r.sent)
    }

    /// A receiver was heard since boot and is lost at `now` (its failsafe, or silent for
    /// [`RECEIVER_TIMEOUT_S`]).
    pub fn receiver_lost(&self, now: Micros) -> bool {
        self.receiver
            .is_some_and(|r| r.lost || now.secs_since(r.at) >= RECEIVER_TIMEOUT_S)
    }

    fn set(&mut self, ch: usize, pwm: i32, now: Micros) {
        match u16::try_from(pwm) {
            Ok(pwm) if (PWM_MIN..=PWM_MAX).contains(&pwm) => {
                self.channels[ch] = Some(Override { pwm, at: now });
                self.seen = true;
            }
            _ => self.counters.out_of_range += 1,
        }
    }

    /// Forget overrides that expired by `now`, so that a later, longer RC_OVERRIDE_TIME never
    /// brings an old client's stick back.
    pub fn expire(&mut self, now: Micros, timeout: Timeout) {
        for c in &mut self.channels {
            if c.is_some_and(|o| !live(o, now, timeout)) {
                *c = None;
            }
        }
    }

    /// Channel `ch` (0-based) in µs: its override while live, else the live receiver's.
    pub fn channel(&self, ch: usize, now: Micros, timeout: Timeout) -> Option<u16> {
        self.channels
            .get(ch)
            .copied()
            .flatten()
            .filter(|&o| live(o, now, timeout))
            .map(|o| o.pwm)
            .or_else(|| {
                self.receiver
                    .filter(|_| !self.receiver_lost(now))
                    .and_then(|r| r.channels.get(ch).copied().flatten())
            })
    }

    /// A throttle is live (an override, or the receiver's).
    pub fn has_throttle(&self, now: Micros, timeout: Timeout) -> bool {
        self.channel(self.cal.map.throttle, now, timeout).is_some()
    }

    /// Some pilot input was taken since boot (ArduPilot's has_ever_seen_rc_input).
    pub fn seen(&self) -> bool {
        self.seen
    }

    /// The sticks at `now`, scaled by the calibration as ArduPilot's RC_Channel does
    /// (roll, pitch, yaw about RCn_TRIM with its dead zone; the throttle from RCn_MIN (+ its
    /// dead zone) to RCn_MAX; pulses past MIN or MAX read as the end): a channel without a
    /// live pulse centres, and the throttle goes to `hold` (the caller's "no change": mid
    /// stick where that holds the height).
    pub fn input(&self, now: Micros, timeout: Timeout, hold: f64) -> PilotInput {
        let m = self.cal.map;
        let centred = |ch| {
            self.channel(ch, now, timeout)
                .map_or(0.0, |v| self.cal.channel(ch).centred(v))
        };
        PilotInput {
            roll: centred(m.roll),
            pitch: centred(m.pitch),
            yaw_rate: centred(m.yaw),
            throttle: self
                .channel(m.throttle, now, timeout)
                .map_or(hold, |v| self.cal.channel(m.throttle).range(v)),
        }
    }
}

fn live(o: Override, now: Micros, timeout: Timeout) -> bool {
    match timeout {
        Timeout::Disabled => false,
        Timeout::Never => true,
        Timeout::After(s) => now.secs_since(o.at) < s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: Timeout = Timeout::After(3.0);

    fn at(s: f64) -> Micros {
        Micros((s * 1e6) as u64)
    }

    fn raw(ch3: u16) -> [u16; CHANNELS] {
        let mut r = [u16::MAX; CHANNELS];
        r[2] = ch3;
        r
    }

    #[test]
    fn an_override_expires_after_the_timeout_and_zero_releases_at_once() {
        let mut p = Pilot::default();
        p.rc_override(at(1.0), &raw(1700));
        assert_eq!(p.channel(2, at(3.9), T), Some(1700));
        assert_eq!(p.channel(2, at(4.0), T), None);
        assert_eq!(p.input(at(4.0), T, 0.5).throttle, 0.5);
        p.rc_override(at(5.0), &raw(1700));
        p.rc_override(at(5.1), &raw(0));
        assert_eq!(p.channel(2, at(5.1), T), None);
        // 0 disables overrides, a negative time never expires.
        p.rc_override(at(6.0), &raw(1700));
        assert_eq!(p.channel(2, at(6.0), Timeout::from_param(0.0)), None);
        assert_eq!(
            p.channel(2, at(600.0), Timeout::from_param(-1.0)),
            Some(1700)
        );
    }

    #[test]
    fn high_channels_release_on_uint16_max_minus_one_and_ignore_zero() {
        let mut p = Pilot::default();
        let mut r = [u16::MAX; CHANNELS];
        r[9] = 1200;
        p.rc_override(at(0.0), &r);
        r[9] = 0;
        p.rc_override(at(0.1), &r);
        assert_eq!(p.channel(9, at(0.2), T), Some(1200));
        r[9] = u16::MAX - 1;
        p.rc_override(at(0.3), &r);
        assert_eq!(p.channel(9, at(0.3), T), None);
    }

    #[test]
    fn out_of_range_values_are_refused_and_counted() {
        let mut p = Pilot::default();
        p.rc_override(at(0.0), &raw(1500));
        p.rc_override(at(0.1), &raw(2500));
        p.rc_override(at(0.1), &raw(799));
        assert_eq!(p.channel(2, at(0.2), T), Some(1500));
        p.manual_control(at(0.2), i16::MIN, 0, -1, 0);
        p.manual_control(at(0.3), i16::MIN, 0, 500, 0);
        assert_eq!(p.counters.out_of_range, 4);
        assert_eq!(p.channel(2, at(0.3), T), Some(1500));
    }

    #[test]
    fn manual_control_maps_onto_channels_and_int16_max_leaves_an_axis() {
        let mut p = Pilot::default();
        // 1000..2000 µs without dead zones, so the axes come back exactly.
        let mut cal = RadioCal::default();
        for ch in 0..4 {
            cal.ch[ch] = super::super::radio::ChannelCal {
                min: 1000,
                max: 2000,
                dz: 0,
                ..cal.ch[ch]
            };
        }
        p.set_calibration(cal);
        p.manual_control(at(0.0), 1000, -1000, 250, 500);
        let i = p.input(at(0.1), T, 0.5);
        assert_eq!(
            (i.pitch, i.roll, i.throttle, i.yaw_rate),
            (-1.0, -1.0, 0.25, 0.5)
        );
        p.manual_control(at(0.2), i16::MAX, i16::MAX, i16::MAX, 0);
        let i = p.input(at(0.3), T, 0.5);
        assert_eq!((i.pitch, i.throttle, i.yaw_rate), (-1.0, 0.25, 0.0));
    }

    #[test]
    fn an_override_wins_on_its_channel_and_the_receiver_gives_the_rest_until_lost() {
        let mut p = Pilot::default();
        let mut us = [0u16; CHANNELS];
        us[..4].copy_from_slice(&[1600, 1500, 1300, 2500]);
        p.receiver(at(0.0), &RcInput::Channels(us));
        assert!(p.seen());
        // Channel 4 out of range: refused, counted, not sent.
        assert_eq!(p.counters.out_of_range, 1);
        assert_eq!(p.channel(3, at(0.1), T), None);
        p.rc_override(at(0.1), &raw(1700));
        assert_eq!(p.channel(2, at(0.2), T), Some(1700), "the override wins");
        assert_eq!(
            p.channel(0, at(0.2), T),
            Some(1600),
            "the receiver gives the rest"
        );
        assert!(!p.receiver_lost(at(0.99)));
        assert!(p.receiver_lost(at(1.0)), "silent for RECEIVER_TIMEOUT_S");
        assert_eq!(p.channel(0, at(1.0), T), None);
        p.receiver(at(1.1), &RcInput::Channels(us));
        assert!(!p.receiver_lost(at(1.1)));
        p.receiver(at(1.2), &RcInput::Lost);
        assert!(p.receiver_lost(at(1.2)));
        assert_eq!(p.channel(0, at(1.2), T), None);
        assert_eq!(
            p.channel(2, at(1.2), T),
            Some(1700),
            "the override outlives it"
        );
    }
}
