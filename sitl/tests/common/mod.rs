//! What the sitl tests share: running the real `sitl` binary in a scratch folder, the services a GCS meets.
// Each test file uses its own share of these helpers.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// Runs `sitl` with `args`.
pub fn sitl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(args)
        .output()
        .expect("run sitl")
}

/// Runs `sitl` with `args`, asserts it succeeded, returns its stdout.
pub fn sitl_ok(args: &[&str]) -> String {
    let out = sitl(args);
    assert!(
        out.status.success(),
        "sitl {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A fresh folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kestrel-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A path as a command-line argument.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A JSON file's content.
pub fn json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

/// The shipped bench scenario (10° roll step, noise, estimator) with a pitch step added, so
/// that both axes a validation is judged on move.
pub fn bench_flight(dir: &Path) -> PathBuf {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/bench.toml");
    let mut text = std::fs::read_to_string(shipped).unwrap();
    let expect = text.find("[expect").unwrap();
    text.insert_str(
        expect,
        "[[target]]\nkind = \"step\"\naxis = \"pitch\"\nat_s = 1.5\nvalue = -8.0\n\n",
    );
    let path = dir.join("bench-roll-pitch.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The default airframe with the motor time constant scaled by `factor`.
pub fn airframe_with_tau(dir: &Path, factor: f64) -> PathBuf {
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../airframes/paper-quad.toml");
    let text = std::fs::read_to_string(shipped).unwrap();
    let tau = sitl::Airframe::default_quad().motor.tau;
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with("tau ="))
        .unwrap();
    let changed = line.replacen(&format!("{tau}"), &format!("{}", tau * factor), 1);
    assert_ne!(line, changed, "the tau line names its value");
    let path = dir.join(format!("tau-x{factor}.toml"));
    std::fs::write(&path, text.replace(line, &changed)).unwrap();
    path
}

/// The vehicle's MAVLink services over `params` with one link, 0 ("gcs": datagrams, not
/// trusted) and no signing: what a ground station on UDP meets.
pub fn services_one_gcs(params: autopilot_core::Params) -> autopilot_core::mav::Services {
    use autopilot_core::mav::link::{Carrier, LinkConfig};
    autopilot_core::mav::Services::new(
        params,
        autopilot_core::mav::Config {
            sysid: 1,
            links: vec![LinkConfig {
                name: "gcs".into(),
                carrier: Carrier::Datagram,
                trusted: false,
            }],
            signing: None,
            signing_epoch_base: 0,
            log_received: false,
        },
    )
}

/// `msg` from a ground station (sysid 255, compid 190) on link 0 at vehicle time `t`.
pub fn send_gcs(
    s: &mut autopilot_core::mav::Services,
    t: autopilot_core::Micros,
    msg: mavlink::dialects::ardupilotmega::MavMessage,
) {
    use autopilot_core::mav::frame::{self, Sender};
    const GCS: Sender = Sender {
        sysid: 255,
        compid: 190,
        seq: 0,
    };
    s.handle(t, 0, &frame::encode(&(&msg).into(), GCS, None));
}

/// A COMMAND_LONG `command` to the vehicle with param1 and param2, from a ground station.
pub fn command_long(
    s: &mut autopilot_core::mav::Services,
    t: autopilot_core::Micros,
    command: mavlink::dialects::ardupilotmega::MavCmd,
    p1: f32,
    p2: f32,
) {
    use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavMessage};
    let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p1,
        param2: p2,
        command,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    send_gcs(s, t, msg);
}
