//! Frame builders and proptest strategies for the scanner's property tests and for the
//! bridge's router fuzzing (feature `testkit`, a dev-dependency only; never in a program).

use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;
use proptest::prelude::*;

use super::{STX_V1, STX_V2};

/// Known ids of assorted shapes (targets, no targets, v1-sized) and one unknown id.
pub const IDS: [u32; 10] = [0, 1, 24, 30, 33, 74, 76, 77, 253, 0x0F_1234];

/// A frame to build, field by field, with any payload (not trimmed, not checked against the
/// message's layout).
#[derive(Clone, Debug)]
pub struct Spec {
    /// MAVLink 2 (else 1).
    pub v2: bool,
    /// With a signature trailer (v2 only).
    pub signed: bool,
    /// Message id.
    pub msgid: u32,
    /// Sender system id.
    pub sysid: u8,
    /// Sender component id.
    pub compid: u8,
    /// Sequence number.
    pub seq: u8,
    /// Payload as sent.
    pub payload: Vec<u8>,
}

/// Frames of the ids in [`IDS`], v1 or v2, signed or not, payloads of 1 to 59 bytes.
pub fn spec() -> impl Strategy<Value = Spec> {
    (
        any::<bool>(),
        any::<bool>(),
        prop::sample::select(IDS.to_vec()),
        any::<u8>(),
        any::<u8>(),
        any::<u8>(),
        prop::collection::vec(any::<u8>(), 1..60),
    )
        .prop_map(|(v2, signed, msgid, sysid, compid, seq, payload)| {
            // MAVLink 1 has one-byte ids and no signatures.
            let v2 = v2 || msgid > 255;
            Spec {
                v2,
                signed: signed && v2,
                msgid,
                sysid,
                compid,
                seq,
                payload,
            }
        })
}

/// The frame's bytes, CRC computed with the id's CRC_EXTRA (0 for an unknown id).
pub fn encode(s: &Spec) -> Vec<u8> {
    let mut f = if s.v2 {
        let flags = u8::from(s.signed);
        let mut f = vec![
            STX_V2,
            s.payload.len() as u8,
            flags,
            0,
            s.seq,
            s.sysid,
            s.compid,
        ];
        f.extend_from_slice(&s.msgid.to_le_bytes()[..3]);
        f
    } else {
        vec![
            STX_V1,
            s.payload.len() as u8,
            s.seq,
            s.sysid,
            s.compid,
            s.msgid as u8,
        ]
    };
    f.extend_from_slice(&s.payload);
    let crc = mavlink::calculate_crc(&f[1..], MavMessage::extra_crc(s.msgid));
    f.extend_from_slice(&crc.to_le_bytes());
    if s.signed {
        // The framer does not need the signature to be valid, only present.
        f.extend_from_slice(&[7; 13]);
    }
    f
}

/// Garbage that cannot start a frame, so the exact frame count is known.
pub fn clean_garbage() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(
        any::<u8>().prop_filter("no STX", |b| *b != STX_V1 && *b != STX_V2),
        0..20,
    )
}
