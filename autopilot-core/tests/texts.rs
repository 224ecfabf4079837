//! What a GCS reads from the vehicle, on simulated time without sockets
//! (docs/autopilot-mavlink.md): long texts whole (MAVLink 2 STATUSTEXT chunks), ArduCopter's
//! wording, the version MAVProxy's `version` shows, no fence in SYS_STATUS, and the
//! standard-modes messages.

use autopilot_core::mav::frame::{self, Framer};
use autopilot_core::mav::{Outgoing, Services};
use autopilot_core::{Micros, Params};
use mavlink::Message;
use mavlink::dialects::ardupilotmega::*;

mod common;
use common::*;

const GEOFENCE: u32 = 0x10_0000;

/// The services at 400 Hz on vehicle time with `links` datagram links, everything decoded.
struct Bench {
    s: Services,
    now: u64,
    framers: Vec<Framer>,
    seen: Vec<(usize, MavMessage)>,
}

impl Bench {
    fn new(links: usize) -> Bench {
        let cfg = |i: usize| datagram(format!("test{i}"));
        Bench {
            s: services(Params::default(), (0..links).map(cfg).collect()),
            now: 0,
            framers: vec![Framer::default(); links],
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
                let m = MavMessage::parse(f.version, f.msgid, &f.payload).expect("frames parse");
                self.seen.push((o.link, m));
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

    fn take(&mut self) -> Vec<(usize, MavMessage)> {
        std::mem::take(&mut self.seen)
    }

    fn command(&mut self, id: MavCmd, p1: f32, p2: f32) {
        self.send(
            0,
            &MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: p1,
                param2: p2,
                command: id,
                target_system: 1,
                target_component: 1,
                ..Default::default()
            }),
        );
    }
}

fn statustexts(seen: &[(usize, MavMessage)], link: usize) -> Vec<STATUSTEXT_DATA> {
    seen.iter()
        .filter_map(|(l, m)| match m {
            MavMessage::STATUSTEXT(t) if *l == link => Some(t.clone()),
            _ => None,
        })
        .collect()
}

fn raw(t: &STATUSTEXT_DATA) -> Vec<u8> {
    t.text.iter().copied().take_while(|&b| b != 0).collect()
}

/// Texts as a receiver reassembles them (MAVProxy's rule: id 0 is whole; otherwise chunks of
/// one id in chunk_seq order, ended by one shorter than 50 bytes), checking the chunking.
fn reassembled(texts: &[STATUSTEXT_DATA]) -> Vec<String> {
    let mut out = Vec::new();
    let mut pending: Option<(u16, Vec<u8>, u8)> = None;
    for t in texts {
        let bytes = raw(t);
        if t.id == 0 {
            assert_eq!(t.chunk_seq, 0);
            out.push(String::from_utf8(bytes).expect("UTF-8"));
            continue;
        }
        let (id, mut acc, next) = pending.take().unwrap_or((t.id, Vec::new(), 0));
        assert_eq!(
            (t.id, t.chunk_seq),
            (id, next),
            "chunks of one text in order"
        );
        acc.extend_from_slice(&bytes);
        if bytes.len() < 50 {
            out.push(String::from_utf8(acc).expect("UTF-8"));
        } else {
            pending = Some((id, acc, next + 1));
        }
    }
    assert!(pending.is_none(), "a text never ended");
    out
}

fn acks(seen: &[(usize, MavMessage)]) -> Vec<(MavCmd, MavResult)> {
    seen.iter()
        .filter_map(|(_, m)| match m {
            MavMessage::COMMAND_ACK(a) => Some((a.command, a.result)),
            _ => None,
        })
        .collect()
}

#[test]
fn a_refused_mode_arrives_whole_in_arducopters_words_on_every_link() {
    // Seen: "mode 6 is not supported (STABILIZE 0, ALT_HOLD 2, " — cut at 50 bytes.
    let mut b = Bench::new(2);
    b.run(0.1);
    b.take();
    // CIRCLE (7): ArduCopter has it, Kestrel does not (RTL 6 is built now).
    b.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 7.0);
    b.run(0.05);
    let seen = b.take();
    assert_eq!(
        acks(&seen),
        vec![(MavCmd::MAV_CMD_DO_SET_MODE, MavResult::MAV_RESULT_DENIED)]
    );
    for link in 0..2 {
        let chunks = statustexts(&seen, link);
        assert!(chunks.len() >= 2, "{} STATUSTEXTs", chunks.len());
        assert!(chunks.iter().all(|c| c.id != 0 && c.id == chunks[0].id));
        let texts = reassembled(&chunks);
        assert_eq!(texts.len(), 1, "{texts:?}");
        let t = &texts[0];
        assert!(t.starts_with("Mode change to CIRCLE failed: "), "{t}");
        for m in [
            "STABILIZE 0",
            "ALT_HOLD 2",
            "GUIDED 4",
            "LOITER 5",
            "RTL 6",
            "LAND 9",
            "POSHOLD 16",
            "BRAKE 17",
            "GUIDED_NOGPS 20",
        ] {
            assert!(t.contains(m), "{m} missing: {t}");
        }
        assert!(!t.contains("..="), "{t}");
    }
    // The vehicle stays in its mode; a mode ArduCopter lacks is "No such mode".
    b.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 99.0);
    b.run(0.05);
    let texts = reassembled(&statustexts(&b.take(), 0));
    assert!(texts[0].starts_with("No such mode 99"), "{texts:?}");
    // Two long texts in a row get two ids.
    b.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 7.0);
    b.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 15.0);
    b.run(0.05);
    let chunks = statustexts(&b.take(), 0);
    let texts = reassembled(&chunks);
    assert_eq!(texts.len(), 2);
    assert!(
        texts[1].starts_with("Mode change to AUTOTUNE failed: "),
        "{texts:?}"
    );
    assert_ne!(chunks[0].id, chunks.last().unwrap().id);
}

#[test]
fn refused_parameter_values_are_explained_in_words() {
    // Seen: "-5 is outside 1000..=8000 cdeg".
    let mut b = Bench::new(1);
    b.run(0.1);
    b.take();
    let set = |name: &str, v: f32| {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: v,
            target_system: 1,
            target_component: 1,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    };
    b.send(0, &set("ANGLE_MAX", -5.0));
    b.send(0, &set("LAND_SPEED", 1000.0));
    b.send(0, &set("WPNAV_SPEED_UP", 0.1));
    b.send(0, &set("SYSID_THISMAV", 9.5));
    b.run(0.05);
    let texts = reassembled(&statustexts(&b.take(), 0));
    assert_eq!(
        texts,
        vec![
            "Param ANGLE_MAX: -5 is out of range 1000 to 8000 cdeg",
            "Param LAND_SPEED: 1000 is out of range 30 to 200 cm/s",
            "Param WPNAV_SPEED_UP: 0.1 is out of range 10 to 1000 cm/s",
            "Param SYSID_THISMAV: 9.5 is not a whole number (integer parameter)",
        ]
    );
}

fn git_hash() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["rev-parse", "--short=8", "HEAD"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_owned())
}

#[test]
fn the_version_carries_name_version_and_git_hash_with_the_banner() {
    let mut b = Bench::new(2);
    b.run(0.1);
    // The boot banner, at the first plant sample, on every link.
    let boot = b.take();
    for link in 0..2 {
        let texts = reassembled(&statustexts(&boot, link));
        assert!(
            texts.iter().any(|t| t.starts_with("Kestrel V")),
            "{texts:?}"
        );
        assert!(texts.iter().any(|t| t == "Frame: QUAD/X"), "{texts:?}");
    }
    // MAVProxy's `version`: REQUEST_MESSAGE AUTOPILOT_VERSION.
    b.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 148.0, 0.0);
    b.run(0.05);
    let seen = b.take();
    let v = seen
        .iter()
        .find_map(|(_, m)| match m {
            MavMessage::AUTOPILOT_VERSION(v) => Some(v.clone()),
            _ => None,
        })
        .expect("AUTOPILOT_VERSION");
    let ver = |s: &str| s.parse::<u32>().unwrap();
    let (major, minor, patch) = (
        ver(env!("CARGO_PKG_VERSION_MAJOR")),
        ver(env!("CARGO_PKG_VERSION_MINOR")),
        ver(env!("CARGO_PKG_VERSION_PATCH")),
    );
    assert_eq!(
        v.flight_sw_version >> 8,
        (major << 16) | (minor << 8) | patch
    );
    // FIRMWARE_VERSION_TYPE_OFFICIAL for a release version (no pre-release).
    assert_eq!(v.flight_sw_version & 0xFF, 255);
    assert_ne!(v.uid, 0);
    let texts = reassembled(&statustexts(&seen, 0));
    let name = format!("Kestrel V{major}.{minor}.{patch}");
    match git_hash() {
        Some(hash) => {
            assert_eq!(&v.flight_custom_version[..], hash.as_bytes());
            assert!(texts.contains(&format!("{name} ({hash})")), "{texts:?}");
        }
        None => assert!(texts.contains(&name), "{texts:?}"),
    }
    assert!(texts.iter().any(|t| t == "Frame: QUAD/X"), "{texts:?}");
    // Only the asking link gets the answer.
    assert!(statustexts(&seen, 1).is_empty());
    // A parameter download starts with the banner too, as ArduPilot's.
    b.send(
        1,
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 0,
        }),
    );
    b.run(0.01);
    let texts = reassembled(&statustexts(&b.take(), 1));
    assert!(texts[0].starts_with(&name), "{texts:?}");
}

#[test]
fn sys_status_says_no_fence_rather_than_a_breach() {
    let mut b = Bench::new(1);
    b.run(1.5);
    let s = b
        .take()
        .into_iter()
        .find_map(|(_, m)| match m {
            MavMessage::SYS_STATUS(s) => Some(s),
            _ => None,
        })
        .expect("SYS_STATUS");
    // MAVProxy's fence module: not present, not enabled, and healthy (a clear health bit is
    // a "fence breach").
    assert_eq!(s.onboard_control_sensors_present.bits() & GEOFENCE, 0);
    assert_eq!(s.onboard_control_sensors_enabled.bits() & GEOFENCE, 0);
    assert_eq!(s.onboard_control_sensors_health.bits() & GEOFENCE, GEOFENCE);
}

fn available(seen: &[(usize, MavMessage)]) -> Vec<AVAILABLE_MODES_DATA> {
    seen.iter()
        .filter_map(|(_, m)| match m {
            MavMessage::AVAILABLE_MODES(a) => Some(a.clone()),
            _ => None,
        })
        .collect()
}

fn current(seen: &[(usize, MavMessage)]) -> Vec<CURRENT_MODE_DATA> {
    seen.iter()
        .filter_map(|(l, m)| match m {
            MavMessage::CURRENT_MODE(c) if *l == 0 => Some(c.clone()),
            _ => None,
        })
        .collect()
}

#[test]
fn available_modes_lists_every_mode_and_current_mode_follows_changes() {
    let mut b = Bench::new(1);
    b.run(0.1);
    b.take();
    b.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 435.0, 0.0);
    b.run(0.05);
    let seen = b.take();
    assert!(acks(&seen).contains(&(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        MavResult::MAV_RESULT_ACCEPTED
    )));
    let modes: Vec<(u8, u8, u32, String)> = available(&seen)
        .iter()
        .map(|a| {
            (
                a.number_modes,
                a.mode_index,
                a.custom_mode,
                a.mode_name.to_str().unwrap().to_owned(),
            )
        })
        .collect();
    let want = [
        (0, "STABILIZE"),
        (2, "ALT_HOLD"),
        (3, "AUTO"),
        (4, "GUIDED"),
        (5, "LOITER"),
        (6, "RTL"),
        (9, "LAND"),
        (16, "POSHOLD"),
        (17, "BRAKE"),
        (20, "GUIDED_NOGPS"),
    ];
    assert_eq!(modes.len(), want.len(), "{modes:?}");
    for (i, (n, name)) in want.iter().enumerate() {
        assert_eq!(modes[i], (10, i as u8 + 1, *n, name.to_string()));
    }
    let alt = available(&seen)[1].clone();
    assert_eq!(
        alt.standard_mode,
        MavStandardMode::MAV_STANDARD_MODE_ALTITUDE_HOLD
    );
    // One mode by its index; an index past the last is refused.
    b.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 435.0, 7.0);
    b.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 435.0, 11.0);
    b.run(0.05);
    let seen = b.take();
    let one = available(&seen);
    assert_eq!(one.len(), 1);
    assert_eq!((one[0].mode_index, one[0].custom_mode), (7, 9));
    assert_eq!(
        acks(&seen)[1],
        (
            MavCmd::MAV_CMD_REQUEST_MESSAGE,
            MavResult::MAV_RESULT_DENIED
        )
    );

    // CURRENT_MODE: at the low rate, and at once on a change.
    b.run(4.0);
    let idle = current(&b.take());
    assert!((2..=3).contains(&idle.len()), "{} in 4 s", idle.len());
    assert!(idle.iter().all(|c| c.custom_mode == 0));
    b.command(MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 2.0);
    b.run(0.01);
    let now = current(&b.take());
    assert_eq!(now.len(), 1);
    assert_eq!((now[0].custom_mode, now[0].intended_custom_mode), (2, 2));
    assert_eq!(
        now[0].standard_mode,
        MavStandardMode::MAV_STANDARD_MODE_ALTITUDE_HOLD
    );
    b.command(MavCmd::MAV_CMD_REQUEST_MESSAGE, 436.0, 0.0);
    b.run(0.01);
    assert_eq!(current(&b.take()).len(), 1);
}
