//! Property tests (bounded fuzzing) over the router: no input panics it, nothing echoes, and
//! the counters match the frames injected. The framer's own property tests moved with it to
//! `kestrel-mavlink/src/frame/fuzz.rs`.

use std::time::{Duration, Instant};

use gcs_bridge::framing::{FramingStats, STX_V1, STX_V2, scan};
use gcs_bridge::hub::{Hub, Policy, QueueSettings};
use gcs_bridge::routing::LinkId;
use kestrel_mavlink::frame::testkit::{Spec, encode, spec};
use mavlink::Message;
use mavlink::dialects::ardupilotmega::MavMessage;
use proptest::prelude::*;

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
                        hub.handle(origin, &f, now, Duration::from_secs(1_700_000_000), &mut |to, _, f| {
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
        let sources = sources.chain(std::iter::once(&all.other_sources));
        let dropped = |d: &gcs_bridge::stats::Drops| d.no_route + d.link_down + d.queue_full.total();
        prop_assert_eq!(sources.map(|s| dropped(&s.drops)).sum::<u64>(), dropped(&all.drops));
    }
}

/// A seeded generator for the sweeps below: `FUZZ_SEED=n` reproduces a run.
struct Rng(u64);

impl Rng {
    fn from_env(what: &str) -> Rng {
        let seed = std::env::var("FUZZ_SEED")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(0x006b_6573_7472_656c);
        println!("{what}: FUZZ_SEED={seed}");
        Rng(seed | 1)
    }

    fn next(&mut self) -> u64 {
        // xorshift64*
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Every message id of the ardupilotmega dialect with the length of its payload.
fn dialect_messages() -> Vec<(u32, usize)> {
    (0..=0xFFFFu32)
        .filter_map(|id| {
            let msg = MavMessage::default_message_from_id(id)?;
            let mut buf = [0u8; 255];
            // MAVLink 1 serialisation is never trimmed: the base payload's full length.
            let len = msg.ser(mavlink::MavlinkVersion::V1, &mut buf).max(1);
            Some((id, len))
        })
        .collect()
}

/// Payloads with extreme field values: all zeros, all ones (-1, NaN), the sign bits (i*::MIN,
/// -0.0), the largest positives (i*::MAX), infinities (0x7F800000 little-endian), random.
fn extreme_payload(rng: &mut Rng, len: usize) -> Vec<u8> {
    match rng.below(6) {
        0 => vec![0; len],
        1 => vec![0xFF; len],
        2 => (0..len)
            .map(|i| if i % 4 == 3 { 0x80 } else { 0 })
            .collect(),
        3 => (0..len)
            .map(|i| if i % 4 == 3 { 0x7F } else { 0xFF })
            .collect(),
        4 => [0x00, 0x00, 0x80, 0x7F]
            .iter()
            .copied()
            .cycle()
            .take(len)
            .collect(),
        _ => (0..len).map(|_| rng.next() as u8).collect(),
    }
}

const VEHICLE: (u8, u8) = (1, 1);
const GCS: (u8, u8) = (255, 190);

/// A vehicle behind a configured link and a GCS and a stranger as peers of a UDP server.
struct Net {
    hub: Hub,
    vehicle: LinkId,
    gcs: LinkId,
    stranger: LinkId,
    now: Instant,
}

impl Net {
    fn new() -> Net {
        let now = Instant::now();
        let mut hub = Hub::new(None, None);
        let q = QueueSettings {
            capacity: 1 << 16,
            rate: None,
        };
        let v = hub.add_endpoint("vehicle", Policy::default(), q);
        let g = hub.add_endpoint("gcs", Policy::default(), q);
        let vehicle = hub.add_link(v, false, now);
        let gcs = hub.add_peer_link(g, false, now);
        let stranger = hub.add_peer_link(g, false, now);
        let mut net = Net {
            hub,
            vehicle,
            gcs,
            stranger,
            now,
        };
        net.send(vehicle, &heartbeat(VEHICLE));
        net.send(gcs, &heartbeat(GCS));
        net
    }

    /// Routes every frame in `bytes` from `from`; returns where they went.
    fn send(&mut self, from: LinkId, bytes: &[u8]) -> Vec<(LinkId, Vec<u8>)> {
        let mut out = Vec::new();
        let (hub, now) = (&mut self.hub, self.now);
        let table = hub.table();
        scan(bytes, true, table, &mut FramingStats::default(), |f| {
            hub.handle(
                from,
                &f,
                now,
                Duration::from_secs(1_700_000_000),
                &mut |to, _, f| {
                    assert_ne!(to, from, "echoed to its origin");
                    out.push((to, f.bytes.to_vec()));
                },
            );
        });
        out
    }

    /// The routes a user notices: the GCS reaches the vehicle, the vehicle the GCS.
    fn assert_routes_intact(&mut self, after: &str) {
        let cmd = encode(&addressed(frame_spec(GCS, 76, vec![0; 33]), VEHICLE));
        let to: Vec<LinkId> = self
            .send(self.gcs, &cmd)
            .into_iter()
            .map(|(l, _)| l)
            .collect();
        assert_eq!(to, vec![self.vehicle], "GCS command after {after}");
        let hb = heartbeat(VEHICLE);
        let to: Vec<LinkId> = self
            .send(self.vehicle, &hb)
            .into_iter()
            .map(|(l, _)| l)
            .collect();
        assert!(
            to.contains(&self.gcs),
            "vehicle heartbeat after {after}: {to:?}"
        );
        let ack = encode(&addressed(frame_spec(VEHICLE, 76, vec![0; 33]), GCS));
        let to: Vec<LinkId> = self
            .send(self.vehicle, &ack)
            .into_iter()
            .map(|(l, _)| l)
            .collect();
        assert!(
            to.contains(&self.gcs),
            "vehicle to GCS after {after}: {to:?}"
        );
    }
}

fn frame_spec(src: (u8, u8), msgid: u32, payload: Vec<u8>) -> Spec {
    Spec {
        v2: true,
        signed: false,
        msgid,
        sysid: src.0,
        compid: src.1,
        seq: 0,
        payload,
    }
}

fn heartbeat(src: (u8, u8)) -> Vec<u8> {
    encode(&frame_spec(src, 0, vec![0, 0, 0, 0, 6, 8, 0, 0, 3]))
}

/// Every message of the dialect with extreme field values, from the GCS and spoofed by a
/// stranger as the vehicle and as the GCS: nothing panics, nothing echoes, no forged vehicle
/// frame reaches the GCS, and after each one the GCS still reaches the vehicle and back.
#[test]
fn every_dialect_message_with_extreme_values_changes_no_route() {
    let mut rng = Rng::from_env("structured");
    let messages = dialect_messages();
    assert!(messages.len() > 200, "{} ids", messages.len());
    let mut net = Net::new();
    let started = Instant::now();
    let mut frames = 0;
    for round in 0..4 {
        for &(id, len) in &messages {
            let len = if round == 3 { 1 + rng.below(255) } else { len };
            let payload = extreme_payload(&mut rng, len);
            let v2 = id > 255 || rng.below(2) == 0;
            let mut spec = |src: (u8, u8)| Spec {
                v2,
                seq: rng.next() as u8,
                ..frame_spec(src, id, payload.clone())
            };
            let (from_gcs, forged_vehicle, forged_gcs) = (spec(GCS), spec(VEHICLE), spec(GCS));
            net.send(net.gcs, &encode(&from_gcs));
            let out = net.send(net.stranger, &encode(&forged_vehicle));
            assert!(
                out.is_empty(),
                "a forged vehicle frame (id {id}) went to {out:?}"
            );
            let out = net.send(net.stranger, &encode(&forged_gcs));
            assert!(
                out.iter().all(|(l, _)| *l == net.vehicle),
                "id {id}: {out:?}"
            );
            frames += 3;
            net.assert_routes_intact(&format!("id {id}"));
        }
    }
    let r = net.hub.report();
    let gcs = r.endpoints.iter().find(|e| e.name == "gcs").unwrap();
    assert_eq!(gcs.stats.drops.spoofed, 4 * messages.len() as u64);
    assert!(
        started.elapsed() < Duration::from_secs(30),
        "bounded in time"
    );
    println!("{frames} frames of {} ids", messages.len());
}

/// Raw datagrams (random bytes, frames cut and spliced, STX storms) from a stranger and from
/// the GCS: no panic, and the routes stay.
#[test]
fn raw_datagrams_change_no_route() {
    let mut rng = Rng::from_env("raw");
    let mut net = Net::new();
    let forged = heartbeat(VEHICLE);
    for i in 0..20_000 {
        let len = rng.below(600);
        let data: Vec<u8> = match rng.below(4) {
            0 => (0..len).map(|_| rng.next() as u8).collect(),
            1 => (0..len)
                .map(|_| [STX_V1, STX_V2, 0, 0xFF][rng.below(4)])
                .collect(),
            2 => {
                // A forged vehicle frame cut and spliced into noise.
                let cut = rng.below(forged.len() + 1);
                let mut d: Vec<u8> = (0..len % 40).map(|_| rng.next() as u8).collect();
                d.extend_from_slice(&forged[..cut]);
                d.extend_from_slice(&forged);
                d
            }
            _ => {
                let mut d = heartbeat(GCS);
                let at = rng.below(d.len());
                d[at] ^= 1 << rng.below(8);
                d
            }
        };
        let from = if i % 2 == 0 { net.stranger } else { net.gcs };
        for (to, bytes) in net.send(from, &data) {
            // Whatever a stranger gets through is never the vehicle's.
            if from == net.stranger {
                assert!(
                    !(bytes.len() > 6
                        && bytes[5] == VEHICLE.0
                        && bytes[6] == VEHICLE.1
                        && to == net.gcs)
                );
            }
        }
        if i % 1000 == 0 {
            net.assert_routes_intact(&format!("datagram {i}"));
        }
    }
    net.assert_routes_intact("the raw sweep");
}

/// Random values of random types into every key of the config: the loader never panics, and
/// every error names the file and a line of it.
#[test]
fn config_fuzz_never_panics_and_names_the_line() {
    use gcs_bridge::config::Config;
    let mut rng = Rng::from_env("config");
    let top = [
        "dedup_ms",
        "peer_timeout_s",
        "stats_interval_s",
        "stats_socket",
    ];
    let tlog = ["dir", "rotate_mib", "while_armed", "min_free_mib"];
    let ep = ["name", "url", "group", "rate", "queue_bytes"];
    let rule = ["msg_id", "src_sys", "src_comp"];
    let values = [
        "inf",
        "-inf",
        "nan",
        "1e30",
        "-1",
        "0",
        "0.0",
        "1",
        "0.05",
        "18446744073709551615",
        "9223372036854775807",
        "-9223372036854775808",
        "4294967296",
        "true",
        "\"\"",
        "\"x\"",
        "\"udpin:127.0.0.1:0\"",
        "\"udpout:127.0.0.1:9\"",
        "\"serial:/dev/null:0\"",
        "[]",
        "[1, 2]",
        "[-1]",
        "[1e30]",
        "{}",
        "{ allow = [1] }",
        "{ allow = [1], block = [1] }",
        "{ block = [300] }",
        "1979-05-27",
        "\"/\"",
    ];
    let dir = std::env::temp_dir().join(format!("gcs-bridge-cfgfuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("fuzz.toml");
    let pick = |rng: &mut Rng, keys: &[&str]| {
        format!(
            "{} = {}\n",
            keys[rng.below(keys.len())],
            values[rng.below(values.len())]
        )
    };
    let mut refused = 0;
    for _ in 0..3000 {
        let mut text = String::new();
        for _ in 0..rng.below(3) {
            text += &pick(&mut rng, &top);
        }
        if rng.below(3) == 0 {
            text += "[tlog]\n";
            for _ in 0..rng.below(3) {
                text += &pick(&mut rng, &tlog);
            }
        }
        for _ in 0..rng.below(3) {
            text += "[[endpoint]]\nurl = \"udpin:127.0.0.1:0\"\n";
            for _ in 0..rng.below(3) {
                text += &pick(&mut rng, &ep);
            }
            if rng.below(2) == 0 {
                text += ["[endpoint.filter.in]\n", "[endpoint.filter.out]\n"][rng.below(2)];
                text += &pick(&mut rng, &rule);
            }
        }
        let lines = text.lines().count().max(1);
        match std::panic::catch_unwind(|| Config::parse(&text, &path)) {
            Err(_) => panic!("the loader panicked on:\n{text}"),
            Ok(Ok(_)) => {}
            Ok(Err(e)) => {
                refused += 1;
                let e = e.to_string();
                let prefix = format!("{}:", path.display());
                let line: usize = e
                    .strip_prefix(&prefix)
                    .and_then(|rest| rest.split(':').next())
                    .and_then(|n| n.parse().ok())
                    .unwrap_or_else(|| panic!("no line in {e:?} for:\n{text}"));
                assert!(
                    (1..=lines).contains(&line),
                    "line {line} of {lines} in {e:?}:\n{text}"
                );
            }
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(refused > 100, "the sweep found only {refused} bad configs");
}
