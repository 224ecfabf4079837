//! Signing that protects: with a key set, no unsigned frame changes the
//! vehicle. Each test reproduces a seen input on `Services` without sockets, twice — once
//! with the unsigned frames and once without — and asserts that the two vehicles are the same
//! (motors, mode, arming, parameters, telemetry); the same frames signed do act, so each test
//! shows its frames are effective.

use autopilot_core::mav::frame::{self, Framer, Signer};
use autopilot_core::mav::link::{Carrier, LinkConfig};
use autopilot_core::mav::signing::SigningKey;
use autopilot_core::mav::{Config, Event, Outgoing, Services};
use autopilot_core::{Micros, Mode, MotorOutputs, Params};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{Message, MessageData};

mod common;
use common::*;

const KEY: [u8; 32] = [0x5A; 32];
/// The stored signing timestamp: some years after 2015, in 10 µs units.
const T0: u64 = 3_000_000_000_000;

type Seen = Vec<(u64, MavMessage)>;

/// One vehicle with a key set, on one datagram link the operator marked `?trusted` (as in the
/// sweep), and a GCS that signs with the key or not.
struct Bench {
    s: Services,
    now: u64,
    framer: Framer,
    seen: Seen,
    motors: Vec<MotorOutputs>,
    /// The GCS's signing clock.
    ts: u64,
}

impl Bench {
    fn new(key: Option<[u8; 32]>, trusted: bool) -> Bench {
        let s = Services::new(
            Params::default(),
            Config {
                sysid: 1,
                links: vec![LinkConfig {
                    name: "gcs".into(),
                    carrier: Carrier::Datagram,
                    trusted,
                }],
                signing: key.map(|key| SigningKey { key, timestamp: T0 }),
                signing_epoch_base: 0,
                log_received: false,
            },
        );
        Bench {
            s,
            now: 0,
            framer: Framer::default(),
            seen: Vec::new(),
            motors: Vec::new(),
            ts: T0,
        }
    }

    fn frame(&mut self, msg: &MavMessage, key: Option<&[u8; 32]>) -> Vec<u8> {
        self.ts = self.ts.max(T0 + self.now / 10) + 1;
        let signer = key.map(|key| Signer {
            key,
            link_id: 0,
            timestamp: self.ts,
        });
        frame::encode(&msg.into(), GCS, signer)
    }

    fn unsigned(&mut self, msg: &MavMessage) {
        let bytes = self.frame(msg, None);
        self.s.handle(Micros(self.now), 0, &bytes);
    }

    fn signed(&mut self, msg: &MavMessage) {
        let bytes = self.frame(msg, Some(&KEY));
        self.s.handle(Micros(self.now), 0, &bytes);
    }

    fn collect(&mut self, out: Vec<Outgoing>) {
        for o in out {
            self.framer.push(&o.bytes);
            while let Some(f) = self.framer.next_frame() {
                let m = MavMessage::parse(f.version, f.msgid, &f.payload).expect("parses");
                self.seen.push((self.now, m));
            }
        }
    }

    fn run(&mut self, secs: f64) {
        let end = self.now + (secs * 1e6) as u64;
        while self.now < end {
            self.now += STEP_US;
            let m = self.s.step(Micros(self.now), &at_rest(), None);
            self.motors.push(m);
            let out = self.s.poll(Micros(self.now));
            self.collect(out);
        }
    }

    fn take(&mut self) -> Seen {
        std::mem::take(&mut self.seen)
    }
}

fn command(id: MavCmd, p: [f32; 7]) -> MavMessage {
    command_long(id, p)
}

fn param_set(name: &str, v: f32) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: v,
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    })
}

#[allow(deprecated)]
fn set_mode(mode: u32) -> MavMessage {
    MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: mode,
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    })
}

fn manual(z: i16, y: i16) -> MavMessage {
    MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x: 0,
        y,
        z,
        r: 0,
        target: 1,
        ..Default::default()
    })
}

fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    })
}

/// Armed in STABILIZE at mid throttle (everything signed).
fn armed_stabilize(b: &mut Bench) {
    b.run(0.5);
    b.signed(&command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0., 0., 0., 0., 0., 0.],
    ));
    assert!(b.s.vehicle().is_armed(), "arms in STABILIZE at rest");
    b.signed(&manual(600, 0));
    b.run(0.5);
}

/// Armed in GUIDED_NOGPS (everything signed).
fn armed_guided(b: &mut Bench) {
    b.run(0.5);
    b.signed(&command(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 20.0, 0., 0., 0., 0., 0.],
    ));
    b.signed(&command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0., 0., 0., 0., 0., 0.],
    ));
    assert!(b.s.vehicle().is_armed());
    b.run(0.5);
}

/// What the vehicle sent but the refusals themselves: their STATUSTEXT and their count in
/// SYS_STATUS.errors_comm.
fn not_text(seen: &Seen) -> Seen {
    seen.iter()
        .filter(|(_, m)| !matches!(m, MavMessage::STATUSTEXT(_)))
        .map(|(t, m)| match m {
            MavMessage::SYS_STATUS(s) => (
                *t,
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    errors_comm: 0,
                    ..s.clone()
                }),
            ),
            _ => (*t, m.clone()),
        })
        .collect()
}

fn texts(seen: &Seen) -> Vec<String> {
    seen.iter()
        .filter_map(|(_, m)| match m {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_owned()),
            _ => None,
        })
        .collect()
}

/// Runs `setup`, then `inject` (or nothing), then `secs` of flight, on two vehicles; asserts
/// that the one that got the frames is the one that did not. Returns the injected bench.
fn unchanged_by(setup: fn(&mut Bench), inject: impl Fn(&mut Bench), secs: f64) -> (Bench, Bench) {
    let mut quiet = Bench::new(Some(KEY), true);
    let mut hit = Bench::new(Some(KEY), true);
    for b in [&mut quiet, &mut hit] {
        setup(b);
        b.take();
        b.motors.clear();
    }
    let steps = (secs * 1e6) as u64 / STEP_US;
    for _ in 0..steps {
        inject(&mut hit);
        quiet.run(STEP_US as f64 * 1e-6);
        hit.run(STEP_US as f64 * 1e-6);
    }
    assert_eq!(hit.s.vehicle().mode(), quiet.s.vehicle().mode(), "mode");
    assert_eq!(hit.s.vehicle().is_armed(), quiet.s.vehicle().is_armed());
    assert_eq!(hit.s.vehicle().params(), quiet.s.vehicle().params());
    assert!(hit.motors == quiet.motors, "motor outputs differ");
    let (h, q) = (not_text(&hit.seen), not_text(&quiet.seen));
    assert_eq!(h.len(), q.len(), "as many messages out");
    assert!(h == q, "telemetry differs");
    let c = hit.s.signing_counters();
    assert!(
        c.unsigned + c.unauthenticated > 0,
        "the frames arrived: {c:?}"
    );
    (quiet, hit)
}

#[test]
fn unsigned_set_mode_is_refused_signed_is_taken() {
    // Seen: an unsigned SET_MODE LAND was taken.
    unchanged_by(armed_guided, |b| b.unsigned(&set_mode(9)), 0.5);
    let mut b = Bench::new(Some(KEY), true);
    armed_guided(&mut b);
    b.signed(&set_mode(9));
    assert_eq!(b.s.vehicle().mode(), Mode::Land);
}

#[test]
fn unsigned_manual_control_does_not_cut_the_throttle() {
    // Seen: unsigned MANUAL_CONTROL z = 0 in STABILIZE: fell 4.5 m.
    let (quiet, _) = unchanged_by(armed_stabilize, |b| b.unsigned(&manual(0, 0)), 0.5);
    let mut b = Bench::new(Some(KEY), true);
    armed_stabilize(&mut b);
    b.motors.clear();
    b.signed(&manual(0, 0));
    b.run(0.5);
    assert!(
        b.motors != quiet.motors,
        "a signed z = 0 does cut the throttle"
    );
}

#[test]
fn unsigned_rc_override_does_not_roll() {
    // Seen: unsigned RC_CHANNELS_OVERRIDE gave a 30° roll.
    // The throttle differs from the bench's (600) too: on the ground the attitude loop is
    // relaxed until lift-off, so only the throttle shows that a signed override acts.
    let roll = MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
        chan1_raw: 2000,
        chan3_raw: 1700,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let (quiet, _) = unchanged_by(armed_stabilize, |b| b.unsigned(&roll), 0.5);
    let mut b = Bench::new(Some(KEY), true);
    armed_stabilize(&mut b);
    b.motors.clear();
    b.signed(&roll);
    b.run(0.5);
    assert!(b.motors != quiet.motors, "a signed override acts");
}

#[test]
#[allow(deprecated)]
fn unsigned_request_data_stream_does_not_change_rates() {
    // Seen: unsigned REQUEST_DATA_STREAM made 6,642 msgs/s on the shared link.
    let all = MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
        req_message_rate: 400,
        target_system: 1,
        target_component: 1,
        req_stream_id: MavDataStream::MAV_DATA_STREAM_ALL,
        start_stop: 1,
    });
    let (quiet, _) = unchanged_by(|b| b.run(0.5), |b| b.unsigned(&all), 1.0);
    let mut b = Bench::new(Some(KEY), true);
    b.run(0.5);
    b.take();
    b.signed(&all);
    b.run(1.0);
    assert!(b.take().len() > 2 * quiet.seen.len(), "a signed one does");
}

#[test]
fn an_unsigned_gcs_heartbeat_does_not_hold_off_the_gcs_failsafe() {
    // Seen: an unsigned GCS HEARTBEAT kept the GCS failsafe from firing.
    fn setup(b: &mut Bench) {
        b.signed(&param_set("FS_GCS_ENABLE", 1.0));
        b.signed(&param_set("FS_GCS_TIMEOUT", 2.0));
        armed_guided(b);
        b.signed(&gcs_heartbeat());
    }
    // Unsigned heartbeats at 400 Hz for 4 s: the failsafe fires as if there were none.
    let (_, hit) = unchanged_by(setup, |b| b.unsigned(&gcs_heartbeat()), 4.0);
    assert_eq!(hit.s.vehicle().mode(), Mode::Land);
    assert!(hit.s.failsafe().gcs_lost);
    assert!(texts(&hit.seen).iter().any(|t| t.contains("GCS lost")));
    // Signed heartbeats do hold it off.
    let mut b = Bench::new(Some(KEY), true);
    setup(&mut b);
    for _ in 0..8 {
        b.signed(&gcs_heartbeat());
        b.run(0.5);
    }
    assert_eq!(b.s.vehicle().mode(), Mode::GuidedNoGps);
    assert!(!b.s.failsafe().gcs_lost);
}

#[test]
fn unsigned_system_time_does_not_set_the_clock() {
    // Seen: unsigned SYSTEM_TIME set the clock to 2000.
    let y2000 = MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
        time_unix_usec: 946_684_800_000_000,
        time_boot_ms: 0,
    });
    let (_, hit) = unchanged_by(|b| b.run(0.5), |b| b.unsigned(&y2000), 2.0);
    let clock = |seen: &Seen| {
        seen.iter()
            .filter_map(|(_, m)| match m {
                MavMessage::SYSTEM_TIME(t) => Some(t.time_unix_usec),
                _ => None,
            })
            .collect::<Vec<_>>()
    };
    assert!(clock(&hit.seen).iter().all(|&t| t == 0));
    let mut b = Bench::new(Some(KEY), true);
    b.run(0.5);
    b.signed(&y2000);
    b.run(2.0);
    assert!(clock(&b.seen).iter().any(|&t| t > 946_684_800_000_000));
}

#[test]
fn unsigned_commands_params_missions_and_ftp_get_no_answer_and_change_nothing() {
    // Seen acting unsigned: COMMAND_LONG/INT, PARAM_SET, missions, FTP.
    let frames = vec![
        command(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [0.0, 21196.0, 0., 0., 0., 0., 0.],
        ),
        command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 0.0, 0., 0., 0., 0., 0.]),
        MavMessage::COMMAND_INT(COMMAND_INT_DATA {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            param1: 1.0,
            param2: 9.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        param_set("LAND_SPEED", 200.0),
        param_set("ANGLE_MAX", 8000.0),
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 3,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        MavMessage::MISSION_CLEAR_ALL(MISSION_CLEAR_ALL_DATA {
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
        MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        }),
    ];
    let (_, hit) = unchanged_by(
        armed_guided,
        |b| {
            if b.now % 50_000 == 0 {
                for f in &frames {
                    b.unsigned(f);
                }
            }
        },
        1.0,
    );
    let answers = hit
        .seen
        .iter()
        .filter(|(_, m)| {
            [
                COMMAND_ACK_DATA::ID,
                PARAM_VALUE_DATA::ID,
                MISSION_ACK_DATA::ID,
                MISSION_COUNT_DATA::ID,
                FILE_TRANSFER_PROTOCOL_DATA::ID,
            ]
            .contains(&m.message_id())
        })
        .count();
    assert_eq!(answers, 0);
    assert!(hit.s.vehicle().is_armed());
    // The same frames signed are answered.
    let mut b = Bench::new(Some(KEY), true);
    armed_guided(&mut b);
    b.take();
    for f in &frames {
        b.signed(f);
    }
    b.run(0.5);
    let seen = b.take();
    assert!(!b.s.vehicle().is_armed(), "a signed disarm disarms");
    for id in [
        COMMAND_ACK_DATA::ID,
        PARAM_VALUE_DATA::ID,
        MISSION_ACK_DATA::ID,
        MISSION_COUNT_DATA::ID,
        FILE_TRANSFER_PROTOCOL_DATA::ID,
    ] {
        assert!(seen.iter().any(|(_, m)| m.message_id() == id), "{id}");
    }
}

fn setup_signing(key: [u8; 32], initial_timestamp: u64) -> MavMessage {
    MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
        initial_timestamp,
        target_system: 1,
        target_component: 1,
        secret_key: key,
    })
}

#[test]
fn an_unsigned_setup_signing_on_a_trusted_link_neither_replaces_nor_clears_the_key() {
    // Seen: an unsigned SETUP_SIGNING from any peer replaced the key (persisted); an all-zero
    // key switched signing off and an unsigned disarm then worked in the air.
    let mut b = Bench::new(Some(KEY), true);
    armed_guided(&mut b);
    b.take_events_clear();
    b.unsigned(&setup_signing([0x77; 32], T0 * 2));
    b.unsigned(&setup_signing([0; 32], 0));
    assert_eq!(b.s.take_events(), vec![], "nothing to persist");
    b.unsigned(&command(
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [0.0, 21196.0, 0., 0., 0., 0., 0.],
    ));
    b.run(0.1);
    assert!(b.s.vehicle().is_armed(), "the unsigned disarm was refused");
    let t = texts(&b.take());
    assert!(t.iter().any(|t| t.contains("refused")), "{t:?}");
    // The key is the same: a frame signed with it still acts.
    b.signed(&set_mode(9));
    assert_eq!(b.s.vehicle().mode(), Mode::Land);
    // Signed with the current key, SETUP_SIGNING does change it, on any link.
    let mut b = Bench::new(Some(KEY), false);
    b.run(0.1);
    b.signed(&setup_signing([0x77; 32], T0 * 2));
    assert!(matches!(
        b.s.take_events().as_slice(),
        [Event::SigningChanged(Some(k))] if k.key == [0x77; 32]
    ));
    // ... and the old key no longer signs.
    b.signed(&set_mode(9));
    assert_ne!(b.s.vehicle().mode(), Mode::Land);
    // A signed all-zero key switches signing off.
    let mut b = Bench::new(Some(KEY), false);
    b.run(0.1);
    b.signed(&setup_signing([0; 32], 0));
    assert_eq!(b.s.take_events(), vec![Event::SigningChanged(None)]);
}

#[test]
fn without_a_key_setup_signing_needs_a_trusted_link() {
    let mut b = Bench::new(None, false);
    b.run(0.1);
    b.unsigned(&setup_signing(KEY, T0));
    assert_eq!(b.s.take_events(), vec![]);
    let mut b = Bench::new(None, true);
    b.run(0.1);
    b.unsigned(&setup_signing(KEY, T0));
    assert_eq!(b.s.take_events().len(), 1);
    // An all-zero key with a timestamp is still "off", not an all-zero key in use.
    let mut b = Bench::new(None, true);
    b.run(0.1);
    b.unsigned(&setup_signing([0; 32], 12345));
    assert_eq!(b.s.take_events(), vec![Event::SigningChanged(None)]);
}

#[test]
fn refusals_are_announced_at_most_once_per_five_seconds() {
    // A flood of unsigned frames must not become a flood of STATUSTEXTs on the shared link.
    let mut b = Bench::new(Some(KEY), true);
    b.run(0.1);
    b.take();
    for _ in 0..400 {
        for _ in 0..10 {
            b.unsigned(&set_mode(9));
        }
        b.run(0.025);
    }
    let refusals = texts(&b.take())
        .iter()
        .filter(|t| t.contains("refused"))
        .count();
    assert!((1..=2).contains(&refusals), "{refusals} in 10 s");
    assert_eq!(b.s.signing_counters().unsigned, 4000);
}

#[test]
fn unsigned_radio_status_and_heartbeat_pass_for_display_only() {
    let mut b = Bench::new(Some(KEY), true);
    b.run(0.1);
    b.unsigned(&MavMessage::RADIO_STATUS(RADIO_STATUS_DATA {
        rssi: 100,
        txbuf: 50,
        ..Default::default()
    }));
    b.unsigned(&gcs_heartbeat());
    let c = b.s.signing_counters();
    assert_eq!((c.unsigned, c.unauthenticated), (0, 2));
}

#[test]
fn the_key_never_reaches_the_flight_log() {
    let mut s = Services::new(
        Params::default(),
        Config {
            sysid: 1,
            links: vec![LinkConfig {
                name: "gcs".into(),
                carrier: Carrier::Datagram,
                trusted: true,
            }],
            signing: None,
            signing_epoch_base: 0,
            log_received: true,
        },
    );
    let setup = frame::encode(&(&setup_signing(KEY, T0)).into(), GCS, None);
    s.handle(Micros(1000), 0, &setup);
    assert_eq!(s.take_events().len(), 1, "the key was set");
    let logged = s.take_received();
    assert!(
        logged.iter().all(|f| !f.windows(32).any(|w| w == KEY)),
        "SETUP_SIGNING logged with its key"
    );
}

impl Bench {
    fn take_events_clear(&mut self) {
        self.s.take_events();
    }
}
