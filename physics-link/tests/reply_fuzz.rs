//! Seeded, bounded fuzz of the reply path: random and extreme JSON values and
//! structure into `StateReply::decode` and `ReplyChecker::check`. Never a panic; never a
//! non-finite, out-of-range or non-unit value out of the checker. Set KESTREL_FUZZ_SEED to
//! replay a run; the seed is printed.

use physics_link::check::*;
use physics_link::{ReplyChecker, StateReply, Verdict};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const CASES: usize = 20_000;

fn extreme(rng: &mut ChaCha8Rng) -> String {
    const V: [&str; 22] = [
        "0",
        "-0",
        "1",
        "-1",
        "1e308",
        "-1e308",
        "1e300",
        "1e-320",
        "5e-324",
        "1e6",
        "-1e6",
        "9.81",
        "-9.81",
        "0.7071",
        "101325",
        "1e400",
        "-1e400",
        "18446744073709551616",
        "NaN",
        "null",
        "true",
        "\"1\"",
    ];
    match rng.random_range(0..4) {
        0 => V[rng.random_range(0..V.len())].to_owned(),
        1 => format!(
            "{}",
            rng.random::<f64>() * 10f64.powi(rng.random_range(-10..20))
        ),
        2 => format!(
            "{}",
            -rng.random::<f64>() * 10f64.powi(rng.random_range(-10..20))
        ),
        _ => format!("{}", f64::from_bits(rng.random::<u64>())),
    }
}

fn num(rng: &mut ChaCha8Rng, sane: f64) -> String {
    if rng.random_bool(0.15) {
        extreme(rng)
    } else {
        format!("{}", sane + rng.random_range(-0.01..0.01))
    }
}

fn arr(rng: &mut ChaCha8Rng, sane: &[f64]) -> String {
    let mut n = sane.len();
    if rng.random_bool(0.05) {
        n = rng.random_range(0..40);
    }
    let items: Vec<String> = (0..n)
        .map(|i| num(rng, sane.get(i).copied().unwrap_or(0.0)))
        .collect();
    format!("[{}]", items.join(","))
}

/// A reply-shaped object: each key may be missing, mistyped or extreme.
fn reply_json(rng: &mut ChaCha8Rng, t: f64) -> String {
    let mut keys = vec![
        format!("\"timestamp\":{}", num(rng, t)),
        format!(
            "\"imu\":{{\"gyro\":{},\"accel_body\":{}}}",
            arr(rng, &[0.0; 3]),
            arr(rng, &[0.0, 0.0, -9.81])
        ),
        format!("\"position\":{}", arr(rng, &[0.0, 0.0, -1.0])),
        format!("\"velocity\":{}", arr(rng, &[0.0; 3])),
        format!("\"quaternion\":{}", arr(rng, &[1.0, 0.0, 0.0, 0.0])),
        format!("\"velocity_wind\":{}", arr(rng, &[0.0; 3])),
        format!("\"airspeed\":{}", num(rng, 1.0)),
        format!(
            "\"battery\":{{\"voltage\":{},\"current\":{}}}",
            num(rng, 16.0),
            num(rng, 10.0)
        ),
        format!("\"motor\":{{\"rpm\":{}}}", arr(rng, &[5000.0; 4])),
        format!("\"mag\":{}", arr(rng, &[0.2, 0.0, 0.4])),
        format!(
            "\"baro\":{{\"pressure\":{},\"temperature\":{}}}",
            num(rng, 101_300.0),
            num(rng, 15.0)
        ),
        gps_json(rng, t),
        rc_json(rng),
    ];
    keys.retain(|_| !rng.random_bool(0.03));
    if rng.random_bool(0.05) {
        keys.push("\"extra\":{\"deep\":[[[[1]]]]}".into());
    }
    format!("{{{}}}", keys.join(","))
}

/// A `gps` object: sane values around CMAC, any of them extreme, the time of week following
/// the plant time (sometimes going back).
fn gps_json(rng: &mut ChaCha8Rng, t: f64) -> String {
    let tow =
        (86_418_000.0 + t * 1000.0 - if rng.random_bool(0.05) { 5000.0 } else { 0.0 }).round();
    format!(
        "\"gps\":{{\"fix_type\":{},\"lat\":{},\"lon\":{},\"alt\":{},\"vel_ned\":{},\"sats\":{},\"hdop\":{},\"vdop\":{},\"h_acc\":{},\"v_acc\":{},\"s_acc\":{},\"week\":{},\"tow_ms\":{},\"delay\":{}}}",
        num(rng, 3.0).split('.').next().unwrap_or("3"),
        num(rng, -35.36),
        num(rng, 149.16),
        num(rng, 590.0),
        arr(rng, &[0.0; 3]),
        num(rng, 14.0).split('.').next().unwrap_or("14"),
        num(rng, 0.8),
        num(rng, 1.3),
        num(rng, 0.6),
        num(rng, 1.1),
        num(rng, 0.08),
        num(rng, 2295.0).split('.').next().unwrap_or("2295"),
        num(rng, tow).split('.').next().unwrap_or("0"),
        num(rng, 0.12),
    )
}

/// An `rc` object: a receiver's link and up to 20 pulses, some past any receiver's range or
/// not numbers at all.
fn rc_json(rng: &mut ChaCha8Rng) -> String {
    let link = ["up", "failsafe", "silent", "lost", "7"][rng.random_range(0..5)];
    let n = rng.random_range(0..21);
    let channels: Vec<String> = (0..n)
        .map(|_| match rng.random_range(0..10) {
            0 => num(rng, 1500.0),
            1 => rng.random_range(3001..70_000).to_string(),
            _ => rng.random_range(0..3001).to_string(),
        })
        .collect();
    format!(
        "\"rc\":{{\"link\":\"{link}\",\"channels\":[{}]}}",
        channels.join(",")
    )
}

fn in_range(x: f64, max: f64) -> bool {
    x.is_finite() && x.abs() <= max
}

fn assert_sane(r: &StateReply, seed: u64) {
    let ctx = format!("seed {seed}: {r:?}");
    assert!((0.0..=TIMESTAMP_MAX_S).contains(&r.timestamp), "{ctx}");
    let qn: f64 = r.quaternion.iter().map(|x| x * x).sum::<f64>().sqrt();
    assert!((qn - 1.0).abs() < 1e-9, "unit quaternion: {ctx}");
    assert!(
        r.position.iter().all(|&x| in_range(x, POSITION_MAX_M)),
        "{ctx}"
    );
    assert!(
        r.velocity.iter().all(|&x| in_range(x, VELOCITY_MAX_M_S)),
        "{ctx}"
    );
    if let Some(g) = r.imu.gyro {
        assert!(g.iter().all(|&x| in_range(x, GYRO_MAX_RAD_S)), "{ctx}");
    }
    if let Some(a) = r.imu.accel_body {
        assert!(a.iter().all(|&x| in_range(x, ACCEL_MAX_M_S2)), "{ctx}");
    }
    if let Some(m) = r.mag {
        assert!(m.iter().all(|&x| in_range(x, MAG_MAX_GAUSS)), "{ctx}");
    }
    if let Some(b) = r.baro {
        assert!(PRESSURE_RANGE_PA.contains(&b.pressure), "{ctx}");
        assert!(TEMPERATURE_RANGE_C.contains(&b.temperature), "{ctx}");
    }
    if let Some(b) = r.battery {
        assert!(VOLTAGE_RANGE_V.contains(&b.voltage), "{ctx}");
        assert!(in_range(b.current, CURRENT_MAX_A), "{ctx}");
    }
    if let Some(m) = &r.motor {
        assert!(m.rpm.len() <= MOTORS_MAX, "{ctx}");
        assert!(m.rpm.iter().all(|x| (0.0..=RPM_MAX).contains(x)), "{ctx}");
    }
    if let Some(w) = r.velocity_wind {
        assert!(w.iter().all(|&x| in_range(x, VELOCITY_MAX_M_S)), "{ctx}");
    }
    if let Some(a) = r.airspeed {
        assert!((0.0..=VELOCITY_MAX_M_S).contains(&a), "{ctx}");
    }
    if let Some(rc) = &r.rc {
        assert!(rc.channels.len() <= RC_CHANNELS_MAX, "{ctx}");
        assert!(rc.channels.iter().all(|&us| us <= RC_US_MAX), "{ctx}");
    }
    if let Some(g) = r.gps {
        assert!(gps_valid(&g), "{ctx}");
        assert!(
            g.lat.abs() <= 90.0 && g.lon.abs() <= 180.0 && g.alt.is_finite(),
            "{ctx}"
        );
        assert!(
            g.vel_ned.iter().all(|&x| in_range(x, VELOCITY_MAX_M_S)),
            "{ctx}"
        );
        assert!(g.tow_ms < GPS_WEEK_MS && g.delay.is_finite(), "{ctx}");
    }
}

#[test]
fn reply_fuzz_never_panics_and_never_lets_a_bad_value_through() {
    let seed = std::env::var("KESTREL_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0x6b65_7374_7265_6c11);
    println!("reply fuzz seed {seed} (KESTREL_FUZZ_SEED={seed} replays it)");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let started = std::time::Instant::now();
    let mut checker = ReplyChecker::new(400);
    let mut t = 0.0025;
    let (mut samples, mut dropped, mut undecodable) = (0u64, 0u64, 0u64);
    let mut last_accepted: Option<f64> = None;
    let mut last_gps: Option<(u16, u32)> = None;
    for _ in 0..CASES {
        let bytes: Vec<u8> = match rng.random_range(0..10) {
            // Raw bytes, sometimes JSON-looking.
            0 => {
                let n = rng.random_range(0..200);
                let mut b: Vec<u8> = (0..n).map(|_| rng.random()).collect();
                if rng.random_bool(0.5) {
                    b.insert(0, b'{');
                }
                b
            }
            // A reply with a byte flipped.
            1 => {
                let mut b = reply_json(&mut rng, t).into_bytes();
                let i = rng.random_range(0..b.len());
                b[i] = rng.random();
                b
            }
            _ => reply_json(&mut rng, t).into_bytes(),
        };
        let Ok(reply) = StateReply::decode(&bytes) else {
            undecodable += 1;
            continue;
        };
        match checker.check(reply, rng.random_bool(0.01)) {
            Verdict::Sample(r, _) => {
                assert_sane(&r, seed);
                if let Some(last) = last_accepted {
                    assert!(
                        r.timestamp > last || r.timestamp <= RESTART_MAX_S,
                        "seed {seed}: time went back to {} from {last}",
                        r.timestamp
                    );
                }
                if let Some(g) = r.gps {
                    if r.timestamp > RESTART_MAX_S
                        && let Some(last) = last_gps
                    {
                        assert!(
                            (g.week, g.tow_ms) >= last,
                            "seed {seed}: GPS time went back"
                        );
                    }
                    last_gps = Some((g.week, g.tow_ms));
                }
                last_accepted = Some(r.timestamp);
                t = r.timestamp;
                samples += 1;
            }
            Verdict::Stale => {}
            Verdict::Dropped(f) => {
                assert!(f[0].drops_sample(), "seed {seed}: {f:?}");
                dropped += 1;
            }
        }
        t += 1.0 / 400.0;
    }
    println!(
        "{CASES} cases: {samples} samples, {dropped} dropped, {undecodable} undecodable, {:?}",
        started.elapsed()
    );
    assert!(
        samples > 1000 && dropped > 100,
        "the fuzz reaches the checker"
    );
    assert!(started.elapsed() < std::time::Duration::from_secs(30));
}
