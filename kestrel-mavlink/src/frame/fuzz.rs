//! Property tests (bounded fuzzing) of the scanner, moved from the bridge's `tests/fuzz.rs`
//! and run under both policies for unknown ids: no input panics it, every byte is accounted
//! for, chunking a stream changes nothing, and the counters match the frames injected.

use proptest::prelude::*;

use super::testkit::{Spec, clean_garbage, encode, spec};
use super::*;

fn scan_all(data: &[u8], policy: UnknownIds) -> (Vec<Vec<u8>>, Counters) {
    let mut stats = Counters::default();
    let mut out = Vec::new();
    scan(data, true, MessageTable::get(), policy, &mut stats, |f| {
        out.push(f.bytes.to_vec())
    });
    (out, stats)
}

fn stream_all(data: &[u8], cuts: &[usize], policy: UnknownIds) -> (Vec<Vec<u8>>, Counters) {
    let mut framer = StreamFramer::new(policy);
    let mut out = Vec::new();
    let mut at = 0;
    let mut points: Vec<usize> = cuts.iter().map(|c| c % (data.len() + 1)).collect();
    points.sort_unstable();
    points.push(data.len());
    for p in points {
        framer.feed(&data[at..p], MessageTable::get(), |f| {
            out.push(f.bytes.to_vec())
        });
        assert!(framer.buffered() <= MAX_FRAME_LEN + 1);
        at = p;
    }
    // What is left is the start of a frame that never ended: garbage, for the accounting.
    framer.reset();
    (out, framer.stats)
}

fn policy() -> impl Strategy<Value = UnknownIds> {
    prop_oneof![Just(UnknownIds::Forward), Just(UnknownIds::Drop)]
}

fn known(s: &Spec) -> bool {
    MessageTable::get().is_known(s.msgid)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic_and_every_byte_is_accounted(
        data in prop::collection::vec(any::<u8>(), 0..1500),
        policy in policy(),
    ) {
        let (_, stats) = scan_all(&data, policy);
        prop_assert_eq!(stats.frame_bytes + stats.garbage_bytes, data.len() as u64);
    }

    #[test]
    fn chunking_never_changes_what_a_stream_yields(
        data in prop::collection::vec(any::<u8>(), 0..1500),
        cuts in prop::collection::vec(any::<usize>(), 0..20),
        policy in policy(),
    ) {
        // Padding that cannot start a frame settles every candidate, so both framers see the
        // same complete input.
        let mut padded = data.clone();
        padded.extend_from_slice(&[0u8; 300]);
        let (whole, whole_stats) = scan_all(&padded, policy);
        let (pieces, piece_stats) = stream_all(&padded, &cuts, policy);
        prop_assert_eq!(whole, pieces);
        prop_assert_eq!(whole_stats, piece_stats);
    }

    #[test]
    fn injected_frames_are_found_exactly_among_garbage(
        items in prop::collection::vec((clean_garbage(), spec()), 0..30),
        tail in clean_garbage(),
        cuts in prop::collection::vec(any::<usize>(), 0..20),
    ) {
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
            frames.push((f, known(s)));
            after_unknown = !known(s);
        }
        if !after_unknown {
            data.extend_from_slice(&tail);
            garbage += tail.len();
        }
        // A known frame last, so a stream has the byte after every unknown frame.
        let last = encode(&Spec { v2: true, signed: false, msgid: 0, sysid: 1, compid: 1, seq: 0, payload: vec![1] });
        data.extend_from_slice(&last);
        frames.push((last, true));
        let unknown = items.iter().filter(|(_, s)| !known(s)).count();
        // A router forwards every frame; a vehicle drops the unknown ones, whose bytes then
        // count as garbage.
        let all: Vec<Vec<u8>> = frames.iter().map(|(f, _)| f.clone()).collect();
        for (found, stats) in [scan_all(&data, UnknownIds::Forward), stream_all(&data, &cuts, UnknownIds::Forward)] {
            prop_assert_eq!(&found, &all);
            prop_assert_eq!(stats.frames, all.len() as u64);
            prop_assert_eq!(stats.crc_errors, 0);
            prop_assert_eq!(stats.unknown_ids, unknown as u64);
            prop_assert_eq!(stats.garbage_bytes, garbage as u64);
        }
        let kept: Vec<Vec<u8>> = frames.iter().filter(|(_, k)| *k).map(|(f, _)| f.clone()).collect();
        // A dropped frame is skipped a byte at a time, so a start byte inside it starts a new
        // candidate: exact only where none has one.
        let clean = frames.iter().all(|(f, k)| *k || !f[1..].iter().any(|&b| b == STX_V1 || b == STX_V2));
        for (found, stats) in [scan_all(&data, UnknownIds::Drop), stream_all(&data, &cuts, UnknownIds::Drop)] {
            prop_assert_eq!(stats.frame_bytes + stats.garbage_bytes, data.len() as u64);
            let unknown_out = found.iter().filter(|f| {
                let id = if f[0] == STX_V2 { u32::from_le_bytes([f[7], f[8], f[9], 0]) } else { u32::from(f[5]) };
                !MessageTable::get().is_known(id)
            }).count();
            prop_assert_eq!(unknown_out, 0);
            if clean {
                prop_assert_eq!(&found, &kept);
                prop_assert_eq!(stats.unknown_ids, unknown as u64);
                prop_assert_eq!(stats.crc_errors, 0);
            }
        }
    }

    #[test]
    fn corrupting_a_byte_loses_at_most_that_frame(
        specs in prop::collection::vec(spec().prop_filter("known", known), 2..10),
        victim in any::<prop::sample::Index>(),
        flip in 1u8..=255,
        policy in policy(),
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
        let (found, stats) = scan_all(&data, policy);
        prop_assert_eq!(stats.crc_errors, 1);
        let expected: Vec<Vec<u8>> = frames.iter().enumerate().filter(|(i, _)| *i != v).map(|(_, f)| f.clone()).collect();
        prop_assert_eq!(found, expected);
    }
}
