//! The one MAVLink frame scanner of the vehicle and the bridge: finds v1 and v2 frames (signed
//! or not) in datagrams and byte streams, checks the CRC of every id the dialect knows,
//! resynchronises after garbage and counts what it skipped and why. It hands out borrowed
//! views of the input ([`Frame`]): nothing is copied or allocated per frame.
//!
//! rust-mavlink's reader drops unknown ids and never reports CRC errors, which neither a router
//! nor a vehicle that counts link errors can live with, so only its CRC_EXTRA table and target
//! field layout are borrowed (see [`MessageTable`]). What to do with an id the dialect lacks
//! is the caller's ([`UnknownIds`]): a router forwards it unchecked, a vehicle drops it.
//!
//! [`encode`] builds the frames a program sends (the vehicle; the bridge forwards bytes).

mod crc;
mod encode;
mod table;

pub use crc::frame_crc;
pub use encode::{Payload, Sender, Signer, encode, framed_len};
pub use table::MessageTable;

pub use crate::signing::IFLAG_SIGNED;
use crate::signing::{FrameView, Trailer};

/// Start byte of a MAVLink 1 frame.
pub const STX_V1: u8 = 0xFE;
/// Start byte of a MAVLink 2 frame.
pub const STX_V2: u8 = 0xFD;
/// Length of the signature trailer of a signed MAVLink 2 frame.
pub const SIGNATURE_LEN: usize = crate::signing::TRAILER_LEN;
/// The longest possible frame (v2, 255-byte payload, signed).
pub const MAX_FRAME_LEN: usize = V2_HEADER + 255 + 2 + SIGNATURE_LEN;

const V1_HEADER: usize = 6;
const V2_HEADER: usize = 10;

/// A `(sysid, compid)` pair.
pub type Address = (u8, u8);

/// What a scan does with a frame whose message id the dialect lacks: its CRC cannot be
/// checked (the CRC_EXTRA is unknown), so the caller decides.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UnknownIds {
    /// Hand it out unchanged (a router: mavlink-router does the same). Garbage holding a start
    /// byte could pass for such a frame and swallow a real one, so it is taken only where the
    /// next frame starts or the datagram ends.
    Forward,
    /// Skip it and count it in [`Counters::unknown_ids`] (a vehicle: nothing unchecked acts).
    Drop,
}

/// MAVLink protocol version of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub enum Version {
    /// MAVLink 1 (STX 0xFE).
    V1,
    /// MAVLink 2 (STX 0xFD).
    V2,
}

impl From<Version> for mavlink::MavlinkVersion {
    fn from(v: Version) -> Self {
        match v {
            Version::V1 => mavlink::MavlinkVersion::V1,
            Version::V2 => mavlink::MavlinkVersion::V2,
        }
    }
}

/// The header fields of one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Header {
    /// Protocol version.
    pub version: Version,
    /// Payload length as sent (MAVLink 2 trims trailing zeros).
    pub payload_len: u8,
    /// Packet sequence number.
    pub seq: u8,
    /// Sender system id.
    pub sysid: u8,
    /// Sender component id.
    pub compid: u8,
    /// Message id.
    pub msgid: u32,
    /// Whether the frame carries a signature trailer.
    pub signed: bool,
    /// Whether the dialect knows the id (so the CRC was checked).
    pub known: bool,
}

impl Header {
    /// The sender, `(sysid, compid)`.
    pub fn source(&self) -> Address {
        (self.sysid, self.compid)
    }

    fn len(&self) -> usize {
        match self.version {
            Version::V1 => V1_HEADER,
            Version::V2 => V2_HEADER,
        }
    }
}

/// One complete frame: its header and all its bytes, STX to CRC or signature, borrowed from
/// the scanned input.
#[derive(Clone, Copy, Debug)]
pub struct Frame<'a> {
    /// Parsed header.
    pub header: Header,
    /// The frame exactly as received.
    pub bytes: &'a [u8],
}

impl<'a> Frame<'a> {
    /// The payload as sent.
    #[inline]
    pub fn payload(&self) -> &'a [u8] {
        let start = self.header.len();
        &self.bytes[start..start + self.header.payload_len as usize]
    }

    /// A payload byte; bytes past the sent length are zero (MAVLink 2 trims trailing zeros).
    #[inline]
    pub fn payload_byte(&self, offset: usize) -> u8 {
        self.payload().get(offset).copied().unwrap_or(0)
    }

    /// `(target_system, target_component)`; 0 means broadcast or that the message has no target.
    #[inline]
    pub fn target(&self, table: &MessageTable) -> Address {
        let (sys, comp) = table.target_offsets(self.header.msgid);
        let field = |ofs: Option<usize>| ofs.map_or(0, |o| self.payload_byte(o));
        (field(sys), field(comp))
    }

    /// Everything the signature covers, and the signature trailer itself, if signed.
    pub fn signature_parts(&self) -> Option<(&'a [u8], &'a [u8])> {
        if !self.header.signed {
            return None;
        }
        let split = self.bytes.len() - SIGNATURE_LEN;
        Some(self.bytes.split_at(split))
    }

    /// The signature trailer, if signed.
    pub fn trailer(&self) -> Option<Trailer> {
        self.view().trailer()
    }

    /// The frame as the signing policy reads it.
    pub fn view(&self) -> FrameView<'a> {
        let h = &self.header;
        FrameView {
            msgid: h.msgid,
            sysid: h.sysid,
            compid: h.compid,
            signed: h.signed,
            bytes: self.bytes,
        }
    }
}

/// What a framer found and skipped, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct Counters {
    /// Frames found (CRC good, or id unknown and forwarded).
    pub frames: u64,
    /// Bytes in those frames.
    pub frame_bytes: u64,
    /// Frames of a known id whose CRC failed (a corrupt frame counts once, not once per start
    /// byte inside it).
    pub crc_errors: u64,
    /// Frames of an id the dialect lacks: forwarded unchecked ([`UnknownIds::Forward`]) or
    /// dropped ([`UnknownIds::Drop`]).
    pub unknown_ids: u64,
    /// Bytes that belonged to no frame.
    pub garbage_bytes: u64,
    /// Candidate frames with incompatibility flags we do not implement (dropped: such a frame
    /// cannot be read or forwarded safely).
    pub bad_flags: u64,
}

impl Counters {
    /// What was counted since `before` (an earlier copy of the same counters).
    pub fn since(&self, before: &Counters) -> Counters {
        Counters {
            frames: self.frames - before.frames,
            frame_bytes: self.frame_bytes - before.frame_bytes,
            crc_errors: self.crc_errors - before.crc_errors,
            unknown_ids: self.unknown_ids - before.unknown_ids,
            garbage_bytes: self.garbage_bytes - before.garbage_bytes,
            bad_flags: self.bad_flags - before.bad_flags,
        }
    }
}

impl std::ops::AddAssign for Counters {
    fn add_assign(&mut self, o: Counters) {
        self.frames += o.frames;
        self.frame_bytes += o.frame_bytes;
        self.crc_errors += o.crc_errors;
        self.unknown_ids += o.unknown_ids;
        self.garbage_bytes += o.garbage_bytes;
        self.bad_flags += o.bad_flags;
    }
}

impl std::ops::Add for Counters {
    type Output = Counters;
    fn add(mut self, o: Counters) -> Counters {
        self += o;
        self
    }
}

/// What a scan reports as it goes.
#[derive(Clone, Copy, Debug)]
pub enum Scanned<'a> {
    /// A complete frame.
    Frame(Frame<'a>),
    /// A frame of a known id whose CRC failed, with the source its header claims (which may be
    /// as corrupt as the rest of it).
    CrcError(Address),
}

/// Why a candidate at a start byte is not a frame.
enum Reject {
    /// A known id whose CRC failed: the source its header claims, the length it claims.
    Crc(Address, usize),
    /// Incompatibility flags we do not implement.
    Flags,
    /// An id the dialect lacks, under [`UnknownIds::Drop`].
    Unknown,
    /// Anything else that cannot be a frame.
    FalseStart,
}

/// The outcome of looking for a frame at one STX.
enum Candidate {
    Frame(Header, usize),
    /// Not a frame.
    Bad(Reject),
    NeedMore,
}

#[inline]
fn candidate(buf: &[u8], eof: bool, table: &MessageTable, unknown: UnknownIds) -> Candidate {
    let (header_len, payload_len, msgid, signed) = match buf[0] {
        STX_V2 => {
            if buf.len() < V2_HEADER {
                return Candidate::NeedMore;
            }
            if buf[2] & !IFLAG_SIGNED != 0 {
                return Candidate::Bad(Reject::Flags);
            }
            let msgid = u32::from_le_bytes([buf[7], buf[8], buf[9], 0]);
            (
                V2_HEADER,
                buf[1] as usize,
                msgid,
                buf[2] & IFLAG_SIGNED != 0,
            )
        }
        _ => {
            if buf.len() < V1_HEADER {
                return Candidate::NeedMore;
            }
            (V1_HEADER, buf[1] as usize, buf[5] as u32, false)
        }
    };
    let crc_at = header_len + payload_len;
    let total = crc_at + 2 + if signed { SIGNATURE_LEN } else { 0 };
    if buf.len() < total {
        return Candidate::NeedMore;
    }
    if buf[0] == STX_V2 && payload_len == 0 {
        // MAVLink 2 never trims the first payload byte: a zero length is a false start.
        return Candidate::Bad(Reject::FalseStart);
    }
    let info = table.lookup(msgid);
    if !info.known {
        match unknown {
            UnknownIds::Drop => return Candidate::Bad(Reject::Unknown),
            // With no CRC to check, accept it only where the next frame starts (or the
            // datagram ends); on a stream that means waiting for the next byte.
            UnknownIds::Forward => match buf.get(total) {
                Some(&next) if next != STX_V2 && next != STX_V1 => {
                    return Candidate::Bad(Reject::FalseStart);
                }
                Some(_) => {}
                None if eof => {}
                None => return Candidate::NeedMore,
            },
        }
    }
    let version = if buf[0] == STX_V2 {
        Version::V2
    } else {
        Version::V1
    };
    // v2 has incompat and compat flags between len and seq.
    let at = if version == Version::V2 { 4 } else { 2 };
    let header = Header {
        version,
        payload_len: payload_len as u8,
        seq: buf[at],
        sysid: buf[at + 1],
        compid: buf[at + 2],
        msgid,
        signed,
        known: info.known,
    };
    if info.known {
        let crc = frame_crc(&buf[1..crc_at], info.crc_extra);
        if crc != u16::from_le_bytes([buf[crc_at], buf[crc_at + 1]]) {
            return Candidate::Bad(Reject::Crc(header.source(), total));
        }
    }
    Candidate::Frame(header, total)
}

/// Scans `buf` for frames and hands each to `on_frame`. With `eof`, a frame cut off at the end
/// is garbage (a datagram); without it, the scan stops there and the returned offset says where
/// the unconsumed tail begins (a stream).
#[inline]
pub fn scan(
    buf: &[u8],
    eof: bool,
    table: &MessageTable,
    unknown: UnknownIds,
    stats: &mut Counters,
    mut on_frame: impl FnMut(Frame<'_>),
) -> usize {
    scan_events(buf, eof, table, unknown, stats, |e| {
        if let Scanned::Frame(f) = e {
            on_frame(f)
        }
    })
}

/// [`scan`], reporting CRC errors (with their claimed source) as well as frames.
#[inline]
pub fn scan_events(
    buf: &[u8],
    eof: bool,
    table: &MessageTable,
    unknown: UnknownIds,
    stats: &mut Counters,
    on_event: impl FnMut(Scanned<'_>),
) -> usize {
    scan_from(buf, eof, table, unknown, stats, 0, on_event).0
}

/// [`scan_events`] with `bad_until` carried in and out (returned after the offset): bytes of
/// `buf` before it belong to a frame already counted as a CRC error (a stream's corrupt frame
/// can span two reads).
#[inline]
fn scan_from(
    buf: &[u8],
    eof: bool,
    table: &MessageTable,
    unknown: UnknownIds,
    stats: &mut Counters,
    mut bad_until: usize,
    mut on_event: impl FnMut(Scanned<'_>),
) -> (usize, usize) {
    let mut pos = 0;
    // Candidates inside a frame counted as a CRC error that fail too are echoes of the same
    // corruption, not new errors.
    while pos < buf.len() {
        let Some(skip) = buf[pos..].iter().position(|&b| b == STX_V2 || b == STX_V1) else {
            stats.garbage_bytes += (buf.len() - pos) as u64;
            return (buf.len(), bad_until);
        };
        stats.garbage_bytes += skip as u64;
        pos += skip;
        match candidate(&buf[pos..], eof, table, unknown) {
            Candidate::Frame(header, len) => {
                let bytes = &buf[pos..pos + len];
                stats.frames += 1;
                stats.frame_bytes += len as u64;
                if !header.known {
                    stats.unknown_ids += 1;
                }
                on_event(Scanned::Frame(Frame { header, bytes }));
                pos += len;
            }
            Candidate::Bad(why) => {
                match why {
                    Reject::Crc(source, len) if pos >= bad_until => {
                        stats.crc_errors += 1;
                        bad_until = pos + len;
                        on_event(Scanned::CrcError(source));
                    }
                    Reject::Flags => stats.bad_flags += 1,
                    Reject::Unknown => stats.unknown_ids += 1,
                    Reject::Crc(..) | Reject::FalseStart => {}
                }
                // Move on by one byte only: a real frame may start inside the false candidate.
                stats.garbage_bytes += 1;
                pos += 1;
            }
            Candidate::NeedMore if eof => {
                stats.garbage_bytes += 1;
                pos += 1;
            }
            Candidate::NeedMore => return (pos, bad_until),
        }
    }
    (pos, bad_until)
}

/// Whether a datagram holds at least one frame (a good CRC, or an unknown id the policy
/// forwards): only such a sender is a peer worth answering.
pub fn holds_frame(datagram: &[u8], table: &MessageTable, unknown: UnknownIds) -> bool {
    let mut found = false;
    scan(
        datagram,
        true,
        table,
        unknown,
        &mut Counters::default(),
        |_| found = true,
    );
    found
}

/// Frames a byte stream (serial, TCP): keeps an unfinished frame between reads. What it keeps
/// is at most one frame's worth ([`MAX_FRAME_LEN`] and the byte after it), whatever the link
/// sends.
#[derive(Debug, Clone)]
pub struct StreamFramer {
    tail: Vec<u8>,
    /// Where, in `tail`, the last frame counted as a CRC error ends.
    bad_until: usize,
    unknown: UnknownIds,
    /// Counters of everything fed so far.
    pub stats: Counters,
}

impl StreamFramer {
    /// A framer with `unknown` as its policy for ids the dialect lacks.
    pub fn new(unknown: UnknownIds) -> StreamFramer {
        StreamFramer {
            tail: Vec::new(),
            bad_until: 0,
            unknown,
            stats: Counters::default(),
        }
    }

    /// Feeds newly read bytes; each complete frame goes to `on_frame`.
    #[inline]
    pub fn feed(&mut self, data: &[u8], table: &MessageTable, mut on_frame: impl FnMut(Frame<'_>)) {
        self.feed_events(data, table, |e| {
            if let Scanned::Frame(f) = e {
                on_frame(f)
            }
        })
    }

    /// [`StreamFramer::feed`], reporting CRC errors as well (see [`scan_events`]).
    #[inline]
    pub fn feed_events(
        &mut self,
        data: &[u8],
        table: &MessageTable,
        on_event: impl FnMut(Scanned<'_>),
    ) {
        let (unknown, stats, bad) = (self.unknown, &mut self.stats, self.bad_until);
        let (used, bad) = if self.tail.is_empty() {
            let (used, bad) = scan_from(data, false, table, unknown, stats, bad, on_event);
            self.tail.extend_from_slice(&data[used..]);
            (used, bad)
        } else {
            self.tail.extend_from_slice(data);
            let (used, bad) = scan_from(&self.tail, false, table, unknown, stats, bad, on_event);
            self.tail.drain(..used);
            (used, bad)
        };
        self.bad_until = bad.saturating_sub(used);
        // The scan stops only at a candidate still short of its claimed length, which is at
        // most a frame (and, for a forwarded unknown id, the byte after it).
        debug_assert!(self.tail.len() <= MAX_FRAME_LEN + 1);
    }

    /// Bytes kept back as the start of an unfinished frame.
    pub fn buffered(&self) -> usize {
        self.tail.len()
    }

    /// Forgets a partial frame, e.g. when the device went away mid-frame.
    pub fn reset(&mut self) {
        self.stats.garbage_bytes += self.tail.len() as u64;
        self.tail.clear();
        self.bad_until = 0;
    }
}

#[cfg(test)]
mod fuzz;
#[cfg(any(test, feature = "testkit"))]
pub mod testkit;
#[cfg(test)]
mod tests;
