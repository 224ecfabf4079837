//! The vehicle flies on its own sensors: the plant's truth handed to the core is deliberately
//! wrong (position, velocity and attitude offset, as a physics link with broken truth keys
//! would send them) while the sensor samples stay right, and the flight is the same.
//!
//! In process: the sitl `Plant` and the autopilot `Vehicle` stepped together at 400 Hz, with
//! the scenario runner's `sensor_inputs` (every sensor the plant has, GPS included).

use autopilot::{AttitudeTarget, Micros, Mode, Params, PilotInput, SensorInputs, Truth, Vehicle};
use nalgebra::{UnitQuaternion, Vector3};
use autopilot::nav::GeoPoint;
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
/// 2 m, 0.5 holding at the target), hover; (true height at the end, m; motors).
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
    for _ in 0..(20.0 * RATE_HZ) as usize {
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
    }
    (rig.height(), rig.pwm)
}

#[test]
fn guided_takeoff_reaches_its_target_on_sensors_whatever_the_truth_keys_say() {
    let (height, wrong) = guided_takeoff(TruthKeys::Wrong);
    eprintln!("GUIDED take-off to 5 m on sensors, wrong truth: {height:.3} m");
    assert!((height - 5.0).abs() <= 0.5, "ended at {height} m");
    let (_, right) = guided_takeoff(TruthKeys::Right);
    assert!(right == wrong, "the truth keys changed the motors");
}

/// The issue's estimator bounds, flown: ALT_HOLD at mid stick in 8 m/s wind with moderate
/// turbulence, noisy IMU and GPS; 20 s to get the fix and converge from an airborne start,
/// then 60 s measured against the plant's truth.
#[test]
fn in_wind_and_turbulence_the_estimate_stays_within_the_issue_bounds() {
    use sitl::environment::{Turbulence, WindConfig};
    let options = PlantOptions {
        initial: InitialState {
            position_ned: [0.0, 0.0, -10.0],
            motors_at_hover: true,
            ..InitialState::default()
        },
        wind: WindConfig {
            speed: 8.0,
            from_deg: 270.0,
            gusts: vec![],
            turbulence: Turbulence::Moderate,
        },
        ..PlantOptions::default()
    };
    let plant = Plant::new(&Airframe::default_quad(), options, 5).expect("valid options");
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
        pos.push(nav.location().expect("an origin").ned_from(&truth).xy().norm());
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
