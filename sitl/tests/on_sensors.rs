//! The vehicle flies on its own sensors: the plant's truth handed to the core is deliberately
//! wrong (position, velocity and attitude offset, as a physics link with broken truth keys
//! would send them) while the sensor samples stay right, and the flight is the same.
//!
//! In process: the sitl `Plant` and the autopilot `Vehicle` stepped together at 400 Hz, with
//! the scenario runner's `sensor_inputs` (every sensor the plant has, GPS included).

mod common;

use autopilot_core::nav::GeoPoint;
use autopilot_core::{
    AttitudeTarget, Micros, Mode, Params, PilotInput, SensorInputs, Truth, Vehicle,
};
use nalgebra::{UnitQuaternion, Vector3};
use sitl::{Airframe, InitialState, Plant, PlantOptions};

const RATE_HZ: f64 = 400.0;

/// What the core is told about the truth.
#[derive(Clone, Copy, PartialEq)]
enum TruthKeys {
    Right,
    /// Position, velocity and attitude offset: flying on any of them would show.
    Wrong,
}

fn corrupt(t: Truth) -> Truth {
    Truth {
        attitude: UnitQuaternion::from_euler_angles(0.4, -0.3, 1.2) * t.attitude,
        rates: t.rates + Vector3::new(0.5, -0.5, 0.2),
        position_ned: t.position_ned + Vector3::new(120.0, -80.0, -25.0),
        velocity_ned: t.velocity_ned + Vector3::new(3.0, -2.0, 1.5),
    }
}

struct Rig {
    plant: Plant,
    vehicle: Vehicle,
    keys: TruthKeys,
    pwm: Vec<[u64; 4]>,
}

impl Rig {
    fn new(initial: InitialState, mode: Mode, keys: TruthKeys) -> Rig {
        let options = PlantOptions {
            initial,
            ..PlantOptions::default()
        };
        let plant = Plant::new(&Airframe::default_quad(), options, 11).expect("valid options");
        // EST_TRUTH is 0 by default: the point of these tests.
        let mut vehicle = Vehicle::new(Params::default());
        vehicle.set_mode(mode);
        Rig {
            plant,
            vehicle,
            keys,
            pwm: Vec::new(),
        }
    }

    fn now(&self) -> Micros {
        Micros((self.plant.time() * 1e6).round() as u64)
    }

    fn sensors(&self) -> SensorInputs {
        let mut s = sitl::scenario::runner::sensor_inputs(&self.plant);
        if self.keys == TruthKeys::Wrong {
            s.truth = s.truth.map(corrupt);
        }
        s
    }

    fn step(&mut self) {
        let now = self.now();
        let out = self.vehicle.step(now, &self.sensors());
        self.pwm.push(out.pwm_us.map(f64::to_bits));
        self.plant.step(&out.pwm_us, 1.0 / RATE_HZ);
    }

    fn height(&self) -> f64 {
        -self.plant.state().position[2]
    }

    fn tilt_deg(&self) -> f64 {
        let up = self.plant.state().unit_attitude() * Vector3::z();
        up.z.clamp(-1.0, 1.0).acos().to_degrees()
    }
}

/// 30 s of ALT_HOLD at mid stick from a 10 m hover; (worst height error, m; motors).
fn alt_hold(keys: TruthKeys) -> (f64, Vec<[u64; 4]>) {
    let initial = InitialState {
        position_ned: [0.0, 0.0, -10.0],
        motors_at_hover: true,
        ..InitialState::default()
    };
    let mut rig = Rig::new(initial, Mode::AltHold, keys);
    rig.step();
    rig.vehicle.arm(false).expect("ALT_HOLD arms without a GPS");
    rig.vehicle.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    let h0 = rig.height();
    let mut worst: f64 = 0.0;
    for _ in 0..(30.0 * RATE_HZ) as usize {
        rig.step();
        worst = worst.max((rig.height() - h0).abs());
        assert!(rig.tilt_deg() < 10.0, "leaning {}°", rig.tilt_deg());
    }
    (worst, rig.pwm)
}

#[test]
fn alt_hold_holds_its_height_on_sensors_whatever_the_truth_keys_say() {
    let (worst, wrong) = alt_hold(TruthKeys::Wrong);
    eprintln!("ALT_HOLD on sensors, wrong truth: worst height error {worst:.3} m");
    assert!(worst <= 0.5, "height strayed {worst} m");
    let (_, right) = alt_hold(TruthKeys::Right);
    assert!(right == wrong, "the truth keys changed the motors");
}

/// GUIDED from the ground: wait for the GPS position, arm through the pre-arm checks, climb to
/// 5 m on the estimated height (level, climb-rate thrust: full climb, easing off over the last
/// 2 m, 0.5 holding at the target), hover; (true height over the last 4 s, mean, m; motors).
/// The mean: this climb law hunts ±0.8 m about the target with a period of some 8 s, so one
/// instant's height says more about the phase than about reaching the target.
fn guided_takeoff(keys: TruthKeys) -> (f64, Vec<[u64; 4]>) {
    let mut rig = Rig::new(InitialState::default(), Mode::Guided, keys);
    let mut waited = 0.0;
    loop {
        rig.step();
        if rig.vehicle.arm(false).is_ok() {
            break;
        }
        waited += 1.0 / RATE_HZ;
        assert!(waited < 60.0, "no position to arm on after 60 s");
    }
    eprintln!("GUIDED armed after {waited:.2} s of GPS cold start");
    let target = 5.0;
    let steps = (20.0 * RATE_HZ) as usize;
    let mut tail = Vec::new();
    for k in 0..steps {
        let now = rig.now();
        let height = rig.vehicle.nav().solution().height();
        let yaw = rig.vehicle.nav().solution().attitude.euler_angles().2;
        rig.vehicle.set_attitude_target(
            now,
            AttitudeTarget {
                attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
                body_rates: None,
                thrust: 0.5 + 0.5 * ((target - height) / 2.0).clamp(-1.0, 1.0),
            },
        );
        rig.step();
        if k >= steps - (4.0 * RATE_HZ) as usize {
            tail.push(rig.height());
        }
    }
    (tail.iter().sum::<f64>() / tail.len() as f64, rig.pwm)
}

#[test]
fn guided_takeoff_reaches_its_target_on_sensors_whatever_the_truth_keys_say() {
    let (height, wrong) = guided_takeoff(TruthKeys::Wrong);
    eprintln!("GUIDED take-off to 5 m on sensors, wrong truth: {height:.3} m (last 4 s)");
    assert!((height - 5.0).abs() <= 0.5, "ended at {height} m");
    let (_, right) = guided_takeoff(TruthKeys::Right);
    assert!(right == wrong, "the truth keys changed the motors");
}

/// The estimator bounds (docs/design.md §7), flown: ALT_HOLD at mid stick in 8 m/s wind with moderate
/// turbulence, noisy IMU and GPS; 20 s to get the fix and converge from an airborne start,
/// then 60 s measured against the plant's truth.
#[test]
fn in_wind_and_turbulence_the_estimate_stays_within_the_issue_bounds() {
    let plant = sitl::throughput::hover_in_wind(5).expect("valid options");
    let mut vehicle = Vehicle::new(Params::default());
    vehicle.set_mode(Mode::AltHold);
    let mut rig = Rig {
        plant,
        vehicle,
        keys: TruthKeys::Right,
        pwm: Vec::new(),
    };
    rig.step();
    rig.vehicle.arm(false).expect("ALT_HOLD arms");
    rig.vehicle.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    let home = GeoPoint::CMAC;
    let h0 = rig.height();
    for _ in 0..(20.0 * RATE_HZ) as usize {
        rig.step();
    }
    let (mut att, mut hgt, mut vel, mut pos) = (vec![], vec![], vec![], vec![]);
    for _ in 0..(60.0 * RATE_HZ) as usize {
        rig.step();
        let nav = rig.vehicle.nav();
        let s = nav.solution();
        let st = rig.plant.state();
        att.push(s.attitude.angle_to(&st.unit_attitude()).to_degrees());
        hgt.push(s.height() - (rig.height() - h0));
        vel.push((s.velocity_ned - st.velocity).norm());
        let truth = home.offset(&st.position);
        pos.push(
            nav.location()
                .expect("an origin")
                .ned_from(&truth)
                .xy()
                .norm(),
        );
    }
    let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
    pos.sort_by(f64::total_cmp);
    let p95 = pos[pos.len() * 95 / 100];
    eprintln!(
        "estimator in wind: attitude RMS {:.3}°, height RMS {:.3} m, velocity RMS {:.3} m/s, horizontal position p95 {p95:.3} m",
        rms(&att),
        rms(&hgt),
        rms(&vel)
    );
    assert!(rms(&att) <= 0.5, "attitude RMS {}", rms(&att));
    assert!(rms(&hgt) <= 0.3, "height RMS {}", rms(&hgt));
    assert!(rms(&vel) <= 0.2, "velocity RMS {}", rms(&vel));
    assert!(p95 <= 1.5, "position p95 {p95}");
}

/// A GPS loss: GUIDED at 10 m over MAVLink (the real services, in process), the
/// receiver silent for 10 s. The filter drops its position, the EKF failsafe (FS_EKF_ACTION 1)
/// switches to LAND, and the vehicle descends level: never over 10° of lean, never climbing.
/// An airborne start in GUIDED_NOGPS (no EKF failsafe outside a position mode) waits for the
/// fix and the filter's convergence, then switches to GUIDED.
#[test]
fn a_10_s_gps_loss_in_guided_hover_lands_level() {
    use autopilot_core::mav::Services;
    use autopilot_core::mav::frame;
    use mavlink::dialects::ardupilotmega::*;
    use sitl::faults::Fault;
    use sitl::sensors::{SensorFailure, SensorId};

    let loss_at = 25.0;
    let options = PlantOptions {
        initial: InitialState {
            position_ned: [0.0, 0.0, -10.0],
            motors_at_hover: true,
            ..InitialState::default()
        },
        faults: vec![Fault::Sensor {
            sensor: SensorId::Gps,
            failure: SensorFailure::Silent,
            at_s: loss_at,
            until_s: Some(loss_at + 10.0),
        }],
        ..PlantOptions::default()
    };
    let mut plant = Plant::new(&Airframe::default_quad(), options, 3).expect("valid options");
    let mut s = common::services_one_gcs(Params::default());
    let now = |p: &Plant| Micros((p.time() * 1e6).round() as u64);
    let (send, command) = (common::send_gcs, common::command_long);
    let mut texts = Vec::new();
    let step = |s: &mut Services, plant: &mut Plant, texts: &mut Vec<String>| {
        let t = now(plant);
        let out = s.step(t, &sitl::scenario::runner::sensor_inputs(plant), None);
        for o in s.poll(t) {
            let mut f = frame::Framer::default();
            f.push(&o.bytes);
            while let Some(fr) = f.next_frame() {
                if let Ok(MavMessage::STATUSTEXT(st)) =
                    mavlink::Message::parse(fr.version, fr.msgid, &fr.payload)
                {
                    texts.push(st.text.to_str().unwrap_or("").to_owned());
                }
            }
        }
        plant.step(&out.pwm_us, 1.0 / RATE_HZ);
    };
    command(&mut s, now(&plant), MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 20.0);
    // Forced: an airborne start was armed long before.
    command(
        &mut s,
        now(&plant),
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        1.0,
        21196.0,
    );
    assert!(s.vehicle().is_armed());
    let yaw = s.vehicle().nav().solution().attitude.euler_angles().2;
    let q = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    let q = [q.w, q.i, q.j, q.k].map(|c| c as f32);
    let mut guided = false;
    let (mut max_tilt, mut peak, mut failsafe_at) = (0.0f64, 0.0f64, None);
    while plant.time() < loss_at + 12.0 {
        let t = now(&plant);
        if !guided && plant.time() >= loss_at - 5.0 {
            assert!(
                s.vehicle().nav().solution().flags.pos_horiz_abs,
                "{texts:?}"
            );
            command(&mut s, t, MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 4.0);
            assert_eq!(s.vehicle().mode(), Mode::Guided);
            guided = true;
        }
        // Level, holding height (thrust 0.5), as a GCS script flies GUIDED: 20 Hz targets.
        let thrust = 0.5;
        if ((plant.time() * RATE_HZ).round() as u64).is_multiple_of(20) {
            let msg = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
                q,
                type_mask: AttitudeTargetTypemask::from_bits_truncate(7),
                thrust,
                target_system: 1,
                target_component: 1,
                ..Default::default()
            });
            send(&mut s, t, msg);
        }
        step(&mut s, &mut plant, &mut texts);
        let height = -plant.state().position[2];
        if plant.time() > loss_at {
            let up = plant.state().unit_attitude() * Vector3::z();
            max_tilt = max_tilt.max(up.z.clamp(-1.0, 1.0).acos().to_degrees());
            peak = peak.max(height);
            if failsafe_at.is_none() && s.vehicle().mode() == Mode::Land {
                failsafe_at = Some(plant.time() - loss_at);
            }
        } else {
            peak = height;
        }
    }
    let after = failsafe_at.expect("the EKF failsafe switched to LAND");
    eprintln!("GPS loss: LAND after {after:.2} s, worst lean {max_tilt:.2}°, peak {peak:.2} m");
    assert!(after < 5.0, "failsafe {after} s after the loss");
    assert!(max_tilt < 10.0, "leaned {max_tilt}°");
    assert!(peak < 10.6, "climbed to {peak} m");
    assert!(
        texts
            .iter()
            .any(|t| t == "EKF Failsafe: changed to LAND mode"),
        "{texts:?}"
    );
    assert!(-plant.state().position[2] < 9.0, "descending");
}

/// A GPS glitch: the plant's GPS jumps 50 m north for 5 s in an ALT_HOLD hover. The
/// filter refuses it (flagged, counted), its position moves by less than 3 m, and it takes the
/// GPS back when the glitch ends.
#[test]
fn a_50_m_gps_glitch_for_5_s_moves_the_estimate_less_than_3_m() {
    use sitl::faults::Fault;
    let glitch_at = 25.0;
    let options = PlantOptions {
        initial: InitialState {
            position_ned: [0.0, 0.0, -10.0],
            motors_at_hover: true,
            ..InitialState::default()
        },
        faults: vec![Fault::GpsGlitch {
            metres: 50.0,
            at_s: glitch_at,
            until_s: Some(glitch_at + 5.0),
        }],
        ..PlantOptions::default()
    };
    let plant = Plant::new(&Airframe::default_quad(), options, 9).expect("valid options");
    let mut vehicle = Vehicle::new(Params::default());
    vehicle.set_mode(Mode::AltHold);
    let mut rig = Rig {
        plant,
        vehicle,
        keys: TruthKeys::Right,
        pwm: Vec::new(),
    };
    rig.step();
    rig.vehicle.arm(false).expect("ALT_HOLD arms");
    rig.vehicle.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    let error = |rig: &Rig| {
        let truth = GeoPoint::CMAC.offset(&rig.plant.state().position);
        let est = rig.vehicle.nav().location().expect("an origin");
        est.ned_from(&truth).xy().norm()
    };
    while rig.plant.time() < glitch_at {
        rig.step();
    }
    let before = error(&rig);
    let rejected = rig.vehicle.nav().counts().gps_rejected;
    let (mut worst, mut flagged) = (0.0f64, false);
    while rig.plant.time() < glitch_at + 8.0 {
        rig.step();
        worst = worst.max(error(&rig));
        flagged |= rig.vehicle.nav().solution().flags.gps_glitching;
    }
    eprintln!(
        "50 m glitch: position error {before:.2} m before, worst {worst:.2} m, after {:.2} m",
        error(&rig)
    );
    assert!(worst - before <= 3.0, "moved {} m", worst - before);
    assert!(flagged, "flagged as a glitch");
    assert!(rig.vehicle.nav().counts().gps_rejected >= rejected + 20);
    let s = rig.vehicle.nav().solution();
    assert!(
        !s.flags.gps_glitching && s.flags.pos_horiz_abs,
        "GPS taken back"
    );
    assert!(error(&rig) < 1.5);
}

/// LAND from a 3 m hover on sensors: down at LAND_SPEED, and the land detector (on the
/// estimated climb rate) disarms on touchdown.
#[test]
fn land_on_sensors_touches_down_and_disarms() {
    let initial = InitialState {
        position_ned: [0.0, 0.0, -3.0],
        motors_at_hover: true,
        ..InitialState::default()
    };
    let mut rig = Rig::new(initial, Mode::AltHold, TruthKeys::Wrong);
    rig.step();
    rig.vehicle.arm(false).expect("ALT_HOLD arms");
    rig.vehicle.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    for _ in 0..(10.0 * RATE_HZ) as usize {
        rig.step();
    }
    rig.vehicle.set_mode(Mode::Land);
    let mut landed_at = None;
    for k in 0..(15.0 * RATE_HZ) as usize {
        rig.step();
        if landed_at.is_none() && !rig.vehicle.is_armed() {
            landed_at = Some(k as f64 / RATE_HZ);
        }
    }
    let at = landed_at.expect("disarmed on touchdown");
    eprintln!("LAND on sensors: disarmed {at:.2} s after the switch");
    // 3 m at LAND_SPEED (0.5 m/s), then LAND_DET_TIME (1 s) on the ground.
    assert!((6.0..8.5).contains(&at), "disarmed {at} s after the switch");
    assert!(rig.height() < 0.05);
}

/// LAND from a 3 m ALT_HOLD hover on sensors: down at LAND_SPEED, then the filter must see the
/// ground stop the descent (the IMU feels the touchdown) so the land detector disarms; (seconds
/// from the switch to LAND until disarmed, if it did; the filter's height above the ground at
/// the end, m; its worst climb rate from 0.3 s after the touchdown, m/s; the true height, m).
fn land_from(height: f64, seed: u64) -> (Option<f64>, f64, f64, f64) {
    let initial = InitialState {
        position_ned: [0.0, 0.0, -height],
        motors_at_hover: true,
        ..InitialState::default()
    };
    let options = PlantOptions {
        initial,
        ..PlantOptions::default()
    };
    let plant = Plant::new(&Airframe::default_quad(), options, seed).expect("valid options");
    let mut vehicle = Vehicle::new(Params::default());
    vehicle.set_mode(Mode::AltHold);
    let mut rig = Rig {
        plant,
        vehicle,
        keys: TruthKeys::Right,
        pwm: Vec::new(),
    };
    rig.step();
    rig.vehicle.arm(false).expect("ALT_HOLD arms");
    rig.vehicle.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    // The filter's height is from its first baro sample.
    let h0 = rig.height();
    for _ in 0..(3.0 * RATE_HZ) as usize {
        rig.step();
    }
    rig.vehicle.set_mode(Mode::Land);
    let mut disarmed = None;
    let mut touchdown = None;
    let mut worst_after: f64 = 0.0;
    for k in 0..(25.0 * RATE_HZ) as usize {
        rig.step();
        if disarmed.is_none() && !rig.vehicle.is_armed() {
            disarmed = Some(k as f64 / RATE_HZ);
        }
        if touchdown.is_none() && rig.plant.on_ground() {
            touchdown = Some(k);
        }
        // From 0.3 s after the touchdown: the filter must have stopped too.
        if touchdown.is_some_and(|t| k as f64 >= t as f64 + 0.3 * RATE_HZ) {
            worst_after = worst_after.max(rig.vehicle.nav().solution().climb_rate().abs());
        }
    }
    assert!(touchdown.is_some(), "never touched down");
    let s = rig.vehicle.nav().solution();
    (disarmed, s.height() + h0, worst_after, rig.height())
}

#[test]
fn land_on_sensors_sees_the_touchdown_and_disarms() {
    for seed in [3, 11] {
        let (disarmed, height, climb, truth) = land_from(3.0, seed);
        eprintln!(
            "LAND from 3 m, seed {seed}: disarmed after {disarmed:?} s, filter height {height:.3} m, worst climb from 0.3 s after touchdown {climb:.3} m/s, true height {truth:.3} m"
        );
        // 3 m at LAND_SPEED 0.5 m/s, LAND_DET_TIME 1 s, and a margin.
        let t = disarmed.expect("never disarmed after touchdown");
        assert!(t < 10.0, "disarmed only after {t} s");
        assert!(truth < 0.01, "not on the ground: {truth} m");
        assert!(climb < 0.15, "the filter still descends at {climb} m/s");
        // Where it took off, within the baro datum's error (its first sample: 3 Pa of noise is
        // a quarter of a metre).
        assert!(
            height.abs() < 0.4,
            "the filter puts the ground at {height} m"
        );
    }
}

/// Armed on the ground for 10 s at zero throttle in ALT_HOLD, then full throttle: the attitude
/// loop must not rock the vehicle on its legs (the estimate's sub-degree tilt error driving
/// full-authority torque and wound-up integrators) nor with it throw the estimate off; the
/// take-off then climbs level. (Worst true tilt and estimate error on the ground, °; worst tilt
/// in the climb, °; height after 3 s of climb, m.)
fn sit_then_take_off(seed: u64) -> (f64, f64, f64, f64) {
    let options = PlantOptions::default();
    let plant = Plant::new(&Airframe::default_quad(), options, seed).expect("valid options");
    let mut vehicle = Vehicle::new(Params::default());
    vehicle.set_mode(Mode::AltHold);
    let mut rig = Rig {
        plant,
        vehicle,
        keys: TruthKeys::Right,
        pwm: Vec::new(),
    };
    rig.step();
    rig.vehicle
        .arm(false)
        .expect("ALT_HOLD arms at zero throttle");
    let (mut tilt, mut error) = (0.0_f64, 0.0_f64);
    for _ in 0..(10.0 * RATE_HZ) as usize {
        rig.step();
        tilt = tilt.max(rig.tilt_deg());
        let estimate = rig.vehicle.nav().solution().attitude;
        error = error.max(
            estimate
                .angle_to(&rig.plant.state().unit_attitude())
                .to_degrees(),
        );
    }
    rig.vehicle.set_pilot_input(PilotInput {
        throttle: 1.0,
        ..PilotInput::default()
    });
    let mut climb_tilt = 0.0_f64;
    for _ in 0..(3.0 * RATE_HZ) as usize {
        rig.step();
        climb_tilt = climb_tilt.max(rig.tilt_deg());
    }
    (tilt, error, climb_tilt, rig.height())
}

#[test]
fn armed_on_the_ground_the_attitude_loop_idles_and_takes_off_level() {
    for seed in [1, 11] {
        let (tilt, error, climb_tilt, height) = sit_then_take_off(seed);
        eprintln!(
            "seed {seed}: on the ground tilt {tilt:.2}°, estimate error {error:.2}°; climb tilt {climb_tilt:.2}°, height after 3 s {height:.2} m"
        );
        assert!(tilt < 0.5, "rocked on its legs to {tilt}°");
        assert!(error < 3.0, "estimate {error}° off on the ground");
        assert!(climb_tilt < 5.0, "took off leaning {climb_tilt}°");
        assert!(height > 3.0, "climbed only {height} m in 3 s at full stick");
    }
}
