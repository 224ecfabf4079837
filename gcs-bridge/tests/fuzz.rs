//! Property tests (bounded fuzzing) over the framer and the router: no input panics them, every
//! byte is accounted for, and the counters match the frames injected.

use std::time::{Duration, Instant};

use gcs_bridge::framing::{FramingStats, MessageTable, STX_V1, STX_V2, StreamFramer, scan};
use gcs_bridge::hub::{Hub, Policy, QueueSettings};
use gcs_bridge::routing::LinkId;
use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;
use proptest::prelude::*;

/// Known ids of assorted shapes (targets, no targets, v1-sized) and one unknown id.
const IDS: [u32; 10] = [0, 1, 24, 30, 33, 74, 76, 77, 253, 0x0F_1234];

#[derive(Clone, Debug)]
struct Spec {
    v2: bool,
    signed: bool,
    msgid: u32,
    sysid: u8,
    compid: u8,
    seq: u8,
    payload: Vec<u8>,
}

fn spec() -> impl Strategy<Value = Spec> {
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

fn encode(s: &Spec) -> Vec<u8> {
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
fn clean_garbage() -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(
        any::<u8>().prop_filter("no STX", |b| *b != STX_V1 && *b != STX_V2),
        0..20,
    )
}

fn scan_all(data: &[u8]) -> (Vec<Vec<u8>>, FramingStats) {
    let mut stats = FramingStats::default();
    let mut out = Vec::new();
    scan(data, true, MessageTable::get(), &mut stats, |f| {
        out.push(f.bytes.to_vec())
    });
    (out, stats)
}

fn stream_all(data: &[u8], cuts: &[usize]) -> (Vec<Vec<u8>>, FramingStats) {
    let mut framer = StreamFramer::default();
    let mut out = Vec::new();
    let mut at = 0;
    let mut points: Vec<usize> = cuts.iter().map(|c| c % (data.len() + 1)).collect();
    points.sort_unstable();
    points.push(data.len());
    for p in points {
        framer.feed(&data[at..p], MessageTable::get(), |f| {
            out.push(f.bytes.to_vec())
        });
        at = p;
    }
    (out, framer.stats)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic_and_every_byte_is_accounted(data in prop::collection::vec(any::<u8>(), 0..1500)) {
        let (_, stats) = scan_all(&data);
        prop_assert_eq!(stats.frame_bytes + stats.garbage_bytes, data.len() as u64);
    }

    #[test]
    fn chunking_never_changes_what_a_stream_yields(
        data in prop::collection::vec(any::<u8>(), 0..1500),
        cuts in prop::collection::vec(any::<usize>(), 0..20),
    ) {
        // Padding that cannot start a frame settles every candidate, so both framers see the
        // same complete input.
        let mut padded = data.clone();
        padded.extend_from_slice(&[0u8; 300]);
        let (whole, _) = scan_all(&padded);
        let (pieces, _) = stream_all(&padded, &cuts);
        prop_assert_eq!(whole, pieces);
    }

    #[test]
    fn injected_frames_are_found_exactly_among_garbage(
        items in prop::collection::vec((clean_garbage(), spec()), 0..30),
        tail in clean_garbage(),
        cuts in prop::collection::vec(any::<usize>(), 0..20),
    ) {
        let known = |s: &Spec| MessageTable::get().is_known(s.msgid);
        let mut data = Vec::new();
        let mut frames = Vec::new();
        let mut garbage = 0;
        // An unknown-id frame is only taken when a frame follows it directly (nothing else
        // tells it from a false start), so no junk goes right after one.
        let mut after_unknown = false;
        for (junk, s) in &items {
            if !after_unknown {
                data.extend_from_slice(junk);
                garbage += junk.len();
            }
            let f = encode(s);
            data.extend_from_slice(&f);
            frames.push(f);
            after_unknown = !known(s);
        }
        if !after_unknown {
            data.extend_from_slice(&tail);
            garbage += tail.len();
        }
        // A known frame last, so a stream has the byte after every unknown frame.
        let last = encode(&Spec { v2: true, signed: false, msgid: 0, sysid: 1, compid: 1, seq: 0, payload: vec![1] });
        data.extend_from_slice(&last);
        frames.push(last);
        let unknown = items.iter().filter(|(_, s)| !known(s)).count();
        for (found, stats) in [scan_all(&data), stream_all(&data, &cuts)] {
            prop_assert_eq!(&found, &frames);
            prop_assert_eq!(stats.frames, frames.len() as u64);
            prop_assert_eq!(stats.crc_errors, 0);
            prop_assert_eq!(stats.unknown_ids, unknown as u64);
            prop_assert_eq!(stats.garbage_bytes, garbage as u64);
        }
    }

    #[test]
    fn corrupting_a_byte_loses_at_most_that_frame(
        specs in prop::collection::vec(spec().prop_filter("known", |s| MessageTable::get().is_known(s.msgid)), 2..10),
        victim in any::<prop::sample::Index>(),
        flip in 1u8..=255,
    ) {
        let frames: Vec<Vec<u8>> = specs.iter().map(encode).collect();
        let v = victim.index(frames.len());
        // Corrupt the CRC so the frame is surely rejected, whatever its content.
        let mut bad = frames[v].clone();
        let n = bad.len() - if specs[v].signed { 14 } else { 1 };
        bad[n] ^= flip;
        // A victim holding an STX inside (the flipped CRC byte included) could yield a false
        // unknown-id frame; resync proper is what is tested here.
        prop_assume!(!bad[1..].iter().any(|&b| b == STX_V1 || b == STX_V2));
        let data: Vec<u8> = frames
            .iter()
            .enumerate()
            .flat_map(|(i, f)| if i == v { &bad } else { f }.iter().copied())
            .collect();
        let (found, stats) = scan_all(&data);
        prop_assert_eq!(stats.crc_errors, 1);
        let expected: Vec<Vec<u8>> = frames.iter().enumerate().filter(|(i, _)| *i != v).map(|(_, f)| f.clone()).collect();
        prop_assert_eq!(found, expected);
    }
}

#[derive(Clone, Debug)]
enum Op {
    AddLink(bool),
    RemoveLink(usize),
    Frame {
        from: usize,
        spec: Spec,
        target: (u8, u8),
    },
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        1 => any::<bool>().prop_map(Op::AddLink),
        1 => any::<usize>().prop_map(Op::RemoveLink),
        6 => (any::<usize>(), spec(), (0u8..4, 0u8..3)).prop_map(|(from, spec, target)| Op::Frame { from, spec, target }),
    ]
}

/// Writes a COMMAND_LONG-shaped target into a frame so addressed routing gets exercised.
fn addressed(mut s: Spec, target: (u8, u8)) -> Spec {
    s.msgid = 76;
    s.v2 = true;
    s.payload.resize(33, 0);
    s.payload[30] = target.0;
    s.payload[31] = target.1;
    s
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 500, ..ProptestConfig::default() })]

    #[test]
    fn router_never_echoes_and_counts_every_frame(ops in prop::collection::vec(op(), 1..80)) {
        let mut hub = Hub::new(None, None);
        let now = Instant::now();
        let ep = hub.add_endpoint("all", Policy::default(), QueueSettings { capacity: 1 << 20, rate: None });
        let mut links: Vec<LinkId> = vec![hub.add_link(ep, false, now)];
        let mut injected = 0u64;
        let mut sent_to_datagrams = 0u64;
        let mut queued = 0u64;
        for op in ops {
            match op {
                Op::AddLink(queued) => links.push(hub.add_link(ep, queued, now)),
                Op::RemoveLink(i) if !links.is_empty() => {
                    let l = links.swap_remove(i % links.len());
                    hub.remove_link(l);
                }
                Op::RemoveLink(_) => {}
                Op::Frame { from, spec, target } if !links.is_empty() => {
                    let origin = links[from % links.len()];
                    let spec = if target.0 == 0 { spec } else { addressed(spec, target) };
                    let bytes = encode(&spec);
                    let mut stats = FramingStats::default();
                    scan(&bytes, true, hub.table(), &mut stats, |f| {
                        injected += 1;
                        hub.handle(origin, &f, now, Duration::from_secs(1_700_000_000), &mut |to, f| {
                            assert_ne!(to, origin, "frame echoed to its origin");
                            assert_eq!(f.bytes, &bytes[..]);
                            sent_to_datagrams += 1;
                        });
                    });
                    prop_assert_eq!(stats.frames, 1);
                    queued += hub.take_woken().count() as u64;
                }
                Op::Frame { .. } => {}
            }
        }
        let report = hub.report();
        let all = &report.endpoints[0].stats;
        prop_assert_eq!(all.rx_frames, injected);
        prop_assert_eq!(all.tx_frames, sent_to_datagrams);
        prop_assert!(queued <= injected * links.len().max(1) as u64);
        // Per source, the frames add up to those injected and the drops to the endpoint's.
        let sources = all.sources.values();
        prop_assert_eq!(sources.clone().map(|s| s.frames).sum::<u64>(), injected);
        let dropped = |d: &gcs_bridge::stats::Drops| d.no_route + d.link_down + d.queue_full.total();
        prop_assert_eq!(sources.map(|s| dropped(&s.drops)).sum::<u64>(), dropped(&all.drops));
    }
}
