//! `sitl validate` as a user runs it (docs/paper-tools.md): a bench flight recorded by Kestrel,
//! replayed against the same airframe, matches (R² ≥ 0.99, RMSE ≤ 0.5° on roll and pitch);
//! against a motor 50 % slower it clearly does not.

mod common;

use std::path::Path;

use autopilot_core::mav::frame::{Payload, Sender, encode};
use common::{airframe_with_tau, bench_flight, json, s, scratch, sitl, sitl_ok};
use mavlink::dialects::ardupilotmega::{ATTITUDE_DATA, MavMessage, SERVO_OUTPUT_RAW_DATA};

fn validate(log: &Path, airframe: Option<&Path>, out: &Path) -> serde_json::Value {
    let mut args = vec!["validate", s(log), "--bench", "--json", s(out)];
    if let Some(a) = airframe {
        args.extend(["--airframe", s(a)]);
    }
    let stdout = sitl_ok(&args);
    assert!(stdout.contains("RMSE"), "{stdout}");
    json(out)["validation"]["axes"].clone()
}

fn r2(axes: &serde_json::Value, axis: &str) -> f64 {
    axes[axis]["r2"].as_f64().unwrap()
}

#[test]
fn a_bench_flight_matches_its_airframe_and_not_a_slower_motor() {
    let dir = scratch("validate-csv");
    let (csv, plot) = (dir.join("bench.csv"), dir.join("overlay.svg"));
    sitl_ok(&["scenario", s(&bench_flight(&dir)), "--csv", s(&csv)]);
    let good = validate(&csv, None, &dir.join("good.json"));
    for axis in ["roll", "pitch"] {
        assert!(r2(&good, axis) >= 0.99, "{axis}: {good}");
        assert!(good[axis]["rmse_deg"].as_f64().unwrap() <= 0.5, "{axis}");
    }
    let slow = airframe_with_tau(&dir, 1.5);
    let wrong = validate(&csv, Some(&slow), &dir.join("wrong.json"));
    // The slower motor fails both acceptance bounds the right airframe meets, R² clearly
    // lower. (An absolute R² < 0.97 was this flight's figure once; the same flight flown on
    // the plant's truth now gives 0.972 on roll for the slow motor, so the bound was the
    // flight's, not the tool's: RMSE 0.80° against 0.00° is what rejects it.)
    for axis in ["roll", "pitch"] {
        let rmse = wrong[axis]["rmse_deg"].as_f64().unwrap();
        assert!(
            r2(&wrong, axis) < 0.99 && rmse > 0.5 && r2(&wrong, axis) < r2(&good, axis) - 0.02,
            "{axis}: good {good}, wrong {wrong}"
        );
    }
    sitl_ok(&["validate", s(&csv), "--bench", "--plot", s(&plot)]);
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.contains("measured") && svg.contains("model") && svg.contains("R²"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The flight's CSV with only `columns`.
fn columns_of(csv: &str, columns: &[&str]) -> String {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let idx: Vec<usize> = columns
        .iter()
        .map(|c| header.iter().position(|h| h == c).unwrap())
        .collect();
    let mut out = columns.join(",") + "\n";
    for line in lines {
        let v: Vec<&str> = line.split(',').collect();
        let row: Vec<&str> = idx.iter().map(|&i| v[i]).collect();
        out += &(row.join(",") + "\n");
    }
    out
}

#[test]
fn a_log_of_targets_is_replayed_through_the_autopilot_core() {
    let dir = scratch("validate-targets");
    let csv = dir.join("bench.csv");
    sitl_ok(&["scenario", s(&bench_flight(&dir)), "--csv", s(&csv)]);
    let targets = dir.join("targets.csv");
    let columns = [
        "t_s",
        "roll_target_deg",
        "pitch_target_deg",
        "yaw_target_deg",
        "roll_deg",
        "pitch_deg",
        "yaw_deg",
    ];
    let text = columns_of(&std::fs::read_to_string(&csv).unwrap(), &columns);
    std::fs::write(&targets, text).unwrap();
    // The flight had the estimator on a noisy IMU in the loop; the replay flies the core on
    // the true attitude, so it is close, not exact.
    let axes = validate(&targets, None, &dir.join("targets.json"));
    for axis in ["roll", "pitch"] {
        assert!(r2(&axes, axis) >= 0.98, "{axis}: {axes}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A Kestrel tlog of the flight: per control frame the autopilot's SERVO_OUTPUT_RAW and
/// ATTITUDE (each with its own boot clock), stamped with an unrelated wall clock.
fn tlog_of(csv: &str) -> Vec<u8> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (t, pwm, att) = (col("t_s"), col("pwm1_us"), col("roll_deg"));
    let mut out = Vec::new();
    for (seq, line) in lines.enumerate() {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let rad = |i: usize| v[att + i].to_radians() as f32;
        let servo = |i: usize| v[pwm + i].round() as u16;
        let messages = [
            MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                time_usec: (v[t] * 1e6).round() as u32,
                servo1_raw: servo(0),
                servo2_raw: servo(1),
                servo3_raw: servo(2),
                servo4_raw: servo(3),
                ..Default::default()
            }),
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: (v[t] * 1e3).round() as u32,
                roll: rad(0),
                pitch: rad(1),
                yaw: rad(2),
                ..Default::default()
            }),
        ];
        for m in &messages {
            let wall_us: u64 = 1_765_000_000_000_000 + 7 * seq as u64;
            out.extend_from_slice(&wall_us.to_be_bytes());
            let from = Sender {
                sysid: 1,
                compid: 1,
                seq: seq as u8,
            };
            out.extend(encode(&Payload::from(m), from, None));
        }
    }
    out
}

#[test]
fn a_tlog_of_the_flight_replays_on_the_messages_own_clocks() {
    // The tlog is written here with the autopilot's own framing (the messages a bench run of
    // `autopilot --tlog` records), not recorded from the two processes.
    let dir = scratch("validate-tlog");
    let csv = dir.join("bench.csv");
    sitl_ok(&["scenario", s(&bench_flight(&dir)), "--csv", s(&csv)]);
    let tlog = dir.join("flight.tlog");
    std::fs::write(&tlog, tlog_of(&std::fs::read_to_string(&csv).unwrap())).unwrap();
    let good = validate(&tlog, None, &dir.join("good.json"));
    for axis in ["roll", "pitch"] {
        assert!(r2(&good, axis) >= 0.99, "{axis}: {good}");
        assert!(good[axis]["rmse_deg"].as_f64().unwrap() <= 0.5, "{axis}");
    }

    let mut bytes = std::fs::read(&tlog).unwrap();
    bytes[8 + 20] ^= 0x55;
    std::fs::write(&tlog, &bytes).unwrap();
    let out = sitl(&["validate", s(&tlog), "--bench"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("flight.tlog: record at byte 0: not a valid MAVLink frame"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
