//! MAVLink framing: frames found in a byte stream (v1 and v2, signed or not) and frames built for
//! sending. We frame bytes ourselves rather than through rust-mavlink's reader because the
//! services need what that reader hides: counters for garbage and bad CRCs, the raw payload of
//! commands whose enum the dialect lacks, and the signature trailer to check per message.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavlinkVersion, Message, calculate_crc};
use sha2::{Digest, Sha256};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const HEADER_V1: usize = 6;
const HEADER_V2: usize = 10;
const SIGNATURE_LEN: usize = 13;
/// Incompatibility flag: the frame carries a signature trailer.
const IFLAG_SIGNED: u8 = 0x01;
/// Bytes a stream link buffers at most while waiting for the rest of a frame.
const BUFFER_CAP: usize = 4096;

/// A MAVLink 2 signature trailer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Signature {
    /// The sender's link id.
    pub link_id: u8,
    /// 10 µs units since 2015-01-01, 48 bits.
    pub timestamp: u64,
    /// First 48 bits of the SHA-256.
    pub value: [u8; 6],
}

/// One frame with a good CRC.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Wire version.
    pub version: MavlinkVersion,
    /// Sender's system id.
    pub sysid: u8,
    /// Sender's component id.
    pub compid: u8,
    /// Message id.
    pub msgid: u32,
    /// Payload as sent (MAVLink 2 trims trailing zeros; [`Frame::payload_padded`] restores them).
    pub payload: Vec<u8>,
    /// The signature trailer, when the frame is signed.
    pub signature: Option<Signature>,
    /// The whole frame as received, for the flight log and the signature check.
    pub bytes: Vec<u8>,
}

impl Frame {
    /// The payload zero-extended to at least `n` bytes: fields trimmed by the sender read as 0.
    pub fn payload_padded(&self, n: usize) -> Vec<u8> {
        let mut p = self.payload.clone();
        if p.len() < n {
            p.resize(n, 0);
        }
        p
    }

    /// Whether the signature matches `key` (false for an unsigned frame).
    pub fn signature_valid(&self, key: &[u8; 32]) -> bool {
        // The signature covers everything before its own 6 bytes.
        let covered = &self.bytes[..self.bytes.len().saturating_sub(6)];
        self.signature
            .is_some_and(|s| signature(key, covered) == s.value)
    }
}

/// What a link's framer found and threw away, by reason.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FramingCounters {
    /// Frames with a good CRC.
    pub frames: u64,
    /// Bytes skipped while looking for a start marker.
    pub garbage_bytes: u64,
    /// Candidate frames whose CRC did not match.
    pub bad_crc: u64,
    /// Candidate frames with a message id the dialect lacks (their CRC cannot be checked).
    pub unknown_id: u64,
    /// Candidate frames with incompatibility flags we do not implement.
    pub bad_flags: u64,
}

/// Finds frames in the bytes of one link. Datagram links call [`Framer::end_datagram`] after
/// each datagram, so a false start marker never makes the next datagram wait.
#[derive(Debug, Clone, Default)]
pub struct Framer {
    buf: Vec<u8>,
    /// What was found and what was skipped.
    pub counters: FramingCounters,
}

enum Candidate {
    Incomplete,
    Frame(Box<Frame>, usize),
    Reject,
}

impl Framer {
    /// Appends received bytes; a stream that floods garbage keeps only the newest bytes.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
        if self.buf.len() > BUFFER_CAP {
            let excess = self.buf.len() - BUFFER_CAP;
            self.buf.drain(..excess);
            self.counters.garbage_bytes += excess as u64;
        }
    }

    /// Drops what is left of a datagram: MAVLink frames never span datagrams.
    pub fn end_datagram(&mut self) {
        self.counters.garbage_bytes += self.buf.len() as u64;
        self.buf.clear();
    }

    /// The next good frame, or `None` until more bytes arrive.
    pub fn next_frame(&mut self) -> Option<Frame> {
        loop {
            let Some(start) = self.buf.iter().position(|&b| b == STX_V1 || b == STX_V2) else {
                self.counters.garbage_bytes += self.buf.len() as u64;
                self.buf.clear();
                return None;
            };
            self.buf.drain(..start);
            self.counters.garbage_bytes += start as u64;
            match self.candidate() {
                Candidate::Incomplete => return None,
                Candidate::Frame(f, total) => {
                    self.buf.drain(..total);
                    self.counters.frames += 1;
                    return Some(*f);
                }
                Candidate::Reject => {
                    // Skip only the marker: a real frame may start inside a false candidate.
                    self.buf.drain(..1);
                    self.counters.garbage_bytes += 1;
                }
            }
        }
    }

    fn candidate(&mut self) -> Candidate {
        let b = &self.buf;
        let v2 = b[0] == STX_V2;
        let header = if v2 { HEADER_V2 } else { HEADER_V1 };
        if b.len() < header {
            return Candidate::Incomplete;
        }
        let len = b[1] as usize;
        let flags = if v2 { b[2] } else { 0 };
        if flags & !IFLAG_SIGNED != 0 {
            self.counters.bad_flags += 1;
            return Candidate::Reject;
        }
        let sig_len = if flags & IFLAG_SIGNED != 0 {
            SIGNATURE_LEN
        } else {
            0
        };
        let total = header + len + 2 + sig_len;
        if b.len() < total {
            return Candidate::Incomplete;
        }
        let (seq_at, msgid) = if v2 {
            (4, u32::from_le_bytes([b[7], b[8], b[9], 0]))
        } else {
            (2, u32::from(b[5]))
        };
        let crc = u16::from_le_bytes([b[header + len], b[header + len + 1]]);
        if calculate_crc(&b[1..header + len], MavMessage::extra_crc(msgid)) != crc {
            if MavMessage::default_message_from_id(msgid).is_none() {
                self.counters.unknown_id += 1;
            } else {
                self.counters.bad_crc += 1;
            }
            return Candidate::Reject;
        }
        let signature = (sig_len > 0).then(|| {
            let t = &b[header + len + 2..total];
            let mut ts = [0u8; 8];
            ts[..6].copy_from_slice(&t[1..7]);
            Signature {
                link_id: t[0],
                timestamp: u64::from_le_bytes(ts),
                value: t[7..13].try_into().expect("6 bytes"),
            }
        });
        let frame = Frame {
            version: if v2 {
                MavlinkVersion::V2
            } else {
                MavlinkVersion::V1
            },
            sysid: b[seq_at + 1],
            compid: b[seq_at + 2],
            msgid,
            payload: b[header..header + len].to_vec(),
            signature,
            bytes: b[..total].to_vec(),
        };
        Candidate::Frame(Box::new(frame), total)
    }
}

/// A message ready to frame: its id and payload (typed messages serialised, or built raw).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Payload {
    /// Message id.
    pub msgid: u32,
    /// Payload bytes (trailing zeros are trimmed when framed).
    pub bytes: Vec<u8>,
}

impl From<&MavMessage> for Payload {
    fn from(msg: &MavMessage) -> Payload {
        let mut buf = [0u8; 255];
        let n = msg.ser(MavlinkVersion::V2, &mut buf);
        Payload {
            msgid: msg.message_id(),
            bytes: buf[..n].to_vec(),
        }
    }
}

/// Signing of an outgoing frame.
#[derive(Debug, Clone, Copy)]
pub struct Signer<'a> {
    /// The shared secret.
    pub key: &'a [u8; 32],
    /// Our link id on this link.
    pub link_id: u8,
    /// Timestamp for this frame, 10 µs units since 2015-01-01.
    pub timestamp: u64,
}

/// Who sends a frame and with which sequence number.
#[derive(Debug, Clone, Copy)]
pub struct Sender {
    /// Our system id.
    pub sysid: u8,
    /// Our component id.
    pub compid: u8,
    /// This link's sequence number.
    pub seq: u8,
}

/// Length of the MAVLink 2 frame that carries `p`.
pub fn framed_len(p: &Payload, signed: bool) -> usize {
    HEADER_V2 + trimmed_len(&p.bytes) + 2 + if signed { SIGNATURE_LEN } else { 0 }
}

fn trimmed_len(bytes: &[u8]) -> usize {
    if bytes.is_empty() {
        0
    } else {
        mavlink::utils::remove_trailing_zeroes(bytes)
    }
}

/// A MAVLink 2 frame carrying `p`, signed when `signer` is given.
pub fn encode(p: &Payload, from: Sender, signer: Option<Signer>) -> Vec<u8> {
    let n = trimmed_len(&p.bytes);
    let id = p.msgid.to_le_bytes();
    let flags = if signer.is_some() { IFLAG_SIGNED } else { 0 };
    let mut out = Vec::with_capacity(HEADER_V2 + n + 2 + SIGNATURE_LEN);
    out.extend_from_slice(&[
        STX_V2,
        n as u8,
        flags,
        0,
        from.seq,
        from.sysid,
        from.compid,
        id[0],
        id[1],
        id[2],
    ]);
    out.extend_from_slice(&p.bytes[..n]);
    let crc = calculate_crc(&out[1..], MavMessage::extra_crc(p.msgid));
    out.extend_from_slice(&crc.to_le_bytes());
    if let Some(s) = signer {
        out.push(s.link_id);
        out.extend_from_slice(&s.timestamp.to_le_bytes()[..6]);
        let value = signature(s.key, &out);
        out.extend_from_slice(&value);
    }
    out
}

/// First 48 bits of SHA-256(key ‖ frame up to and including the timestamp) (MAVLink 2 signing).
fn signature(key: &[u8; 32], covered: &[u8]) -> [u8; 6] {
    let mut h = Sha256::new();
    h.update(key);
    h.update(covered);
    let d = h.finalize();
    d[..6].try_into().expect("6 bytes")
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{COMMAND_ACK_DATA, MavCmd, MavResult};

    fn ack() -> Payload {
        (&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            result: MavResult::MAV_RESULT_DENIED,
            ..Default::default()
        }))
            .into()
    }

    const FROM: Sender = Sender {
        sysid: 1,
        compid: 1,
        seq: 7,
    };

    #[test]
    fn frames_survive_garbage_bad_crcs_and_splits() {
        let good = encode(&ack(), FROM, None);
        let mut bad = good.clone();
        let last = bad.len() - 1;
        bad[last] ^= 0xFF;
        let mut stream = vec![0x00, 0xFD, 0x13];
        stream.extend_from_slice(&bad);
        stream.extend_from_slice(&good);
        let mut f = Framer::default();
        let (a, b) = stream.split_at(5);
        f.push(a);
        assert!(f.next_frame().is_none());
        f.push(b);
        let frame = f.next_frame().expect("the good frame");
        assert_eq!((frame.sysid, frame.compid, frame.msgid), (1, 1, 77));
        assert!(f.next_frame().is_none());
        assert_eq!(f.counters.frames, 1);
        assert!(f.counters.bad_crc >= 1);
    }

    #[test]
    fn signatures_verify_only_with_the_key() {
        let key = [7u8; 32];
        let signer = Signer {
            key: &key,
            link_id: 3,
            timestamp: 123_456,
        };
        let mut f = Framer::default();
        f.push(&encode(&ack(), FROM, Some(signer)));
        let frame = f.next_frame().expect("frame");
        let s = frame.signature.expect("signed");
        assert_eq!((s.link_id, s.timestamp), (3, 123_456));
        assert!(frame.signature_valid(&key));
        assert!(!frame.signature_valid(&[8u8; 32]));
    }
}
