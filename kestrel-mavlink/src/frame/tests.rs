//! The scanner's unit tests: the bridge's and the vehicle's, merged, and the two policies for
//! unknown ids side by side. The property tests are in `tests/frame_fuzz.rs`.

use super::*;
use crate::signing::Key;
use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA, MavCmd, MavMessage, MavResult,
};
use mavlink::{MavHeader, MavlinkVersion};

const FORWARD: UnknownIds = UnknownIds::Forward;
const DROP: UnknownIds = UnknownIds::Drop;
/// An id no dialect has.
const UNKNOWN_ID: u32 = 0x0F_1234;

fn from(sysid: u8, seq: u8) -> Sender {
    Sender {
        sysid,
        compid: 1,
        seq,
    }
}

/// A v2 frame of `msg` as the vehicle sends it.
fn v2(sysid: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    encode(&msg.into(), from(sysid, seq), None)
}

/// A v1 frame of `msg`, as rust-mavlink writes it.
fn v1(sysid: u8, seq: u8, msg: &MavMessage) -> Vec<u8> {
    let header = MavHeader {
        system_id: sysid.into(),
        component_id: 1,
        sequence: seq,
    };
    let mut out = Vec::new();
    mavlink::write_versioned_msg(&mut out, MavlinkVersion::V1, header, msg).unwrap();
    out
}

fn heartbeat(sysid: u8, seq: u8) -> Vec<u8> {
    v2(
        sysid,
        seq,
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
    )
}

/// A frame of an id no dialect knows, its CRC computed as if its CRC_EXTRA were 0.
fn unknown(sysid: u8, payload: &[u8]) -> Vec<u8> {
    let p = Payload {
        msgid: UNKNOWN_ID,
        bytes: payload.to_vec(),
    };
    encode(&p, from(sysid, 0), None)
}

fn frames(buf: &[u8], eof: bool, policy: UnknownIds) -> (Vec<Vec<u8>>, Counters, usize) {
    let mut stats = Counters::default();
    let mut out = Vec::new();
    let used = scan(buf, eof, MessageTable::get(), policy, &mut stats, |f| {
        out.push(f.bytes.to_vec())
    });
    (out, stats, used)
}

/// What `read` makes of the one frame in `datagram`.
fn only_frame<T>(datagram: &[u8], read: impl Fn(Frame<'_>) -> T) -> T {
    let mut seen = Vec::new();
    let table = MessageTable::get();
    scan(datagram, true, table, DROP, &mut Counters::default(), |f| {
        seen.push(read(f))
    });
    assert_eq!(seen.len(), 1, "one frame");
    seen.pop().expect("one frame")
}

#[test]
fn the_encoder_writes_what_rust_mavlink_writes() {
    let msg = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        result: MavResult::MAV_RESULT_DENIED,
        ..Default::default()
    });
    let header = MavHeader {
        system_id: 3,
        component_id: 1,
        sequence: 9,
    };
    let mut theirs = Vec::new();
    mavlink::write_versioned_msg(&mut theirs, MavlinkVersion::V2, header, &msg).unwrap();
    assert_eq!(v2(3, 9, &msg), theirs);
}

#[test]
fn finds_v1_and_v2_frames_back_to_back() {
    let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
    let a = v1(1, 7, &hb);
    let b = heartbeat(2, 8);
    for policy in [FORWARD, DROP] {
        let (got, stats, used) = frames(&[a.clone(), b.clone()].concat(), true, policy);
        assert_eq!(got, vec![a.clone(), b.clone()]);
        assert_eq!(stats.frames, 2);
        assert_eq!(stats.garbage_bytes, 0);
        assert_eq!(used, a.len() + b.len());
    }
}

#[test]
fn header_fields_payload_and_target_come_from_the_frame() {
    let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        target_system: 1,
        target_component: 190,
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        param1: 1.0,
        ..Default::default()
    });
    let f = v2(255, 42, &msg);
    let (h, target, len) = only_frame(&f, |fr| {
        (
            fr.header,
            fr.target(MessageTable::get()),
            fr.payload().len(),
        )
    });
    assert_eq!((h.msgid, h.sysid, h.compid, h.seq), (76, 255, 1, 42));
    assert_eq!((h.version, h.signed, h.known), (Version::V2, false, true));
    assert_eq!(target, (1, 190));
    assert_eq!(len, f.len() - 12);
}

#[test]
fn resyncs_after_garbage_and_a_corrupt_frame() {
    let good = heartbeat(1, 1);
    let mut bad = heartbeat(1, 0);
    bad[12] ^= 0xFF;
    let input = [vec![0x00, 0xFD, 0x03, 0xFE], bad, good.clone()].concat();
    for policy in [FORWARD, DROP] {
        let (got, stats, _) = frames(&input, true, policy);
        assert_eq!(got, vec![good.clone()]);
        assert_eq!(stats.crc_errors, 1);
    }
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
        FORWARD,
        &mut Counters::default(),
        |e| match e {
            Scanned::Frame(_) => found += 1,
            Scanned::CrcError(source) => claimed.push(source),
        },
    );
    assert_eq!((found, claimed), (1, vec![(42, 1)]));
}

#[test]
fn unknown_ids_pass_intact_for_a_router_and_are_dropped_and_counted_for_a_vehicle() {
    let f = unknown(9, &[1, 2, 3, 4, 5]);
    let hb = heartbeat(1, 0);
    let input = [f.clone(), hb.clone()].concat();
    let (got, stats, _) = frames(&input, true, FORWARD);
    assert_eq!(got, vec![f.clone(), hb.clone()]);
    assert_eq!((stats.frames, stats.unknown_ids), (2, 1));
    let (got, stats, _) = frames(&input, true, DROP);
    assert_eq!(got, vec![hb]);
    assert_eq!((stats.frames, stats.unknown_ids), (1, 1));
    assert_eq!(stats.garbage_bytes, f.len() as u64);
}

#[test]
fn unknown_ids_followed_by_garbage_are_false_starts() {
    let f = unknown(9, &[1, 2, 3]);
    let hb = heartbeat(1, 0);
    let (got, _, _) = frames(&[f.clone(), vec![0x55], hb.clone()].concat(), true, FORWARD);
    assert_eq!(got, vec![hb]);
    // On a stream the frame waits for the byte after it.
    let mut framer = StreamFramer::new(FORWARD);
    let mut n = 0;
    framer.feed(&f, MessageTable::get(), |_| n += 1);
    assert_eq!(n, 0);
    framer.feed(&[STX_V2], MessageTable::get(), |_| n += 1);
    assert_eq!(n, 1);
}

#[test]
fn unknown_incompat_flags_are_refused_and_counted() {
    let mut f = heartbeat(1, 0);
    f[2] = 0x02;
    let hb = heartbeat(1, 1);
    for policy in [FORWARD, DROP] {
        let (got, stats, _) = frames(&[f.clone(), hb.clone()].concat(), true, policy);
        assert_eq!(got, vec![hb.clone()]);
        assert_eq!(stats.bad_flags, 1);
    }
}

#[test]
fn a_zero_length_v2_frame_is_a_false_start() {
    let mut f = vec![STX_V2, 0, 0, 0, 0, 1, 1, 0, 0, 0];
    let crc = mavlink::calculate_crc(&f[1..], MessageTable::get().crc_extra(0));
    f.extend_from_slice(&crc.to_le_bytes());
    let (got, stats, _) = frames(&f, true, DROP);
    assert!(got.is_empty());
    assert_eq!(stats.garbage_bytes, f.len() as u64);
}

#[test]
fn stream_framer_joins_frames_split_across_reads() {
    let f = heartbeat(1, 3);
    let mut framer = StreamFramer::new(DROP);
    let mut got = Vec::new();
    for chunk in f.chunks(3) {
        framer.feed(chunk, MessageTable::get(), |fr| got.push(fr.bytes.to_vec()));
    }
    assert_eq!(got, vec![f]);
    assert_eq!(framer.buffered(), 0);
}

#[test]
fn a_stream_of_false_starts_keeps_at_most_one_frame_buffered() {
    // Every byte a start marker claiming the longest signed frame: the framer may hold one
    // candidate, never the stream.
    let mut framer = StreamFramer::new(FORWARD);
    let junk = [STX_V2, 0xFF, IFLAG_SIGNED, 0, 0, 1, 1, 0, 0, 0];
    for _ in 0..10_000 {
        framer.feed(&junk, MessageTable::get(), |_| panic!("no frame in junk"));
        assert!(
            framer.buffered() <= MAX_FRAME_LEN + 1,
            "{}",
            framer.buffered()
        );
    }
    let before = framer.stats;
    framer.reset();
    assert_eq!(framer.buffered(), 0);
    assert!(framer.stats.garbage_bytes > before.garbage_bytes);
}

#[test]
fn signed_frames_carry_their_trailer_and_verify_only_with_the_key() {
    let key = [7u8; 32];
    let signer = Signer {
        key: &key,
        link_id: 3,
        timestamp: 123_456,
    };
    let ack: Payload = (&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA::default())).into();
    let f = encode(&ack, from(1, 7), Some(signer));
    let (trailer, parts) = only_frame(&f, |fr| {
        (
            fr.trailer(),
            fr.signature_parts().map(|(c, t)| (c.len(), t.len())),
        )
    });
    let t = trailer.expect("signed");
    assert_eq!((t.link_id, t.timestamp), (3, 123_456));
    assert_eq!(parts, Some((f.len() - SIGNATURE_LEN, SIGNATURE_LEN)));
    // The signature covers everything but its own six bytes.
    let covered = &f[..f.len() - 6];
    assert_eq!(Key(key).sign(&[covered]), t.value);
    assert_ne!(Key([8; 32]).sign(&[covered]), t.value);
}

#[test]
fn holds_frame_follows_the_policy() {
    let table = MessageTable::get();
    assert!(holds_frame(&heartbeat(1, 0), table, DROP));
    assert!(!holds_frame(&[STX_V2, 1, 2, 3], table, FORWARD));
    let u = unknown(9, &[1]);
    assert!(holds_frame(&u, table, FORWARD));
    assert!(!holds_frame(&u, table, DROP));
}

#[test]
fn counters_add_and_subtract_field_by_field() {
    let a = Counters {
        frames: 5,
        frame_bytes: 100,
        crc_errors: 1,
        unknown_ids: 2,
        garbage_bytes: 7,
        bad_flags: 3,
    };
    let sum = a + a;
    assert_eq!(sum.since(&a), a);
    assert_eq!(sum.bad_flags, 6);
}
