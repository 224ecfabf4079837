//! The parameter file, PARAM_SET and the persist queue and udpin peer table behind them
//! each seen input reproduced, without sockets or threads.

use autopilot_core::mav::frame::{self, Payload, Sender};
use autopilot_core::mav::link::{self, PeerTable};
use autopilot_core::mav::params::{
    FileError, LOG_QUEUE_BYTES, PersistQueue, apply_file, file_text,
};
use autopilot_core::mav::{Event, Services};
use autopilot_core::params::TABLE;
use autopilot_core::{Micros, Params};
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;
use std::time::{Duration, Instant};

mod common;
use common::*;

fn lines_of(errors: &[FileError]) -> Vec<usize> {
    errors.iter().map(|e| e.line).collect()
}

#[test]
fn a_non_utf8_byte_names_its_line_and_the_rest_is_read() {
    // Seen: one non-UTF-8 byte stopped the start with no line number.
    let mut p = Params::default();
    let errors = apply_file(&mut p, b"LAND_SPEED 80\nANGLE_MAX 2\xff00\nTHR_DZ 50\n");
    assert_eq!(lines_of(&errors), vec![2], "{errors:?}");
    assert!(errors[0].skipped);
    assert!(errors[0].reason.contains("0xff"), "{}", errors[0]);
    assert_eq!(p.get_by_name("LAND_SPEED"), Some(80.0));
    assert_eq!(p.get_by_name("THR_DZ"), Some(50.0));
    assert_eq!(p.get_by_name("ANGLE_MAX"), Some(3000.0));
}

#[test]
fn trailing_junk_is_refused_with_its_line() {
    // Seen: `LAND_SPEED 80 90 junk` accepted (as 80).
    let mut p = Params::default();
    let errors = apply_file(&mut p, "THR_DZ 50\nLAND_SPEED 80 90 junk\n");
    assert_eq!(lines_of(&errors), vec![2], "{errors:?}");
    assert!(errors[0].skipped);
    assert_eq!(
        p.get_by_name("LAND_SPEED"),
        Some(50.0),
        "the default is kept"
    );
    // A comment after the value is not junk.
    assert!(apply_file(&mut p, "LAND_SPEED 80 # slower\r\n").is_empty());
    assert_eq!(p.get_by_name("LAND_SPEED"), Some(80.0));
}

#[test]
fn a_duplicate_name_warns_naming_both_lines_and_the_last_wins() {
    // Seen: duplicate names silently took the last.
    let mut p = Params::default();
    let errors = apply_file(&mut p, "LAND_SPEED 60\nTHR_DZ 50\nLAND_SPEED,70\n");
    assert_eq!(lines_of(&errors), vec![3], "{errors:?}");
    let e = &errors[0];
    assert!(!e.skipped, "the last value is used, as ArduPilot's loader");
    assert!(
        e.reason.contains("line 1") && e.reason.contains("LAND_SPEED"),
        "{e}"
    );
    assert_eq!(p.get_by_name("LAND_SPEED"), Some(70.0));
}

#[test]
fn an_integer_parameter_refuses_a_fraction() {
    // Seen: `SYSID_THISMAV 9.5` accepted.
    let mut p = Params::default();
    let errors = apply_file(&mut p, "SYSID_THISMAV 9.5\nLAND_DET_TIME 0.5\n");
    assert_eq!(lines_of(&errors), vec![1], "{errors:?}");
    assert!(errors[0].reason.contains("whole number"), "{}", errors[0]);
    assert_eq!(p.get_by_name("SYSID_THISMAV"), Some(1.0));
    assert_eq!(p.get_by_name("LAND_DET_TIME"), Some(0.5));
}

#[test]
fn durations_counts_and_rates_refuse_inf_nan_and_huge_values_by_line() {
    let mut p = Params::default();
    let text = "FS_GCS_TIMEOUT inf\nGUID_TIMEOUT 1e30\nSCHED_LOOP_RATE NaN\nLAND_DET_TIME -inf\n\
                ALT_EST_TC 0\nATC_ACC_FLT_HZ 1e308\n";
    let errors = apply_file(&mut p, text);
    assert_eq!(lines_of(&errors), vec![1, 2, 3, 4, 5, 6], "{errors:?}");
    assert_eq!(p, Params::default());
}

#[test]
fn the_written_file_reads_back_without_a_problem() {
    let mut p = Params::default();
    p.set("LAND_SPEED", 137.0).unwrap();
    p.set("GUID_TIMEOUT", 0.1).unwrap();
    let mut q = Params::default();
    assert!(apply_file(&mut q, file_text(&p)).is_empty());
    assert_eq!(q, p);
}

/// splitmix64: a seeded generator, so a failing fuzz case is reproducible from its seed.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// One random line: names, numbers, separators, comments and raw bytes mixed.
fn fuzz_line(r: &mut Rng) -> Vec<u8> {
    const NUMBERS: [&str; 14] = [
        "0", "1", "-1", "9.5", "50", "1e30", "-1e30", "inf", "NaN", "1e-320", "0x10", "80 90",
        "3000", "+7",
    ];
    const SEPS: [&str; 5] = [" ", ",", "\t", " , ", "  "];
    let mut line = Vec::new();
    for _ in 0..=r.below(4) {
        match r.below(8) {
            0 | 1 => line.extend(TABLE[r.below(TABLE.len())].name.as_bytes()),
            2 | 3 => line.extend(NUMBERS[r.below(NUMBERS.len())].as_bytes()),
            4 => line.extend(SEPS[r.below(SEPS.len())].as_bytes()),
            5 => line.extend(b"# note"),
            6 => line.extend("é∞".as_bytes()),
            _ => {
                for _ in 0..=r.below(6) {
                    line.push((r.next() & 0xff) as u8);
                }
            }
        }
        line.extend(SEPS[r.below(SEPS.len())].as_bytes());
    }
    line
}

#[test]
fn config_fuzz_never_panics_and_every_problem_names_a_line() {
    let seed = std::env::var("FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x6b65_7374_7265_6c11_u64);
    println!("parameter file fuzz seed {seed} (FUZZ_SEED={seed} to repeat)");
    let mut r = Rng(seed);
    let started = Instant::now();
    for case in 0..1000 {
        let n_lines = 1 + r.below(30);
        let mut text = Vec::new();
        for i in 0..n_lines {
            text.extend(fuzz_line(&mut r));
            if i + 1 < n_lines {
                text.push(b'\n');
            }
        }
        // The line count as a reader counts it: every \n starts a line.
        let lines = 1 + text.iter().filter(|&&b| b == b'\n').count();
        let mut p = Params::default();
        let errors = apply_file(&mut p, &text);
        for e in &errors {
            assert!(
                (1..=lines).contains(&e.line),
                "seed {seed} case {case}: {e} outside 1..={lines}"
            );
            assert!(!e.reason.is_empty(), "seed {seed} case {case}");
        }
        for (i, d) in TABLE.iter().enumerate() {
            let v = p.by_index(i).unwrap().1;
            assert!(
                v.is_finite() && v >= d.min && v <= d.max,
                "seed {seed} case {case}: {} = {v}",
                d.name
            );
            assert!(
                !d.kind.is_integer() || v.fract() == 0.0,
                "seed {seed} case {case}: {} = {v}",
                d.name
            );
        }
        // What was accepted reads back without a problem.
        let mut q = Params::default();
        assert!(apply_file(&mut q, file_text(&p)).is_empty(), "seed {seed}");
        assert_eq!(q, p, "seed {seed} case {case}");
    }
    // Bounded in time too (generous: the machine is shared).
    assert!(started.elapsed() < Duration::from_secs(60));
}

#[test]
fn a_param_set_flood_holds_one_file_text_and_ends_at_the_last_value() {
    // Seen: a PARAM_SET flood queued one file text per set: 1.54 GB, the writer still
    // rewriting 30 s later. The queue keeps only the newest text whatever the rate.
    let mut q = PersistQueue::default();
    let mut p = Params::default();
    let mut most = 0;
    for i in 0..100_000u32 {
        p.set("LAND_SPEED", f64::from(30 + i % 170)).unwrap();
        q.put_params(file_text(&p));
        most = most.max(q.held_bytes());
        if i % 10_000 == 5_000 {
            // The writer takes what waits now and then (one write at a time).
            assert!(q.take().params.is_some());
        }
    }
    let last = file_text(&p);
    assert!(most <= last.len() + 16, "held {most} bytes");
    let batch = q.take();
    assert_eq!(batch.params.as_deref(), Some(last.as_str()));
    assert!(q.is_empty());
    assert!(q.params_coalesced > 99_000);
    // And the text is the final value.
    let mut r = Params::default();
    assert!(apply_file(&mut r, batch.params.unwrap()).is_empty());
    assert_eq!(r.get_by_name("LAND_SPEED"), p.get_by_name("LAND_SPEED"));
}

#[test]
fn the_flight_log_queue_is_bounded_and_counts_what_it_drops() {
    let mut q = PersistQueue::default();
    let frame = vec![0xfd; 280];
    let mut kept = 0;
    for t in 0..20_000u64 {
        if q.put_log(t, frame.clone()) {
            kept += 1;
        }
    }
    assert!(q.held_bytes() <= LOG_QUEUE_BYTES);
    assert_eq!(kept + q.log_dropped, 20_000);
    assert!(q.log_dropped > 0);
    let batch = q.take();
    assert_eq!(batch.log.len() as u64, kept);
    assert!(batch.log.windows(2).all(|w| w[0].0 < w[1].0), "in order");
    assert!(q.put_log(0, frame), "room again once written");
}

#[test]
fn signing_state_is_coalesced_too() {
    let mut q = PersistQueue::default();
    q.put_signing(None);
    q.put_signing(None);
    let b = q.take();
    assert_eq!(b.signing, Some(None));
    assert!(q.is_empty());
}

fn services() -> Services {
    common::services(Params::default(), vec![datagram("udp")])
}

/// A raw PARAM_SET payload with any param_type byte (the dialect's type refuses 255).
fn param_set_raw(target: u8, name: &str, value: f32, param_type: u8) -> Vec<u8> {
    let mut p = vec![0u8; PARAM_SET_DATA::ENCODED_LEN];
    p[..4].copy_from_slice(&value.to_le_bytes());
    p[4] = target;
    p[5] = 1;
    p[6..6 + name.len()].copy_from_slice(name.as_bytes());
    p[22] = param_type;
    frame::encode(
        &Payload {
            msgid: PARAM_SET_DATA::ID,
            bytes: p,
        },
        Sender {
            sysid: 255,
            compid: 190,
            seq: 0,
        },
        None,
    )
}

fn param_values(s: &mut Services, now: u64) -> Vec<PARAM_VALUE_DATA> {
    let mut f = frame::Framer::default();
    for o in s.poll(Micros(now)) {
        f.push(&o.bytes);
    }
    let mut out = Vec::new();
    while let Some(fr) = f.next_frame() {
        if let Ok(MavMessage::PARAM_VALUE(v)) =
            mavlink::Message::parse(fr.version, fr.msgid, &fr.payload)
        {
            out.push(v);
        }
    }
    out
}

#[test]
fn param_set_with_param_type_255_is_answered_like_ardupilot() {
    // Seen: PARAM_SET with param_type 255 got no reply. ArduPilot takes the value as a float
    // whatever the type: so do we, and answer PARAM_VALUE.
    let mut s = services();
    s.handle(Micros(1000), 0, &param_set_raw(1, "LAND_SPEED", 90.0, 255));
    let v = param_values(&mut s, 2000);
    assert!(
        v.iter()
            .any(|v| v.param_id.to_str() == Ok("LAND_SPEED") && v.param_value == 90.0),
        "{v:?}"
    );
    assert_eq!(s.vehicle().params().get_by_name("LAND_SPEED"), Some(90.0));
    assert!(s.take_events().contains(&Event::ParamsChanged));

    // A fraction for an integer parameter is refused and the old value echoed.
    s.handle(Micros(3000), 0, &param_set_raw(1, "SYSID_THISMAV", 9.5, 9));
    let v = param_values(&mut s, 4000);
    assert!(
        v.iter()
            .any(|v| v.param_id.to_str() == Ok("SYSID_THISMAV") && v.param_value == 1.0),
        "{v:?}"
    );
    assert!(!s.take_events().contains(&Event::ParamsChanged));

    // Another system's PARAM_SET is not ours.
    s.handle(Micros(5000), 0, &param_set_raw(7, "LAND_SPEED", 60.0, 255));
    assert_eq!(s.vehicle().params().get_by_name("LAND_SPEED"), Some(90.0));
    assert_eq!(s.link_counters(0).not_for_us, 1);
}

fn heartbeat() -> Vec<u8> {
    frame::encode(
        &(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            ..Default::default()
        }))
            .into(),
        Sender {
            sysid: 255,
            compid: 190,
            seq: 0,
        },
        None,
    )
}

#[test]
fn one_byte_datagrams_from_20_ports_do_not_lock_out_a_new_gcs() {
    // Seen: 20 one-byte datagrams from 20 ports filled the 16-peer table for 30 s.
    let t0 = Instant::now();
    let mut peers = PeerTable::new(link::UDP_PEERS_MAX, link::UDP_PEER_TIMEOUT);
    for port in 0..20u16 {
        peers.heard(port, t0, link::holds_frame(&[0x55]));
    }
    assert!(peers.is_empty());
    assert_eq!(peers.ignored, 20);
    let gcs = 1000u16;
    peers.heard(gcs, t0, link::holds_frame(&heartbeat()));
    assert_eq!(peers.current(t0).copied().collect::<Vec<_>>(), vec![gcs]);
}

#[test]
fn a_full_peer_table_makes_room_for_a_new_gcs_and_forgets_the_silent() {
    let t0 = Instant::now();
    let s = |n: u64| t0 + Duration::from_millis(n);
    let mut peers = PeerTable::new(link::UDP_PEERS_MAX, link::UDP_PEER_TIMEOUT);
    // 16 MAVLink-speaking strangers, then the GCS: the one heard from longest ago goes.
    for port in 0..16u16 {
        peers.heard(port, s(u64::from(port)), true);
    }
    peers.heard(0, s(100), true); // port 0 speaks again: port 1 is now the oldest
    peers.heard(1000, s(200), true);
    let now: Vec<u16> = peers.current(s(200)).copied().collect();
    assert_eq!(now.len(), link::UDP_PEERS_MAX);
    assert!(
        now.contains(&1000) && now.contains(&0) && !now.contains(&1),
        "{now:?}"
    );
    assert_eq!(peers.evicted, 1);
    // 30 s after it was last heard a peer is forgotten.
    assert_eq!(
        peers.current(s(30_150)).copied().collect::<Vec<_>>(),
        vec![1000u16]
    );
    assert_eq!(peers.current(s(30_250)).count(), 0);
}

#[test]
fn the_same_value_again_is_answered_without_a_rewrite() {
    // A flood of one value (or a GCS retrying) costs no file write and no reconfiguration.
    let mut s = services();
    s.handle(Micros(1000), 0, &param_set_raw(1, "LAND_SPEED", 90.0, 9));
    assert!(s.take_events().contains(&Event::ParamsChanged));
    let _ = param_values(&mut s, 1500);
    s.handle(Micros(2000), 0, &param_set_raw(1, "LAND_SPEED", 90.0, 9));
    assert!(s.take_events().is_empty());
    let v = param_values(&mut s, 3000);
    assert!(v.iter().any(|v| v.param_value == 90.0), "{v:?}");
}
