//! `sitl validate` on a tlog recorded by the real processes (docs/paper-tools.md): `sitl serve
//! --bench` and `autopilot --tlog` in lockstep, driven over MAVLink (attitude and servo
//! telemetry at the control rate, GUIDED_NOGPS, armed, a roll and a pitch step), then the
//! autopilot's own log replayed against the same airframe and against a motor 50 % slower.
//! Needs the release `autopilot` binary (`cargo build --release --workspace --bins`).

mod common;

use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use autopilot_core::mav::frame::{Payload, Sender, encode};
use common::{airframe_with_tau, json, s, scratch, sitl_ok};
use mavlink::dialects::ardupilotmega::{
    AttitudeTargetTypemask, COMMAND_LONG_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage,
    MavType, SET_ATTITUDE_TARGET_DATA,
};

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Stops a child with SIGTERM (the autopilot flushes its tlog) and waits for it.
fn stop(mut child: Child) {
    // SAFETY: kill(2) on the pid of a child we started and have not reaped.
    unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) };
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        if child.try_wait().unwrap().is_some() {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// The GCS side: frames sent to the autopilot's udpin link.
struct Gcs {
    socket: UdpSocket,
    to: String,
    seq: u8,
}

impl Gcs {
    fn send(&mut self, msg: &MavMessage) {
        let from = Sender {
            sysid: 255,
            compid: 190,
            seq: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let _ = self
            .socket
            .send_to(&encode(&Payload::from(msg), from, None), &self.to);
    }

    fn heartbeat(&mut self) {
        self.send(&MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..Default::default()
        }));
    }

    fn command(&mut self, command: MavCmd, p: [f32; 2]) {
        self.send(&MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command,
            param1: p[0],
            param2: p[1],
            ..Default::default()
        }));
    }

    /// An attitude target (roll, pitch in degrees), thrust 0.5 (hold), body rates ignored.
    fn attitude(&mut self, roll_deg: f64, pitch_deg: f64) {
        let q = nalgebra::UnitQuaternion::from_euler_angles(
            roll_deg.to_radians(),
            pitch_deg.to_radians(),
            0.0,
        );
        self.send(&MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            target_system: 1,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::from_bits_truncate(0b111),
            q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
            thrust: 0.4,
            ..Default::default()
        }));
    }
}

/// Flies the bench flight and returns the tlog's path and the on-board log's.
fn record(dir: &Path) -> (PathBuf, PathBuf) {
    let (physics, link) = (free_udp_port(), free_udp_port());
    let tlog = dir.join("bench.tlog");
    // The bench as scenarios/bench.toml sets it up: indoors, no GPS fix (a receiver's own
    // position walk fused on a rig that cannot move tilts the filter's attitude, which is
    // what ATTITUDE reports and this test compares), the constant position held tightly, and
    // thrust as collective (GUID_OPTIONS 8, a little over hover): a rig cannot climb, and a
    // climb-rate hold on the ground is ArduCopter's ground idle.
    let params = dir.join("bench.parm");
    // The on-board log at the loop rate too: the default LOG_BITMASK plus ATTITUDE_FAST (ATT
    // and RCOU every control step), from boot (LOG_DISARMED 1) as a bench run is logged: a log
    // begun at arming would start the replay with the rotors at hover, not stopped.
    std::fs::write(
        &params,
        "EK3_NOAID_M_NSE 0.5\nGUID_OPTIONS 8\nLOG_BITMASK 176127\nLOG_DISARMED 1\n",
    )
    .unwrap();
    let plant = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["serve", "--bench", "--port", &physics.to_string()])
        .args(["--speed", "1", "--seed", "3", "--fault", "gps=silent@0"])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    // The plant is up when its port is taken.
    let deadline = Instant::now() + Duration::from_secs(10);
    while UdpSocket::bind(("127.0.0.1", physics)).is_ok() {
        assert!(Instant::now() < deadline, "sitl serve did not bind");
        std::thread::sleep(Duration::from_millis(10));
    }
    let autopilot = Command::new(kestrel_e2e::binary("autopilot"))
        .args(["--sim", &format!("127.0.0.1:{physics}")])
        .args(["--link", &format!("udpin:127.0.0.1:{link}")])
        .args(["--tlog", s(&tlog), "--params", s(&params)])
        .args(["--log-dir", s(&dir.join("logs"))])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut gcs = Gcs {
        socket: UdpSocket::bind("127.0.0.1:0").unwrap(),
        to: format!("127.0.0.1:{link}"),
        seq: 0,
    };
    let started = Instant::now();
    let mut next_heartbeat = started;
    let mut set_up = false;
    while started.elapsed() < Duration::from_secs(6) {
        let t = started.elapsed().as_secs_f64();
        if Instant::now() >= next_heartbeat {
            gcs.heartbeat();
            next_heartbeat += Duration::from_secs(1);
        }
        if !set_up && t > 0.5 {
            // ATTITUDE (30) and SERVO_OUTPUT_RAW (36) every control frame (2500 µs).
            for id in [30.0, 36.0] {
                gcs.command(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, [id, 2500.0]);
            }
            gcs.command(MavCmd::MAV_CMD_DO_SET_MODE, [1.0, 20.0]);
            gcs.command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0]);
            set_up = true;
        }
        let roll = if t > 2.0 { 10.0 } else { 0.0 };
        let pitch = if t > 3.5 { -8.0 } else { 0.0 };
        if set_up {
            gcs.attitude(roll, pitch);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    stop(autopilot);
    stop(plant);
    // One file, from boot to the end.
    let bin = dir.join("logs").join("00000001.BIN");
    assert!(bin.exists(), "no on-board log in {}", dir.display());
    (tlog, bin)
}

/// `sitl validate` of `log` against the airframe (or another), per axis.
fn fit(dir: &Path, log: &Path, airframe: Option<&Path>, name: &str) -> serde_json::Value {
    let out = dir.join(name);
    let mut args = vec!["validate", s(log), "--bench", "--json", s(&out)];
    if let Some(a) = airframe {
        args.extend(["--airframe", s(a)]);
    }
    println!("{}", sitl_ok(&args));
    json(&out)["validation"]["axes"].clone()
}

#[test]
fn a_tlog_recorded_by_the_autopilot_on_the_bench_validates_its_airframe() {
    let dir = scratch("validate-real-tlog");
    let (tlog, bin) = record(&dir);
    let good = fit(&dir, &tlog, None, "good.json");
    let slow = airframe_with_tau(&dir, 1.5);
    let wrong = fit(&dir, &tlog, Some(&slow), "wrong.json");
    // The same flight's on-board log (ATT and RCOU at the loop rate).
    let bin_good = fit(&dir, &bin, None, "bin-good.json");
    let bin_wrong = fit(&dir, &bin, Some(&slow), "bin-wrong.json");
    for axis in ["roll", "pitch"] {
        let r2 = |v: &serde_json::Value| v[axis]["r2"].as_f64().unwrap();
        let rmse = |v: &serde_json::Value| v[axis]["rmse_deg"].as_f64().unwrap();
        // The tlog's ATTITUDE is f32 radians on a whole-millisecond clock, ATT hundredths of
        // a degree on microseconds.
        assert!(
            (r2(&bin_good) - r2(&good)).abs() < 0.005,
            "{axis}: bin {bin_good} tlog {good}"
        );
        assert!(
            (rmse(&bin_good) - rmse(&good)).abs() < 0.05,
            "{axis}: bin {bin_good} tlog {good}"
        );
        // Both logs are at the loop rate here (the tlog asks ATTITUDE every frame), so the
        // .bin is held to the tlog's own bound: the slower motor at least 0.02 lower.
        assert!(
            r2(&bin_wrong) < r2(&bin_good) - 0.02,
            "{axis}: bin {bin_good} / {bin_wrong}"
        );
    }
    for axis in ["roll", "pitch"] {
        let (g, w) = (
            good[axis]["r2"].as_f64().unwrap(),
            wrong[axis]["r2"].as_f64().unwrap(),
        );
        // Roll 0.9985, pitch 0.9885 since the flight holds a collective from the ground
        // (0.993 with the climb-rate hold it had before ArduCopter's ground idle).
        assert!(g >= 0.985, "{axis}: {good}");
        assert!(good[axis]["rmse_deg"].as_f64().unwrap() <= 0.5, "{axis}");
        assert!(w < g - 0.02, "{axis}: good {g}, wrong {w}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
