//! CRSF receiver input (TBS Crossfire, ExpressLRS).
//!
//! The wire: 420 000 baud 8N1. A frame is `address, length, type, payload, crc`: `length`
//! counts type + payload + crc (2..=62, so a frame is at most 64 bytes) and the CRC-8 (DVB-S2,
//! polynomial 0xD5) covers type and payload. RC_CHANNELS_PACKED (0x16) carries 16 channels of
//! 11 bits in 22 bytes, scaled to µs as ArduPilot's `AP_RCProtocol_CRSF` does (µs = 880 +
//! raw · 5 / 8: 172 → 987, 992 → 1500, 1811 → 2011). LINK_STATISTICS (0x14) carries RSSI,
//! link quality and SNR.
//!
//! [`CrsfParser`] resyncs by dropping one byte at a time until a window starts with a known
//! address, has a length in bounds and a good CRC; rejected windows are counted by cause.
//! CRSF has no failsafe flag: a receiver that loses the link stops sending channels (ELRS) or
//! reports uplink link quality 0 (Crossfire), so [`CrsfReceiver`] calls pilot input lost on a
//! timeout without channels or on a LINK_STATISTICS frame with uplink LQ 0.

use crate::sbus::{PilotInputLost, PilotInputWatch, RcChannels, unpack_11bit};
use crate::uart::{Scanner, StreamParser, Window};

/// CRSF line rate, baud (8N1).
pub const CRSF_BAUD: u32 = 420_000;
/// Address of the flight controller: what a receiver sends to.
pub const ADDR_FLIGHT_CONTROLLER: u8 = 0xC8;
/// Address of the handset.
pub const ADDR_RADIO: u8 = 0xEA;
/// Address of the receiver.
pub const ADDR_RECEIVER: u8 = 0xEC;
/// Address of the transmitter module (some receivers start frames with it).
pub const ADDR_TRANSMITTER: u8 = 0xEE;
/// Frame type of LINK_STATISTICS.
pub const TYPE_LINK_STATISTICS: u8 = 0x14;
/// Frame type of RC_CHANNELS_PACKED.
pub const TYPE_RC_CHANNELS_PACKED: u8 = 0x16;
/// Smallest `length` byte: type and crc.
pub const LEN_MIN: u8 = 2;
/// Largest `length` byte: a 64-byte frame.
pub const LEN_MAX: u8 = 62;
const FRAME_MAX: usize = LEN_MAX as usize + 2;
const RC_PAYLOAD: usize = 22;
const LINK_STATS_PAYLOAD: usize = 10;

/// CRC-8/DVB-S2 (polynomial 0xD5, init 0) of `bytes`, as CRSF computes it over type + payload.
pub fn crc8_dvb_s2(bytes: &[u8]) -> u8 {
    let mut crc: u8 = 0;
    for &b in bytes {
        crc ^= b;
        for _ in 0..8 {
            crc = if crc & 0x80 != 0 {
                (crc << 1) ^ 0xD5
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// One CRSF channel's raw 11-bit value as a pulse width, µs, exactly as ArduPilot scales it.
pub fn crsf_raw_to_us(raw: u16) -> u16 {
    (u32::from(raw & 0x07FF) * 5 / 8 + 880) as u16
}

/// LINK_STATISTICS as the receiver reports it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LinkStatistics {
    /// Uplink RSSI at antenna 1, dBm (the wire carries it positive: −dBm).
    pub uplink_rssi_ant1_dbm: i16,
    /// Uplink RSSI at antenna 2, dBm.
    pub uplink_rssi_ant2_dbm: i16,
    /// Uplink link quality, % of packets received.
    pub uplink_link_quality: u8,
    /// Uplink SNR, dB.
    pub uplink_snr_db: i8,
    /// Which antenna is active (0 or 1).
    pub active_antenna: u8,
    /// The RF mode (packet rate index).
    pub rf_mode: u8,
    /// The transmitter's power index.
    pub uplink_tx_power: u8,
    /// Downlink RSSI, dBm.
    pub downlink_rssi_dbm: i16,
    /// Downlink link quality, %.
    pub downlink_link_quality: u8,
    /// Downlink SNR, dB.
    pub downlink_snr_db: i8,
}

impl LinkStatistics {
    /// The RSSI of the active antenna, dBm.
    pub fn rssi_dbm(&self) -> i16 {
        if self.active_antenna == 0 {
            self.uplink_rssi_ant1_dbm
        } else {
            self.uplink_rssi_ant2_dbm
        }
    }

    fn decode(p: &[u8]) -> LinkStatistics {
        LinkStatistics {
            uplink_rssi_ant1_dbm: -i16::from(p[0]),
            uplink_rssi_ant2_dbm: -i16::from(p[1]),
            uplink_link_quality: p[2],
            uplink_snr_db: p[3] as i8,
            active_antenna: p[4],
            rf_mode: p[5],
            uplink_tx_power: p[6],
            downlink_rssi_dbm: -i16::from(p[7]),
            downlink_link_quality: p[8],
            downlink_snr_db: p[9] as i8,
        }
    }
}

/// One decoded CRSF frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CrsfFrame {
    /// RC_CHANNELS_PACKED: 16 raw 11-bit channels.
    RcChannels([u16; 16]),
    /// LINK_STATISTICS.
    LinkStatistics(LinkStatistics),
    /// A frame of another type with a good CRC (telemetry, device pings): passed over.
    Other {
        /// Its type byte.
        frame_type: u8,
    },
}

/// The 16 channels of an RC_CHANNELS_PACKED frame as pulse widths, µs.
pub fn channels_us(raw: &[u16; 16]) -> RcChannels {
    let mut us = [0u16; 18];
    for (out, &r) in us.iter_mut().zip(raw) {
        *out = crsf_raw_to_us(r);
    }
    RcChannels { us, count: 16 }
}

/// What a CRSF parser has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct CrsfCounters {
    /// Frames accepted (any type).
    pub frames: u64,
    /// Windows whose CRC did not match.
    pub crc_errors: u64,
    /// Windows whose length byte was out of bounds, or known frames with the wrong payload size.
    pub length_errors: u64,
    /// Bytes dropped while looking for an address byte.
    pub skipped_bytes: u64,
}

/// CRSF framing for [`StreamParser`]: an address, a length in bounds, a good CRC.
#[derive(Clone, Debug, Default)]
pub struct CrsfScanner {
    counters: CrsfCounters,
}

/// A streaming CRSF parser: bytes in, frames out, at most one 64-byte frame buffered.
pub type CrsfParser = StreamParser<CrsfScanner>;

fn is_address(b: u8) -> bool {
    matches!(
        b,
        ADDR_FLIGHT_CONTROLLER | ADDR_RADIO | ADDR_RECEIVER | ADDR_TRANSMITTER
    )
}

impl Scanner for CrsfScanner {
    type Frame = CrsfFrame;
    type Counters = CrsfCounters;
    const MAX_FRAME: usize = FRAME_MAX;

    fn counters(&self) -> CrsfCounters {
        self.counters
    }

    fn scan(&mut self, window: &mut Window) -> Option<CrsfFrame> {
        loop {
            let buf = window.bytes();
            if !is_address(*buf.first()?) {
                self.counters.skipped_bytes += 1;
                window.drop_front(1);
                continue;
            }
            let &length = buf.get(1)?;
            if !(LEN_MIN..=LEN_MAX).contains(&length) {
                self.counters.length_errors += 1;
                window.drop_front(1);
                continue;
            }
            let total = usize::from(length) + 2;
            if buf.len() < total {
                return None;
            }
            let body = &buf[2..total - 1];
            if crc8_dvb_s2(body) != buf[total - 1] {
                self.counters.crc_errors += 1;
                window.drop_front(1);
                continue;
            }
            let (frame_type, payload) = (body[0], &body[1..]);
            let frame = match frame_type {
                TYPE_RC_CHANNELS_PACKED if payload.len() == RC_PAYLOAD => {
                    Some(CrsfFrame::RcChannels(unpack_11bit(payload)))
                }
                TYPE_LINK_STATISTICS if payload.len() == LINK_STATS_PAYLOAD => {
                    Some(CrsfFrame::LinkStatistics(LinkStatistics::decode(payload)))
                }
                TYPE_RC_CHANNELS_PACKED | TYPE_LINK_STATISTICS => None,
                _ => Some(CrsfFrame::Other { frame_type }),
            };
            // A frame with a good CRC is consumed whole, even when its size is wrong for its
            // type: its bytes were sent as one frame.
            window.drop_front(total);
            match frame {
                Some(frame) => {
                    self.counters.frames += 1;
                    return Some(frame);
                }
                None => self.counters.length_errors += 1,
            }
        }
    }
}

/// A CRSF receiver: the parser, the last link statistics and the pilot input watch.
#[derive(Clone, Debug)]
pub struct CrsfReceiver {
    parser: CrsfParser,
    watch: PilotInputWatch,
    link: Option<LinkStatistics>,
}

impl CrsfReceiver {
    /// A receiver that calls input lost after `timeout_us` without channels.
    pub fn new(timeout_us: u64) -> CrsfReceiver {
        CrsfReceiver {
            parser: CrsfParser::new(),
            watch: PilotInputWatch::new("CRSF", timeout_us),
            link: None,
        }
    }

    /// Feeds bytes read at `now_us`.
    pub fn feed(&mut self, now_us: u64, bytes: &[u8]) {
        let watch = &mut self.watch;
        let link = &mut self.link;
        self.parser.feed(bytes, |frame| match frame {
            // A Crossfire receiver that lost the link goes on sending its failsafe channels
            // with uplink LQ 0: those are no pilot input.
            CrsfFrame::RcChannels(raw) => match link {
                Some(stats) if stats.uplink_link_quality == 0 => watch.receiver_failsafe(),
                _ => watch.good(now_us, channels_us(&raw)),
            },
            CrsfFrame::LinkStatistics(stats) => {
                if stats.uplink_link_quality == 0 {
                    watch.receiver_failsafe();
                }
                *link = Some(stats);
            }
            CrsfFrame::Other { .. } => {}
        });
    }

    /// The pilot input at `now_us`, or why there is none.
    pub fn pilot_input(&self, now_us: u64) -> Result<RcChannels, PilotInputLost> {
        self.watch.status(now_us)
    }

    /// The last LINK_STATISTICS received.
    pub fn link_statistics(&self) -> Option<LinkStatistics> {
        self.link
    }

    /// The parser's counters.
    pub fn counters(&self) -> CrsfCounters {
        self.parser.counters()
    }
}
