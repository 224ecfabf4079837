//! SBUS receiver input (Futaba S.BUS, as FrSky, Radiolink and most hobby receivers send it).
//!
//! The wire: 100 000 baud, 8 data bits, even parity, 2 stop bits, inverted (a Linux UART does
//! not invert: the board needs a hardware inverter, see `docs/drivers-serial.md`). A frame is 25
//! bytes: `0x0F`, 22 bytes holding 16 channels of 11 bits (little-endian bit stream), a flags
//! byte (bit 0 ch17, bit 1 ch18, bit 2 frame lost, bit 3 failsafe, the upper nibble unused) and
//! `0x00`. Receivers send one every 7 or 14 ms.
//!
//! [`SbusParser`] is streaming and resyncs on garbage: it drops one byte at a time until a
//! 25-byte window starts with the header, ends with the footer and has the unused flag bits
//! clear, counting every rejected window. [`PilotInputWatch`] turns frames and the time the
//! caller passes (µs since boot; the driver reads no clock) into "pilot input lost" on the
//! failsafe flag or on no good frame for a timeout. The CRSF driver reuses it.

use thiserror::Error;

use crate::uart::{Scanner, StreamParser, Window};

/// SBUS line rate, baud (8E2, inverted).
pub const SBUS_BAUD: u32 = 100_000;
/// Bytes in one SBUS frame.
pub const SBUS_FRAME_LEN: usize = 25;
/// First byte of a frame.
pub const SBUS_HEADER: u8 = 0x0F;
/// Last byte of a frame (SBUS2 receivers put telemetry slot numbers here; those are refused).
pub const SBUS_FOOTER: u8 = 0x00;
/// Flags byte, bit 0: digital channel 17.
pub const FLAG_CH17: u8 = 1 << 0;
/// Flags byte, bit 1: digital channel 18.
pub const FLAG_CH18: u8 = 1 << 1;
/// Flags byte, bit 2: the receiver missed a frame from the transmitter (not a link loss).
pub const FLAG_FRAME_LOST: u8 = 1 << 2;
/// Flags byte, bit 3: the receiver is in failsafe (the link is gone).
pub const FLAG_FAILSAFE: u8 = 1 << 3;

/// ArduPilot's SBUS scaling (`AP_RCProtocol_SBUS`): raw 200..1800 is 1000..2000 µs, so
/// µs = raw · 1000 / 1600 + 875 in integer arithmetic; raw 0..2047 spans 875..2154 µs.
const SBUS_SCALE_MUL: u32 = 1000;
const SBUS_SCALE_DIV: u32 = 1600;
/// µs of raw 0; ArduPilot also treats a first-four channel at or below it as failsafe.
pub const SBUS_SCALE_OFFSET_US: u16 = 875;
/// ArduPilot reports the two digital channels as these pulse widths.
const DIGITAL_LOW_US: u16 = 998;
const DIGITAL_HIGH_US: u16 = 1998;

/// One SBUS channel's raw 11-bit value as a pulse width, µs, exactly as ArduPilot scales it.
pub fn sbus_raw_to_us(raw: u16) -> u16 {
    let raw = u32::from(raw & 0x07FF);
    (raw * SBUS_SCALE_MUL / SBUS_SCALE_DIV) as u16 + SBUS_SCALE_OFFSET_US
}

/// Unpacks 16 channels of 11 bits from 22 bytes, least significant bit first: the layout SBUS
/// and CRSF share.
pub fn unpack_11bit(bytes: &[u8]) -> [u16; 16] {
    let mut raw = [0u16; 16];
    let mut acc: u32 = 0;
    let mut bits = 0;
    let mut next = 0;
    for value in raw.iter_mut() {
        while bits < 11 {
            acc |= u32::from(bytes[next]) << bits;
            next += 1;
            bits += 8;
        }
        *value = (acc & 0x07FF) as u16;
        acc >>= 11;
        bits -= 11;
    }
    raw
}

/// One decoded SBUS frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SbusFrame {
    /// The 16 proportional channels, raw 11-bit values (0..=2047).
    pub raw: [u16; 16],
    /// Digital channel 17.
    pub ch17: bool,
    /// Digital channel 18.
    pub ch18: bool,
    /// The receiver missed a frame (a warning only: ArduPilot does not failsafe on it).
    pub frame_lost: bool,
    /// The receiver says its link is gone.
    pub failsafe: bool,
}

impl SbusFrame {
    /// Decodes one 25-byte window, or `None` when it is not a frame.
    pub fn decode(bytes: &[u8]) -> Option<SbusFrame> {
        if bytes.len() != SBUS_FRAME_LEN {
            return None;
        }
        let flags = bytes[23];
        if bytes[0] != SBUS_HEADER || bytes[24] != SBUS_FOOTER || flags & 0xF0 != 0 {
            return None;
        }
        Some(SbusFrame {
            raw: unpack_11bit(&bytes[1..23]),
            ch17: flags & FLAG_CH17 != 0,
            ch18: flags & FLAG_CH18 != 0,
            frame_lost: flags & FLAG_FRAME_LOST != 0,
            failsafe: flags & FLAG_FAILSAFE != 0,
        })
    }

    /// The 18 channels as pulse widths, µs (16 proportional, then ch17 and ch18 as 998/1998).
    pub fn channels_us(&self) -> RcChannels {
        let mut us = [0u16; 18];
        for (out, raw) in us.iter_mut().zip(self.raw) {
            *out = sbus_raw_to_us(raw);
        }
        us[16] = if self.ch17 {
            DIGITAL_HIGH_US
        } else {
            DIGITAL_LOW_US
        };
        us[17] = if self.ch18 {
            DIGITAL_HIGH_US
        } else {
            DIGITAL_LOW_US
        };
        RcChannels { us, count: 18 }
    }

    /// Whether this frame means the pilot is gone: the failsafe flag, or (as ArduPilot checks,
    /// SBUS being a weak protocol) one of the first four channels at or below 875 µs, which no
    /// stick position gives.
    pub fn is_failsafe(&self) -> bool {
        self.failsafe
            || self.raw[..4]
                .iter()
                .any(|&r| sbus_raw_to_us(r) <= SBUS_SCALE_OFFSET_US)
    }
}

/// What an SBUS parser has seen.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SbusCounters {
    /// Frames accepted.
    pub frames: u64,
    /// 25-byte windows that started with the header but were not a frame.
    pub bad_frames: u64,
    /// Bytes dropped while looking for a header.
    pub skipped_bytes: u64,
}

/// SBUS framing for [`StreamParser`]: a header, 25 bytes that decode, or one byte dropped.
#[derive(Clone, Debug, Default)]
pub struct SbusScanner {
    counters: SbusCounters,
}

/// A streaming SBUS parser: bytes in, frames out, never more than one frame buffered.
pub type SbusParser = StreamParser<SbusScanner>;

impl Scanner for SbusScanner {
    type Frame = SbusFrame;
    type Counters = SbusCounters;
    const MAX_FRAME: usize = SBUS_FRAME_LEN;

    fn scan(&mut self, window: &mut Window) -> Option<SbusFrame> {
        loop {
            let bytes = window.bytes();
            if *bytes.first()? != SBUS_HEADER {
                self.counters.skipped_bytes += 1;
                window.drop_front(1);
                continue;
            }
            if bytes.len() < SBUS_FRAME_LEN {
                return None;
            }
            match SbusFrame::decode(&bytes[..SBUS_FRAME_LEN]) {
                Some(frame) => {
                    window.drop_front(SBUS_FRAME_LEN);
                    self.counters.frames += 1;
                    return Some(frame);
                }
                None => {
                    self.counters.bad_frames += 1;
                    window.drop_front(1);
                }
            }
        }
    }

    fn counters(&self) -> SbusCounters {
        self.counters
    }
}

/// Pilot input as pulse widths, µs, the way RC_CHANNELS reports them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RcChannels {
    /// Channel pulse widths, µs; entries past `count` are 0.
    pub us: [u16; 18],
    /// How many channels the receiver sends.
    pub count: u8,
}

/// Why pilot input is lost.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LostReason {
    /// No good frame since the receiver was opened.
    NeverReceived,
    /// The receiver said so (SBUS failsafe flag or an impossible first-four channel; CRSF
    /// uplink link quality 0).
    ReceiverFailsafe,
    /// No good frame for longer than the timeout.
    Timeout {
        /// Time since the last good frame, µs.
        silent_us: u64,
    },
}

impl std::fmt::Display for LostReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LostReason::NeverReceived => write!(f, "no frame received yet"),
            LostReason::ReceiverFailsafe => write!(f, "the receiver reports failsafe"),
            LostReason::Timeout { silent_us } => {
                write!(f, "no good frame for {} ms", silent_us / 1000)
            }
        }
    }
}

/// Pilot input lost, naming the receiver.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Error)]
#[error("{device}: pilot input lost: {reason}")]
pub struct PilotInputLost {
    /// The receiver ("SBUS", "CRSF").
    pub device: &'static str,
    /// Why.
    pub reason: LostReason,
}

/// Turns receiver frames and the caller's time into pilot input or "pilot input lost".
#[derive(Clone, Debug)]
pub struct PilotInputWatch {
    device: &'static str,
    timeout_us: u64,
    last: Option<(u64, RcChannels)>,
    failsafe: bool,
}

impl PilotInputWatch {
    /// A watch for `device` that calls input lost after `timeout_us` without a good frame
    /// (ArduPilot's RC failsafe waits 500 ms, `RC_FS_TIMEOUT`).
    pub fn new(device: &'static str, timeout_us: u64) -> PilotInputWatch {
        PilotInputWatch {
            device,
            timeout_us,
            last: None,
            failsafe: false,
        }
    }

    /// A frame that carries good pilot input, received at `now_us`.
    pub fn good(&mut self, now_us: u64, channels: RcChannels) {
        self.last = Some((now_us, channels));
        self.failsafe = false;
    }

    /// A frame in which the receiver says the link is gone: input is lost at once, and stays
    /// lost until the next good frame.
    pub fn receiver_failsafe(&mut self) {
        self.failsafe = true;
    }

    /// The pilot input at `now_us`, or why there is none.
    pub fn status(&self, now_us: u64) -> Result<RcChannels, PilotInputLost> {
        let lost = |reason| PilotInputLost {
            device: self.device,
            reason,
        };
        let Some((at, channels)) = self.last else {
            return Err(lost(LostReason::NeverReceived));
        };
        if self.failsafe {
            return Err(lost(LostReason::ReceiverFailsafe));
        }
        let silent_us = now_us.saturating_sub(at);
        if silent_us > self.timeout_us {
            return Err(lost(LostReason::Timeout { silent_us }));
        }
        Ok(channels)
    }
}

/// An SBUS receiver: the parser and the watch, fed with bytes and the time they were read.
#[derive(Clone, Debug)]
pub struct SbusReceiver {
    parser: SbusParser,
    watch: PilotInputWatch,
    last_frame: Option<SbusFrame>,
}

impl SbusReceiver {
    /// A receiver that calls input lost after `timeout_us` without a good frame.
    pub fn new(timeout_us: u64) -> SbusReceiver {
        SbusReceiver {
            parser: SbusParser::new(),
            watch: PilotInputWatch::new("SBUS", timeout_us),
            last_frame: None,
        }
    }

    /// Feeds bytes read at `now_us`.
    pub fn feed(&mut self, now_us: u64, bytes: &[u8]) {
        let watch = &mut self.watch;
        let last = &mut self.last_frame;
        self.parser.feed(bytes, |frame| {
            if frame.is_failsafe() {
                watch.receiver_failsafe();
            } else {
                watch.good(now_us, frame.channels_us());
            }
            *last = Some(frame);
        });
    }

    /// The pilot input at `now_us`, or why there is none.
    pub fn pilot_input(&self, now_us: u64) -> Result<RcChannels, PilotInputLost> {
        self.watch.status(now_us)
    }

    /// The last frame decoded, failsafe or not (for logs and the frame-lost flag).
    pub fn last_frame(&self) -> Option<SbusFrame> {
        self.last_frame
    }

    /// The parser's counters.
    pub fn counters(&self) -> SbusCounters {
        self.parser.counters()
    }
}
