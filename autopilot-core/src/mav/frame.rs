//! The vehicle's framing: the shared scanner ([`kestrel_mavlink::frame`]) under the vehicle's
//! policy for ids the dialect lacks, which is to drop and count them (their CRC cannot be
//! checked, so nothing of theirs may act), and owned frames for the services, which need
//! what rust-mavlink's reader hides: counters for garbage and bad CRCs, the raw payload of
//! commands whose enum the dialect lacks, and the signature trailer to check per message.

use std::collections::VecDeque;

use kestrel_mavlink::frame::{self as shared, MessageTable, StreamFramer, UnknownIds};
pub use kestrel_mavlink::frame::{
    Counters as FramingCounters, Payload, Sender, Signer, encode, framed_len,
};
pub use kestrel_mavlink::signing::Trailer as Signature;
use mavlink::MavlinkVersion;

/// What the vehicle does with a frame of an id the dialect lacks.
pub const UNKNOWN_IDS: UnknownIds = UnknownIds::Drop;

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

impl From<shared::Frame<'_>> for Frame {
    fn from(f: shared::Frame<'_>) -> Frame {
        let h = f.header;
        Frame {
            version: h.version.into(),
            sysid: h.sysid,
            compid: h.compid,
            msgid: h.msgid,
            payload: f.payload().to_vec(),
            signature: f.trailer(),
            bytes: f.bytes.to_vec(),
        }
    }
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
}

/// Finds frames in the bytes of one link. A stream keeps at most one unfinished frame between
/// reads; a datagram ([`Framer::push_datagram`]) is framed whole, as MAVLink frames never span
/// datagrams, so a false start marker never makes the next datagram wait.
#[derive(Debug, Clone)]
pub struct Framer {
    stream: StreamFramer,
    ready: VecDeque<Frame>,
    /// What was found and what was skipped.
    pub counters: FramingCounters,
}

impl Default for Framer {
    fn default() -> Framer {
        Framer {
            stream: StreamFramer::new(UNKNOWN_IDS),
            ready: VecDeque::new(),
            counters: FramingCounters::default(),
        }
    }
}

impl Framer {
    /// Appends bytes received on a stream; the frames they complete wait for [`Framer::next_frame`].
    pub fn push(&mut self, bytes: &[u8]) {
        let before = self.stream.stats;
        let ready = &mut self.ready;
        self.stream
            .feed(bytes, MessageTable::get(), |f| ready.push_back(f.into()));
        self.counters += self.stream.stats.since(&before);
    }

    /// Frames one datagram whole: a frame cut off at its end is garbage.
    pub fn push_datagram(&mut self, datagram: &[u8]) {
        let ready = &mut self.ready;
        shared::scan(
            datagram,
            true,
            MessageTable::get(),
            UNKNOWN_IDS,
            &mut self.counters,
            |f| ready.push_back(f.into()),
        );
    }

    /// Drops a partial frame left by [`Framer::push`] (a record or datagram that ended
    /// mid-frame: its bytes never continue in the next one).
    pub fn end_datagram(&mut self) {
        let before = self.stream.stats;
        self.stream.reset();
        self.counters += self.stream.stats.since(&before);
    }

    /// The next good frame, or `None` until more bytes arrive.
    pub fn next_frame(&mut self) -> Option<Frame> {
        self.ready.pop_front()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{COMMAND_ACK_DATA, MavCmd, MavMessage, MavResult};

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
        assert_eq!(frame.payload, good[10..good.len() - 2]);
        assert!(f.next_frame().is_none());
        assert_eq!(f.counters.frames, 1);
        assert!(f.counters.crc_errors >= 1);
    }

    #[test]
    fn signed_frames_keep_their_trailer() {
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
        assert_eq!(frame.bytes.len(), framed_len(&ack(), true));
    }

    #[test]
    fn ids_the_dialect_lacks_are_dropped_and_counted() {
        let unknown = Payload {
            msgid: 0x0F_1234,
            bytes: vec![1, 2, 3],
        };
        let mut f = Framer::default();
        f.push_datagram(&[encode(&unknown, FROM, None), encode(&ack(), FROM, None)].concat());
        assert_eq!(f.next_frame().map(|fr| fr.msgid), Some(77));
        assert!(f.next_frame().is_none());
        assert_eq!((f.counters.frames, f.counters.unknown_ids), (1, 1));
    }

    #[test]
    fn a_false_start_in_a_datagram_hides_no_frame_after_it() {
        // A start marker claiming a long frame, then a good frame inside its claimed length.
        let good = encode(&ack(), FROM, None);
        let datagram = [vec![0xFD, 200, 0, 0, 0, 1, 1, 0, 0, 0], good].concat();
        let mut f = Framer::default();
        f.push_datagram(&datagram);
        assert_eq!(f.next_frame().map(|fr| fr.msgid), Some(77));
        assert_eq!(f.counters.garbage_bytes, 10);
    }

    #[test]
    fn a_long_read_loses_no_frame() {
        // More than any buffer cap in one read: every frame comes out.
        let one = encode(&ack(), FROM, None);
        let mut f = Framer::default();
        f.push(&one.repeat(1000));
        let mut n = 0;
        while f.next_frame().is_some() {
            n += 1;
        }
        assert_eq!(n, 1000);
    }
}
