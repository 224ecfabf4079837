//! u-blox GPS over UBX: the NAV-PVT solution and the configuration that asks for it.
//!
//! Frames are parsed by the `ublox` crate (0.10, protocol 23 packets, no default features):
//! its parser reads from a byte stream into a fixed buffer of [`BUFFER`] bytes (no allocation
//! while parsing, memory bounded whatever comes in), checks the 8-bit Fletcher checksum and
//! resyncs by dropping the two sync bytes of a bad frame; NMEA text on the same port never
//! holds `0xB5 0x62` and is passed over. What the crate hands out is checked again here: a
//! NAV-PVT with a fix type past 5 or a position out of range is refused and counted, the
//! crate's errors (checksum, length, field) are counted by kind, and only NAV-PVT and
//! ACK-ACK / ACK-NAK come out, in SI units.
//!
//! Configuration ([`config_frames`]: CFG-RATE and CFG-MSG from the crate's builders, CFG-VALSET
//! written here, see [`frame`]): the driver sends
//! both dialects, because which one a receiver speaks depends on its generation and neither
//! breaks the other: UBX-CFG-VALSET (protocol 27 and later: M9, M10, F9, where the legacy
//! messages are deprecated and on M10 gone) with CFG-RATE-MEAS and
//! CFG-MSGOUT-UBX_NAV_PVT_UART1 in the RAM layer, then the legacy UBX-CFG-RATE and UBX-CFG-MSG
//! (M8 and older, protocol ≤ 23, the NEO-M8N of most hobby GPS modules, which NAKs the VALSET
//! it does not know). [`ConfigAcks`] reads the ACKs: configured when the VALSET is
//! acknowledged, or both legacy messages are; refused when the VALSET and a legacy message
//! were NAKed. Only RAM is written, so a power-cycled receiver keeps its flash settings.

use thiserror::Error;
use ublox::cfg_msg::CfgMsgSinglePortBuilder;
use ublox::cfg_rate::{AlignmentToReferenceTime, CfgRateBuilder};
use ublox::nav_pvt::proto23::{NavPvt as UbxNavPvt, NavPvtRef};
use ublox::proto23::{PacketRef, Proto23};
use ublox::{FixedBuffer, Parser, ParserBuilder, ParserError, UbxPacket};

/// The parser's buffer, bytes: the largest frame it can hold (NAV-PVT is 100 bytes with its
/// header and checksum; longer messages the driver does not enable are dropped as too long).
pub const BUFFER: usize = 1024;
const CLASS_CFG: u8 = 0x06;
const ID_CFG_MSG: u8 = 0x01;
const ID_CFG_RATE: u8 = 0x08;
const ID_CFG_VALSET: u8 = 0x8A;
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

/// A whole UBX frame around `payload`. Only for CFG-VALSET: the `ublox` crate 0.10 has a
/// builder for it, but its `cfg_val` packet module is shadowed by the `cfg_val` key module
/// and cannot be named from outside the crate.
pub fn frame(class: u8, id: u8, payload: &[u8]) -> Vec<u8> {
    let mut out = vec![0xB5, 0x62, class, id];
    out.extend_from_slice(&(payload.len() as u16).to_le_bytes());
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

impl NavPvt {
    /// The solution of the crate's NAV-PVT view; `None` when a field is out of its range (a
    /// fix type past 5, a latitude past ±90° or a longitude past ±180°): such a frame is
    /// refused whole.
    fn from_packet(p: &NavPvtRef<'_>) -> Option<NavPvt> {
        let fix = FixType::from_wire(p.fix_type_raw())?;
        let (lat, lon) = (p.latitude_raw(), p.longitude_raw());
        if !(-900_000_000..=900_000_000).contains(&lat)
            || !(-1_800_000_000..=1_800_000_000).contains(&lon)
        {
            return None;
        }
        Some(NavPvt {
            itow_ms: p.itow(),
            fix,
            fix_ok: p.flags_raw() & 0x01 != 0,
            num_sv: p.num_satellites(),
            latitude_deg: f64::from(lat) * 1e-7,
            longitude_deg: f64::from(lon) * 1e-7,
            height_ellipsoid_m: p.height_above_ellipsoid(),
            height_msl_m: p.height_msl(),
            velocity_ned_mps: [p.vel_north(), p.vel_east(), p.vel_down()],
            h_acc_m: p.horizontal_accuracy(),
            v_acc_m: p.vertical_accuracy(),
            s_acc_mps: p.speed_accuracy(),
            pdop: p.pdop(),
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
    /// Frames whose checksum did not match.
    pub checksum_errors: u64,
    /// Frames too long for the buffer, or a known message of the wrong size.
    pub length_errors: u64,
    /// Frames with a good checksum and a field out of range.
    pub invalid_frames: u64,
    /// Good frames of messages the driver does not use.
    pub ignored_frames: u64,
}

/// A streaming UBX parser: bytes in, messages out, at most [`BUFFER`] bytes held.
pub struct UbxParser {
    parser: Parser<FixedBuffer<BUFFER>, Proto23>,
    counters: UbxCounters,
}

impl std::fmt::Debug for UbxParser {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("UbxParser")
            .field("buffered", &self.parser.buffer_len())
            .field("counters", &self.counters)
            .finish()
    }
}

impl Default for UbxParser {
    fn default() -> Self {
        UbxParser::new()
    }
}

impl UbxParser {
    /// An empty parser.
    pub fn new() -> UbxParser {
        UbxParser {
            parser: ParserBuilder::new()
                .with_protocol::<Proto23>()
                .with_fixed_buffer::<BUFFER>(),
            counters: UbxCounters::default(),
        }
    }

    /// What the parser has seen so far.
    pub fn counters(&self) -> UbxCounters {
        self.counters
    }

    /// Bytes held waiting for the rest of a frame (never more than [`BUFFER`]).
    pub fn buffered(&self) -> usize {
        self.parser.buffer_len()
    }

    /// Feeds bytes; `on_message` gets every message they complete, in order.
    pub fn feed(&mut self, bytes: &[u8], mut on_message: impl FnMut(UbxMessage)) {
        // The crate keeps what its iterator did not consume when the iterator is dropped, so
        // it is always run to the end; a chunk longer than the buffer is fed in pieces, or the
        // bytes past the buffer would be lost.
        for chunk in bytes.chunks(BUFFER / 2) {
            let mut it = self.parser.consume_ubx(chunk);
            while let Some(result) = it.next() {
                let c = &mut self.counters;
                let message = match result {
                    Ok(packet) => {
                        c.frames += 1;
                        match packet {
                            UbxPacket::Proto23(PacketRef::NavPvt(p)) => {
                                let pvt = NavPvt::from_packet(&p);
                                if pvt.is_none() {
                                    c.invalid_frames += 1;
                                }
                                pvt.map(UbxMessage::NavPvt)
                            }
                            UbxPacket::Proto23(PacketRef::AckAck(a)) => Some(UbxMessage::Ack {
                                class: a.class(),
                                id: a.msg_id(),
                            }),
                            UbxPacket::Proto23(PacketRef::AckNak(a)) => Some(UbxMessage::Nak {
                                class: a.class(),
                                id: a.msg_id(),
                            }),
                            _ => {
                                c.ignored_frames += 1;
                                None
                            }
                        }
                    }
                    Err(ParserError::InvalidChecksum { .. }) => {
                        c.checksum_errors += 1;
                        None
                    }
                    Err(ParserError::InvalidPacketLen { .. } | ParserError::OutOfMemory { .. }) => {
                        c.length_errors += 1;
                        None
                    }
                    Err(ParserError::InvalidField { .. }) => {
                        c.invalid_frames += 1;
                        None
                    }
                };
                if let Some(m) = message {
                    on_message(m);
                }
            }
        }
    }

    /// Feeds bytes and returns the messages they complete.
    pub fn feed_vec(&mut self, bytes: &[u8]) -> Vec<UbxMessage> {
        let mut out = Vec::new();
        self.feed(bytes, |m| out.push(m));
        out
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
    let rate = CfgRateBuilder {
        measure_rate_ms: period_ms,
        nav_rate: 1,
        time_ref: AlignmentToReferenceTime::Gps,
    }
    .into_packet_bytes();
    let msg = CfgMsgSinglePortBuilder::set_rate_for::<UbxNavPvt>(1).into_packet_bytes();
    Ok(vec![
        frame(CLASS_CFG, ID_CFG_VALSET, &valset),
        rate.to_vec(),
        msg.to_vec(),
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
