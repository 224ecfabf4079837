//! The physics link between autopilot and plant (docs/design.md §4): ArduPilot's JSON SITL
//! protocol.
//!
//! The autopilot sends a little-endian binary [`ServoPacket`] per control frame; the plant steps
//! `1 / frame_rate` seconds per *new* `frame_count` and answers with one newline-framed JSON
//! [`StateReply`]. The codec (encode, decode) and the [`check`] module, the one validation of a
//! reply (finite, in physical range, unit quaternion, plausible time step), read no clock and do
//! no I/O. The [`socket`] module is the shell part both ends share: a receive that polls the
//! socket against the monotonic clock for a short window before it blocks.

use serde::{Deserialize, Deserializer, Serialize};

pub mod check;
pub mod socket;

pub use check::{Fault, ReplyChecker, Verdict};

/// Magic of the 16-channel servo packet.
pub const MAGIC_16: u16 = 18458;
/// Magic of the 32-channel servo packet (ArduPilot's `SERVO_32_ENABLE=1`).
pub const MAGIC_32: u16 = 29569;
/// Wire size of the 16-channel packet: magic, frame_rate, frame_count, 16 × u16.
pub const PACKET_LEN_16: usize = 8 + 2 * 16;
/// Wire size of the 32-channel packet.
pub const PACKET_LEN_32: usize = 8 + 2 * 32;

/// Why a datagram is not a servo packet. Each kind is counted separately by the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ServoError {
    /// Fewer bytes than the smallest packet.
    #[error("short datagram: {0} bytes, a servo packet has 40 (or 72)")]
    Short(usize),
    /// More bytes than the largest packet.
    #[error("oversize datagram: {0} bytes, a servo packet has 40 (or 72)")]
    Oversize(usize),
    /// The first two bytes are not a known magic.
    #[error("wrong magic {0}, expected 18458 (16 channels) or 29569 (32 channels)")]
    BadMagic(u16),
    /// The length does not match what the magic announces.
    #[error("{len} bytes do not match the {channels}-channel magic")]
    LengthMismatch {
        /// Datagram length.
        len: usize,
        /// Channels announced by the magic.
        channels: usize,
    },
    /// frame_rate 0 would mean an infinite step.
    #[error("frame_rate is 0 Hz")]
    ZeroFrameRate,
}

impl ServoError {
    /// A short stable name for counters and logs.
    pub fn kind(&self) -> &'static str {
        match self {
            ServoError::Short(_) => "short",
            ServoError::Oversize(_) => "oversize",
            ServoError::BadMagic(_) => "bad_magic",
            ServoError::LengthMismatch { .. } => "length_mismatch",
            ServoError::ZeroFrameRate => "zero_frame_rate",
        }
    }
}

/// One control frame from the autopilot: the PWM of every servo channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoPacket {
    /// Frame rate in Hz; the plant steps `1 / frame_rate` seconds.
    pub frame_rate: u16,
    /// Monotonic counter; a repeat is a duplicate, a decrease a restart.
    pub frame_count: u32,
    /// Channel PWM in µs (channel 1 is index 0). Channels past `channels` are 0.
    pub pwm: [u16; 32],
    /// 16 or 32.
    pub channels: usize,
}

impl ServoPacket {
    /// A 16-channel packet with the given motor PWM on the first channels.
    pub fn new(frame_rate: u16, frame_count: u32, pwm_us: &[u16]) -> Self {
        let mut pwm = [0u16; 32];
        let n = pwm_us.len().min(16);
        pwm[..n].copy_from_slice(&pwm_us[..n]);
        ServoPacket {
            frame_rate,
            frame_count,
            pwm,
            channels: 16,
        }
    }

    /// Decodes one datagram.
    pub fn decode(bytes: &[u8]) -> Result<Self, ServoError> {
        if bytes.len() < PACKET_LEN_16 {
            return Err(ServoError::Short(bytes.len()));
        }
        if bytes.len() > PACKET_LEN_32 {
            return Err(ServoError::Oversize(bytes.len()));
        }
        let u16_at = |i: usize| u16::from_le_bytes([bytes[i], bytes[i + 1]]);
        let magic = u16_at(0);
        let channels = match magic {
            MAGIC_16 => 16,
            MAGIC_32 => 32,
            other => return Err(ServoError::BadMagic(other)),
        };
        if bytes.len() != 8 + 2 * channels {
            return Err(ServoError::LengthMismatch {
                len: bytes.len(),
                channels,
            });
        }
        let frame_rate = u16_at(2);
        if frame_rate == 0 {
            return Err(ServoError::ZeroFrameRate);
        }
        let frame_count = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
        let mut pwm = [0u16; 32];
        for (c, slot) in pwm.iter_mut().take(channels).enumerate() {
            *slot = u16_at(8 + 2 * c);
        }
        Ok(ServoPacket {
            frame_rate,
            frame_count,
            pwm,
            channels,
        })
    }

    /// Encodes into `buf`, returning the number of bytes written (40 or 72).
    pub fn encode(&self, buf: &mut [u8; PACKET_LEN_32]) -> usize {
        let magic = if self.channels == 32 {
            MAGIC_32
        } else {
            MAGIC_16
        };
        buf[0..2].copy_from_slice(&magic.to_le_bytes());
        buf[2..4].copy_from_slice(&self.frame_rate.to_le_bytes());
        buf[4..8].copy_from_slice(&self.frame_count.to_le_bytes());
        let channels = if self.channels == 32 { 32 } else { 16 };
        for c in 0..channels {
            buf[8 + 2 * c..10 + 2 * c].copy_from_slice(&self.pwm[c].to_le_bytes());
        }
        8 + 2 * channels
    }
}

/// IMU block of the reply. A silent sensor (a fault) leaves its field out.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Imu {
    /// Body rates, rad/s, FRD.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gyro: Option<[f64; 3]>,
    /// Specific force, m/s², FRD (at rest `[0, 0, -9.81]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub accel_body: Option<[f64; 3]>,
}

/// Barometer block (a Kestrel extra key).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Baro {
    /// Static pressure, Pa.
    pub pressure: f64,
    /// Air temperature, °C.
    pub temperature: f64,
}

/// GPS block (a Kestrel extra key): the receiver's latest solution, as u-blox NAV-PVT gives
/// it, held between epochs (a new epoch has a new `tow_ms`). Left out while there is no fix.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gps {
    /// MAVLink GPS_FIX_TYPE: 2 = 2-D, 3 = 3-D (0/1: no fix).
    pub fix_type: u8,
    /// Latitude, degrees (WGS-84, north positive).
    pub lat: f64,
    /// Longitude, degrees (east positive).
    pub lon: f64,
    /// Altitude above mean sea level, m.
    pub alt: f64,
    /// Velocity NED, m/s.
    pub vel_ned: [f64; 3],
    /// Satellites used.
    pub sats: u8,
    /// Horizontal dilution of precision.
    pub hdop: f64,
    /// Vertical dilution of precision.
    pub vdop: f64,
    /// Horizontal accuracy (1σ), m.
    pub h_acc: f64,
    /// Vertical accuracy (1σ), m.
    pub v_acc: f64,
    /// Speed accuracy (1σ), m/s.
    pub s_acc: f64,
    /// GPS week.
    pub week: u16,
    /// Time of week of the epoch, ms.
    pub tow_ms: u32,
    /// Age of the solution when sent (measurement to reply), s.
    pub delay: f64,
}

impl Gps {
    /// What a `gps` object of the wrong shape decodes to: refused by the checker as a bad
    /// `gps` field instead of costing the whole reply.
    pub const MALFORMED: Gps = Gps {
        fix_type: u8::MAX,
        lat: f64::NAN,
        lon: f64::NAN,
        alt: f64::NAN,
        vel_ned: [f64::NAN; 3],
        sats: 0,
        hdop: f64::NAN,
        vdop: f64::NAN,
        h_acc: f64::NAN,
        v_acc: f64::NAN,
        s_acc: f64::NAN,
        week: 0,
        tow_ms: 0,
        delay: f64::NAN,
    };
}

/// A `gps` object that does not decode is [`Gps::MALFORMED`], not an undecodable reply.
fn lenient_gps<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Gps>, D::Error> {
    let v = Option::<serde_json::Value>::deserialize(d)?;
    Ok(v.map(|v| Gps::deserialize(v).unwrap_or(Gps::MALFORMED)))
}

/// Battery block (ArduPilot's optional key).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Battery {
    /// Terminal voltage, V.
    pub voltage: f64,
    /// Current drawn, A.
    pub current: f64,
}

/// Motor block (ArduPilot's optional key).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Motors {
    /// Rotor speed per motor in servo-channel order, rpm.
    pub rpm: Vec<f64>,
}

/// What the pilot's receiver does (the `rc` key's `link`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RcLink {
    /// Frames with `channels`.
    Up,
    /// The receiver's own failsafe: it lost the transmitter (SBUS's flag).
    Failsafe,
    /// No frames at all (a receiver unplugged).
    Silent,
}

/// The pilot's transmitter as the plant's receiver hands it on (a Kestrel extra key), at the
/// reply rate: frames with channels, its failsafe, or nothing. Left out while the plant has
/// no transmitter switched on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Rc {
    /// The receiver's state.
    pub link: RcLink,
    /// Channel 1.. pulses, µs (0: not sent); empty unless the link is up.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub channels: Vec<u16>,
}

impl Rc {
    /// What an `rc` object of the wrong shape decodes to: refused by the checker as a bad
    /// `rc` field instead of costing the whole reply.
    pub fn malformed() -> Rc {
        Rc {
            link: RcLink::Up,
            channels: vec![u16::MAX],
        }
    }
}

/// An `rc` object that does not decode is [`Rc::malformed`], not an undecodable reply.
fn lenient_rc<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Rc>, D::Error> {
    let v = Option::<serde_json::Value>::deserialize(d)?;
    Ok(v.map(|v| Rc::deserialize(v).unwrap_or_else(|_| Rc::malformed())))
}

/// One state reply from the plant. Required keys first; the rest are optional extras that
/// readers may ignore (ArduPilot ignores keys it does not know).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateReply {
    /// Simulation time since the plant's start, s.
    pub timestamp: f64,
    /// IMU samples.
    pub imu: Imu,
    /// Position NED, m.
    pub position: [f64; 3],
    /// Velocity NED, m/s.
    pub velocity: [f64; 3],
    /// Attitude body→NED, `[w, x, y, z]`.
    pub quaternion: [f64; 4],
    /// Wind at the vehicle, NED m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity_wind: Option<[f64; 3]>,
    /// Airspeed magnitude, m/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub airspeed: Option<f64>,
    /// Battery state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub battery: Option<Battery>,
    /// Rotor speeds.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motor: Option<Motors>,
    /// Magnetometer, gauss, FRD (Kestrel extra).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mag: Option<[f64; 3]>,
    /// Barometer (Kestrel extra).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub baro: Option<Baro>,
    /// GPS receiver, while it has a fix (Kestrel extra).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "lenient_gps"
    )]
    pub gps: Option<Gps>,
    /// The pilot's receiver, while the plant has a transmitter on (Kestrel extra).
    #[serde(
        default,
        skip_serializing_if = "Option::is_none",
        deserialize_with = "lenient_rc"
    )]
    pub rc: Option<Rc>,
}

/// Why a datagram is not a state reply.
#[derive(Debug, thiserror::Error)]
#[error("bad state reply: {0}")]
pub struct ReplyError(#[from] serde_json::Error);

impl StateReply {
    /// Appends the newline-framed JSON object to `out`.
    pub fn encode_into(&self, out: &mut Vec<u8>) {
        out.push(b'\n');
        // Serialising plain numbers and arrays into a Vec cannot fail.
        serde_json::to_writer(&mut *out, self).expect("state reply serialises");
        out.push(b'\n');
    }

    /// Decodes one datagram (surrounding whitespace allowed, unknown keys ignored).
    pub fn decode(bytes: &[u8]) -> Result<Self, ReplyError> {
        Ok(serde_json::from_slice(bytes.trim_ascii())?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn servo_packet_layout_matches_ardupilot() {
        let p = ServoPacket::new(400, 7, &[1100, 1200, 1300, 1400]);
        let mut buf = [0u8; PACKET_LEN_32];
        let n = p.encode(&mut buf);
        assert_eq!(n, 40);
        assert_eq!(&buf[0..2], &18458u16.to_le_bytes());
        assert_eq!(&buf[2..4], &400u16.to_le_bytes());
        assert_eq!(&buf[4..8], &7u32.to_le_bytes());
        assert_eq!(&buf[8..10], &1100u16.to_le_bytes());
        assert_eq!(&buf[14..16], &1400u16.to_le_bytes());
        assert_eq!(ServoPacket::decode(&buf[..n]).unwrap(), p);
    }

    #[test]
    fn malformed_packets_are_classified() {
        assert_eq!(ServoPacket::decode(&[0; 10]), Err(ServoError::Short(10)));
        assert_eq!(
            ServoPacket::decode(&[0; 100]),
            Err(ServoError::Oversize(100))
        );
        let mut buf = [0u8; 40];
        buf[0] = 1;
        assert_eq!(ServoPacket::decode(&buf), Err(ServoError::BadMagic(1)));
        let mut long = [0u8; 72];
        long[0..2].copy_from_slice(&MAGIC_16.to_le_bytes());
        assert_eq!(
            ServoPacket::decode(&long),
            Err(ServoError::LengthMismatch {
                len: 72,
                channels: 16
            })
        );
        buf[0..2].copy_from_slice(&MAGIC_16.to_le_bytes());
        assert_eq!(ServoPacket::decode(&buf), Err(ServoError::ZeroFrameRate));
    }

    #[test]
    fn reply_round_trips_and_ignores_unknown_keys() {
        let r = StateReply {
            timestamp: 1.0025,
            imu: Imu {
                gyro: Some([0.1, -0.2, 0.3]),
                accel_body: Some([0.0, 0.0, -9.81]),
            },
            position: [1.0, 2.0, -3.0],
            velocity: [0.0; 3],
            quaternion: [1.0, 0.0, 0.0, 0.0],
            velocity_wind: None,
            airspeed: None,
            battery: None,
            motor: Some(Motors {
                rpm: vec![4000.0; 4],
            }),
            mag: None,
            baro: None,
            gps: None,
            rc: Some(Rc {
                link: RcLink::Up,
                channels: vec![1500, 1500, 1000, 1500],
            }),
        };
        let mut out = Vec::new();
        r.encode_into(&mut out);
        assert_eq!(out.first(), Some(&b'\n'));
        assert_eq!(out.last(), Some(&b'\n'));
        assert_eq!(StateReply::decode(&out).unwrap(), r);
        let extra = br#"{"timestamp":1,"imu":{"gyro":[0,0,0],"accel_body":[0,0,-9.81]},"position":[0,0,0],"velocity":[0,0,0],"quaternion":[1,0,0,0],"rng_1":3.0}"#;
        assert_eq!(StateReply::decode(extra).unwrap().timestamp, 1.0);
        assert_eq!(StateReply::decode(extra).unwrap().rc, None);
    }

    #[test]
    fn the_rc_key_carries_frames_failsafe_and_silence_and_a_bad_one_is_malformed() {
        let base = r#"{"timestamp":1,"imu":{},"position":[0,0,0],"velocity":[0,0,0],"quaternion":[1,0,0,0],"rc":"#;
        let rc = |json: &str| {
            StateReply::decode(format!("{base}{json}}}").as_bytes())
                .unwrap()
                .rc
        };
        assert_eq!(
            rc(r#"{"link":"up","channels":[1100,1900]}"#),
            Some(Rc {
                link: RcLink::Up,
                channels: vec![1100, 1900]
            })
        );
        assert_eq!(rc(r#"{"link":"failsafe"}"#).unwrap().link, RcLink::Failsafe);
        assert_eq!(rc(r#"{"link":"silent"}"#).unwrap().link, RcLink::Silent);
        for bad in [
            r#"{"link":"up","channels":[70000]}"#,
            r#"{"link":"x"}"#,
            "3",
            r#"{"link":"up","more":1}"#,
        ] {
            assert_eq!(rc(bad), Some(Rc::malformed()), "{bad}");
        }
    }

    proptest! {
        #[test]
        fn decode_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..100)) {
            let _ = ServoPacket::decode(&bytes);
            let _ = StateReply::decode(&bytes);
        }

        #[test]
        fn encode_decode_round_trip(rate in 1u16.., count: u32, pwm in proptest::array::uniform16(any::<u16>())) {
            let p = ServoPacket::new(rate, count, &pwm);
            let mut buf = [0u8; PACKET_LEN_32];
            let n = p.encode(&mut buf);
            prop_assert_eq!(ServoPacket::decode(&buf[..n]).unwrap(), p);
        }
    }
}
