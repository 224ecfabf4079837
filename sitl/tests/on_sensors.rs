//! The vehicle flies on its own sensors: the plant's truth handed to the core is deliberately
//! wrong (position, velocity and attitude offset, as a physics link with broken truth keys
//! would send them) while the sensor samples stay right, and the flight is the same.
//!
//! In process: the sitl `Plant` and the autopilot `Vehicle` stepped together at 400 Hz, with
//! the scenario runner's `sensor_inputs` (every sensor the plant has, GPS included).

use autopilot::{AttitudeTarget, Micros, Mode, Params, PilotInput, SensorInputs, Truth, Vehicle};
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
/// 5 m the way NAV_TAKEOFF does (level, climb-rate thrust 1 until the estimated height, then
/// 0.5), hover; (true height at the end, m; motors).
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
                thrust: if height < target - 0.05 { 1.0 } else { 0.5 },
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
