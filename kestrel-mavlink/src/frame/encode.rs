//! Frames built for sending: MAVLink 2, trailing payload zeros trimmed, signed on request.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{MavlinkVersion, Message};

use super::{IFLAG_SIGNED, SIGNATURE_LEN, STX_V2, V2_HEADER};
use crate::signing::Key;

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
    V2_HEADER + trimmed_len(&p.bytes) + 2 + if signed { SIGNATURE_LEN } else { 0 }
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
    let mut out = Vec::with_capacity(V2_HEADER + n + 2 + SIGNATURE_LEN);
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
    let crc = super::frame_crc(&out[1..], MavMessage::extra_crc(p.msgid));
    out.extend_from_slice(&crc.to_le_bytes());
    if let Some(s) = signer {
        out.push(s.link_id);
        out.extend_from_slice(&s.timestamp.to_le_bytes()[..6]);
        // The signature covers everything before its own 6 bytes.
        let value = Key(*s.key).sign(&[&out]);
        out.extend_from_slice(&value);
    }
    out
}
