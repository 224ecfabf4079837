//! The log download (`mav/logs.rs`) on simulated time over an in-memory store: a scripted GCS
//! lists, downloads, resumes and erases, and the budget and the bound per step are measured.

use autopilot_core::mav::frame::{self, Framer};
use autopilot_core::mav::link::{Carrier, LinkConfig};
use autopilot_core::mav::logs::{
    CHUNK, LAST_LOG, LogInfo, LogStore, LogStoreError, SENDS_PER_POLL, TO_END,
};
use autopilot_core::mav::{Outgoing, Services};
use autopilot_core::{Micros, Mode, Params};
use mavlink::Message;
use mavlink::dialects::ardupilotmega::*;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

mod common;
use common::*;

/// Logs in memory: (number, bytes, mtime), oldest first; the file being written is kept by an
/// erase, as the shell's directory does.
#[derive(Debug, Default)]
struct Mem {
    logs: Mutex<Vec<(u32, Vec<u8>, u32)>>,
    writing: Option<u32>,
    reads: AtomicUsize,
}

impl Mem {
    fn with(logs: &[(u32, Vec<u8>)]) -> Arc<Mem> {
        Arc::new(Mem {
            logs: Mutex::new(
                logs.iter()
                    .map(|(n, b)| (*n, b.clone(), 1_700_000_000 + n))
                    .collect(),
            ),
            ..Mem::default()
        })
    }

    fn numbers(&self) -> Vec<u32> {
        self.logs.lock().unwrap().iter().map(|l| l.0).collect()
    }

    fn truncate(&self, number: u32, len: usize) {
        let mut logs = self.logs.lock().unwrap();
        logs.iter_mut()
            .find(|l| l.0 == number)
            .unwrap()
            .1
            .truncate(len);
    }
}

impl LogStore for Mem {
    fn list(&self) -> Vec<LogInfo> {
        let logs = self.logs.lock().unwrap();
        logs.iter()
            .map(|(number, b, t)| LogInfo {
                number: *number,
                size: b.len() as u64,
                modified_utc: *t,
            })
            .collect()
    }

    fn read(&self, number: u32, offset: u64, buf: &mut [u8]) -> Result<usize, LogStoreError> {
        self.reads.fetch_add(1, Ordering::Relaxed);
        let logs = self.logs.lock().unwrap();
        let (_, b, _) = logs
            .iter()
            .find(|l| l.0 == number)
            .ok_or_else(|| LogStoreError("gone".into()))?;
        let from = (offset as usize).min(b.len());
        let n = buf.len().min(b.len() - from);
        buf[..n].copy_from_slice(&b[from..from + n]);
        Ok(n)
    }

    fn erase(&self) -> Result<usize, LogStoreError> {
        let mut logs = self.logs.lock().unwrap();
        let before = logs.len();
        logs.retain(|l| Some(l.0) == self.writing);
        Ok(before - logs.len())
    }
}

/// Bytes that differ at every offset a chunk could start at.
fn pattern(len: usize, seed: u8) -> Vec<u8> {
    (0..len)
        .map(|i| (i as u32).wrapping_mul(2_654_435_761).to_le_bytes()[1] ^ seed)
        .collect()
}

struct Bench {
    s: Services,
    now: u64,
    framers: Vec<Framer>,
    /// (time µs, link, message, frame bytes)
    seen: Vec<(u64, usize, MavMessage, usize)>,
    /// LOG_DATA sent per poll, at most.
    max_per_poll: usize,
}

impl Bench {
    fn new(links: Vec<LinkConfig>, params: Params, store: Option<Arc<Mem>>) -> Bench {
        let n = links.len();
        let mut s = services(params, links);
        if let Some(st) = store {
            s.set_log_store(st);
        }
        let mut b = Bench {
            s,
            now: 0,
            framers: vec![Framer::default(); n],
            seen: Vec::new(),
            max_per_poll: 0,
        };
        b.run(0.1);
        b.seen.clear();
        b
    }

    fn udp(store: Option<Arc<Mem>>) -> Bench {
        Bench::new(vec![datagram("udp")], Params::default(), store)
    }

    fn send(&mut self, link: usize, msg: &MavMessage) {
        let bytes = frame::encode(&msg.into(), GCS, None);
        self.s.handle(Micros(self.now), link, &bytes);
    }

    fn collect(&mut self, out: Vec<Outgoing>) {
        let mut chunks = 0;
        for o in out {
            self.framers[o.link].push(&o.bytes);
            while let Some(f) = self.framers[o.link].next_frame() {
                let m = MavMessage::parse(f.version, f.msgid, &f.payload).unwrap();
                chunks += usize::from(matches!(m, MavMessage::LOG_DATA(_)));
                self.seen.push((self.now, o.link, m, o.bytes.len()));
            }
        }
        self.max_per_poll = self.max_per_poll.max(chunks);
    }

    fn run(&mut self, secs: f64) {
        let end = self.now + (secs * 1e6) as u64;
        while self.now < end {
            self.now += STEP_US;
            self.s.step(Micros(self.now), &at_rest(), None);
            let out = self.s.poll(Micros(self.now));
            self.collect(out);
        }
    }

    fn list(&mut self, start: u16, end: u16) -> Vec<LOG_ENTRY_DATA> {
        self.send(0, &request_list(start, end));
        self.run(0.2);
        self.take()
            .into_iter()
            .filter_map(|(_, _, m, _)| match m {
                MavMessage::LOG_ENTRY(e) => Some(e),
                _ => None,
            })
            .collect()
    }

    /// LOG_DATA answering one request on link 0 within `secs`.
    fn data(&mut self, id: u16, ofs: u32, count: u32, secs: f64) -> Vec<LOG_DATA_DATA> {
        self.send(0, &request_data(id, ofs, count));
        self.run(secs);
        chunks(&self.take())
    }

    fn take(&mut self) -> Vec<(u64, usize, MavMessage, usize)> {
        std::mem::take(&mut self.seen)
    }

    fn texts(&self) -> Vec<String> {
        texts(&self.seen)
    }
}

fn request_list(start: u16, end: u16) -> MavMessage {
    MavMessage::LOG_REQUEST_LIST(LOG_REQUEST_LIST_DATA {
        start,
        end,
        target_system: 1,
        target_component: 1,
    })
}

fn request_data(id: u16, ofs: u32, count: u32) -> MavMessage {
    MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
        ofs,
        count,
        id,
        target_system: 1,
        target_component: 1,
    })
}

fn chunks(seen: &[(u64, usize, MavMessage, usize)]) -> Vec<LOG_DATA_DATA> {
    seen.iter()
        .filter_map(|(_, _, m, _)| match m {
            MavMessage::LOG_DATA(d) => Some(d.clone()),
            _ => None,
        })
        .collect()
}

fn texts(seen: &[(u64, usize, MavMessage, usize)]) -> Vec<String> {
    seen.iter()
        .filter_map(|(_, _, m, _)| match m {
            MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap_or("").to_owned()),
            _ => None,
        })
        .collect()
}

/// The bytes the chunks carry, placed at their offsets; every chunk checked for its padding.
fn assemble(chunks: &[LOG_DATA_DATA]) -> Vec<u8> {
    let mut out = Vec::new();
    for c in chunks {
        let (ofs, n) = (c.ofs as usize, usize::from(c.count));
        assert!(n <= CHUNK);
        assert!(c.data[n..].iter().all(|b| *b == 0), "zero-padded");
        if out.len() < ofs + n {
            out.resize(ofs + n, 0);
        }
        out[ofs..ofs + n].copy_from_slice(&c.data[..n]);
    }
    out
}

fn three_logs() -> Arc<Mem> {
    Mem::with(&[
        (1, pattern(1000, 1)),
        (2, pattern(4321, 2)),
        (3, pattern(90 * 7, 3)),
    ])
}

#[test]
fn the_list_gives_one_entry_per_log_in_range_and_no_logs_one_zero_entry() {
    let mut b = Bench::udp(Some(three_logs()));
    let all = b.list(0, LAST_LOG);
    let got: Vec<_> = all
        .iter()
        .map(|e| (e.id, e.num_logs, e.last_log_num, e.size, e.time_utc))
        .collect();
    assert_eq!(
        got,
        [
            (1, 3, 3, 1000, 1_700_000_001),
            (2, 3, 3, 4321, 1_700_000_002),
            (3, 3, 3, 630, 1_700_000_003)
        ]
    );
    let some: Vec<_> = b
        .list(2, 2)
        .iter()
        .map(|e| (e.id, e.last_log_num))
        .collect();
    assert_eq!(some, [(2, 2)]);
    // A range past the end is clamped; one wholly past it lists nothing.
    assert_eq!(b.list(3, 40).len(), 1);
    assert!(b.list(9, LAST_LOG).is_empty());

    for store in [None, Some(Mem::with(&[]))] {
        let mut empty = Bench::udp(store);
        let e = empty.list(0, LAST_LOG);
        assert_eq!(e.len(), 1, "{e:?}");
        assert_eq!(
            (
                e[0].id,
                e[0].num_logs,
                e[0].last_log_num,
                e[0].size,
                e[0].time_utc
            ),
            (0, 0, 0, 0, 0)
        );
    }
}

#[test]
fn a_whole_log_comes_in_90_byte_chunks_the_last_shorter() {
    let store = three_logs();
    let mut b = Bench::udp(Some(store.clone()));
    let c = b.data(2, 0, TO_END, 1.0);
    assert_eq!(c.len(), 4321usize.div_ceil(CHUNK));
    assert!(c[..c.len() - 1].iter().all(|d| d.count == 90 && d.id == 2));
    assert_eq!(c.last().unwrap().count as usize, 4321 % 90);
    assert_eq!(assemble(&c), store.logs.lock().unwrap()[1].1);
    assert!(!b.s.log_transfer_active(), "a short chunk ends it");
    // A log a whole number of chunks long ends on its last full chunk.
    let c = b.data(3, 0, TO_END, 1.0);
    assert_eq!((c.len(), c.last().unwrap().count), (7, 90));
    assert!(!b.s.log_transfer_active());
}

#[test]
fn resumes_at_odd_offsets_overlapping_and_out_of_order() {
    let store = three_logs();
    let log = store.logs.lock().unwrap()[1].1.clone();
    let mut b = Bench::udp(Some(store));
    let c = b.data(2, 377, 200, 0.2);
    let counts: Vec<_> = c.iter().map(|d| (d.ofs, d.count)).collect();
    assert_eq!(counts, [(377, 90), (467, 90), (557, 20)]);
    assert_eq!(&assemble(&c)[377..577], &log[377..577]);
    // Gaps as MAVProxy asks for them: backwards, overlapping, one past the last byte.
    for (ofs, count) in [(4000, TO_END), (91, 45), (100, 180), (4320, 9)] {
        let c = b.data(2, ofs, count, 0.2);
        let end = (ofs as usize + count as usize).min(log.len());
        assert_eq!(c[0].ofs, ofs);
        assert_eq!(&assemble(&c)[ofs as usize..], &log[ofs as usize..end]);
    }
}

#[test]
fn a_new_request_replaces_the_one_in_progress() {
    let store = Mem::with(&[(1, pattern(60_000, 9))]);
    let mut b = Bench::udp(Some(store));
    b.send(0, &request_data(1, 0, TO_END));
    b.run(0.01);
    b.send(0, &request_data(1, 50_000, 100));
    b.run(0.2);
    let c = chunks(&b.take());
    let last_two: Vec<_> = c[c.len() - 2..].iter().map(|d| (d.ofs, d.count)).collect();
    assert_eq!(last_two, [(50_000, 90), (50_090, 10)]);
    assert!(
        c.len() < 100,
        "the first request stopped: {} chunks",
        c.len()
    );
}

#[test]
fn at_or_past_the_end_one_empty_chunk_and_unknown_ids_get_no_answer() {
    let mut b = Bench::udp(Some(three_logs()));
    for (ofs, count) in [(1000, TO_END), (5000, 90), (u32::MAX, TO_END), (10, 0)] {
        let c = b.data(1, ofs, count, 0.1);
        let got: Vec<_> = c.iter().map(|d| (d.id, d.ofs, d.count)).collect();
        assert_eq!(got, [(1, ofs, 0)], "ofs {ofs} count {count}");
        assert!(c[0].data.iter().all(|x| *x == 0));
    }
    for id in [0, 4, LAST_LOG] {
        assert!(b.data(id, 0, TO_END, 0.1).is_empty(), "id {id}");
    }
    // An unknown id ends the transfer in progress, as ArduPilot's.
    b.send(0, &request_data(2, 0, TO_END));
    b.send(0, &request_data(7, 0, TO_END));
    b.run(0.2);
    assert!(chunks(&b.take()).is_empty());
    assert!(!b.s.log_transfer_active());
}

#[test]
fn log_request_end_stops_the_stream() {
    let mut b = Bench::udp(Some(Mem::with(&[(1, pattern(60_000, 4))])));
    b.send(0, &request_data(1, 0, TO_END));
    b.run(0.02);
    b.send(
        0,
        &MavMessage::LOG_REQUEST_END(LOG_REQUEST_END_DATA {
            target_system: 1,
            target_component: 1,
        }),
    );
    let before = chunks(&b.take()).len();
    b.run(0.5);
    assert!(before > 0 && before < 60_000 / CHUNK);
    assert!(chunks(&b.take()).is_empty());
}

#[test]
fn a_log_that_shrinks_or_vanishes_mid_transfer_ends_it() {
    let store = Mem::with(&[(1, pattern(60_000, 5)), (2, pattern(60_000, 6))]);
    let mut b = Bench::udp(Some(store.clone()));
    b.send(0, &request_data(1, 0, TO_END));
    b.run(0.01);
    store.truncate(1, 5000);
    b.run(0.5);
    let c = chunks(&b.take());
    let last = c.last().unwrap();
    assert_eq!((last.ofs, last.count), (4950, 50), "the short read ends it");
    assert!(!b.s.log_transfer_active());
    b.send(0, &request_data(2, 0, TO_END));
    b.run(0.01);
    store.logs.lock().unwrap().retain(|l| l.0 != 2);
    b.run(0.5);
    assert_eq!(chunks(&b.take()).last().unwrap().count, 0);
    assert_eq!(b.s.log_counters().read_errors, 1);
    assert!(!b.s.log_transfer_active());
}

#[test]
fn erase_removes_all_but_the_log_being_written_and_is_refused_while_armed() {
    let mut params = Params::default();
    params.set("ARMING_CHECK", 0.0).unwrap();
    let store = Arc::new(Mem {
        writing: Some(3),
        ..Arc::into_inner(three_logs()).unwrap()
    });
    let mut b = Bench::new(vec![datagram("udp")], params, Some(store.clone()));
    let erase = MavMessage::LOG_ERASE(LOG_ERASE_DATA {
        target_system: 1,
        target_component: 1,
    });
    b.send(
        0,
        &command_long(
            MavCmd::MAV_CMD_DO_SET_MODE,
            [1.0, Mode::GuidedNoGps.number() as f32, 0., 0., 0., 0., 0.],
        ),
    );
    b.send(
        0,
        &command_long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0., 0., 0., 0., 0., 0.],
        ),
    );
    assert!(b.s.vehicle().is_armed());
    b.send(0, &erase);
    b.send(0, &request_list(0, LAST_LOG));
    b.send(0, &request_data(1, 0, TO_END));
    b.run(0.3);
    assert_eq!(store.numbers(), [1, 2, 3], "not erased while armed");
    let said = b.texts();
    let n = said
        .iter()
        .filter(|t| *t == "Disarm for log download")
        .count();
    assert_eq!(n, 1, "said once: {said:?}");
    let seen = b.take();
    assert!(
        !seen
            .iter()
            .any(|(_, _, m, _)| matches!(m, MavMessage::LOG_ENTRY(_) | MavMessage::LOG_DATA(_)))
    );
    b.send(
        0,
        &command_long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [0.0, 0., 0., 0., 0., 0., 0.],
        ),
    );
    assert!(!b.s.vehicle().is_armed());
    b.send(0, &erase);
    b.run(0.1);
    assert_eq!(store.numbers(), [3], "the log being written stays");
    let e = b.list(0, LAST_LOG);
    assert_eq!((e.len(), e[0].id, e[0].size), (1, 1, 630));
}

#[test]
fn another_links_request_is_refused_while_one_is_in_progress() {
    let links = vec![datagram("a"), datagram("b")];
    let mut b = Bench::new(
        links,
        Params::default(),
        Some(Mem::with(&[(1, pattern(60_000, 7))])),
    );
    b.send(0, &request_data(1, 0, TO_END));
    b.run(0.01);
    b.send(1, &request_data(1, 0, TO_END));
    b.send(1, &request_list(0, LAST_LOG));
    b.run(1.0);
    let seen = b.take();
    let on = |link: usize| {
        chunks(
            &seen
                .iter()
                .filter(|s| s.1 == link)
                .cloned()
                .collect::<Vec<_>>(),
        )
    };
    assert_eq!(assemble(&on(0)).len(), 60_000, "link a got it all");
    assert!(on(1).is_empty(), "link b got none");
    let b_texts = texts(
        &seen
            .iter()
            .filter(|s| s.1 == 1)
            .cloned()
            .collect::<Vec<_>>(),
    );
    let refused = b_texts
        .iter()
        .filter(|t| *t == "Log download in progress")
        .count();
    assert_eq!(refused, 2);
}

#[test]
fn on_an_unlimited_link_each_step_sends_a_bounded_number_of_chunks() {
    let store = Mem::with(&[(1, pattern(60_000, 8))]);
    let mut b = Bench::udp(Some(store.clone()));
    let c = b.data(1, 0, TO_END, 1.0);
    assert_eq!(assemble(&c).len(), 60_000);
    assert_eq!(b.max_per_poll, SENDS_PER_POLL);
    // One read per chunk: none wasted, none repeated.
    assert_eq!(store.reads.load(Ordering::Relaxed), c.len());
    // Hostile requests: the work per step stays bounded and nothing is held for them.
    for (id, ofs, count) in [
        (1, 0, u32::MAX),
        (1, u32::MAX - 10, u32::MAX),
        (u16::MAX, u32::MAX, 0),
    ] {
        b.send(0, &request_data(id, ofs, count));
        b.run(0.01);
        assert!(b.max_per_poll <= SENDS_PER_POLL);
    }
}

/// Streams at the rates MAVProxy asks for on a serial link, with or without a download.
fn serial_bench(store: Arc<Mem>) -> Bench {
    let link = LinkConfig {
        name: "radio".into(),
        carrier: Carrier::Serial(57_600),
        trusted: false,
    };
    let mut b = Bench::new(vec![link], Params::default(), Some(store));
    #[allow(deprecated)]
    for (stream, hz) in [
        (MavDataStream::MAV_DATA_STREAM_EXTRA1, 10),
        (MavDataStream::MAV_DATA_STREAM_EXTRA2, 10),
        (MavDataStream::MAV_DATA_STREAM_POSITION, 3),
        (MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS, 2),
        (MavDataStream::MAV_DATA_STREAM_RAW_SENSORS, 2),
    ] {
        b.send(
            0,
            &MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
                req_message_rate: hz,
                target_system: 1,
                target_component: 1,
                req_stream_id: stream,
                start_stop: 1,
            }),
        );
    }
    b.run(1.0);
    b.take();
    b
}

fn count(seen: &[(u64, usize, MavMessage, usize)], name: &str) -> usize {
    seen.iter().filter(|s| s.2.message_name() == name).count()
}

#[test]
fn on_a_serial_link_the_download_takes_what_the_streams_leave_within_the_budget() {
    let log = pattern(9_000, 3);
    let mut quiet = serial_bench(Mem::with(&[(1, log.clone())]));
    quiet.run(4.0);
    let quiet = quiet.take();

    let mut b = serial_bench(Mem::with(&[(1, log.clone())]));
    b.send(0, &request_data(1, 0, TO_END));
    b.run(4.0);
    let busy = b.take();
    for name in [
        "ATTITUDE",
        "HEARTBEAT",
        "VFR_HUD",
        "GLOBAL_POSITION_INT",
        "SYS_STATUS",
    ] {
        let (q, d) = (count(&quiet, name), count(&busy, name));
        assert!(
            d + 1 >= q && q > 0,
            "{name}: {q} in 4 s alone, {d} while downloading"
        );
    }
    let bytes: usize = busy.iter().map(|s| s.3).sum();
    let limit = 0.8 * 57_600.0 / 10.0 * 4.0;
    assert!(
        bytes as f64 <= limit + 300.0,
        "{bytes} bytes in 4 s, limit {limit}"
    );
    let got = assemble(&chunks(&busy));
    assert!(
        got == log,
        "the whole log in 4 s: {} of {} bytes",
        got.len(),
        log.len()
    );
    // It used the line: most of what the streams leave went to the log.
    let rest = limit - quiet.iter().map(|s| s.3).sum::<usize>() as f64;
    let log_bytes: usize = busy
        .iter()
        .filter(|s| matches!(s.2, MavMessage::LOG_DATA(_)))
        .map(|s| s.3)
        .sum();
    let first = busy
        .iter()
        .find(|s| matches!(s.2, MavMessage::LOG_DATA(_)))
        .unwrap()
        .0;
    let last = busy
        .iter()
        .rev()
        .find(|s| matches!(s.2, MavMessage::LOG_DATA(_)))
        .unwrap()
        .0;
    let rate = log_bytes as f64 / ((last - first) as f64 * 1e-6);
    assert!(
        rate > 0.6 * rest / 4.0,
        "{rate:.0} B/s of log, {:.0} B/s left by the streams",
        rest / 4.0
    );
}
