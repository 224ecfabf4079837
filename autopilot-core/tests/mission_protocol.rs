//! The mission protocol on simulated time: a scripted GCS uploads and downloads through
//! `Services::handle` / `poll`, as QGC and MAVProxy do, and every bad input docs/design.md §11 lists.
// MISSION_REQUEST, MISSION_ITEM and MISSION_SET_CURRENT are deprecated but MAVProxy sends them.
#![allow(deprecated)]

use autopilot_core::Micros;
use autopilot_core::Params;
use autopilot_core::mav::frame::{self, Payload};
use autopilot_core::mav::{Event, Services};
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;

mod common;
use common::*;

const MISSION: MavMissionType = MavMissionType::MAV_MISSION_TYPE_MISSION;
const FENCE: MavMissionType = MavMissionType::MAV_MISSION_TYPE_FENCE;

/// One item as a GCS sends it: (command, frame, params 1-4, x, y, z).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Wire {
    command: u16,
    frame: u8,
    p: [f32; 4],
    x: i32,
    y: i32,
    z: f32,
}

fn waypoint(north_e7: i32, alt: f32) -> Wire {
    Wire {
        command: 16,
        frame: 3,
        p: [0.0, 2.0, 0.0, f32::NAN],
        x: -353_632_610 + north_e7,
        y: 1_491_652_300,
        z: alt,
    }
}

/// A five-item mission: home slot, take-off, two waypoints, RTL.
fn square() -> Vec<Wire> {
    vec![
        Wire {
            command: 16,
            frame: 0,
            p: [0.0; 4],
            x: -353_632_610,
            y: 1_491_652_300,
            z: 584.0,
        },
        Wire {
            command: 22,
            frame: 3,
            p: [0.0, 0.0, 0.0, f32::NAN],
            x: 0,
            y: 0,
            z: 10.0,
        },
        waypoint(4_500, 10.0),
        waypoint(9_000, 12.0),
        Wire {
            command: 20,
            frame: 2,
            p: [0.0; 4],
            x: 0,
            y: 0,
            z: 0.0,
        },
    ]
}

/// MISSION_ITEM_INT built raw, so a command or frame the dialect lacks can be sent.
fn item_payload(seq: u16, w: &Wire, t: MavMissionType) -> Payload {
    let mut b = Vec::with_capacity(38);
    for v in w.p {
        b.extend_from_slice(&v.to_le_bytes());
    }
    b.extend_from_slice(&w.x.to_le_bytes());
    b.extend_from_slice(&w.y.to_le_bytes());
    b.extend_from_slice(&w.z.to_le_bytes());
    b.extend_from_slice(&seq.to_le_bytes());
    b.extend_from_slice(&w.command.to_le_bytes());
    b.extend_from_slice(&[1, 1, w.frame, 0, 1, t as u8]);
    Payload {
        msgid: MISSION_ITEM_INT_DATA::ID,
        bytes: b,
    }
}

/// A GCS on link 0 of a vehicle stepped at 400 Hz.
struct Gcs {
    s: Services,
    t: u64,
    inbox: Vec<(u64, MavMessage)>,
    /// The opaque_id of the last upload's MISSION_ACK.
    ack_id: u32,
}

impl Gcs {
    fn new() -> Gcs {
        Gcs::with(services(Params::default(), vec![datagram("gcs")]))
    }

    fn with(s: Services) -> Gcs {
        let mut g = Gcs {
            s,
            t: 0,
            inbox: Vec::new(),
            ack_id: 0,
        };
        g.wait(0.05);
        g.inbox.clear();
        g
    }

    fn raw(&mut self, p: &Payload) {
        let bytes = frame::encode(p, GCS, None);
        self.s.handle(Micros(self.t), 0, &bytes);
    }

    fn send(&mut self, m: &MavMessage) {
        self.raw(&m.into());
    }

    fn wait(&mut self, secs: f64) {
        let end = self.t + (secs * 1e6) as u64;
        while self.t < end {
            self.t += STEP_US;
            self.s.step(Micros(self.t), &at_rest(), None);
            let out = self.s.poll(Micros(self.t));
            let t = self.t;
            self.inbox
                .extend(messages_in(&out).into_iter().map(|m| (t, m)));
        }
    }

    fn drain(&mut self) -> Vec<(u64, MavMessage)> {
        std::mem::take(&mut self.inbox)
    }

    fn count(&mut self, n: u16, t: MavMissionType) {
        self.send(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: n,
            target_system: 1,
            target_component: 1,
            mission_type: t,
            opaque_id: 0,
        }));
    }

    /// Answer every MISSION_REQUEST_INT from `items` until the ACK; the ACK's result and
    /// the texts seen.
    fn upload(&mut self, items: &[Wire], t: MavMissionType) -> (MavMissionResult, Vec<String>) {
        self.count(items.len() as u16, t);
        let mut texts = Vec::new();
        for _ in 0..2000 {
            self.wait(0.01);
            let mut ack = None;
            for (_, m) in self.drain() {
                match m {
                    MavMessage::MISSION_REQUEST_INT(r) => {
                        let w = items[usize::from(r.seq)];
                        self.raw(&item_payload(r.seq, &w, t));
                    }
                    MavMessage::STATUSTEXT(s) => {
                        texts.push(s.text.to_str().unwrap_or("").to_owned())
                    }
                    MavMessage::MISSION_ACK(a) => {
                        ack = Some(a.mavtype);
                        self.ack_id = a.opaque_id;
                    }
                    _ => {}
                }
            }
            if let Some(r) = ack {
                self.wait(0.01);
                texts.extend(self.texts());
                return (r, texts);
            }
        }
        panic!("no MISSION_ACK");
    }

    /// The MISSION_ACK results waiting.
    fn acks(&mut self) -> Vec<MavMissionResult> {
        self.drain()
            .into_iter()
            .filter_map(|(_, m)| match m {
                MavMessage::MISSION_ACK(a) => Some(a.mavtype),
                _ => None,
            })
            .collect()
    }

    fn texts(&mut self) -> Vec<String> {
        self.drain()
            .into_iter()
            .filter_map(|(_, m)| match m {
                MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap_or("").to_owned()),
                _ => None,
            })
            .collect()
    }

    /// MISSION_REQUEST_LIST then every item by MISSION_REQUEST_INT.
    fn download(&mut self, t: MavMissionType) -> Vec<MISSION_ITEM_INT_DATA> {
        self.send(&MavMessage::MISSION_REQUEST_LIST(
            MISSION_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
                mission_type: t,
            },
        ));
        self.wait(0.01);
        let n = self
            .drain()
            .into_iter()
            .find_map(|(_, m)| match m {
                MavMessage::MISSION_COUNT(c) if c.mission_type == t => Some(c.count),
                _ => None,
            })
            .expect("MISSION_COUNT of the type asked");
        (0..n)
            .map(|seq| {
                self.send(&MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                    seq,
                    target_system: 1,
                    target_component: 1,
                    mission_type: t,
                }));
                self.wait(0.005);
                self.drain()
                    .into_iter()
                    .find_map(|(_, m)| match m {
                        MavMessage::MISSION_ITEM_INT(i) if i.seq == seq => Some(i),
                        _ => None,
                    })
                    .expect("the item asked for")
            })
            .collect()
    }
}

fn as_wire(i: &MISSION_ITEM_INT_DATA) -> Wire {
    Wire {
        command: i.command as u16,
        frame: i.frame as u8,
        p: [i.param1, i.param2, i.param3, i.param4],
        x: i.x,
        y: i.y,
        z: i.z,
    }
}

fn same(a: &[Wire], b: &[Wire]) -> bool {
    let bits = |w: &Wire| {
        (
            w.command,
            w.frame,
            w.p.map(f32::to_bits),
            w.x,
            w.y,
            w.z.to_bits(),
        )
    };
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| bits(x) == bits(y))
}

#[test]
fn an_upload_downloads_back_identical_after_home() {
    let mut g = Gcs::new();
    // Empty: home only, as ArduPilot's (count 1, not 0).
    assert_eq!(g.download(MISSION).len(), 1);
    let (r, _) = g.upload(&square(), MISSION);
    assert_eq!(r, MavMissionResult::MAV_MISSION_ACCEPTED);
    assert!(g.s.take_events().contains(&Event::MissionChanged));
    let back: Vec<Wire> = g.download(MISSION).iter().map(as_wire).collect();
    assert_eq!(back.len(), 5);
    assert!(same(&back[1..], &square()[1..]), "{back:?}");
    // Item 0 is home's slot: what the upload put there is not kept.
    assert_eq!(back[0].command, 16);
    // The legacy MISSION_REQUEST gets MISSION_ITEM in degrees.
    g.send(&MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
        seq: 2,
        target_system: 1,
        target_component: 1,
        mission_type: MISSION,
    }));
    g.wait(0.01);
    let legacy = g.drain().into_iter().find_map(|(_, m)| match m {
        MavMessage::MISSION_ITEM(i) => Some(i),
        _ => None,
    });
    let legacy = legacy.expect("MISSION_ITEM");
    assert!((f64::from(legacy.x) - (-35.363261 + 0.00045)).abs() < 1e-5);
}

#[test]
fn every_bad_item_is_refused_with_its_result_and_a_text_and_the_old_mission_stays() {
    use MavMissionResult::*;
    let mut g = Gcs::new();
    assert_eq!(g.upload(&square(), MISSION).0, MAV_MISSION_ACCEPTED);
    let good: Vec<Wire> = g.download(MISSION).iter().map(as_wire).collect();
    let with = |seq: usize, w: Wire| {
        let mut m = square();
        m[seq] = w;
        m
    };
    let cases: Vec<(&str, Vec<Wire>, MavMissionResult, &str)> = vec![
        (
            "DO_SET_SERVO",
            with(
                2,
                Wire {
                    command: 183,
                    frame: 2,
                    ..waypoint(0, 0.0)
                },
            ),
            MAV_MISSION_UNSUPPORTED,
            "item 2",
        ),
        (
            "unknown command",
            with(
                3,
                Wire {
                    command: 60_000,
                    ..waypoint(0, 10.0)
                },
            ),
            MAV_MISSION_UNSUPPORTED,
            "item 3",
        ),
        (
            "NaN altitude",
            with(2, waypoint(4_500, f32::NAN)),
            MAV_MISSION_INVALID_PARAM7,
            "item 2",
        ),
        (
            "inf param1",
            with(
                2,
                Wire {
                    p: [f32::INFINITY, 0.0, 0.0, 0.0],
                    ..waypoint(0, 10.0)
                },
            ),
            MAV_MISSION_INVALID_PARAM1,
            "item 2",
        ),
        (
            "latitude 95",
            with(
                3,
                Wire {
                    x: 950_000_000,
                    ..waypoint(0, 10.0)
                },
            ),
            MAV_MISSION_INVALID_PARAM5_X,
            "item 3",
        ),
        (
            "terrain frame",
            with(
                2,
                Wire {
                    frame: 10,
                    ..waypoint(0, 10.0)
                },
            ),
            MAV_MISSION_UNSUPPORTED_FRAME,
            "item 2",
        ),
        (
            "jump to nowhere",
            with(
                4,
                Wire {
                    command: 177,
                    frame: 2,
                    p: [9.0, 1.0, 0.0, 0.0],
                    x: 0,
                    y: 0,
                    z: 0.0,
                },
            ),
            MAV_MISSION_INVALID_PARAM1,
            "item 4",
        ),
    ];
    for (what, items, result, names) in cases {
        let (r, texts) = g.upload(&items, MISSION);
        assert_eq!(r, result, "{what}");
        assert!(texts.iter().any(|t| t.contains(names)), "{what}: {texts:?}");
        let now: Vec<Wire> = g.download(MISSION).iter().map(as_wire).collect();
        assert!(same(&now, &good), "{what}: the old mission changed");
    }
    // Too many: refused at MISSION_COUNT.
    g.count(701, MISSION);
    g.wait(0.01);
    let acks = g.acks();
    assert_eq!(acks, vec![MAV_MISSION_NO_SPACE]);
}

#[test]
fn fence_polygons_need_three_consecutive_vertices() {
    let v = |n: f32, k: i32, command: u16| Wire {
        command,
        frame: 0,
        p: [n, 0.0, 0.0, 0.0],
        x: -353_630_000 + k * 1000,
        y: 1_491_650_000 + k * 700,
        z: 0.0,
    };
    let mut g = Gcs::new();
    let two = [v(2.0, 0, 5001), v(2.0, 1, 5001)];
    let (r, texts) = g.upload(&two, FENCE);
    assert_eq!(r, MavMissionResult::MAV_MISSION_INVALID);
    assert!(
        texts.iter().any(|t| t.contains("fence item 0")),
        "{texts:?}"
    );
    let split = [
        v(3.0, 0, 5001),
        v(3.0, 1, 5001),
        v(3.0, 2, 5002),
        v(3.0, 3, 5001),
    ];
    assert_eq!(
        g.upload(&split, FENCE).0,
        MavMissionResult::MAV_MISSION_INVALID
    );
    assert_eq!(g.download(FENCE).len(), 0);
    let ok = [
        v(3.0, 0, 5001),
        v(3.0, 1, 5001),
        v(3.0, 2, 5001),
        Wire {
            command: 5003,
            p: [50.0, 0.0, 0.0, 0.0],
            ..v(0.0, 0, 0)
        },
    ];
    assert_eq!(
        g.upload(&ok, FENCE).0,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    assert_eq!(g.download(FENCE).len(), 4);
    // A waypoint is not a fence item.
    assert_eq!(
        g.upload(&[waypoint(0, 10.0)], FENCE).0,
        MavMissionResult::MAV_MISSION_UNSUPPORTED
    );
}

#[test]
fn a_silent_gcs_is_asked_again_every_1_5_s_then_the_upload_is_cancelled() {
    let mut g = Gcs::new();
    assert_eq!(
        g.upload(&square(), MISSION).0,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    g.count(3, MISSION);
    let t0 = g.t;
    g.wait(0.01);
    // Item 0 answered, then silence.
    g.raw(&item_payload(0, &square()[0], MISSION));
    g.drain();
    g.wait(12.0);
    let seen = g.drain();
    let requests: Vec<u64> = seen
        .iter()
        .filter_map(|(t, m)| match m {
            MavMessage::MISSION_REQUEST_INT(r) if r.seq == 1 => Some(*t - t0),
            _ => None,
        })
        .collect();
    // The request for item 1, then 5 retries 1.5 s apart.
    assert_eq!(requests.len(), 6, "{requests:?}");
    for w in requests.windows(2) {
        assert!((w[1] - w[0]).abs_diff(1_500_000) <= STEP_US, "{requests:?}");
    }
    let cancelled = seen.iter().find_map(|(t, m)| match m {
        MavMessage::MISSION_ACK(a) => Some((*t - t0, a.mavtype)),
        _ => None,
    });
    let (at, r) = cancelled.expect("an ACK");
    assert_eq!(r, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED);
    assert!((8_900_000..9_200_000).contains(&at), "cancelled at {at} µs");
    assert!(seen.iter().any(|(_, m)| matches!(m, MavMessage::STATUSTEXT(s) if s.text.to_str().unwrap_or("").contains("timed out"))));
    assert_eq!(g.download(MISSION).len(), 5, "the old mission is kept");
}

#[test]
fn a_gap_or_duplicate_is_invalid_sequence_and_the_upload_goes_on() {
    let mut g = Gcs::new();
    let items = square();
    g.count(5, MISSION);
    g.wait(0.01);
    g.raw(&item_payload(0, &items[0], MISSION));
    g.raw(&item_payload(2, &items[2], MISSION)); // a gap
    g.raw(&item_payload(0, &items[0], MISSION)); // a duplicate
    g.wait(0.01);
    let acks = g.acks();
    assert_eq!(
        acks,
        vec![MavMissionResult::MAV_MISSION_INVALID_SEQUENCE; 2]
    );
    for seq in 1..5 {
        g.raw(&item_payload(seq, &items[usize::from(seq)], MISSION));
    }
    g.wait(0.01);
    assert_eq!(
        g.acks().last(),
        Some(&MavMissionResult::MAV_MISSION_ACCEPTED)
    );
    assert_eq!(g.download(MISSION).len(), 5);
}

#[test]
fn an_upload_cut_off_midway_leaves_the_old_mission_whole() {
    let mut g = Gcs::new();
    assert_eq!(
        g.upload(&square(), MISSION).0,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    g.s.take_events();
    let longer: Vec<Wire> = (0..8).map(|k| waypoint(k * 1000, 30.0)).collect();
    g.count(8, MISSION);
    g.wait(0.01);
    for seq in 0..4 {
        g.raw(&item_payload(seq, &longer[usize::from(seq)], MISSION));
    }
    // The GCS gives up (QGC sends an error ACK when the user cancels).
    g.send(&MavMessage::MISSION_ACK(MISSION_ACK_DATA {
        target_system: 1,
        target_component: 1,
        mavtype: MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
        mission_type: MISSION,
        opaque_id: 0,
    }));
    g.wait(2.0);
    let back: Vec<Wire> = g.download(MISSION).iter().map(as_wire).collect();
    assert!(same(&back[1..], &square()[1..]));
    assert!(
        !g.s.take_events().contains(&Event::MissionChanged),
        "nothing to write"
    );
}

#[test]
fn the_store_file_round_trips_through_a_restart_and_clear_keeps_home() {
    let mut g = Gcs::new();
    g.upload(&square(), MISSION);
    let file = g.s.mission_file();
    let mut s = services(Params::default(), vec![datagram("gcs")]);
    s.load_mission(file.as_bytes()).unwrap();
    let mut h = Gcs::with(s);
    let a: Vec<Wire> = g.download(MISSION).iter().map(as_wire).collect();
    let b: Vec<Wire> = h.download(MISSION).iter().map(as_wire).collect();
    assert!(same(&a, &b));
    // A corrupt file: the error names the line, the store stays empty.
    let mut bad = services(Params::default(), vec![datagram("gcs")]);
    let e = bad
        .load_mission(
            file.replacen("mission 2 3 16", "mission 2 3 sixteen", 1)
                .as_bytes(),
        )
        .unwrap_err();
    assert_eq!(e.line, 4);
    assert_eq!(
        bad.mission()
            .count(autopilot_core::mission::MissionType::Mission),
        1
    );
    h.send(&MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: MISSION,
    }));
    h.wait(0.01);
    assert!(h.s.take_events().contains(&Event::MissionChanged));
    assert_eq!(h.download(MISSION).len(), 1, "home stays");
}

#[test]
fn current_item_is_set_streamed_and_reached_items_are_announced() {
    let mut g = Gcs::new();
    g.upload(&square(), MISSION);
    g.send(&MavMessage::MISSION_SET_CURRENT(MISSION_SET_CURRENT_DATA {
        seq: 3,
        target_system: 1,
        target_component: 1,
    }));
    g.wait(0.01);
    let now = g.drain().into_iter().find_map(|(_, m)| match m {
        MavMessage::MISSION_CURRENT(c) => Some(c),
        _ => None,
    });
    let c = now.expect("MISSION_CURRENT on change");
    assert_eq!(
        (c.seq, c.total, c.mission_state),
        (3, 4, MissionState::MISSION_STATE_NOT_STARTED)
    );
    g.send(&command_long(
        MavCmd::MAV_CMD_DO_SET_MISSION_CURRENT,
        [9.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ));
    g.wait(0.01);
    let denied = g.drain().into_iter().any(|(_, m)| matches!(m, MavMessage::COMMAND_ACK(a) if a.result == MavResult::MAV_RESULT_DENIED));
    assert!(denied, "no item 9");
    // Streamed with EXT_STAT (2 Hz by default).
    g.wait(2.0);
    let streamed = g
        .drain()
        .into_iter()
        .filter(|(_, m)| matches!(m, MavMessage::MISSION_CURRENT(c) if c.seq == 3))
        .count();
    assert!((3..=5).contains(&streamed), "{streamed} in 2 s");
    // AUTO's hook: the last item completes the mission.
    assert!(g.s.mission_reached(4));
    g.wait(0.01);
    let seen = g.drain();
    assert!(
        seen.iter()
            .any(|(_, m)| matches!(m, MavMessage::MISSION_ITEM_REACHED(r) if r.seq == 4))
    );
    assert!(seen.iter().any(|(_, m)| matches!(m, MavMessage::MISSION_CURRENT(c) if c.mission_state == MissionState::MISSION_STATE_COMPLETE)));
}

#[test]
fn legacy_mission_items_in_degrees_are_taken_and_a_nan_latitude_refused() {
    // MISSION_ITEM: MISSION_ITEM_INT's layout with x, y as f32 degrees (MAVProxy sends it
    // when asked with MISSION_REQUEST; older tools always).
    let legacy = |seq: u16, w: &Wire, lat: f32, lon: f32| {
        let mut p = item_payload(seq, w, MISSION);
        p.bytes[16..20].copy_from_slice(&lat.to_le_bytes());
        p.bytes[20..24].copy_from_slice(&lon.to_le_bytes());
        p.msgid = MISSION_ITEM_DATA::ID;
        p
    };
    let mut g = Gcs::new();
    let items = square();
    let upload = |g: &mut Gcs, nan_at: Option<u16>| {
        g.count(3, MISSION);
        for seq in 0..3u16 {
            g.wait(0.01);
            let w = items[usize::from(seq)];
            let lat = if nan_at == Some(seq) {
                f32::NAN
            } else {
                (f64::from(w.x) * 1e-7) as f32
            };
            g.raw(&legacy(seq, &w, lat, (f64::from(w.y) * 1e-7) as f32));
        }
        g.wait(0.01);
        g.acks()
    };
    assert_eq!(
        upload(&mut g, Some(2)),
        vec![MavMissionResult::MAV_MISSION_INVALID_PARAM5_X]
    );
    assert_eq!(g.download(MISSION).len(), 1, "nothing stored");
    assert_eq!(
        upload(&mut g, None),
        vec![MavMissionResult::MAV_MISSION_ACCEPTED]
    );
    let back = g.download(MISSION);
    // f32 degrees round to half an ulp: 1.9e-6° at 35° (≈ 0.2 m), 7.6e-6° at 149° (≈ 0.7 m).
    let (dx, dy) = (
        (back[2].x - items[2].x).abs(),
        (back[2].y - items[2].y).abs(),
    );
    assert!(dx <= 20 && dy <= 77, "{dx} {dy}");
}

#[test]
fn auto_and_mission_start_are_refused_without_a_mission_and_start_takes_only_its_items() {
    let mut g = Gcs::new();
    let ack_of = |seen: &[(u64, MavMessage)], cmd: MavCmd| {
        seen.iter().find_map(|(_, m)| match m {
            MavMessage::COMMAND_ACK(a) if a.command == cmd => Some(a.result),
            _ => None,
        })
    };
    let texts = |seen: &[(u64, MavMessage)]| -> Vec<String> {
        seen.iter()
            .filter_map(|(_, m)| match m {
                MavMessage::STATUSTEXT(s) => Some(s.text.to_str().unwrap_or("").to_owned()),
                _ => None,
            })
            .collect()
    };
    // No mission: AUTO refused in ArduCopter's words, MISSION_START DENIED.
    g.send(&command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ));
    g.send(&command_long(MavCmd::MAV_CMD_MISSION_START, [0.0; 7]));
    g.wait(0.05);
    let seen = g.drain();
    assert_eq!(
        ack_of(&seen, MavCmd::MAV_CMD_DO_SET_MODE),
        Some(MavResult::MAV_RESULT_FAILED)
    );
    assert_eq!(
        ack_of(&seen, MavCmd::MAV_CMD_MISSION_START),
        Some(MavResult::MAV_RESULT_DENIED)
    );
    assert!(
        texts(&seen)
            .iter()
            .any(|t| t == "Mode change to AUTO failed: no mission"),
        "{:?}",
        texts(&seen)
    );
    assert_ne!(g.s.vehicle().mode(), autopilot_core::Mode::Auto);
    // With one (disarmed: arming checks the position): items it lacks are DENIED and said so;
    // a whole range is ACCEPTED and AUTO entered.
    assert_eq!(
        g.upload(&square(), MISSION).0,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    for bad in [[9.0, 0.0], [1.5, 0.0], [3.0, 2.0], [f32::NAN, 0.0]] {
        g.send(&command_long(
            MavCmd::MAV_CMD_MISSION_START,
            [bad[0], bad[1], 0.0, 0.0, 0.0, 0.0, 0.0],
        ));
        g.wait(0.02);
        let seen = g.drain();
        assert_eq!(
            ack_of(&seen, MavCmd::MAV_CMD_MISSION_START),
            Some(MavResult::MAV_RESULT_DENIED),
            "{bad:?}"
        );
    }
    g.send(&command_long(
        MavCmd::MAV_CMD_MISSION_START,
        [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ));
    g.wait(0.05);
    let seen = g.drain();
    assert_eq!(
        ack_of(&seen, MavCmd::MAV_CMD_MISSION_START),
        Some(MavResult::MAV_RESULT_ACCEPTED)
    );
    assert_eq!(g.s.vehicle().mode(), autopilot_core::Mode::Auto);
    // Disarmed it waits: nothing started, MISSION_CURRENT in AUTO's mission mode.
    g.wait(2.0);
    let seen = g.drain();
    let cur = seen
        .iter()
        .rev()
        .find_map(|(_, m)| match m {
            MavMessage::MISSION_CURRENT(c) => Some(c.clone()),
            _ => None,
        })
        .expect("MISSION_CURRENT");
    assert_eq!(cur.mission_mode, 1);
    assert_eq!(cur.mission_state, MissionState::MISSION_STATE_NOT_STARTED);
}

/// The plan ids of the last MISSION_CURRENT within 0.6 s (streamed at 2 Hz, and sent on change).
fn announced_ids(g: &mut Gcs) -> (u32, u32, u32) {
    g.wait(0.6);
    g.drain()
        .into_iter()
        .rev()
        .find_map(|(_, m)| match m {
            MavMessage::MISSION_CURRENT(c) => Some((c.mission_id, c.fence_id, c.rally_points_id)),
            _ => None,
        })
        .expect("MISSION_CURRENT")
}

/// The opaque_id of a download's MISSION_COUNT.
fn count_id(g: &mut Gcs, t: MavMissionType) -> u32 {
    g.send(&MavMessage::MISSION_REQUEST_LIST(
        MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            mission_type: t,
        },
    ));
    g.wait(0.01);
    g.drain()
        .into_iter()
        .find_map(|(_, m)| match m {
            MavMessage::MISSION_COUNT(c) if c.mission_type == t => Some(c.opaque_id),
            _ => None,
        })
        .expect("MISSION_COUNT")
}

#[test]
fn each_plan_has_an_id_that_changes_with_it_and_is_0_when_empty() {
    let mut g = Gcs::new();
    assert_eq!(count_id(&mut g, MISSION), 0, "no mission: id 0");
    assert_eq!(
        g.upload(&square(), MISSION).0,
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    let mission_id = g.ack_id;
    assert_ne!(mission_id, 0);
    assert_eq!(announced_ids(&mut g), (mission_id, 0, 0));
    assert_eq!(count_id(&mut g, MISSION), mission_id);
    // The same plan again: the same id; one altitude changed: another.
    g.upload(&square(), MISSION);
    assert_eq!(g.ack_id, mission_id);
    let mut higher = square();
    higher[3].z += 1.0;
    g.upload(&higher, MISSION);
    let changed = g.ack_id;
    assert!(changed != mission_id && changed != 0);
    // A fence: its own id, the mission's kept.
    let vertex = |k: i32| Wire {
        command: 5001,
        frame: 0,
        p: [3.0, 0.0, 0.0, 0.0],
        x: -353_630_000 + k * 1000,
        y: 1_491_650_000 + k * 700 * (k % 2),
        z: 0.0,
    };
    g.upload(&[vertex(0), vertex(1), vertex(2)], FENCE);
    let fence_id = g.ack_id;
    assert!(fence_id != 0 && fence_id != changed);
    assert_eq!(announced_ids(&mut g), (changed, fence_id, 0));
    assert_eq!(count_id(&mut g, FENCE), fence_id);
    // Cleared: 0 again.
    g.send(&MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
        target_system: 1,
        target_component: 1,
        mission_type: FENCE,
    }));
    assert_eq!(announced_ids(&mut g), (changed, 0, 0));
}
