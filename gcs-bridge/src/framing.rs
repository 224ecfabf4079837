//! MAVLink v1/v2 framing of our own: finds frames in a byte stream, checks the CRC of the ids the
//! dialect knows, passes unknown ids through intact and resynchronises after garbage.
//!
//! rust-mavlink's reader drops unknown ids and never reports CRC errors, which a router cannot
//! live with, so only its extra-CRC table and target-field layout are borrowed here.

use std::sync::OnceLock;

use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;

use crate::routing::Address;

/// Start byte of a MAVLink 1 frame.
pub const STX_V1: u8 = 0xFE;
/// Start byte of a MAVLink 2 frame.
pub const STX_V2: u8 = 0xFD;
/// Incompatibility flag of a signed MAVLink 2 frame.
pub const IFLAG_SIGNED: u8 = 0x01;
/// Length of the signature trailer of a signed MAVLink 2 frame.
pub const SIGNATURE_LEN: usize = 13;
/// The longest possible frame (v2, 255-byte payload, signed).
pub const MAX_FRAME_LEN: usize = 10 + 255 + 2 + SIGNATURE_LEN;

const V1_HEADER: usize = 6;
const V2_HEADER: usize = 10;
const NO_FIELD: u8 = u8::MAX;
/// Ids above this are not in any dialect we ship; they are treated as unknown.
const TABLE_SIZE: usize = 1 << 16;

/// What the dialect says about one message id.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct MsgInfo {
    known: bool,
    crc_extra: u8,
    target_system: u8,
    target_component: u8,
}

const UNKNOWN: MsgInfo = MsgInfo {
    known: false,
    crc_extra: 0,
    target_system: NO_FIELD,
    target_component: NO_FIELD,
};

/// The extra-CRC and target-field offsets of every message of the ardupilotmega dialect.
pub struct MessageTable {
    info: Vec<MsgInfo>,
}

impl std::fmt::Debug for MessageTable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let known = self.info.iter().filter(|i| i.known).count();
        write!(f, "MessageTable({known} known ids)")
    }
}

impl MessageTable {
    /// The table for the ardupilotmega dialect, built once per process.
    pub fn get() -> &'static MessageTable {
        static TABLE: OnceLock<MessageTable> = OnceLock::new();
        TABLE.get_or_init(MessageTable::build)
    }

    fn build() -> MessageTable {
        let mut info = vec![UNKNOWN; TABLE_SIZE];
        for (id, slot) in info.iter_mut().enumerate() {
            let id = id as u32;
            let crc_extra = MavMessage::extra_crc(id);
            // extra_crc is 0 for unknown ids, but 0 is also a legal extra CRC: ask the dialect.
            let Some(mut msg) = MavMessage::default_message_from_id(id) else {
                continue;
            };
            *slot = MsgInfo {
                known: true,
                crc_extra,
                target_system: field_offset(&mut msg, |m| m.target_system_id_mut()),
                target_component: field_offset(&mut msg, |m| m.target_component_id_mut()),
            };
        }
        MessageTable { info }
    }

    fn lookup(&self, msgid: u32) -> MsgInfo {
        self.info.get(msgid as usize).copied().unwrap_or(UNKNOWN)
    }

    /// Whether the dialect knows this id (and so its CRC can be checked).
    pub fn is_known(&self, msgid: u32) -> bool {
        self.lookup(msgid).known
    }
}

/// Finds a target field's byte offset in the payload by serialising the message with two
/// different values in it: the one byte that changes is the field.
fn field_offset(msg: &mut MavMessage, field: impl Fn(&mut MavMessage) -> Option<&mut u8>) -> u8 {
    let mut a = [0u8; 255];
    let mut b = [0u8; 255];
    let Some(f) = field(msg) else {
        return NO_FIELD;
    };
    *f = 0xAA;
    msg.ser(mavlink::MavlinkVersion::V2, &mut a);
    if let Some(f) = field(msg) {
        *f = 0x55;
    }
    msg.ser(mavlink::MavlinkVersion::V2, &mut b);
    a.iter()
        .zip(&b)
        .position(|(x, y)| x != y)
        .map_or(NO_FIELD, |p| p as u8)
}

/// MAVLink protocol version of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Version {
    /// MAVLink 1 (STX 0xFE).
    V1,
    /// MAVLink 2 (STX 0xFD).
    V2,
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
}

/// One complete frame: its header and all its bytes, STX to CRC or signature.
#[derive(Clone, Copy, Debug)]
pub struct Frame<'a> {
    /// Parsed header.
    pub header: Header,
    /// The frame exactly as received.
    pub bytes: &'a [u8],
}

impl<'a> Frame<'a> {
    fn header_len(&self) -> usize {
        match self.header.version {
            Version::V1 => V1_HEADER,
            Version::V2 => V2_HEADER,
        }
    }

    /// The payload as sent.
    pub fn payload(&self) -> &'a [u8] {
        let start = self.header_len();
        &self.bytes[start..start + self.header.payload_len as usize]
    }

    /// A payload byte; bytes past the sent length are zero (MAVLink 2 trims trailing zeros).
    pub fn payload_byte(&self, offset: usize) -> u8 {
        self.payload().get(offset).copied().unwrap_or(0)
    }

    /// `(target_system, target_component)`; 0 means broadcast or that the message has no target.
    pub fn target(&self, table: &MessageTable) -> (u8, u8) {
        let info = table.lookup(self.header.msgid);
        let field = |ofs: u8| {
            if ofs == NO_FIELD {
                0
            } else {
                self.payload_byte(ofs as usize)
            }
        };
        (field(info.target_system), field(info.target_component))
    }

    /// Everything the signature covers, and the signature trailer itself, if signed.
    pub fn signature_parts(&self) -> Option<(&'a [u8], &'a [u8])> {
        if !self.header.signed {
            return None;
        }
        let split = self.bytes.len() - SIGNATURE_LEN;
        Some(self.bytes.split_at(split))
    }
}

/// Framing counters of one input (an endpoint link).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct FramingStats {
    /// Frames found (CRC good, or id unknown).
    pub frames: u64,
    /// Bytes in those frames.
    pub frame_bytes: u64,
    /// Frames of a known id whose CRC failed.
    pub crc_errors: u64,
    /// Frames passed through without a CRC check because the id is unknown.
    pub unknown_ids: u64,
    /// Bytes that belonged to no frame.
    pub garbage_bytes: u64,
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

/// The outcome of looking for a frame at one STX.
enum Candidate {
    Frame(Header, usize),
    /// Not a frame; `crc_of` holds the claimed source when it failed only its CRC check.
    Bad {
        crc_of: Option<Address>,
        len: usize,
    },
    NeedMore,
}

fn candidate(buf: &[u8], eof: bool, table: &MessageTable) -> Candidate {
    let (header_len, payload_len, msgid, signed) = match buf[0] {
        STX_V2 => {
            if buf.len() < V2_HEADER {
                return Candidate::NeedMore;
            }
            if buf[2] & !IFLAG_SIGNED != 0 {
                // An incompat flag we do not understand: the frame cannot be forwarded safely.
                return Candidate::Bad {
                    crc_of: None,
                    len: 1,
                };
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
        return Candidate::Bad {
            crc_of: None,
            len: 1,
        };
    }
    let info = table.lookup(msgid);
    if !info.known {
        // An unknown id has no CRC to check, so garbage holding an STX could pass for one and
        // swallow the real frame after it. Accept it only where the next frame starts (or the
        // datagram ends); on a stream that means waiting for the next byte.
        match buf.get(total) {
            Some(&next) if next != STX_V2 && next != STX_V1 => {
                return Candidate::Bad {
                    crc_of: None,
                    len: 1,
                };
            }
            Some(_) => {}
            None if eof => {}
            None => return Candidate::NeedMore,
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
        let crc = mavlink::calculate_crc(&buf[1..crc_at], info.crc_extra);
        if crc != u16::from_le_bytes([buf[crc_at], buf[crc_at + 1]]) {
            return Candidate::Bad {
                crc_of: Some(header.source()),
                len: total,
            };
        }
    }
    Candidate::Frame(header, total)
}

/// Scans `buf` for frames and hands each to `on_frame`. With `eof`, a frame cut off at the end
/// is garbage (a datagram); without it, the scan stops there and the returned offset says where
/// the unconsumed tail begins (a stream).
pub fn scan(
    buf: &[u8],
    eof: bool,
    table: &MessageTable,
    stats: &mut FramingStats,
    mut on_frame: impl FnMut(Frame<'_>),
) -> usize {
    scan_events(buf, eof, table, stats, |e| {
        if let Scanned::Frame(f) = e {
            on_frame(f)
        }
    })
}

/// [`scan`], reporting CRC errors (with their claimed source) as well as frames.
pub fn scan_events(
    buf: &[u8],
    eof: bool,
    table: &MessageTable,
    stats: &mut FramingStats,
    mut on_event: impl FnMut(Scanned<'_>),
) -> usize {
    let mut pos = 0;
    // Bytes up to here belong to a frame already counted as a CRC error; candidates inside it
    // that fail too are echoes of the same corruption, not new errors.
    let mut bad_until = 0;
    while pos < buf.len() {
        let Some(skip) = buf[pos..].iter().position(|&b| b == STX_V2 || b == STX_V1) else {
            stats.garbage_bytes += (buf.len() - pos) as u64;
            return buf.len();
        };
        stats.garbage_bytes += skip as u64;
        pos += skip;
        match candidate(&buf[pos..], eof, table) {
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
            Candidate::Bad { crc_of, len } => {
                if let Some(source) = crc_of
                    && pos >= bad_until
                {
                    stats.crc_errors += 1;
                    bad_until = pos + len;
                    on_event(Scanned::CrcError(source));
                }
                // Move on by one byte only: a real frame may start inside the false candidate.
                stats.garbage_bytes += 1;
                pos += 1;
            }
            Candidate::NeedMore if eof => {
                stats.garbage_bytes += 1;
                pos += 1;
            }
            Candidate::NeedMore => return pos,
        }
    }
    pos
}

/// Frames a byte stream (serial, TCP): keeps an unfinished frame between reads.
#[derive(Debug, Default)]
pub struct StreamFramer {
    tail: Vec<u8>,
    /// Counters of everything fed so far.
    pub stats: FramingStats,
}

impl StreamFramer {
    /// Feeds newly read bytes; each complete frame goes to `on_frame`.
    pub fn feed(&mut self, data: &[u8], table: &MessageTable, mut on_frame: impl FnMut(Frame<'_>)) {
        self.feed_events(data, table, |e| {
            if let Scanned::Frame(f) = e {
                on_frame(f)
            }
        })
    }

    /// [`StreamFramer::feed`], reporting CRC errors as well (see [`scan_events`]).
    pub fn feed_events(
        &mut self,
        data: &[u8],
        table: &MessageTable,
        on_event: impl FnMut(Scanned<'_>),
    ) {
        if self.tail.is_empty() {
            let used = scan_events(data, false, table, &mut self.stats, on_event);
            self.tail.extend_from_slice(&data[used..]);
        } else {
            self.tail.extend_from_slice(data);
            let used = scan_events(&self.tail, false, table, &mut self.stats, on_event);
            self.tail.drain(..used);
        }
    }

    /// Forgets a partial frame, e.g. when the device went away mid-frame.
    pub fn reset(&mut self) {
        self.stats.garbage_bytes += self.tail.len() as u64;
        self.tail.clear();
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavModeFlag,
    };
    use mavlink::{MavHeader, MavlinkVersion};

    /// Serialises a message as one frame.
    pub fn frame_of(version: MavlinkVersion, sysid: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
        let header = MavHeader {
            system_id: sysid.into(),
            component_id: 1,
            sequence: seq,
        };
        let mut out = Vec::new();
        mavlink::write_versioned_msg(&mut out, version, header, msg).unwrap();
        out
    }

    /// A HEARTBEAT frame from `sysid`.
    pub fn heartbeat(sysid: u8, seq: u8) -> Vec<u8> {
        frame_of(
            MavlinkVersion::V2,
            sysid,
            seq,
            // The dialect's default base_mode is SAFETY_ARMED; a test vehicle starts disarmed.
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                base_mode: MavModeFlag::empty(),
                ..Default::default()
            }),
        )
    }

    /// A COMMAND_LONG from `sysid` to `(target_system, target_component)`.
    pub fn command(sysid: u8, target: (u8, u8)) -> Vec<u8> {
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: target.0,
            target_component: target.1,
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            ..Default::default()
        });
        frame_of(MavlinkVersion::V2, sysid, 0, &msg)
    }

    /// A v2 frame of an id no dialect knows, with a CRC computed as if its extra CRC were 0.
    pub fn unknown_frame(sysid: u8, payload: &[u8]) -> Vec<u8> {
        let mut f = vec![
            STX_V2,
            payload.len() as u8,
            0,
            0,
            0,
            sysid,
            1,
            0x34,
            0x12,
            0x0F,
        ];
        f.extend_from_slice(payload);
        let crc = mavlink::calculate_crc(&f[1..], 0);
        f.extend_from_slice(&crc.to_le_bytes());
        f
    }

    fn frames(buf: &[u8], eof: bool) -> (Vec<Vec<u8>>, FramingStats, usize) {
        let mut stats = FramingStats::default();
        let mut out = Vec::new();
        let used = scan(buf, eof, MessageTable::get(), &mut stats, |f| {
            out.push(f.bytes.to_vec())
        });
        (out, stats, used)
    }

    #[test]
    fn finds_v1_and_v2_frames_back_to_back() {
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let v1 = frame_of(MavlinkVersion::V1, 1, 7, &hb);
        let v2 = heartbeat(2, 8);
        let (got, stats, used) = frames(&[v1.clone(), v2.clone()].concat(), true);
        assert_eq!(got, vec![v1.clone(), v2.clone()]);
        assert_eq!(stats.frames, 2);
        assert_eq!(stats.garbage_bytes, 0);
        assert_eq!(used, v1.len() + v2.len());
    }

    #[test]
    fn resyncs_after_garbage_and_a_corrupt_frame() {
        let good = heartbeat(1, 1);
        let mut bad = heartbeat(1, 0);
        bad[12] ^= 0xFF;
        let input = [vec![0x00, 0xFD, 0x03, 0xFE], bad, good.clone()].concat();
        let (got, stats, _) = frames(&input, true);
        assert_eq!(got, vec![good]);
        assert_eq!(stats.crc_errors, 1);
    }

    #[test]
    fn a_crc_error_is_reported_with_the_source_its_header_claims() {
        let mut bad = heartbeat(42, 0);
        bad[12] ^= 0xFF;
        let mut claimed = Vec::new();
        let mut found = 0;
        let input = [bad, heartbeat(1, 1)].concat();
        scan_events(
            &input,
            true,
            MessageTable::get(),
            &mut FramingStats::default(),
            |e| match e {
                Scanned::Frame(_) => found += 1,
                Scanned::CrcError(source) => claimed.push(source),
            },
        );
        assert_eq!((found, claimed), (1, vec![(42, 1)]));
    }

    #[test]
    fn unknown_ids_pass_intact() {
        let f = unknown_frame(9, &[1, 2, 3, 4, 5]);
        let (got, stats, _) = frames(&f, true);
        assert_eq!(got, vec![f]);
        assert_eq!(stats.unknown_ids, 1);
    }

    #[test]
    fn unknown_ids_followed_by_garbage_are_false_starts() {
        let f = unknown_frame(9, &[1, 2, 3]);
        let hb = heartbeat(1, 0);
        let (got, _, _) = frames(&[f.clone(), vec![0x55], hb.clone()].concat(), true);
        assert_eq!(got, vec![hb]);
        // On a stream the frame waits for the byte after it.
        let mut framer = StreamFramer::default();
        let mut n = 0;
        framer.feed(&f, MessageTable::get(), |_| n += 1);
        assert_eq!(n, 0);
        framer.feed(&[STX_V2], MessageTable::get(), |_| n += 1);
        assert_eq!(n, 1);
    }

    #[test]
    fn stream_framer_joins_frames_split_across_reads() {
        let f = heartbeat(1, 3);
        let mut framer = StreamFramer::default();
        let mut got = Vec::new();
        for chunk in f.chunks(3) {
            framer.feed(chunk, MessageTable::get(), |fr| got.push(fr.bytes.to_vec()));
        }
        assert_eq!(got, vec![f]);
    }

    #[test]
    fn targets_come_from_the_dialect_layout() {
        let f = command(255, (1, 190));
        let (mut header, mut target) = (None, (0, 0));
        scan(
            &f,
            true,
            MessageTable::get(),
            &mut FramingStats::default(),
            |fr| {
                header = Some(fr.header);
                target = fr.target(MessageTable::get());
            },
        );
        assert_eq!(header.unwrap().msgid, 76);
        assert_eq!(target, (1, 190));
    }
}
