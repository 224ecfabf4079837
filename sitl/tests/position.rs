//! The position controller flown closed-loop: the sitl `Plant` and the autopilot
//! stepped together at 400 Hz in process, on the vehicle's own sensors (IMU, baro, compass and
//! GPS noise on; EST_TRUTH 0), judged against the plant's truth.
//!
//! The bounds of LOITER, GUIDED and RTL through the MAVLink services and at the core's API are
//! asserted here; the shipped scenarios `loiter-wind`, `rtl-100m` and `square-mission` hold
//! the position bounds through `[expect.position]`.
// MAV_FRAME_GLOBAL_INT is deprecated for MAV_FRAME_GLOBAL, but DroneKit's simple_goto and
// MAVProxy still send it.
#![allow(deprecated)]

mod common;

use autopilot_core::mav::Services;
use autopilot_core::mav::frame;
use autopilot_core::nav::GeoPoint;
use autopilot_core::{Micros, Mode, Params, PilotInput, Vehicle};
use mavlink::dialects::ardupilotmega::*;
use nalgebra::Vector3;
use sitl::environment::{Turbulence, WindConfig};
use sitl::{Airframe, InitialState, Plant, PlantOptions};

const RATE_HZ: f64 = 400.0;

fn now(p: &Plant) -> Micros {
    Micros((p.time() * 1e6).round() as u64)
}

/// Where the plant's truth is on Earth (its NED frame is anchored at CMAC).
fn truth_point(p: &Plant) -> GeoPoint {
    GeoPoint::CMAC.offset(&p.state().position)
}

fn airborne(wind: WindConfig, seed: u64) -> Plant {
    let options = PlantOptions {
        initial: InitialState {
            position_ned: [0.0, 0.0, -10.0],
            motors_at_hover: true,
            ..InitialState::default()
        },
        wind,
        ..PlantOptions::default()
    };
    Plant::new(&Airframe::default_quad(), options, seed).expect("valid options")
}

/// A vehicle armed in the air over `plant` in ALT_HOLD at mid stick (no position yet: the
/// GPS is in its cold start).
fn hovering(plant: &mut Plant) -> Vehicle {
    let mut v = Vehicle::new(Params::default());
    v.set_mode(Mode::AltHold);
    step_vehicle(&mut v, plant);
    v.arm_airborne();
    v.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    v
}

fn step_vehicle(v: &mut Vehicle, p: &mut Plant) {
    let out = v.step(now(p), &sitl::scenario::runner::sensor_inputs(p));
    p.step(&out.pwm_us, 1.0 / RATE_HZ);
}

/// CPU time used by the calling thread, s (as `sitl bench` measures its real-time factor).
fn thread_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime");
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// LOITER 60 s in an 8 m/s wind with moderate turbulence: (RMS, max) horizontal deviation of
/// the truth from the loiter point, m, and the simulated seconds per CPU second of the 60 s
/// (plant, sensors, navigation filter and position controller in process).
/// With `loiter` false the same flight stays in ALT_HOLD (no position controller): the cost
/// baseline.
fn loiter_in_wind(seed: u64, loiter: bool) -> (f64, f64, f64) {
    let wind = WindConfig {
        speed: 8.0,
        from_deg: 270.0,
        gusts: vec![],
        turbulence: Turbulence::Moderate,
    };
    let mut plant = airborne(wind, seed);
    let mut v = hovering(&mut plant);
    // Disarmed-only modes aside, LOITER is refused until the filter has a position.
    assert!(
        v.try_set_mode(Mode::Loiter).is_err(),
        "LOITER without a position"
    );
    // The GPS's cold start and the filter's convergence (as the estimator bounds' test).
    while plant.time() < 20.0 {
        step_vehicle(&mut v, &mut plant);
        if loiter && v.mode() != Mode::Loiter && v.position_ok() && plant.time() > 12.0 {
            v.try_set_mode(Mode::Loiter)
                .expect("LOITER with a position");
        }
    }
    if !loiter {
        let cpu = thread_cpu_seconds();
        for _ in 0..(75.0 * RATE_HZ) as usize {
            step_vehicle(&mut v, &mut plant);
        }
        return (f64::NAN, f64::NAN, 75.0 / (thread_cpu_seconds() - cpu));
    }
    assert_eq!(v.mode(), Mode::Loiter);
    // Entered drifting with the wind: braked, then settled on the integrator.
    for _ in 0..(15.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
    }
    let origin = v.nav().origin().expect("an origin");
    let target = v.status().position_target.expect("a loiter point");
    let point = origin.offset(&target);
    let mut dev = Vec::new();
    let cpu = thread_cpu_seconds();
    for _ in 0..(60.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
        assert_eq!(
            v.status().position_target,
            Some(target),
            "the loiter point held still"
        );
        dev.push(truth_point(&plant).ned_from(&point).xy().norm());
    }
    let rms = (dev.iter().map(|e| e * e).sum::<f64>() / dev.len() as f64).sqrt();
    let max = dev.iter().copied().fold(0.0, f64::max);
    (rms, max, 60.0 / (thread_cpu_seconds() - cpu))
}

#[test]
fn loiter_holds_its_point_in_an_8_m_s_wind_with_moderate_turbulence() {
    let (rms, max, speed) = loiter_in_wind(5, true);
    let (_, _, alt_hold) = loiter_in_wind(5, false);
    eprintln!(
        "LOITER in 8 m/s wind, moderate turbulence: deviation RMS {rms:.3} m, max {max:.3} m; \
         {speed:.0}x real time per CPU second (ALT_HOLD, same flight: {alt_hold:.0}x)"
    );
    assert!(rms <= 1.0, "RMS {rms} m");
    assert!(max <= 2.5, "max {max} m");
    // The cost is a benchmark's figure (`sitl bench`, its `loiter` row), not asserted here.
}

fn services() -> Services {
    services_with(Params::default())
}

fn services_with(params: Params) -> Services {
    common::services_one_gcs(params)
}

use common::{command_long as command, send_gcs as send};

/// Steps services and plant once; returns the STATUSTEXTs and COMMAND_ACKs sent.
fn step_services(s: &mut Services, plant: &mut Plant) -> Vec<MavMessage> {
    let t = now(plant);
    let out = s.step(t, &sitl::scenario::runner::sensor_inputs(plant), None);
    let mut seen = Vec::new();
    for o in s.poll(t) {
        let mut f = frame::Framer::default();
        f.push(&o.bytes);
        while let Some(fr) = f.next_frame() {
            if let Ok(m @ (MavMessage::STATUSTEXT(_) | MavMessage::COMMAND_ACK(_))) =
                mavlink::Message::parse(fr.version, fr.msgid, &fr.payload)
            {
                seen.push(m);
            }
        }
    }
    plant.step(&out.pwm_us, 1.0 / RATE_HZ);
    seen
}

fn texts(seen: &[MavMessage]) -> Vec<String> {
    seen.iter()
        .filter_map(|m| match m {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap_or("").to_owned()),
            _ => None,
        })
        .collect()
}

/// Flown over MAVLink as `simple_goto` does: GUIDED, then SET_POSITION_TARGET_GLOBAL_INT 20 m
/// away (relative altitude, position only). The vehicle gets within 1.5 m of it and stays.
#[test]
fn guided_flies_to_a_global_position_target_20_m_away_and_holds_it() {
    let mut plant = airborne(WindConfig::default(), 3);
    let mut s = services();
    command(&mut s, now(&plant), MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 20.0);
    command(
        &mut s,
        now(&plant),
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        1.0,
        21196.0,
    );
    assert!(s.vehicle().is_armed());
    // Armed without a position: GUIDED is refused, and says why.
    let t = now(&plant);
    command(&mut s, t, MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0);
    let seen = step_services(&mut s, &mut plant);
    assert_eq!(s.vehicle().mode(), Mode::GuidedNoGps);
    assert!(
        texts(&seen)
            .iter()
            .any(|t| t == "Mode change to GUIDED failed: requires position"),
        "{:?}",
        texts(&seen)
    );
    while plant.time() < 20.0 {
        step_services(&mut s, &mut plant);
    }
    assert!(s.vehicle().position_ok());
    command(&mut s, now(&plant), MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0);
    assert_eq!(s.vehicle().mode(), Mode::Guided);
    // GUIDED with no target stops (from the drift of GUIDED_NOGPS) and holds where it
    // stopped (before, it drifted on).
    let entry_speed = plant.state().velocity.xy().norm();
    for _ in 0..(5.0 * RATE_HZ) as usize {
        step_services(&mut s, &mut plant);
    }
    let held = truth_point(&plant);
    for _ in 0..(5.0 * RATE_HZ) as usize {
        step_services(&mut s, &mut plant);
    }
    let drift = truth_point(&plant).ned_from(&held).xy().norm();
    eprintln!(
        "GUIDED without a target: entered at {entry_speed:.2} m/s, then moved {drift:.3} m in 5 s"
    );
    assert!(drift < 1.0, "GUIDED without a target drifted {drift} m");
    // 12 m north, 16 m east of where the filter says it is, at its altitude (AMSL: this
    // airborne start has no home).
    let here = s.vehicle().nav().location().expect("a location");
    let goal = here.offset(&Vector3::new(12.0, 16.0, 0.0));
    let (lat, lon, _) = goal.to_mavlink();
    let h0 = -plant.state().position[2];
    let mask = PositionTargetTypemask::from_bits_truncate(0b0000_1111_1111_1000);
    let target = MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        lat_int: lat,
        lon_int: lon,
        alt: goal.altitude_m as f32,
        type_mask: mask,
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
        ..Default::default()
    });
    let sent_at = plant.time();
    send(&mut s, now(&plant), target);
    let mut arrived = None;
    let (mut truth_after, mut worst_est) = (Vec::new(), 0.0f64);
    while plant.time() < sent_at + 25.0 {
        step_services(&mut s, &mut plant);
        let off = truth_point(&plant).ned_from(&goal).xy().norm();
        if arrived.is_none() && off <= 1.5 {
            arrived = Some(plant.time() - sent_at);
        }
        if arrived.is_some() {
            truth_after.push(off);
            let est = s
                .vehicle()
                .nav()
                .location()
                .unwrap()
                .ned_from(&goal)
                .xy()
                .norm();
            worst_est = worst_est.max(est);
        }
    }
    let arrived = arrived.expect("reached within 1.5 m");
    let height = -plant.state().position[2];
    let rms = (truth_after.iter().map(|e| e * e).sum::<f64>() / truth_after.len() as f64).sqrt();
    let worst = truth_after.iter().copied().fold(0.0, f64::max);
    eprintln!(
        "GUIDED 20 m: within 1.5 m after {arrived:.2} s; then truth RMS {rms:.3} m, max {worst:.3} m; \
         the estimate within {worst_est:.3} m of the target; height {height:.2} m"
    );
    assert!(arrived < 15.0, "took {arrived} s");
    // Held: the controller keeps the estimate on the target; the truth is that plus the
    // filter's own horizontal error (GPS walk, ≤ 1.5 m p95 by the estimator bounds).
    assert!(
        worst_est <= 0.5,
        "the estimate strayed {worst_est} m from the target"
    );
    assert!(rms <= 1.5, "truth RMS {rms} m after arriving");
    assert!((height - h0).abs() < 1.0, "height {height}, was {h0}");
    // A NaN target is refused aloud, the last one kept.
    let nan = MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        lat_int: lat,
        lon_int: lon,
        alt: f32::NAN,
        type_mask: mask,
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_INT,
        ..Default::default()
    });
    send(&mut s, now(&plant), nan);
    let seen = step_services(&mut s, &mut plant);
    assert!(
        texts(&seen)
            .iter()
            .any(|t| t.starts_with("Position target refused")),
        "{:?}",
        texts(&seen)
    );
    for _ in 0..(3.0 * RATE_HZ) as usize {
        step_services(&mut s, &mut plant);
    }
    let off = truth_point(&plant).ned_from(&goal).xy().norm();
    assert!(off <= 1.5, "moved {off} m after a refused target");
    // CONDITION_YAW to 90° at 30°/s turns it there in place; DO_CHANGE_SPEED with NaN is DENIED.
    let acks = |seen: &[MavMessage]| -> Vec<(MavCmd, MavResult)> {
        seen.iter()
            .filter_map(|m| match m {
                MavMessage::COMMAND_ACK(a) => Some((a.command, a.result)),
                _ => None,
            })
            .collect()
    };
    command(
        &mut s,
        now(&plant),
        MavCmd::MAV_CMD_CONDITION_YAW,
        90.0,
        30.0,
    );
    command(
        &mut s,
        now(&plant),
        MavCmd::MAV_CMD_DO_CHANGE_SPEED,
        1.0,
        f32::NAN,
    );
    let seen = step_services(&mut s, &mut plant);
    assert_eq!(
        acks(&seen),
        [
            (
                MavCmd::MAV_CMD_CONDITION_YAW,
                MavResult::MAV_RESULT_ACCEPTED
            ),
            (
                MavCmd::MAV_CMD_DO_CHANGE_SPEED,
                MavResult::MAV_RESULT_DENIED
            )
        ]
    );
    for _ in 0..(6.0 * RATE_HZ) as usize {
        step_services(&mut s, &mut plant);
    }
    let yaw = plant.state().unit_attitude().euler_angles().2.to_degrees();
    let off = truth_point(&plant).ned_from(&goal).xy().norm();
    eprintln!("CONDITION_YAW 90: heading {yaw:.1}°, {off:.2} m from the target");
    assert!((yaw - 90.0).abs() < 5.0, "heading {yaw}°");
    assert!(off <= 1.5, "moved {off} m while turning");
}

/// RTL from 30 m away in calm air: climbs to RTL_ALT (15 m), flies home at WPNAV_SPEED,
/// descends, lands within 2.5 m of home and disarms.
#[test]
fn rtl_from_30_m_away_lands_near_home_and_disarms() {
    let mut plant = airborne(WindConfig::default(), 7);
    let mut v = hovering(&mut plant);
    assert!(
        v.try_set_mode(Mode::Rtl).is_err(),
        "RTL needs a position and home"
    );
    while plant.time() < 15.0 {
        step_vehicle(&mut v, &mut plant);
    }
    v.try_set_mode(Mode::Loiter)
        .expect("LOITER with a position");
    // Home: the ground under the plant's start (CMAC), in the filter's frame.
    let origin = v.nav().origin().expect("an origin");
    assert!(v.set_home_ned(GeoPoint::CMAC.ned_from(&origin)));
    // Full forward stick for 4 s at heading ~0: some 30-40 m north.
    v.set_pilot_input(PilotInput {
        pitch: -1.0,
        throttle: 0.5,
        ..PilotInput::default()
    });
    for _ in 0..(4.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
    }
    v.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    for _ in 0..(5.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
    }
    let away = truth_point(&plant).ned_from(&GeoPoint::CMAC).xy().norm();
    assert!(away > 20.0, "only {away} m away");
    v.try_set_mode(Mode::Rtl)
        .expect("RTL with a position and home");
    let start = plant.time();
    let mut peak: f64 = 0.0;
    while v.is_armed() && plant.time() < start + 90.0 {
        step_vehicle(&mut v, &mut plant);
        peak = peak.max(-plant.state().position[2]);
    }
    let landed = truth_point(&plant).ned_from(&GeoPoint::CMAC).xy().norm();
    let took = plant.time() - start;
    eprintln!(
        "RTL from {away:.1} m: peak {peak:.2} m, landed {landed:.2} m from home after {took:.1} s"
    );
    assert!(!v.is_armed(), "still armed after {took} s");
    assert!(landed <= 2.5, "landed {landed} m from home");
    assert!(
        (peak - 15.0).abs() < 1.0,
        "climbed to {peak} m (RTL_ALT 15 m)"
    );
}

/// LOITER at full forward stick (12 m/s), then BRAKE: stopped within 5 s (4.5 m/s² takes 2.7 s)
/// and held there; then POSHOLD
/// with the stick forward leans and flies, and on release brakes and holds.
#[test]
fn brake_stops_a_vehicle_flying_at_speed_and_poshold_holds_on_release() {
    let mut plant = airborne(WindConfig::default(), 9);
    let mut v = hovering(&mut plant);
    while plant.time() < 15.0 {
        step_vehicle(&mut v, &mut plant);
    }
    v.try_set_mode(Mode::Loiter)
        .expect("LOITER with a position");
    let forward = PilotInput {
        pitch: -1.0,
        throttle: 0.5,
        ..PilotInput::default()
    };
    v.set_pilot_input(forward);
    for _ in 0..(5.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
    }
    let speed = plant.state().velocity.xy().norm();
    assert!(speed > 8.0, "only {speed} m/s at full stick");
    v.try_set_mode(Mode::Brake).expect("BRAKE with a position");
    for _ in 0..(5.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
    }
    let stopped = plant.state().velocity.xy().norm();
    let at = truth_point(&plant);
    for _ in 0..(5.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
    }
    let moved = truth_point(&plant).ned_from(&at).xy().norm();
    eprintln!(
        "BRAKE from {speed:.1} m/s: {stopped:.2} m/s after 5 s, then moved {moved:.2} m in 5 s"
    );
    assert!(stopped < 0.5, "{stopped} m/s 5 s into BRAKE");
    assert!(moved < 1.0, "moved {moved} m while braked");
    // POSHOLD: the stick leans the vehicle (it flies off), released it brakes and holds.
    v.try_set_mode(Mode::PosHold)
        .expect("POSHOLD with a position");
    v.set_pilot_input(forward);
    for _ in 0..(2.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
    }
    let flying = plant.state().velocity.xy().norm();
    v.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    for _ in 0..(8.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
    }
    let at = truth_point(&plant);
    for _ in 0..(5.0 * RATE_HZ) as usize {
        step_vehicle(&mut v, &mut plant);
    }
    let moved = truth_point(&plant).ned_from(&at).xy().norm();
    eprintln!("POSHOLD: {flying:.1} m/s on the stick; released, then moved {moved:.2} m in 5 s");
    assert!(flying > 3.0, "POSHOLD's stick flew only {flying} m/s");
    assert!(moved < 1.0, "POSHOLD moved {moved} m after the release");
}

/// The GCS failsafe comes home, as ArduCopter's with FS_GCS_ENABLE 1: the GCS's heartbeats
/// stop while the vehicle holds in GUIDED with a position and a home, and FS_GCS_TIMEOUT later
/// it is in RTL, announced (without a position it lands: `autopilot-core/tests/mav_services.rs`).
#[test]
fn a_lost_gcs_brings_a_vehicle_with_a_position_home() {
    let mut plant = airborne(WindConfig::default(), 11);
    let mut params = Params::default();
    params.set("FS_GCS_ENABLE", 1.0).unwrap();
    let mut s = services_with(params);
    let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    });
    command(&mut s, now(&plant), MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 20.0);
    command(
        &mut s,
        now(&plant),
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        1.0,
        21196.0,
    );
    assert!(s.vehicle().is_armed());
    let mut k = 0usize;
    let mut fly = |s: &mut Services, plant: &mut Plant, seconds: f64, beat: bool| {
        let mut seen = Vec::new();
        for _ in 0..(seconds * RATE_HZ) as usize {
            if beat && k.is_multiple_of(RATE_HZ as usize) {
                send(s, now(plant), heartbeat.clone());
            }
            k += 1;
            seen.extend(step_services(s, plant));
        }
        seen
    };
    fly(&mut s, &mut plant, 20.0, true);
    assert!(s.vehicle().position_ok());
    command(&mut s, now(&plant), MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0);
    assert_eq!(s.vehicle().mode(), Mode::Guided);
    fly(&mut s, &mut plant, 2.0, true);
    let seen = fly(&mut s, &mut plant, 6.0, false);
    let texts = texts(&seen);
    assert!(
        texts.iter().any(|t| t == "Failsafe: GCS lost, RTL"),
        "{texts:?}"
    );
    assert_eq!(s.vehicle().mode(), Mode::Rtl);
}
