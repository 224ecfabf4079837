//! The MAVLink services on simulated time, without sockets: a scripted GCS talks to
//! `Services` through `handle` and reads what `poll` sends.

use autopilot_core::mav::frame::{self, Framer, Payload, Signer};
use autopilot_core::mav::link::{Carrier, LinkConfig};
use autopilot_core::mav::{Event, Outgoing, Services};
use autopilot_core::{Micros, Params};
use mavlink::Message;
use mavlink::dialects::ardupilotmega::*;

mod common;
use common::*;

fn link(carrier: Carrier, trusted: bool) -> LinkConfig {
    LinkConfig {
        name: "test".into(),
        carrier,
        trusted,
    }
}

/// A bench: the services stepped at 400 Hz on vehicle time, everything they send decoded.
struct Bench {
    s: Services,
    now: u64,
    framers: Vec<Framer>,
    /// (time, link, message, frame length)
    seen: Vec<(u64, usize, MavMessage, usize)>,
}

impl Bench {
    fn new(links: Vec<LinkConfig>) -> Bench {
        let n = links.len();
        Bench {
            s: services(Params::default(), links),
            now: 0,
            framers: vec![Framer::default(); n],
            seen: Vec::new(),
        }
    }

    fn send(&mut self, link: usize, msg: &MavMessage) {
        let bytes = frame::encode(&msg.into(), GCS, None);
        self.s.handle(Micros(self.now), link, &bytes);
    }

    fn collect(&mut self, out: Vec<Outgoing>) {
        for o in out {
            self.framers[o.link].push(&o.bytes);
            while let Some(f) = self.framers[o.link].next_frame() {
                let m =
                    MavMessage::parse(f.version, f.msgid, &f.payload).expect("our frames parse");
                self.seen.push((self.now, o.link, m, o.bytes.len()));
            }
        }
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

    fn take(&mut self) -> Vec<(u64, usize, MavMessage, usize)> {
        std::mem::take(&mut self.seen)
    }

    fn command(&mut self, link: usize, id: MavCmd, p: [f32; 7]) {
        self.send(link, &command_long(id, p));
    }
}

fn acks(seen: &[(u64, usize, MavMessage, usize)]) -> Vec<(u16, MavResult)> {
    seen.iter()
        .filter_map(|(_, _, m, _)| match m {
            MavMessage::COMMAND_ACK(a) => Some((a.command as u16, a.result)),
            _ => None,
        })
        .collect()
}

fn texts(seen: &[(u64, usize, MavMessage, usize)]) -> Vec<(u64, String)> {
    seen.iter()
        .filter_map(|(t, _, m, _)| match m {
            MavMessage::STATUSTEXT(s) => Some((*t, s.text.to_str().unwrap_or("").to_owned())),
            _ => None,
        })
        .collect()
}

#[test]
fn parameter_list_read_and_set() {
    let mut b = Bench::new(vec![
        link(Carrier::Datagram, false),
        link(Carrier::Datagram, false),
    ]);
    b.run(0.1);
    b.take();
    b.send(
        0,
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 0,
        }),
    );
    b.run(0.1);
    let values: Vec<PARAM_VALUE_DATA> = b
        .take()
        .into_iter()
        .filter_map(|(_, l, m, _)| match m {
            MavMessage::PARAM_VALUE(p) if l == 0 => Some(p),
            _ => None,
        })
        .collect();
    let count = Params::default().len();
    assert_eq!(values.len(), count);
    for (i, p) in values.iter().enumerate() {
        assert_eq!(p.param_index as usize, i);
        assert_eq!(p.param_count as usize, count);
        assert_eq!(p.param_type, MavParamType::MAV_PARAM_TYPE_REAL32);
    }

    // Accepted: the new value to every link, and the file must be written.
    let set = |v: f32| {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: v,
            target_system: 1,
            target_component: 1,
            param_id: "LAND_SPEED".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    };
    b.send(0, &set(80.0));
    b.run(0.01);
    let seen = b.take();
    let echoes: Vec<(usize, f32)> = seen
        .iter()
        .filter_map(|(_, l, m, _)| match m {
            MavMessage::PARAM_VALUE(p) => Some((*l, p.param_value)),
            _ => None,
        })
        .collect();
    assert_eq!(echoes, vec![(0, 80.0), (1, 80.0)]);
    assert_eq!(b.s.take_events(), vec![Event::ParamsChanged]);

    // Refused: the old value echoed, a STATUSTEXT says why, nothing to persist.
    b.send(0, &set(f32::NAN));
    b.send(0, &set(5000.0));
    b.run(0.01);
    let seen = b.take();
    assert!(seen.iter().all(|(_, _, m, _)| match m {
        MavMessage::PARAM_VALUE(p) => p.param_value == 80.0,
        _ => true,
    }));
    // One text per refusal per link (a text over 50 bytes goes out in chunks: count firsts).
    let firsts = seen
        .iter()
        .filter(|(_, _, m, _)| matches!(m, MavMessage::STATUSTEXT(t) if t.chunk_seq == 0))
        .count();
    assert_eq!(firsts, 4, "one text per refusal per link");
    assert!(b.s.take_events().is_empty());
}

#[test]
fn every_command_is_acked_unknown_ids_unsupported() {
    let mut b = Bench::new(vec![link(Carrier::Datagram, false)]);
    b.run(0.1);
    b.take();
    b.command(
        0,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [148.0, 0., 0., 0., 0., 0., 0.],
    );
    b.command(
        0,
        MavCmd::MAV_CMD_DO_PARACHUTE,
        [1.0, 0., 0., 0., 0., 0., 0.],
    );
    // A command id the vehicle does not act on (DO_DIGICAM_CONTROL, 203; 42424 was used
    // until DO_START_MAG_CAL was built), patched into the payload as raw bytes carry it.
    let mut p: Payload = (&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }))
        .into();
    p.bytes[28..30].copy_from_slice(&203u16.to_le_bytes());
    b.s.handle(Micros(b.now), 0, &frame::encode(&p, GCS, None));
    // Addressed to system 7: not ours, no ACK.
    p.bytes[30] = 7;
    b.s.handle(Micros(b.now), 0, &frame::encode(&p, GCS, None));
    b.run(0.01);
    let seen = b.take();
    assert_eq!(
        acks(&seen),
        vec![
            (512, MavResult::MAV_RESULT_ACCEPTED),
            (208, MavResult::MAV_RESULT_UNSUPPORTED),
            (203, MavResult::MAV_RESULT_UNSUPPORTED),
        ]
    );
    assert!(
        seen.iter()
            .any(|(_, _, m, _)| matches!(m, MavMessage::AUTOPILOT_VERSION(_)))
    );
    assert_eq!(b.s.link_counters(0).not_for_us, 1);
}

#[test]
fn message_interval_is_exact_on_vehicle_time() {
    let mut b = Bench::new(vec![link(Carrier::Datagram, false)]);
    b.command(
        0,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [30.0, 20_000.0, 0., 0., 0., 0., 0.],
    );
    b.run(0.5);
    b.take();
    b.run(10.0);
    let n = b
        .take()
        .iter()
        .filter(|(_, _, m, _)| matches!(m, MavMessage::ATTITUDE(_)))
        .count();
    assert!((499..=501).contains(&n), "{n} ATTITUDE in 10 s at 50 Hz");
}

#[test]
fn failsafes_fire_on_vehicle_time() {
    let mut b = Bench::new(vec![link(Carrier::Datagram, false)]);
    let set = |name: &str, v: f32| {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: v,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    };
    b.send(0, &set("FS_GCS_ENABLE", 1.0));
    b.send(0, &set("FS_GCS_TIMEOUT", 2.0));
    b.send(0, &set("GUID_TIMEOUT", 0.5));
    b.run(0.5);
    b.command(
        0,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 20.0, 0., 0., 0., 0., 0.],
    );
    b.command(
        0,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0., 0., 0., 0., 0., 0.],
    );
    let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    });
    b.send(0, &heartbeat);
    let target = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
        q: [1.0, 0.0, 0.0, 0.0],
        thrust: 0.5,
        target_system: 1,
        target_component: 1,
        type_mask: AttitudeTargetTypemask::from_bits_retain(7),
        ..Default::default()
    });
    b.send(0, &target);
    let t_target = b.now;
    b.take();
    b.run(3.0);
    let seen = b.take();
    assert!(
        acks(&seen)
            .iter()
            .all(|(_, r)| *r == MavResult::MAV_RESULT_ACCEPTED)
    );
    let texts = texts(&seen);
    let at = |needle: &str| {
        texts
            .iter()
            .find(|(_, t)| t.contains(needle))
            .map(|(t, _)| (*t - t_target) as f64 * 1e-6)
    };
    let target_lost = at("attitude target").expect("attitude-target failsafe announced");
    assert!((0.5..0.52).contains(&target_lost), "{target_lost}");
    let gcs_lost = at("GCS lost").expect("GCS failsafe announced");
    assert!((2.0..2.02).contains(&gcs_lost), "{gcs_lost}");
    assert_eq!(b.s.vehicle().mode(), autopilot_core::Mode::Land);
    let last_hb = seen
        .iter()
        .rev()
        .find_map(|(_, _, m, _)| match m {
            MavMessage::HEARTBEAT(h) => Some(h.clone()),
            _ => None,
        })
        .unwrap();
    assert_eq!(last_hb.system_status, MavState::MAV_STATE_CRITICAL);
    assert_eq!(last_hb.custom_mode, 9);
}

#[test]
fn signing_refuses_unsigned_commands_and_setup_needs_a_trusted_link() {
    let mut b = Bench::new(vec![
        link(Carrier::Datagram, false),
        link(Carrier::Datagram, true),
    ]);
    let key = [9u8; 32];
    let setup = MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
        initial_timestamp: 1_000,
        target_system: 1,
        target_component: 1,
        secret_key: key,
    });
    b.send(0, &setup);
    assert!(b.s.take_events().is_empty(), "refused on an untrusted link");
    b.send(1, &setup);
    assert!(matches!(
        b.s.take_events().as_slice(),
        [Event::SigningChanged(Some(k))] if k.key == key
    ));
    b.run(0.1);
    b.take();
    // Unsigned: refused, counted, no ACK. HEARTBEAT passes.
    b.command(
        0,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [148.0, 0., 0., 0., 0., 0., 0.],
    );
    b.send(
        0,
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            ..Default::default()
        }),
    );
    assert_eq!(b.s.signing_counters().unsigned, 1);
    // Signed with the key: accepted; with a wrong key: refused.
    let cmd: Payload = (&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: 148.0,
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    }))
        .into();
    let signed = |k: &[u8; 32], ts| {
        frame::encode(
            &cmd,
            GCS,
            Some(Signer {
                key: k,
                link_id: 0,
                timestamp: ts,
            }),
        )
    };
    b.s.handle(Micros(b.now), 0, &signed(&[1u8; 32], 2_000));
    b.s.handle(Micros(b.now), 0, &signed(&key, 2_000));
    // A replay of the same timestamp is refused.
    b.s.handle(Micros(b.now), 0, &signed(&key, 2_000));
    b.run(0.01);
    let seen = b.take();
    assert_eq!(acks(&seen), vec![(512, MavResult::MAV_RESULT_ACCEPTED)]);
    let c = b.s.signing_counters();
    assert_eq!((c.unsigned, c.bad_signature, c.replay), (1, 1, 1));
    // What we send is signed: every frame carries the trailer.
    let out = b.s.poll(Micros(b.now + 1_000_000));
    assert!(!out.is_empty() && out.iter().all(|o| o.bytes[2] & 1 == 1));
}

#[test]
fn serial_budget_keeps_under_80_percent_and_serves_replies_first() {
    let baud = 9600;
    let mut b = Bench::new(vec![link(Carrier::Serial(baud), false)]);
    // Everything at once: all streams at 50 Hz, a parameter download, then a command.
    for msgid in [1.0, 30.0, 31.0, 33.0, 32.0, 74.0, 36.0, 105.0, 194.0] {
        b.command(
            0,
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            [msgid, 20_000.0, 0., 0., 0., 0., 0.],
        );
    }
    b.send(
        0,
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 0,
        }),
    );
    b.run(2.0);
    b.command(
        0,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [148.0, 0., 0., 0., 0., 0., 0.],
    );
    let t_cmd = b.now;
    b.take();
    b.run(8.0);
    let seen = b.take();
    let bytes: usize = seen.iter().map(|(_, _, _, n)| n).sum();
    let limit = 0.8 * f64::from(baud) / 10.0 * 8.0;
    assert!(
        bytes as f64 <= limit + 300.0,
        "{bytes} bytes in 8 s, limit {limit}"
    );
    assert!(bytes as f64 > 0.6 * limit, "the budget is used: {bytes}");
    // The ACK went out within a few frames' time despite the saturated streams.
    let ack_at = seen
        .iter()
        .find(|(_, _, m, _)| matches!(m, MavMessage::COMMAND_ACK(_)))
        .map(|(t, _, _, _)| (*t - t_cmd) as f64 * 1e-6)
        .expect("ACK sent");
    assert!(ack_at < 0.1, "ACK after {ack_at} s");
    // Heartbeats keep 1 Hz.
    let hbs = seen
        .iter()
        .filter(|(_, _, m, _)| matches!(m, MavMessage::HEARTBEAT(_)))
        .count();
    assert!((7..=9).contains(&hbs), "{hbs} heartbeats in 8 s");
}

#[test]
fn garbage_is_counted_never_fatal() {
    let mut b = Bench::new(vec![
        link(Carrier::Datagram, false),
        link(Carrier::Stream, false),
    ]);
    let mut x: u32 = 12345;
    let mut junk = vec![0u8; 300];
    for _ in 0..2000 {
        for v in junk.iter_mut() {
            // xorshift: deterministic noise with plenty of 0xFD and 0xFE.
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            *v = (x >> 24) as u8;
        }
        b.s.handle(Micros(b.now), 0, &junk);
        b.s.handle(Micros(b.now), 1, &junk[..(x as usize % 300)]);
    }
    // A truncated frame followed by a good one on the stream link.
    let good = frame::encode(
        &(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: 0,
            target_system: 1,
            target_component: 1,
            param_id: "".into(),
        }))
            .into(),
        GCS,
        None,
    );
    b.s.handle(Micros(b.now), 1, &[0u8; 600]);
    b.s.handle(Micros(b.now), 1, &good[..good.len() / 2]);
    b.s.handle(Micros(b.now), 1, &good);
    b.run(0.01);
    let seen = b.take();
    assert!(
        seen.iter()
            .any(|(_, l, m, _)| *l == 1 && matches!(m, MavMessage::PARAM_VALUE(_)))
    );
    let c = b.s.link_counters(0).framing;
    assert!(c.garbage_bytes > 100_000 && c.crc_errors > 0, "{c:?}");
}

#[test]
fn timesync_data_streams_pid_tuning_and_pilot_overrides() {
    let mut b = Bench::new(vec![link(Carrier::Datagram, false)]);
    b.run(1.0);
    b.take();
    b.send(
        0,
        &MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1: 77,
            target_system: 1,
            target_component: 1,
        }),
    );
    b.command(
        0,
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [194.0, 0., 0., 0., 0., 0., 0.],
    );
    // REQUEST_DATA_STREAM: RC_CHANNELS (3) at 10 Hz brings SERVO_OUTPUT_RAW to 10 Hz.
    #[allow(deprecated)]
    let rds = MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
        req_message_rate: 10,
        target_system: 1,
        target_component: 1,
        req_stream_id: MavDataStream::MAV_DATA_STREAM_RC_CHANNELS,
        start_stop: 1,
    });
    b.send(0, &rds);
    // Throttle high by RC override: STABILIZE refuses to arm, and says why.
    b.send(
        0,
        &MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
            chan3_raw: 1800,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    b.command(
        0,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0., 0., 0., 0., 0., 0.],
    );
    b.run(2.0);
    let seen = b.take();
    let ts = seen.iter().find_map(|(_, _, m, _)| match m {
        MavMessage::TIMESYNC(t) => Some(t.clone()),
        _ => None,
    });
    let ts = ts.expect("TIMESYNC answered");
    assert_eq!((ts.ts1, ts.target_system), (77, 255));
    assert_eq!(ts.tc1, 1_000_000_000);
    let axes: Vec<PidTuningAxis> = seen
        .iter()
        .filter_map(|(_, _, m, _)| match m {
            MavMessage::PID_TUNING(p) => Some(p.axis),
            _ => None,
        })
        .collect();
    assert_eq!(
        axes,
        vec![
            PidTuningAxis::PID_TUNING_ROLL,
            PidTuningAxis::PID_TUNING_PITCH,
            PidTuningAxis::PID_TUNING_YAW
        ]
    );
    let servo = seen
        .iter()
        .filter(|(_, _, m, _)| matches!(m, MavMessage::SERVO_OUTPUT_RAW(_)))
        .count();
    assert!(
        (19..=21).contains(&servo),
        "{servo} SERVO_OUTPUT_RAW in 2 s at 10 Hz"
    );
    assert!(acks(&seen).contains(&(400, MavResult::MAV_RESULT_FAILED)));
    assert!(texts(&seen).iter().any(|(_, t)| t.contains("throttle")));
    assert!(!b.s.vehicle().is_armed());
}

#[test]
fn mavlink1_frames_are_accepted_and_answered_in_mavlink2() {
    let mut b = Bench::new(vec![link(Carrier::Datagram, false)]);
    b.run(0.1);
    b.take();
    let mut v1 = Vec::new();
    mavlink::write_v1_msg(
        &mut v1,
        mavlink::MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 3,
        },
        &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 0.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    )
    .unwrap();
    assert_eq!(v1[0], 0xFE);
    b.s.handle(Micros(b.now), 0, &v1);
    let out = b.s.poll(Micros(b.now + 1));
    assert!(out.iter().all(|o| o.bytes[0] == 0xFD));
    b.collect(out);
    assert_eq!(acks(&b.take()), vec![(400, MavResult::MAV_RESULT_ACCEPTED)]);
}

#[test]
fn before_the_plant_answers_the_vehicle_says_it_waits_and_stops_saying_once_it_flies() {
    let mut b = Bench::new(vec![link(Carrier::Datagram, false)]);
    // No plant yet: vehicle time stands at 0; the shell calls this every wall second.
    for _ in 0..2 {
        b.s.waiting_for_plant("127.0.0.1:9002");
        let out = b.s.poll(Micros(0));
        b.collect(out);
    }
    let seen = b.take();
    let beats: Vec<_> = seen
        .iter()
        .filter_map(|(_, _, m, _)| match m {
            MavMessage::HEARTBEAT(h) => Some(h.system_status),
            _ => None,
        })
        .collect();
    assert!(beats.len() >= 2, "a heartbeat per call: {beats:?}");
    assert!(beats.iter().all(|s| *s == MavState::MAV_STATE_BOOT));
    let said = texts(&seen);
    assert_eq!(said.len(), 2);
    assert!(
        said[0]
            .1
            .contains("Waiting for the plant on 127.0.0.1:9002")
    );
    // The plant answered: nothing more about waiting.
    b.run(0.1);
    b.s.waiting_for_plant("127.0.0.1:9002");
    b.run(0.1);
    assert!(texts(&b.take()).iter().all(|(_, t)| !t.contains("Waiting")));
}
