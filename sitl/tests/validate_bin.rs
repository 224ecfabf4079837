//! `sitl validate` on an ArduPilot DataFlash `.bin` (docs/paper-tools.md): one bench flight,
//! simulated at the loop rate, written as the vehicle's telemetry would carry it (a tlog) and
//! as its on-board log would hold it (a `.bin` with ArduCopter's ATT and RCOU layouts at
//! 400 Hz). Both hold the vehicle's estimate, not the plant's truth: what a real flight logs.
//! The `.bin` must give the tlog's figures and tell a wrong motor at least as clearly.

mod common;

use std::path::Path;

use autopilot_core::mav::frame::{Payload, Sender, encode};
use common::{airframe_with_tau, bench_flight, json, s, scratch, sitl, sitl_ok};
use kestrel_dataflash::{Field, Format, Writer, write};
use mavlink::dialects::ardupilotmega::{ATTITUDE_DATA, MavMessage, SERVO_OUTPUT_RAW_DATA};

/// ArduCopter's ATT: degrees as centidegrees (`c`, `C`), yaw 0-360.
const ATT: Format = Format {
    id: 35,
    name: "ATT",
    types: "QccccCCCCB",
    labels: "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF",
    units: "sddddhhdh-",
    mults: "FBBBBBBBB-",
};

/// ArduPilot's RCOU: the PWM of outputs 1-14, µs.
const RCOU: Format = Format {
    id: 36,
    name: "RCOU",
    types: "QHHHHHHHHHHHHHH",
    labels: "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8,C9,C10,C11,C12,C13,C14",
    units: "sYYYYYYYYYYYYYY",
    mults: "F--------------",
};

/// One control frame of the flight: time, PWM 1-4, estimated and target angles (degrees).
struct Frame {
    t: f64,
    pwm: [f64; 4],
    est: [f64; 3],
    target: [f64; 3],
}

/// The scenario CSV's control frames.
fn frames(csv: &str) -> Vec<Frame> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (t, pwm, est, target) = (
        col("t_s"),
        col("pwm1_us"),
        col("roll_est_deg"),
        col("roll_target_deg"),
    );
    lines
        .map(|line| {
            let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
            Frame {
                t: v[t],
                pwm: std::array::from_fn(|i| v[pwm + i]),
                est: std::array::from_fn(|i| v[est + i]),
                target: std::array::from_fn(|i| v[target + i]),
            }
        })
        .collect()
}

/// The flight as the vehicle's telemetry sends it: SERVO_OUTPUT_RAW every frame (the
/// 2500 µs interval `validate_tlog.rs` asks for; `time_usec`, µs) and ATTITUDE every
/// `attitude_every` frames (f32 radians, `time_boot_ms` truncated as the vehicle does).
fn tlog(frames: &[Frame], attitude_every: usize) -> Vec<u8> {
    let mut out = Vec::new();
    for (k, f) in frames.iter().enumerate() {
        let us = (f.t * 1e6).round() as u64;
        let servo = |i: usize| f.pwm[i].round() as u16;
        let mut messages = vec![MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
            time_usec: us as u32,
            servo1_raw: servo(0),
            servo2_raw: servo(1),
            servo3_raw: servo(2),
            servo4_raw: servo(3),
            ..Default::default()
        })];
        if k % attitude_every == 0 {
            let rad = |i: usize| f.est[i].to_radians() as f32;
            messages.push(MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: (us / 1000) as u32,
                roll: rad(0),
                pitch: rad(1),
                yaw: rad(2),
                ..Default::default()
            }));
        }
        for m in &messages {
            out.extend_from_slice(&(1_765_000_000_000_000 + us).to_be_bytes());
            let from = Sender {
                sysid: 1,
                compid: 1,
                seq: k as u8,
            };
            out.extend(encode(&Payload::from(m), from, None));
        }
    }
    out
}

/// The flight as the on-board log holds it: ATT and RCOU every frame (400 Hz), RCOU left out
/// when not `with_rcou`.
fn bin(frames: &[Frame], with_rcou: bool) -> Vec<u8> {
    let mut out = Vec::new();
    Writer::new(&[ATT, RCOU]).unwrap().header(0, &mut out);
    // 0-359.99 as ArduPilot logs a heading (a rounded 360.00 is 0).
    let heading = |deg: f64| Field::F((deg * 100.0).round().rem_euclid(36000.0) / 100.0);
    for f in frames {
        let us = Field::U((f.t * 1e6).round() as u64);
        let att = [
            us,
            Field::F(f.target[0]),
            Field::F(f.est[0]),
            Field::F(f.target[1]),
            Field::F(f.est[1]),
            heading(f.target[2]),
            heading(f.est[2]),
            Field::F(0.0),
            Field::F(0.0),
            Field::U(3),
        ];
        write::record(&mut out, &ATT, &att).unwrap();
        if with_rcou {
            let mut rcou = vec![us];
            rcou.extend(f.pwm.map(Field::F));
            rcou.extend([Field::U(0); 10]);
            write::record(&mut out, &RCOU, &rcou).unwrap();
        }
    }
    out
}

/// R² and RMSE (degrees) of roll and pitch.
type Figures = [(f64, f64); 2];

/// The figures of `sitl validate LOG --bench [--airframe]`.
fn figures(log: &Path, airframe: Option<&Path>) -> Figures {
    let out = log.with_extension("json");
    let mut args = vec!["validate", s(log), "--bench", "--json", s(&out)];
    if let Some(a) = airframe {
        args.extend(["--airframe", s(a)]);
    }
    sitl_ok(&args);
    let axes = json(&out)["validation"]["axes"].clone();
    ["roll", "pitch"].map(|a| {
        let f = &axes[a];
        (f["r2"].as_f64().unwrap(), f["rmse_deg"].as_f64().unwrap())
    })
}

#[test]
fn a_bin_gives_the_tlogs_figures_and_tells_a_slow_motor_at_least_as_clearly() {
    let dir = scratch("validate-bin");
    let csv = dir.join("bench.csv");
    sitl_ok(&["scenario", s(&bench_flight(&dir)), "--csv", s(&csv)]);
    let frames = frames(&std::fs::read_to_string(&csv).unwrap());
    let slow = airframe_with_tau(&dir, 1.5);
    let logs = [
        ("fast.tlog", tlog(&frames, 1)),
        // ATTITUDE at the vehicle's default EXTRA1 rate, 10 Hz.
        ("stream.tlog", tlog(&frames, 40)),
        ("flight.bin", bin(&frames, true)),
    ];
    let mut by_log = Vec::new();
    for (name, bytes) in &logs {
        let path = dir.join(name);
        std::fs::write(&path, bytes).unwrap();
        let (good, wrong) = (figures(&path, None), figures(&path, Some(&slow)));
        eprintln!("{name}: right {good:?}, tau_m x 1.5 {wrong:?}");
        by_log.push((good, wrong));
    }
    let [fast, stream, bin] = [0, 1, 2].map(|i| by_log[i]);
    for axis in 0..2 {
        // Same samples, same PWM (whole µs either way): the two differ only by the angles'
        // resolution (0.01° in ATT, f32 radians in ATTITUDE) and the time's (ATTITUDE's
        // `time_boot_ms` puts every other 2.5 ms sample 0.5 ms early; ATT's TimeUS is exact).
        // At the flight's rates (tens of °/s at the steps) that is ≲ 0.01° on a few samples
        // against RMSEs of 0.2-1°: 0.01° on RMSE and 1e-3 on R² hold it with room.
        for (b, t) in [(bin.0[axis], fast.0[axis]), (bin.1[axis], fast.1[axis])] {
            assert!((b.0 - t.0).abs() <= 1e-3, "R² {axis}: bin {b:?} tlog {t:?}");
            assert!(
                (b.1 - t.1).abs() <= 0.01,
                "RMSE {axis}: bin {b:?} tlog {t:?}"
            );
        }
        // The R² the wrong motor loses: as large from the .bin as from either tlog (to the
        // same 1e-3), and large enough to tell (validate.rs's 0.02).
        let gap = |l: (Figures, Figures)| l.0[axis].0 - l.1[axis].0;
        assert!(gap(bin) >= 0.02, "axis {axis}: {bin:?}");
        assert!(
            gap(bin) >= gap(fast) - 1e-3,
            "axis {axis}: {bin:?} {fast:?}"
        );
        assert!(
            gap(bin) >= gap(stream) - 1e-3,
            "axis {axis}: {bin:?} {stream:?}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_cut_bin_validates_with_a_warning_and_one_without_rcou_is_refused() {
    let dir = scratch("validate-bin-cut");
    let csv = dir.join("bench.csv");
    sitl_ok(&["scenario", s(&bench_flight(&dir)), "--csv", s(&csv)]);
    let frames = frames(&std::fs::read_to_string(&csv).unwrap());
    let whole = bin(&frames, true);
    // Cut in the middle of the last record but a few: what a power loss leaves.
    let cut_at = whole.len() - 5 * RCOU.record_len() - 7;
    let path = dir.join("cut.bin");
    std::fs::write(&path, &whole[..cut_at]).unwrap();
    let out = sitl(&["validate", s(&path), "--bench"]);
    let (stdout, stderr) = (
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr),
    );
    assert!(out.status.success(), "{stderr}");
    assert!(stdout.contains("RMSE"), "{stdout}");
    assert_eq!(stderr.matches("cut off").count(), 1, "{stderr}");
    assert!(stderr.contains("cut.bin: cut off"), "{stderr}");

    let path = dir.join("no-rcou.bin");
    std::fs::write(&path, bin(&frames, false)).unwrap();
    let out = sitl(&["validate", s(&path), "--bench"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no-rcou.bin: no RCOU records"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}
