//! The plant's GPS receiver: its error model, latency, cold start, faults, determinism, and that
//! adding it left every other sensor as it was.

mod common;

use autopilot_core::nav::GeoPoint;
use nalgebra::Vector3;
use sitl::faults::{Fault, TRUTH_OFFSET};
use sitl::sensors::{
    GpsFaults, GpsFixType, GpsSample, GpsTruth, Home, SensorFailure, SensorId,
    gps::{Gps, START_TOW_MS, START_WEEK},
};
use sitl::{Airframe, InitialState, Plant, PlantOptions};

const FRAME: f64 = 1.0 / 400.0;

fn ned_of(s: &GpsSample, home: &GeoPoint) -> Vector3<f64> {
    GeoPoint {
        latitude_deg: s.latitude_deg,
        longitude_deg: s.longitude_deg,
        altitude_m: s.altitude_msl_m,
    }
    .ned_from(home)
}

fn options(faults: Vec<Fault>) -> PlantOptions {
    PlantOptions {
        faults,
        ..PlantOptions::default()
    }
}

/// Steps the plant on the ground (motors off) to `until_s`, calling `each` after every frame.
fn fly(plant: &mut Plant, until_s: f64, mut each: impl FnMut(&Plant)) {
    while plant.time() < until_s - 1e-9 {
        plant.step(&[1000.0; 4], FRAME);
        each(plant);
    }
}

/// Mean and standard deviation.
fn stats(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().sum::<f64>() / n;
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// Normalised autocorrelation at a lag of `lag` samples.
fn autocorrelation(x: &[f64], lag: usize) -> f64 {
    let (mean, sd) = stats(x);
    let n = x.len() - lag;
    (0..n)
        .map(|i| (x[i] - mean) * (x[i + lag] - mean))
        .sum::<f64>()
        / (n as f64 * sd * sd)
}

#[test]
fn error_model_matches_the_airframe_over_long_seeded_runs() {
    let model = Airframe::default_quad().sensors.gps;
    let home = GeoPoint::CMAC;
    let truth = GpsTruth {
        position_ned: Vector3::new(3.0, -4.0, -10.0),
        velocity_ned: Vector3::new(1.0, 0.5, -0.2),
    };
    let (mut north, mut down, mut vel) = (Vec::new(), Vec::new(), Vec::new());
    let mut acc = (0.0, 0.0, 0.0);
    let per_run: Vec<Vec<f64>> = (0..12u64)
        .map(|seed| {
            let mut gps = Gps::new(&model, true, seed, home);
            let mut run = Vec::new();
            let mut last_tow = None;
            // 3000 s at 20 ms steps: 15 000 epochs, a hundred walk correlation times.
            for k in 0..150_000u64 {
                gps.update(k as f64 * 0.02, &truth, &GpsFaults::default());
                let Some(s) = gps.sample() else { continue };
                if last_tow == Some(s.time_of_week_ms) {
                    continue;
                }
                last_tow = Some(s.time_of_week_ms);
                let e = ned_of(&s, &home) - truth.position_ned;
                run.push(e.x);
                north.push(e.x);
                down.push(e.z);
                vel.extend((s.velocity_ned - truth.velocity_ned).iter());
                acc = (
                    s.horizontal_accuracy_m,
                    s.vertical_accuracy_m,
                    s.speed_accuracy_mps,
                );
            }
            run
        })
        .collect();
    let (mn, sn) = stats(&north);
    let (md, sd) = stats(&down);
    let (mv, sv) = stats(&vel);
    let sn_model = model.horizontal_walk.hypot(model.horizontal_noise);
    let sd_model = model.vertical_walk.hypot(model.vertical_noise);
    eprintln!(
        "north σ {sn:.3} (model {sn_model:.3}, mean {mn:.3}), down σ {sd:.3} (model {sd_model:.3}, mean {md:.3}), velocity σ {sv:.4} (mean {mv:.4})"
    );
    assert!((sn / sn_model - 1.0).abs() < 0.1, "north σ {sn}");
    assert!((sd / sd_model - 1.0).abs() < 0.1, "down σ {sd}");
    assert!(sd > 1.5 * sn, "vertical error larger than horizontal");
    assert!(
        (sv / model.velocity_noise - 1.0).abs() < 0.05,
        "velocity σ {sv}"
    );
    assert!(mn.abs() < 0.1 && md.abs() < 0.2 && mv.abs() < 0.01);
    assert!(
        (0.5..=1.5).contains(&sn) && (0.05..=0.1).contains(&sv),
        "u-blox M8-like"
    );
    // What it claims is what it does.
    assert!((acc.0 / sn - 1.0).abs() < 0.1, "h_acc {} vs {sn}", acc.0);
    assert!((acc.1 / sd - 1.0).abs() < 0.1, "v_acc {} vs {sd}", acc.1);
    assert_eq!(acc.2, model.velocity_noise);
    // A slow walk plus white noise: epoch to epoch mostly the walk, after τ about e⁻¹ of it.
    let walk_share = model.horizontal_walk.powi(2) / sn_model.powi(2);
    let epochs_per_tau = (model.walk_tau * model.rate) as usize;
    let lag1: f64 = per_run.iter().map(|r| autocorrelation(r, 1)).sum::<f64>() / 12.0;
    let lag_tau: f64 = per_run
        .iter()
        .map(|r| autocorrelation(r, epochs_per_tau))
        .sum::<f64>()
        / 12.0;
    eprintln!(
        "autocorrelation: 1 epoch {lag1:.3} (model {:.3}), τ {lag_tau:.3} (model {:.3})",
        walk_share * (-1.0 / (model.walk_tau * model.rate)).exp(),
        walk_share * (-1.0f64).exp()
    );
    assert!((lag1 - walk_share).abs() < 0.08, "lag 1: {lag1}");
    assert!(
        (lag_tau - walk_share * (-1.0f64).exp()).abs() < 0.08,
        "lag τ: {lag_tau}"
    );
}

#[test]
fn reported_latency_is_the_actual_lag_behind_the_true_state() {
    // Ideal sensors, free space, a vehicle thrown sideways and falling: every GPS position is
    // the true position exactly `delay_s` before the frame that delivers it.
    let af = Airframe::default_quad();
    let mut plant = Plant::new(
        &af,
        PlantOptions {
            sensor_noise: false,
            ground: false,
            initial: InitialState {
                velocity_ned: [6.0, -3.0, 0.0],
                ..InitialState::default()
            },
            ..PlantOptions::default()
        },
        1,
    )
    .unwrap();
    let home = PlantOptions::default().home.point();
    let mut history = vec![(0.0, plant.state().position, plant.state().velocity)];
    let (mut epochs, mut last_tow) = (0, None);
    fly(&mut plant, 10.0, |p| {
        history.push((p.time(), p.state().position, p.state().velocity));
        let Some(s) = p.sensors().gps else { return };
        if last_tow == Some(s.time_of_week_ms) {
            return;
        }
        last_tow = Some(s.time_of_week_ms);
        epochs += 1;
        assert!(
            (s.delay_s - af.sensors.gps.delay).abs() < FRAME,
            "{}",
            s.delay_s
        );
        let measured_at = p.time() - s.delay_s;
        let &(t, pos, vel) = history
            .iter()
            .min_by(|a, b| {
                (a.0 - measured_at)
                    .abs()
                    .total_cmp(&(b.0 - measured_at).abs())
            })
            .unwrap();
        assert!((t - measured_at).abs() < 1e-6, "a frame time");
        let err = (ned_of(&s, &home) - pos).norm();
        assert!(err < 1e-3, "position {err} m off the truth at t − delay");
        assert!((s.velocity_ned - vel).norm() < 1e-9);
        // The time of week is the measurement's time.
        let tow = START_TOW_MS as f64 + (measured_at * 1000.0).round();
        assert_eq!(f64::from(s.time_of_week_ms), tow);
        assert_eq!(s.week, START_WEEK);
    });
    // 5 Hz from the first fix at 3 s to 10 s.
    assert!((34..=36).contains(&epochs), "{epochs} epochs");
}

#[test]
fn cold_start_has_no_fix_then_a_3d_fix_with_many_satellites() {
    let af = Airframe::default_quad();
    let mut plant = Plant::new(&af, PlantOptions::default(), 3).unwrap();
    let mut first_fix = None;
    fly(&mut plant, 6.0, |p| {
        let json = serde_json::to_string(&p.reply()).unwrap();
        match p.sensors().gps {
            None => {
                assert!(first_fix.is_none(), "the fix is not lost again");
                assert!(!json.contains("\"gps\""), "no key without a fix: {json}");
            }
            Some(s) => {
                first_fix.get_or_insert(p.time());
                assert_eq!(s.fix, GpsFixType::Fix3d);
                assert!(s.satellites >= 6 && s.hdop < 1.5, "{s:?}");
                assert!(json.contains("\"gps\":{\"fix_type\":3"), "{json}");
            }
        }
    });
    let first = first_fix.expect("a fix within 6 s");
    let expected = af.sensors.gps.cold_start + af.sensors.gps.delay;
    assert!(
        (first - expected).abs() < 2.0 * FRAME,
        "first fix at {first} s"
    );
}

/// The GPS samples of a run, one per epoch: (delivery time, sample).
fn epochs(faults: Vec<Fault>, until_s: f64) -> Vec<(f64, GpsSample)> {
    let mut plant = Plant::new(&Airframe::default_quad(), options(faults), 5).unwrap();
    let mut out: Vec<(f64, GpsSample)> = Vec::new();
    fly(&mut plant, until_s, |p| {
        if let Some(s) = p.sensors().gps
            && out
                .last()
                .is_none_or(|(_, l)| l.time_of_week_ms != s.time_of_week_ms)
        {
            out.push((p.time(), s));
        }
    });
    out
}

fn gps_fault(failure: SensorFailure, at_s: f64, until_s: f64) -> Fault {
    Fault::Sensor {
        sensor: SensorId::Gps,
        failure,
        at_s,
        until_s: Some(until_s),
    }
}

#[test]
fn silent_gps_delivers_nothing_then_recovers() {
    let mut plant = Plant::new(
        &Airframe::default_quad(),
        options(vec![gps_fault(SensorFailure::Silent, 5.0, 7.0)]),
        5,
    )
    .unwrap();
    fly(&mut plant, 9.0, |p| {
        let t = p.time();
        let gps = p.sensors().gps;
        if (5.0..7.0).contains(&t) {
            assert_eq!(gps, None, "silent at {t}");
            assert!(
                !serde_json::to_string(&p.reply())
                    .unwrap()
                    .contains("\"gps\"")
            );
        } else if (4.0..5.0).contains(&t) || t >= 7.4 {
            assert!(gps.is_some(), "a fix at {t}");
        }
    });
}

#[test]
fn stuck_gps_repeats_its_solution_while_its_time_counts_on() {
    let clean = epochs(vec![], 9.0);
    let stuck = epochs(vec![gps_fault(SensorFailure::Stuck, 5.0, 7.0)], 9.0);
    let frozen: Vec<&GpsSample> = stuck
        .iter()
        .filter(|(t, s)| (5.2..7.0).contains(t) && s.delay_s > 0.0)
        .map(|(_, s)| s)
        .collect();
    assert!(
        frozen.len() >= 8,
        "new epochs keep coming: {}",
        frozen.len()
    );
    for pair in frozen.windows(2) {
        assert!(pair[1].time_of_week_ms > pair[0].time_of_week_ms);
        assert_eq!(
            (
                pair[1].latitude_deg,
                pair[1].longitude_deg,
                pair[1].velocity_ned
            ),
            (
                pair[0].latitude_deg,
                pair[0].longitude_deg,
                pair[0].velocity_ned
            )
        );
    }
    // Before and after, the same solutions as without the fault (noise draws unshifted).
    let same = |t: f64| {
        let at =
            |v: &Vec<(f64, GpsSample)>| v.iter().find(|(u, _)| (u - t).abs() < 1e-6).map(|x| x.1);
        assert_eq!(at(&clean), at(&stuck), "at {t}");
        assert!(at(&clean).is_some());
    };
    same(4.12);
    same(8.12);
}

#[test]
fn glitch_moves_the_position_north_for_its_window_only() {
    let home = PlantOptions::default().home.point();
    let clean = epochs(vec![], 10.0);
    let glitch = epochs(
        vec![Fault::GpsGlitch {
            metres: 50.0,
            at_s: 5.0,
            until_s: Some(7.0),
        }],
        10.0,
    );
    assert_eq!(clean.len(), glitch.len());
    for ((t, c), (_, g)) in clean.iter().zip(&glitch) {
        let jump = ned_of(g, &home) - ned_of(c, &home);
        let measured = t - g.delay_s;
        let expected = if (5.0..7.0).contains(&(measured + 1e-9)) {
            50.0
        } else {
            0.0
        };
        assert!((jump.x - expected).abs() < 1e-6, "at {t}: {jump}");
        assert!(jump.y.abs() < 1e-6 && jump.z.abs() < 1e-6);
        assert_eq!(c.velocity_ned, g.velocity_ned, "velocity unaffected");
    }
}

#[test]
fn few_satellites_grow_the_dop_and_accuracy_then_lose_the_3d_fix_and_the_fix() {
    let af = Airframe::default_quad();
    let nominal = af.sensors.gps;
    let sats = |n: u8| Fault::GpsSats {
        satellites: n,
        at_s: 5.0,
        until_s: None,
    };
    let last = |f| epochs(vec![f], 7.0).last().unwrap().1;
    let clear = epochs(vec![], 7.0).last().unwrap().1;
    let five = last(sats(5));
    assert_eq!((five.fix, five.satellites), (GpsFixType::Fix3d, 5));
    let scale = f64::from(nominal.satellites) / 5.0;
    assert!(
        (five.hdop - clear.hdop * scale).abs() < 1e-9,
        "{} {}",
        five.hdop,
        clear.hdop
    );
    assert!(
        five.vdop > clear.vdop && five.horizontal_accuracy_m > 2.0 * clear.horizontal_accuracy_m
    );
    let three = last(sats(3));
    assert_eq!(three.fix, GpsFixType::Fix2d);
    assert!(three.vertical_accuracy_m >= 50.0);
    let two = epochs(vec![sats(2)], 7.0);
    assert!(
        two.last().unwrap().0 < 5.2,
        "no fix delivered after 5.12 s with 2 satellites"
    );
    let mut plant = Plant::new(&af, options(vec![sats(2)]), 5).unwrap();
    fly(&mut plant, 7.0, |_| {});
    assert_eq!(plant.sensors().gps, None);
}

#[test]
fn same_seed_same_receiver_bit_for_bit_and_another_seed_another() {
    let run = |seed| {
        let mut plant =
            Plant::new(&Airframe::default_quad(), PlantOptions::default(), seed).unwrap();
        let mut replies = Vec::new();
        fly(&mut plant, 8.0, |p| {
            replies.push(serde_json::to_string(&p.reply().gps).unwrap())
        });
        replies
    };
    let a = run(11);
    assert_eq!(a, run(11));
    assert_ne!(a, run(12));
}

#[test]
fn adding_the_gps_left_every_other_sensor_as_it_was() {
    // Every other sensor draws from its own stream: its readings do not depend on the GPS at all,
    // neither on its noise model nor on what fails it.
    let af = Airframe::default_quad();
    let mut quiet_gps = af.clone();
    quiet_gps.sensors.gps.horizontal_walk = 5.0;
    quiet_gps.sensors.gps.velocity_noise = 1.0;
    quiet_gps.sensors.gps.rate = 10.0;
    let others = |af: &Airframe, faults: Vec<Fault>| {
        let mut plant = Plant::new(af, options(faults), 21).unwrap();
        let mut out = Vec::new();
        fly(&mut plant, 5.0, |p| {
            let s = p.sensors();
            out.push((s.gyro, s.accel, s.mag, s.baro.map(|b| b.pressure)));
        });
        out
    };
    let reference = others(&af, vec![]);
    assert_eq!(reference, others(&quiet_gps, vec![]));
    assert_eq!(
        reference,
        others(&af, vec![gps_fault(SensorFailure::Silent, 0.0, 5.0)])
    );
    // And the first gyro draw of seed 21 is still the turn-on bias plus the first noise draw of
    // stream 1, as before the GPS existed.
    let mut gyro_stream = sitl::noise::Noise::stream(21, 1);
    let bias = gyro_stream.reference_gaussian3() * af.sensors.gyro.bias;
    let first = Plant::new(&af, options(vec![]), 21)
        .unwrap()
        .sensors()
        .gyro
        .unwrap();
    let expected = bias + gyro_stream.gaussian3() * af.sensors.gyro.noise;
    assert!((first - expected).norm() < 1e-15, "{first} vs {expected}");
}

#[test]
fn truth_offset_changes_the_truth_keys_and_no_sensor_key() {
    let af = Airframe::default_quad();
    let start = InitialState {
        position_ned: [0.0, 0.0, -10.0],
        motors_at_hover: true,
        ..InitialState::default()
    };
    let plant = |faults| {
        let mut p = Plant::new(
            &af,
            PlantOptions {
                initial: start.clone(),
                faults,
                ..PlantOptions::default()
            },
            8,
        )
        .unwrap();
        let pwm = af.hover_pwm();
        for _ in 0..2000 {
            p.step(&[pwm; 4], FRAME);
        }
        p.reply()
    };
    let right = plant(vec![]);
    let wrong = plant(vec![Fault::TruthOffset {
        at_s: 0.0,
        until_s: None,
    }]);
    assert!(right.gps.is_some());
    assert_eq!(
        (
            right.imu,
            right.mag,
            right.baro,
            right.gps,
            right.battery,
            right.motor
        ),
        (
            wrong.imu,
            wrong.mag,
            wrong.baro,
            wrong.gps,
            wrong.battery,
            wrong.motor
        )
    );
    let d = |i| wrong.position[i] - right.position[i];
    assert!((d(0) - TRUTH_OFFSET.position_ned[0]).abs() < 1e-9);
    assert!((d(2) - TRUTH_OFFSET.position_ned[2]).abs() < 1e-9);
    assert!((wrong.velocity[0] - right.velocity[0] - 1.0).abs() < 1e-9);
    let yaw = |q: [f64; 4]| {
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]))
            .euler_angles()
            .2
            .to_degrees()
    };
    assert!((yaw(wrong.quaternion) - yaw(right.quaternion) - 30.0).abs() < 1e-6);
}

#[test]
fn home_moves_the_reported_position_and_a_bad_home_is_refused() {
    let home = Home {
        latitude_deg: 51.5,
        longitude_deg: -0.12,
        altitude_m: 20.0,
    };
    let mut plant = Plant::new(
        &Airframe::default_quad(),
        PlantOptions {
            home,
            sensor_noise: false,
            ..PlantOptions::default()
        },
        1,
    )
    .unwrap();
    fly(&mut plant, 4.0, |_| {});
    let s = plant.sensors().gps.unwrap();
    assert!((s.latitude_deg - 51.5).abs() < 1e-9 && (s.longitude_deg + 0.12).abs() < 1e-9);
    assert!((s.altitude_msl_m - 20.0).abs() < 1e-9);
    let bad = Home {
        latitude_deg: 91.0,
        ..home
    };
    let err = Plant::new(
        &Airframe::default_quad(),
        PlantOptions {
            home: bad,
            ..PlantOptions::default()
        },
        1,
    )
    .unwrap_err();
    assert!(err.to_string().contains("not a place on Earth"), "{err}");
}

#[test]
fn home_on_the_command_line_names_what_is_wrong() {
    for (bad, says) in [
        ("95,0,0", "latitude 95"),
        ("-35.36,149.16", "LAT,LON,ALT[,HDG]"),
        ("-35.36,east,584", "longitude must be a number"),
    ] {
        for cmd in ["serve", "up"] {
            let out = common::sitl(&[cmd, "--home", bad]);
            assert!(!out.status.success());
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(
                err.contains("--home") && err.contains(says),
                "{cmd} {bad}: {err}"
            );
        }
    }
}

#[test]
fn serve_takes_a_southern_home_with_a_heading_and_says_where_it_is() {
    use std::io::{BufRead, BufReader};
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args([
            "serve",
            "--port",
            &port.to_string(),
            "--home",
            "-35.363261,149.165230,584,353",
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    // Keep draining its log: a closed pipe would stop the plant.
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(stderr).lines().map_while(Result::ok) {
            if l.contains("serving") {
                let _ = tx.send(l);
            }
        }
    });
    let line = rx.recv_timeout(std::time::Duration::from_secs(10)).ok();
    // One frame: the vehicle faces the home's heading, 353° (−7°).
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(std::time::Duration::from_secs(5)))
        .unwrap();
    let mut buf = [0u8; physics_link::PACKET_LEN_32];
    let n = physics_link::ServoPacket::new(400, 1, &[1000; 4]).encode(&mut buf);
    sock.send_to(&buf[..n], ("127.0.0.1", port)).unwrap();
    let mut reply = [0u8; 4096];
    let got = sock.recv(&mut reply);
    child.kill().unwrap();
    child.wait().unwrap();
    let line = line.expect("serve started");
    assert!(line.contains("home -35.363261,149.16523,584"), "{line}");
    let r = physics_link::StateReply::decode(&reply[..got.unwrap()]).unwrap();
    let q = r.quaternion;
    let yaw = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q[0], q[1], q[2], q[3],
    ))
    .euler_angles()
    .2
    .to_degrees();
    assert!((yaw + 7.0).abs() < 1e-6, "yaw {yaw}");
}
