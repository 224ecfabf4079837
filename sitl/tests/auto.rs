//! AUTO flown closed-loop: the sitl `Plant` and a bare `Vehicle` with the mission executor
//! (`mission::auto::Auto`) stepped together at 400 Hz in process, on the vehicle's own sensors
//! (IMU, baro, compass and GPS noise on; EST_TRUTH 0), judged against the plant's truth: the
//! square mission (four 50 m legs at 10 m).

use autopilot_core::mission::auto::{Auto, AutoEvent};
use autopilot_core::mission::{self, Item};
use autopilot_core::nav::GeoPoint;
use autopilot_core::params::Id;
use autopilot_core::{Micros, Mode, Params, PilotInput, Vehicle};
use nalgebra::{Vector2, Vector3};
use sitl::{Airframe, InitialState, Plant, PlantOptions};

const RATE_HZ: f64 = 400.0;

fn now(p: &Plant) -> Micros {
    Micros((p.time() * 1e6).round() as u64)
}

/// The truth, m NED about CMAC (the plant's frame; the mission's home).
fn truth(p: &Plant) -> Vector3<f64> {
    let s = p.state().position;
    Vector3::new(s[0], s[1], s[2])
}

fn step_vehicle(v: &mut Vehicle, p: &mut Plant) {
    let out = v.step(now(p), &sitl::scenario::runner::sensor_inputs(p));
    p.step(&out.pwm_us, 1.0 / RATE_HZ);
}

/// The square: take-off to 10 m, four 50 m legs at 10 m (north, east, south, west: back over
/// home), RTL; as `QGC WPL 110` text, read as a scenario reads a mission file.
/// The corners come back m NED about CMAC (the truth's frame).
fn square(o: GeoPoint) -> (Vec<Item>, Vec<Vector2<f64>>) {
    let corners = [
        (0.0, 0.0),
        (50.0, 0.0),
        (50.0, 50.0),
        (0.0, 50.0),
        (0.0, 0.0),
    ];
    let mut text = String::from("QGC WPL 110\n");
    text += &format!(
        "0\t1\t0\t16\t0\t0\t0\t0\t{}\t{}\t{}\t1\n",
        o.latitude_deg, o.longitude_deg, o.altitude_m
    );
    text += "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1\n";
    for (k, (n, e)) in corners[1..].iter().enumerate() {
        let p = o.offset(&Vector3::new(*n, *e, 0.0));
        text += &format!(
            "{}\t0\t3\t16\t0\t0\t0\t0\t{:.8}\t{:.8}\t10\t1\n",
            k + 2,
            p.latitude_deg,
            p.longitude_deg
        );
    }
    text += "6\t0\t3\t20\t0\t0\t0\t0\t0\t0\t0\t1\n";
    let set = mission::read_file("square.waypoints", &text).expect("a valid mission");
    let base = o.ned_from(&GeoPoint::CMAC).xy();
    let points = corners
        .iter()
        .map(|(n, e)| base + Vector2::new(*n, *e))
        .collect();
    (set.mission, points)
}

/// Leg time of a straight leg of `d` m flown from rest to rest at speed `v`, acceleration `a`
/// and jerk `j` (the jerk-limited trapezoid ArduCopter's S-curve flies when it stops at a
/// waypoint): d/v + v/a + a/j when the cruise speed is reached.
fn leg_time(d: f64, v: f64, a: f64, j: f64) -> f64 {
    let ramp = v / a + a / j;
    if d >= v * ramp {
        d / v + ramp
    } else {
        // Short leg: cruise not reached; bounded below by the accelerate-brake time.
        2.0 * (d / a).sqrt()
    }
}

/// The square mission on sensors (GPS noise on, calm air): cross-track error ≤ 1.0 m RMS over
/// the four legs, every waypoint reached with the truth within its acceptance radius
/// (WPNAV_RADIUS, 2 m), and the mission time — from the start of the first leg (MISSION_CURRENT
/// moving to item 2) to the last waypoint reached — within 15 % of what the legs' distance,
/// WPNAV_SPEED, WPNAV_ACCEL and PSC_JERK_XY predict for legs that start and end at rest (Kestrel
/// stops at every waypoint; ArduCopter's S-curves do too unless the next leg is blended). Then
/// RTL lands near home and disarms.
#[test]
fn the_square_mission_flies_its_legs_on_track_and_on_time() {
    // At 5 m/s (ArduCopter's WPNAV_SPEED before 4.0, the example mission's DO_CHANGE_SPEED).
    let (flown, predicted) = square_mission(500.0, true);
    assert!(
        (flown / predicted - 1.0).abs() <= 0.15,
        "mission time {flown} s, predicted {predicted} s"
    );
}

/// The same at the default 10 m/s (WPNAV_SPEED 1000): the legs brake at the whole of
/// WPNAV_ACCEL, so they take what the S-curve's trapezoid predicts.
#[test]
fn the_square_mission_at_the_default_10_m_s_is_on_time_too() {
    let (flown, predicted) = square_mission(1000.0, true);
    assert!(
        (flown / predicted - 1.0).abs() <= 0.15,
        "mission time {flown} s, predicted {predicted} s"
    );
}

/// Fly the square at WPNAV_SPEED `speed_cms`; (mission time, predicted), s. The bounds other
/// than the time are asserted here.
fn square_mission(speed_cms: f64, verbose: bool) -> (f64, f64) {
    let options = PlantOptions {
        initial: InitialState {
            position_ned: [0.0, 0.0, -10.0],
            motors_at_hover: true,
            ..InitialState::default()
        },
        ..PlantOptions::default()
    };
    let mut plant = Plant::new(&Airframe::default_quad(), options, 11).expect("valid options");
    let mut v = Vehicle::new(Params::default());
    v.set_param("WPNAV_SPEED", speed_cms).unwrap();
    v.set_mode(Mode::AltHold);
    step_vehicle(&mut v, &mut plant);
    v.arm_airborne();
    v.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    let mut auto = Auto::default();
    assert!(
        v.try_set_mode(Mode::Auto).is_err(),
        "AUTO needs a position (the GPS is in its cold start)"
    );
    while plant.time() < 15.0 {
        step_vehicle(&mut v, &mut plant);
    }
    v.try_set_mode(Mode::Loiter).expect("a position by now");
    for _ in 0..(3.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
    }
    // Home under the vehicle (where it drifted in ALT_HOLD), as arming there would set it;
    // the square starts there.
    let origin = v.nav().origin().expect("an origin");
    let mut home = v.nav().solution().position_ned;
    home.z = GeoPoint::CMAC.ned_from(&origin).z;
    assert!(v.set_home_ned(home));
    let (items, corners) = square(origin.offset(&home));
    Auto::check_entry(&v, &items).expect("a mission, flying");
    v.try_set_mode(Mode::Auto).expect("AUTO with a position");

    let start = plant.time();
    let mut events: Vec<(f64, Vector3<f64>, AutoEvent)> = Vec::new();
    let mut leg: Option<usize> = None;
    let (mut xt_sq, mut xt_n, mut xt_max) = (0.0, 0usize, 0.0f64);
    let mut per_leg = [(0.0f64, 0usize, 0.0f64); 5];
    let mut alt_err_max = 0.0f64;
    while v.is_armed() && plant.time() < start + 200.0 {
        for e in auto.step(now(&plant), &mut v, &items) {
            if let AutoEvent::Current(seq) = e {
                leg = (2..=5).contains(&seq).then_some(usize::from(seq) - 1);
            }
            if let AutoEvent::Reached(6) = e {
                leg = None;
            }
            events.push((plant.time(), truth(&plant), e));
        }
        step_vehicle(&mut v, &mut plant);
        if let Some(k) = leg {
            // Distance from the leg's line, corner k-1 → corner k.
            let (a, b) = (corners[k - 1], corners[k]);
            let dir = (b - a).normalize();
            let rel = truth(&plant).xy() - a;
            let xt = dir.x * rel.y - dir.y * rel.x;
            xt_sq += xt * xt;
            xt_n += 1;
            xt_max = xt_max.max(xt.abs());
            per_leg[k].0 += xt * xt;
            per_leg[k].1 += 1;
            per_leg[k].2 = per_leg[k].2.max(xt.abs());
            alt_err_max = alt_err_max.max((-truth(&plant).z - 10.0).abs());
        }
    }
    // The step that sees the disarm ends the mission.
    for e in auto.step(now(&plant), &mut v, &items) {
        events.push((plant.time(), truth(&plant), e));
    }
    let at = |want: &AutoEvent| {
        events
            .iter()
            .find(|(_, _, e)| e == want)
            .map(|(t, p, _)| (*t, *p))
            .unwrap_or_else(|| {
                panic!(
                    "no {want:?} in {:?}",
                    events.iter().map(|e| &e.2).collect::<Vec<_>>()
                )
            })
    };
    let reached: Vec<u16> = events
        .iter()
        .filter_map(|(_, _, e)| match e {
            AutoEvent::Reached(s) => Some(*s),
            _ => None,
        })
        .collect();
    assert_eq!(reached, vec![1, 2, 3, 4, 5, 6], "every nav item, in order");
    let radius = v.params().get(Id::WpnavRadius) * 0.01;
    for seq in 2..=5u16 {
        let (_, p) = at(&AutoEvent::Reached(seq));
        let miss = (p.xy() - corners[usize::from(seq) - 1]).norm();
        eprintln!("waypoint {seq}: truth {miss:.2} m from it when reached");
        assert!(miss <= radius, "waypoint {seq} reached {miss} m away");
    }
    let rms = (xt_sq / xt_n as f64).sqrt();
    for (k, (sq, n, max)) in per_leg.iter().enumerate().skip(1) {
        eprintln!(
            "leg {k}: cross-track {:.2} m RMS, {max:.2} max",
            (sq / *n as f64).sqrt()
        );
    }
    if verbose {
        for (t, p, e) in &events {
            eprintln!("{t:7.2} {:6.1} {:6.1} {e:?}", p.x, p.y);
        }
    }
    let (t0, _) = at(&AutoEvent::Current(2));
    let (t1, _) = at(&AutoEvent::Reached(5));
    let flown = t1 - t0;
    let p = v.params();
    let (speed, accel, jerk) = (
        p.get(Id::WpnavSpeed) * 0.01,
        p.get(Id::WpnavAccel) * 0.01,
        p.get(Id::PscJerkXy),
    );
    let predicted = 4.0 * leg_time(50.0, speed, accel, jerk);
    let cruise_only = 200.0 / speed;
    let landed = (truth(&plant).xy() - corners[0]).norm();
    eprintln!(
        "square: cross-track {rms:.2} m RMS ({xt_max:.2} max), height error {alt_err_max:.2} m max, \
         mission time {flown:.1} s vs {predicted:.1} s predicted ({:+.1} %; distance/WPNAV_SPEED \
         alone {cruise_only:.1} s); RTL landed {landed:.2} m from home",
        (flown / predicted - 1.0) * 100.0
    );
    assert!(rms <= 1.0, "cross-track {rms} m RMS");
    assert!(!v.is_armed(), "RTL did not land and disarm");
    assert!(landed <= 2.5, "landed {landed} m from home");
    assert!(events.iter().any(|(_, _, e)| *e == AutoEvent::Finished));
    (flown, predicted)
}
