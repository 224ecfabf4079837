//! u-blox GPS over UBX: the NAV-PVT solution and the configuration that asks for it.
//!
//! A UBX frame is `0xB5 0x62, class, id, length (u16 LE), payload, CK_A, CK_B`, the 8-bit
//! Fletcher checksum over class..payload. [`UbxParser`] is streaming and bounded: it keeps at
//! most one frame of [`MAX_PAYLOAD`] bytes, drops one byte at a time on a bad sync, length or
//! checksum (so a frame starting inside a bad window is still found), and hands out NAV-PVT
//! (class 0x01 id 0x07, 92 bytes) and ACK-ACK / ACK-NAK; other messages with a good checksum
//! are counted and passed over. NMEA text on the same port never holds `0xB5 0x62`, so it is
//! skipped as garbage.
//!
//! Configuration ([`config_frames`]): the driver sends both dialects, because which one a
//! receiver speaks depends on its generation and neither breaks the other: UBX-CFG-VALSET
//! (protocol 27 and later: M9, M10, F9, where the legacy messages are deprecated and on M10
//! gone) with CFG-RATE-MEAS and CFG-MSGOUT-UBX_NAV_PVT_UART1 in the RAM layer, then the legacy
//! UBX-CFG-RATE and UBX-CFG-MSG (M8 and older, protocol ≤ 23, the NEO-M8N of most hobby GPS
//! modules, which NAKs the VALSET it does not know). [`ConfigAcks`] reads the ACKs: configured
//! when the VALSET is acknowledged, or both legacy messages are; refused when every one was
//! NAKed. Only RAM is written, so a receiver power-cycled keeps its flash settings.

use thiserror::Error;

use crate::uart::{Scanner, StreamParser, Window};

/// First sync byte.
pub const SYNC_1: u8 = 0xB5;
/// Second sync byte.
pub const SYNC_2: u8 = 0x62;
/// Largest payload the parser buffers; a longer declared length is a length error (NAV-PVT
/// is 92 bytes, the ACKs 2; the driver enables nothing longer).
pub const MAX_PAYLOAD: usize = 512;
const HEADER: usize = 6;
const CLASS_NAV: u8 = 0x01;
const ID_NAV_PVT: u8 = 0x07;
const NAV_PVT_LEN: usize = 92;
const CLASS_ACK: u8 = 0x05;
const ID_ACK_NAK: u8 = 0x00;
const ID_ACK_ACK: u8 = 0x01;
/// UBX-CFG class.
pub const CLASS_CFG: u8 = 0x06;
/// UBX-CFG-MSG (legacy): a message's output rate on the current port.
pub const ID_CFG_MSG: u8 = 0x01;
/// UBX-CFG-RATE (legacy): measurement period.
pub const ID_CFG_RATE: u8 = 0x08;
/// UBX-CFG-VALSET (protocol 27+): key/value configuration.
pub const ID_CFG_VALSET: u8 = 0x8A;
/// CFG-RATE-MEAS, U2, ms.
pub const KEY_RATE_MEAS: u32 = 0x3021_0001;
/// CFG-MSGOUT-UBX_NAV_PVT_UART1, U1, output every N navigation solutions.
pub const KEY_MSGOUT_NAV_PVT_UART1: u32 = 0x2091_0007;

/// The 8-bit Fletcher checksum (CK_A, CK_B) of `bytes` (class, id, length and payload).
pub fn fletcher8(bytes: &[u8]) -> (u8, u8) {
    bytes.iter().fold((0u8, 0u8), |(a, b), &x| {
        let a = a.wrapping_add(x);
        (a, b.wrapping_add(a))
    })
}

/// A whole UBX frame around `payload`.
pub fn frame(class: u8, id: u8, payload: &[u8]) -> Vec<u8> {
    let len = payload.len() as u16;
    let mut out = Vec::with_capacity(payload.len() + 8);
    out.extend_from_slice(&[SYNC_1, SYNC_2, class, id]);
    out.extend_from_slice(&len.to_le_bytes());
    out.extend_from_slice(payload);
    let (a, b) = fletcher8(&out[2..]);
    out.extend_from_slice(&[a, b]);
    out
}

/// The receiver's fix type (NAV-PVT `fixType`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FixType {
    /// 0: no fix.
    NoFix,
    /// 1: dead reckoning only.
    DeadReckoning,
    /// 2: 2D fix.
    Fix2D,
    /// 3: 3D fix.
    Fix3D,
    /// 4: GNSS and dead reckoning.
    GnssDeadReckoning,
    /// 5: time only.
    TimeOnly,
}

impl FixType {
    fn from_wire(b: u8) -> Option<FixType> {
        Some(match b {
            0 => FixType::NoFix,
            1 => FixType::DeadReckoning,
            2 => FixType::Fix2D,
            3 => FixType::Fix3D,
            4 => FixType::GnssDeadReckoning,
            5 => FixType::TimeOnly,
            _ => return None,
        })
    }
}

/// A NAV-PVT solution, in SI units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavPvt {
    /// GPS time of week of the epoch, ms.
    pub itow_ms: u32,
    /// Fix type.
    pub fix: FixType,
    /// `flags` bit 0, gnssFixOK: the fix is within the receiver's DOP and accuracy masks.
    pub fix_ok: bool,
    /// Satellites used.
    pub num_sv: u8,
    /// Latitude, degrees (wire: 1e-7 deg).
    pub latitude_deg: f64,
    /// Longitude, degrees (wire: 1e-7 deg).
    pub longitude_deg: f64,
    /// Height above the ellipsoid, m (wire: mm).
    pub height_ellipsoid_m: f64,
    /// Height above mean sea level, m (wire: mm).
    pub height_msl_m: f64,
    /// Velocity north, east, down, m/s (wire: mm/s).
    pub velocity_ned_mps: [f64; 3],
    /// Horizontal accuracy estimate, m (wire: mm).
    pub h_acc_m: f64,
    /// Vertical accuracy estimate, m (wire: mm).
    pub v_acc_m: f64,
    /// Speed accuracy estimate, m/s (wire: mm/s).
    pub s_acc_mps: f64,
    /// Position DOP (wire: 0.01).
    pub pdop: f64,
}

fn u32_at(p: &[u8], at: usize) -> u32 {
    u32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]])
}

fn i32_at(p: &[u8], at: usize) -> i32 {
    u32_at(p, at) as i32
}

impl NavPvt {
    /// Decodes a 92-byte NAV-PVT payload; `None` when a field is out of its range (a fix type
    /// past 5, a latitude past ±90° or a longitude past ±180°): such a frame is refused whole.
    pub fn decode(p: &[u8]) -> Option<NavPvt> {
        if p.len() != NAV_PVT_LEN {
            return None;
        }
        let fix = FixType::from_wire(p[20])?;
        let lon = i32_at(p, 24);
        let lat = i32_at(p, 28);
        if !(-900_000_000..=900_000_000).contains(&lat)
            || !(-1_800_000_000..=1_800_000_000).contains(&lon)
        {
            return None;
        }
        let mm = |at| f64::from(i32_at(p, at)) * 1e-3;
        let umm = |at| f64::from(u32_at(p, at)) * 1e-3;
        Some(NavPvt {
            itow_ms: u32_at(p, 0),
            fix,
            fix_ok: p[21] & 0x01 != 0,
            num_sv: p[23],
            latitude_deg: f64::from(lat) * 1e-7,
            longitude_deg: f64::from(lon) * 1e-7,
            height_ellipsoid_m: mm(32),
            height_msl_m: mm(36),
            h_acc_m: umm(40),
            v_acc_m: umm(44),
            velocity_ned_mps: [mm(48), mm(52), mm(56)],
            s_acc_mps: umm(68),
            pdop: f64::from(u16::from_le_bytes([p[76], p[77]])) * 0.01,
        })
    }

    /// Whether the solution is good enough to fly on: a 3D (or GNSS + dead reckoning) fix the
    /// receiver itself calls OK.
    pub fn is_3d_fix(&self) -> bool {
        self.fix_ok && matches!(self.fix, FixType::Fix3D | FixType::GnssDeadReckoning)
    }
}

/// One UBX message the driver acts on.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UbxMessage {
    /// NAV-PVT.
    NavPvt(NavPvt),
    /// ACK-ACK for the configuration message `class`, `id`.
    Ack {
        /// Class acknowledged.
        class: u8,
        /// Id acknowledged.
        id: u8,
    },
    /// ACK-NAK: the receiver refused `class`, `id`.
    Nak {
        /// Class refused.
        class: u8,
        /// Id refused.
        id: u8,
    },
}

/// What a UBX parser has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UbxCounters {
    /// Frames with a good checksum (any message).
    pub frames: u64,
    /// Windows whose checksum did not match.
    pub checksum_errors: u64,
    /// Declared lengths past [`MAX_PAYLOAD`], or a NAV-PVT / ACK of the wrong size.
    pub length_errors: u64,
    /// NAV-PVT frames with a good checksum and a field out of range.
    pub invalid_frames: u64,
    /// Bytes dropped while looking for the sync bytes.
    pub skipped_bytes: u64,
    /// Good frames of messages the driver does not use.
    pub ignored_frames: u64,
}

/// UBX framing for [`StreamParser`]: the sync bytes, a length in bounds, a good checksum.
#[derive(Clone, Debug, Default)]
pub struct UbxScanner {
    counters: UbxCounters,
}

/// A streaming UBX parser: bytes in, messages out, at most one frame buffered.
pub type UbxParser = StreamParser<UbxScanner>;

impl Scanner for UbxScanner {
    type Frame = UbxMessage;
    type Counters = UbxCounters;
    const MAX_FRAME: usize = HEADER + MAX_PAYLOAD + 2;

    fn counters(&self) -> UbxCounters {
        self.counters
    }

    fn scan(&mut self, window: &mut Window) -> Option<UbxMessage> {
        loop {
            let buf = window.bytes();
            if *buf.first()? != SYNC_1 || buf.get(1).is_some_and(|&b| b != SYNC_2) {
                self.counters.skipped_bytes += 1;
                window.drop_front(1);
                continue;
            }
            if buf.len() < HEADER {
                return None;
            }
            let length = usize::from(u16::from_le_bytes([buf[4], buf[5]]));
            if length > MAX_PAYLOAD {
                self.counters.length_errors += 1;
                window.drop_front(1);
                continue;
            }
            let total = HEADER + length + 2;
            if buf.len() < total {
                return None;
            }
            if fletcher8(&buf[2..HEADER + length]) != (buf[total - 2], buf[total - 1]) {
                self.counters.checksum_errors += 1;
                window.drop_front(1);
                continue;
            }
            self.counters.frames += 1;
            let message = self.decode(buf[2], buf[3], &buf[HEADER..HEADER + length]);
            window.drop_front(total);
            if message.is_some() {
                return message;
            }
        }
    }
}

impl UbxScanner {
    /// The message a frame with a good checksum holds, counting what is refused or unused.
    fn decode(&mut self, class: u8, id: u8, payload: &[u8]) -> Option<UbxMessage> {
        match (class, id, payload.len()) {
            (CLASS_NAV, ID_NAV_PVT, NAV_PVT_LEN) => {
                let pvt = NavPvt::decode(payload);
                if pvt.is_none() {
                    self.counters.invalid_frames += 1;
                }
                pvt.map(UbxMessage::NavPvt)
            }
            (CLASS_ACK, ID_ACK_ACK, 2) => Some(UbxMessage::Ack {
                class: payload[0],
                id: payload[1],
            }),
            (CLASS_ACK, ID_ACK_NAK, 2) => Some(UbxMessage::Nak {
                class: payload[0],
                id: payload[1],
            }),
            (CLASS_NAV, ID_NAV_PVT, _) | (CLASS_ACK, ID_ACK_ACK | ID_ACK_NAK, _) => {
                self.counters.length_errors += 1;
                None
            }
            _ => {
                self.counters.ignored_frames += 1;
                None
            }
        }
    }
}

/// A configuration the driver cannot send or the receiver refused, naming the device.
#[derive(Clone, Debug, PartialEq, Eq, Error)]
pub enum UbxError {
    /// The rate asked for is outside what the driver configures.
    #[error("u-blox GPS: navigation rate {0} Hz is outside 5..=10 Hz")]
    Rate(u32),
    /// The receiver NAKed every configuration message.
    #[error(
        "u-blox GPS: the receiver refused the configuration (NAK for CFG-VALSET and for CFG-RATE or CFG-MSG)"
    )]
    Refused,
}

/// The frames that make the receiver send NAV-PVT at `rate_hz` (5..=10) on the port they are
/// written to: CFG-VALSET (RAM layer: CFG-RATE-MEAS, CFG-MSGOUT-UBX_NAV_PVT_UART1 = 1), then
/// the legacy CFG-RATE (measurement period, one solution per measurement, GPS time) and
/// CFG-MSG (NAV-PVT once per solution on the current port).
pub fn config_frames(rate_hz: u32) -> Result<Vec<Vec<u8>>, UbxError> {
    if !(5..=10).contains(&rate_hz) {
        return Err(UbxError::Rate(rate_hz));
    }
    let period_ms = (1000 / rate_hz) as u16;
    let mut valset = vec![0x00, 0x01, 0x00, 0x00]; // version 0, layer RAM, reserved
    valset.extend_from_slice(&KEY_RATE_MEAS.to_le_bytes());
    valset.extend_from_slice(&period_ms.to_le_bytes());
    valset.extend_from_slice(&KEY_MSGOUT_NAV_PVT_UART1.to_le_bytes());
    valset.push(1);
    let mut rate = period_ms.to_le_bytes().to_vec();
    rate.extend_from_slice(&[1, 0, 1, 0]); // navRate 1 cycle, timeRef 1 = GPS time
    Ok(vec![
        frame(CLASS_CFG, ID_CFG_VALSET, &valset),
        frame(CLASS_CFG, ID_CFG_RATE, &rate),
        frame(CLASS_CFG, ID_CFG_MSG, &[CLASS_NAV, ID_NAV_PVT, 1]),
    ])
}

/// Whether the receiver took the configuration of [`config_frames`], from its ACKs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ConfigAcks {
    valset: Option<bool>,
    rate: Option<bool>,
    msg: Option<bool>,
}

impl ConfigAcks {
    /// Records an ACK or NAK; other messages change nothing.
    pub fn record(&mut self, message: &UbxMessage) {
        let (class, id, ok) = match *message {
            UbxMessage::Ack { class, id } => (class, id, true),
            UbxMessage::Nak { class, id } => (class, id, false),
            UbxMessage::NavPvt(_) => return,
        };
        if class != CLASS_CFG {
            return;
        }
        match id {
            ID_CFG_VALSET => self.valset = Some(ok),
            ID_CFG_RATE => self.rate = Some(ok),
            ID_CFG_MSG => self.msg = Some(ok),
            _ => {}
        }
    }

    /// `Ok(true)` once configured, `Ok(false)` while answers are missing, `Err` when refused.
    pub fn outcome(&self) -> Result<bool, UbxError> {
        if self.valset == Some(true) || (self.rate == Some(true) && self.msg == Some(true)) {
            return Ok(true);
        }
        let nak = Some(false);
        if self.valset == nak && (self.rate == nak || self.msg == nak) {
            return Err(UbxError::Refused);
        }
        Ok(false)
    }
}
