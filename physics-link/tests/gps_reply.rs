//! The `gps` key of the state reply: decoded, checked, and a bad one costs the GPS sample only.

use physics_link::check::Fault;
use physics_link::{Gps, ReplyChecker, StateReply, Verdict};

const BASE: &str = r#""imu":{"gyro":[0,0,0],"accel_body":[0,0,-9.81]},"position":[0,0,-1],"velocity":[0,0,0],"quaternion":[1,0,0,0]"#;

fn gps() -> Gps {
    Gps {
        fix_type: 3,
        lat: -35.363261,
        lon: 149.16523,
        alt: 585.0,
        vel_ned: [0.1, -0.2, 0.0],
        sats: 14,
        hdop: 0.8,
        vdop: 1.3,
        h_acc: 0.6,
        v_acc: 1.1,
        s_acc: 0.08,
        week: 2295,
        tow_ms: 86_421_000,
        delay: 0.12,
    }
}

fn reply(t: f64, gps: Option<Gps>) -> StateReply {
    let mut r = StateReply::decode(format!(r#"{{"timestamp":{t},{BASE}}}"#).as_bytes()).unwrap();
    r.gps = gps;
    r
}

/// A checker that has taken a clean sample with `gps()` at 1 s.
fn checker() -> ReplyChecker {
    let mut c = ReplyChecker::new(400);
    assert_eq!(
        c.check(reply(1.0, Some(gps())), false),
        Verdict::Sample(reply(1.0, Some(gps())), vec![])
    );
    c
}

/// Checks `g` at the next frame: (GPS kept?, faults).
fn verdict(c: &mut ReplyChecker, t: f64, g: Gps) -> (Option<Gps>, Vec<Fault>) {
    match c.check(reply(t, Some(g)), false) {
        Verdict::Sample(r, f) => {
            assert_eq!(
                r.position,
                [0.0, 0.0, -1.0],
                "the rest of the sample is kept"
            );
            assert!(r.imu.gyro.is_some());
            (r.gps, f)
        }
        other => panic!("a bad GPS must not cost the sample: {other:?}"),
    }
}

#[test]
fn gps_round_trips_with_its_wire_names() {
    let r = reply(1.0, Some(gps()));
    let mut out = Vec::new();
    r.encode_into(&mut out);
    let text = String::from_utf8(out.clone()).unwrap();
    for key in [
        "\"gps\":{",
        "\"fix_type\":3",
        "\"lat\":",
        "\"lon\":",
        "\"alt\":",
        "\"vel_ned\":[",
        "\"sats\":14",
        "\"hdop\":",
        "\"vdop\":",
        "\"h_acc\":",
        "\"v_acc\":",
        "\"s_acc\":",
        "\"week\":2295",
        "\"tow_ms\":86421000",
        "\"delay\":0.12",
    ] {
        assert!(text.contains(key), "{key} in {text}");
    }
    assert_eq!(StateReply::decode(&out).unwrap(), r);
}

#[test]
fn ardupilot_replies_without_gps_stay_valid() {
    let r = StateReply::decode(format!(r#"{{"timestamp":1.0,{BASE}}}"#).as_bytes()).unwrap();
    assert_eq!(r.gps, None);
    let mut c = ReplyChecker::new(400);
    assert!(matches!(c.check(r, false), Verdict::Sample(s, f) if f.is_empty() && s.gps.is_none()));
    let mut out = Vec::new();
    reply(1.0, None).encode_into(&mut out);
    assert!(
        !String::from_utf8(out).unwrap().contains("gps"),
        "left out without a fix"
    );
}

#[test]
fn nan_impossible_and_out_of_range_gps_is_dropped_and_counted_the_flight_goes_on() {
    let mut c = checker();
    let mut t = 1.0;
    type Spoil = Box<dyn Fn(&mut Gps)>;
    let cases: Vec<(&str, Spoil)> = vec![
        ("NaN latitude", Box::new(|g| g.lat = f64::NAN)),
        ("latitude 91", Box::new(|g| g.lat = 91.0)),
        ("longitude -181", Box::new(|g| g.lon = -181.0)),
        ("infinite altitude", Box::new(|g| g.alt = f64::INFINITY)),
        ("altitude in orbit", Box::new(|g| g.alt = 4e5)),
        ("velocity 1e9", Box::new(|g| g.vel_ned = [1e9, 0.0, 0.0])),
        ("NaN velocity", Box::new(|g| g.vel_ned[2] = f64::NAN)),
        ("3-D fix with 0 satellites", Box::new(|g| g.sats = 0)),
        ("3-D fix with 3 satellites", Box::new(|g| g.sats = 3)),
        ("fix type 9", Box::new(|g| g.fix_type = 9)),
        ("negative HDOP", Box::new(|g| g.hdop = -1.0)),
        ("HDOP 1e300", Box::new(|g| g.hdop = 1e300)),
        ("NaN VDOP", Box::new(|g| g.vdop = f64::NAN)),
        ("negative h_acc", Box::new(|g| g.h_acc = -0.1)),
        ("NaN v_acc", Box::new(|g| g.v_acc = f64::NAN)),
        ("s_acc 1e6", Box::new(|g| g.s_acc = 1e6)),
        (
            "time of week past the week",
            Box::new(|g| g.tow_ms = 604_800_000),
        ),
        ("negative delay", Box::new(|g| g.delay = -0.1)),
        ("delay 10 s", Box::new(|g| g.delay = 10.0)),
    ];
    for (i, (what, spoil)) in cases.iter().enumerate() {
        t += 1.0 / 400.0;
        let mut g = gps();
        spoil(&mut g);
        let (kept, faults) = verdict(&mut c, t, g);
        assert_eq!((kept, faults), (None, vec![Fault::Gps]), "{what}");
        assert_eq!(c.count(Fault::Gps), i as u64 + 1);
    }
    // A 2-D fix with 3 satellites is a fix; no fix needs none.
    t += 1.0 / 400.0;
    let two_d = Gps {
        fix_type: 2,
        sats: 3,
        ..gps()
    };
    assert_eq!(verdict(&mut c, t, two_d), (Some(two_d), vec![]));
    // The next good one is taken.
    t += 1.0 / 400.0;
    assert_eq!(verdict(&mut c, t, gps()), (Some(gps()), vec![]));
    assert_eq!(Fault::Gps.kind(), "gps");
}

#[test]
fn a_gps_object_of_the_wrong_shape_costs_only_the_gps() {
    let mut c = checker();
    for (i, bad) in [
        r#"{"fix_type":3}"#,
        r#""fix""#,
        r#"{"fix_type":3,"lat":0,"lon":0,"alt":0,"vel_ned":[0,0],"sats":9,"hdop":1,"vdop":1,"h_acc":1,"v_acc":1,"s_acc":1,"week":1,"tow_ms":1,"delay":0.1}"#,
        r#"{"fix_type":3,"lat":0,"lon":0,"alt":0,"vel_ned":[0,0,0],"sats":300,"hdop":1,"vdop":1,"h_acc":1,"v_acc":1,"s_acc":1,"week":1,"tow_ms":1,"delay":0.1}"#,
        r#"{"fix_type":3,"lat":0,"lon":0,"alt":0,"vel_ned":[0,0,0],"sats":9,"hdop":1,"vdop":1,"h_acc":1,"v_acc":1,"s_acc":1,"week":1,"tow_ms":-5,"delay":0.1}"#,
    ]
    .iter()
    .enumerate()
    {
        let t = 1.0 + (i + 1) as f64 / 400.0;
        let text = format!(r#"{{"timestamp":{t},{BASE},"gps":{bad}}}"#);
        let r = StateReply::decode(text.as_bytes()).expect("the reply still decodes");
        let Verdict::Sample(s, f) = c.check(r, false) else {
            panic!("kept: {bad}")
        };
        assert_eq!((s.gps, f), (None, vec![Fault::Gps]), "{bad}");
    }
    let null = format!(r#"{{"timestamp":1.5,{BASE},"gps":null}}"#);
    assert_eq!(StateReply::decode(null.as_bytes()).unwrap().gps, None);
}

#[test]
fn gps_time_going_back_is_dropped_held_or_forward_is_kept() {
    let mut c = checker();
    let dt = 1.0 / 400.0;
    // Held between epochs: the same time of week again is the same solution, fine.
    assert_eq!(verdict(&mut c, 1.0 + dt, gps()), (Some(gps()), vec![]));
    let back = Gps {
        tow_ms: gps().tow_ms - 200,
        ..gps()
    };
    assert_eq!(
        verdict(&mut c, 1.0 + 2.0 * dt, back),
        (None, vec![Fault::GpsTime])
    );
    let last_week = Gps {
        week: 2294,
        tow_ms: 600_000_000,
        ..gps()
    };
    assert_eq!(
        verdict(&mut c, 1.0 + 3.0 * dt, last_week),
        (None, vec![Fault::GpsTime])
    );
    let next = Gps {
        tow_ms: gps().tow_ms + 200,
        ..gps()
    };
    assert_eq!(verdict(&mut c, 1.0 + 4.0 * dt, next), (Some(next), vec![]));
    // The week rolls over: a small time of week in the next week is forward.
    let rolled = Gps {
        week: 2296,
        tow_ms: 100,
        ..gps()
    };
    assert_eq!(
        verdict(&mut c, 1.0 + 5.0 * dt, rolled),
        (Some(rolled), vec![])
    );
    assert_eq!(c.count(Fault::GpsTime), 2);
    assert_eq!(Fault::GpsTime.kind(), "gps_time");
}

#[test]
fn a_plant_restart_restarts_the_gps_time() {
    let mut c = checker();
    let early = Gps {
        tow_ms: 86_418_000 + 3_000,
        ..gps()
    };
    // The plant restarted (silence, then a time near 0): its GPS time restarts too.
    let Verdict::Sample(s, f) = c.check(reply(0.0025, Some(early)), true) else {
        panic!("a restart is a sample")
    };
    assert_eq!((s.gps, f), (Some(early), vec![]));
}

#[test]
fn a_dropped_sample_does_not_advance_the_gps_time() {
    let mut c = checker();
    let ahead = Gps {
        tow_ms: gps().tow_ms + 10_000,
        ..gps()
    };
    let mut r = reply(1.0 + 1.0 / 400.0, Some(ahead));
    r.quaternion = [0.0; 4];
    assert!(matches!(c.check(r, false), Verdict::Dropped(_)));
    let next = Gps {
        tow_ms: gps().tow_ms + 200,
        ..gps()
    };
    assert_eq!(
        verdict(&mut c, 1.0 + 2.0 / 400.0, next),
        (Some(next), vec![])
    );
}
