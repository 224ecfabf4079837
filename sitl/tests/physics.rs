//! The plant against closed-form answers.

use nalgebra::Vector3;
use sitl::environment::{Disturbance, Turbulence, WindConfig};
use sitl::{Airframe, InitialState, Plant, PlantOptions};

const FRAME: f64 = 1.0 / 400.0;

fn quiet() -> PlantOptions {
    PlantOptions {
        sensor_noise: false,
        ..PlantOptions::default()
    }
}

fn airborne(z: f64) -> InitialState {
    InitialState {
        position_ned: [0.0, 0.0, z],
        motors_at_hover: true,
        ..InitialState::default()
    }
}

fn run(plant: &mut Plant, pwm: f64, seconds: f64) {
    let frames = (seconds / FRAME).round() as usize;
    for _ in 0..frames {
        plant.step(&[pwm; 4], FRAME);
    }
}

#[test]
fn accelerometer_at_rest_reads_minus_g_within_its_noise() {
    let af = Airframe::default_quad();
    let mut ideal = Plant::new(&af, quiet(), 1).unwrap();
    run(&mut ideal, 1000.0, 1.0);
    assert_eq!(ideal.sensors().accel, Some(Vector3::new(0.0, 0.0, -9.81)));

    let mut noisy = Plant::new(&af, PlantOptions::default(), 1).unwrap();
    let (noise, bias) = (af.sensors.accel.noise, af.sensors.accel.bias);
    let mut sum = Vector3::zeros();
    let n = 400;
    for _ in 0..n {
        noisy.step(&[1000.0; 4], FRAME);
        let a = noisy.sensors().accel.unwrap();
        let err = a - Vector3::new(0.0, 0.0, -9.81);
        assert!(err.amax() < 5.0 * (noise + bias), "sample {a}");
        sum += a;
    }
    let mean_err = sum / n as f64 - Vector3::new(0.0, 0.0, -9.81);
    assert!(mean_err.amax() < 4.0 * bias, "mean error {mean_err}");
    assert!(mean_err.amax() > 0.0, "noise is on");
}

#[test]
fn equal_motors_at_hover_pwm_hold_position_within_a_centimetre() {
    let af = Airframe::default_quad();
    let opts = PlantOptions {
        initial: airborne(-10.0),
        ..quiet()
    };
    let mut plant = Plant::new(&af, opts, 1).unwrap();
    let start = plant.state().position;
    for _ in 0..4000 {
        plant.step(&[af.hover_pwm(); 4], FRAME);
        let drift = (plant.state().position - start).norm();
        assert!(drift < 0.01, "drifted {drift} m at t = {}", plant.time());
    }
    assert!((plant.time() - 10.0).abs() < 1e-9);
}

#[test]
fn drop_from_ten_metres_follows_half_g_t_squared_then_rests() {
    let mut af = Airframe::default_quad();
    af.drag_area = Vector3::zeros();
    let opts = PlantOptions {
        initial: InitialState {
            position_ned: [0.0, 0.0, -10.0],
            ..InitialState::default()
        },
        ..quiet()
    };
    let mut plant = Plant::new(&af, opts, 1).unwrap();
    let g = af.gravity;
    let impact = (2.0 * 10.0 / g).sqrt();
    while plant.time() + FRAME < impact {
        plant.step(&[1000.0; 4], FRAME);
        let t = plant.time();
        let z = plant.state().position.z;
        assert!((z - (-10.0 + 0.5 * g * t * t)).abs() < 1e-9, "t {t}: z {z}");
        assert!((plant.state().velocity.z - g * t).abs() < 1e-9);
        // Free fall: the accelerometer reads zero.
        assert!(plant.sensors().accel.unwrap().norm() < 1e-9);
    }
    run(&mut plant, 1000.0, 2.0);
    let s = plant.state();
    assert_eq!(s.position.z, 0.0, "no sinking, no bounce");
    assert_eq!(s.velocity, Vector3::zeros());
    assert!(plant.on_ground());
    assert!(
        s.position.x.abs() < 1e-12 && s.position.y.abs() < 1e-12,
        "no drift"
    );
}

#[test]
fn ground_holds_below_weight_and_lets_go_above_it() {
    let af = Airframe::default_quad();
    let mut plant = Plant::new(&af, quiet(), 1).unwrap();
    run(&mut plant, af.hover_pwm() - 20.0, 3.0);
    assert!(plant.on_ground());
    assert_eq!(plant.state().position, Vector3::zeros());
    assert_eq!(plant.sensors().accel, Some(Vector3::new(0.0, 0.0, -9.81)));
    run(&mut plant, af.hover_pwm() + 40.0, 3.0);
    assert!(!plant.on_ground());
    assert!(
        plant.state().position.z < -1.0,
        "climbed: {}",
        plant.state().position
    );
    run(&mut plant, 1000.0, 6.0);
    assert!(
        plant.on_ground(),
        "came back down and rests: {:?}",
        plant.state()
    );
    assert!(plant.state().position.iter().all(|x| x.is_finite()));
    assert_eq!(plant.state().velocity, Vector3::zeros());
}

#[test]
fn pure_roll_torque_gives_roll_acceleration_torque_over_ixx() {
    let af = Airframe::default_quad();
    let tau = 0.1;
    let opts = PlantOptions {
        initial: airborne(-50.0),
        disturbances: vec![Disturbance {
            at_s: 0.0,
            duration_s: None,
            torque_nm: [tau, 0.0, 0.0],
            force_n: [0.0; 3],
        }],
        ..quiet()
    };
    let mut plant = Plant::new(&af, opts, 1).unwrap();
    let alpha = tau / af.inertia.x;
    run(&mut plant, af.hover_pwm(), 0.5);
    let t = plant.time();
    let (roll, pitch, yaw) = plant.state().unit_attitude().euler_angles();
    assert!(
        (roll / (0.5 * alpha * t * t) - 1.0).abs() < 1e-9,
        "roll {roll}"
    );
    assert!((plant.state().rates.x / (alpha * t) - 1.0).abs() < 1e-9);
    assert!(pitch.abs() < 1e-12 && yaw.abs() < 1e-12);
}

#[test]
fn motor_reaches_63_percent_of_a_pwm_step_after_tau() {
    let af = Airframe::default_quad();
    let mut plant = Plant::new(&af, quiet(), 1).unwrap();
    run(&mut plant, 1200.0, 20.0 * af.motor.tau);
    let before = plant.state().omega[0];
    assert!(
        (before - af.omega_for_pwm(1200.0)).abs() < 1e-3,
        "settled at 1200 µs"
    );
    let after = af.omega_for_pwm(1600.0);
    run(&mut plant, 1600.0, af.motor.tau);
    let fraction = (plant.state().omega[0] - before) / (after - before);
    assert!((fraction / 0.632 - 1.0).abs() < 0.02, "fraction {fraction}");
}

#[test]
fn below_start_pwm_the_motor_stops() {
    let af = Airframe::default_quad();
    let mut plant = Plant::new(&af, quiet(), 1).unwrap();
    run(&mut plant, af.motor.pwm_start - 1.0, 3.0);
    assert_eq!(plant.state().omega.max(), 0.0);
    run(&mut plant, 2500.0, 10.0);
    assert!(
        plant.state().omega.max() <= af.motor.omega_max + 1e-9,
        "bounded"
    );
}

#[test]
fn torque_free_tumble_conserves_angular_momentum_with_gyroscopic_rotors() {
    let mut af = Airframe::default_quad();
    // Rotors that spin but push nothing: all that remains is rigid body + rotor momentum.
    af.rotor.k_thrust = 0.0;
    af.rotor.k_torque = 0.0;
    let opts = PlantOptions {
        ground: false,
        initial: InitialState {
            rates_dps: [60.0, -120.0, 30.0],
            attitude_deg: [10.0, 5.0, 0.0],
            ..InitialState::default()
        },
        ..quiet()
    };
    let mut plant = Plant::new(&af, opts, 1).unwrap();
    let l0 = plant.angular_momentum();
    let mut rotor_momentum_seen = false;
    for k in 0..4000 {
        // CCW pair fast, CW pair slow, changing over time: net rotor momentum, spin-up included.
        let fast = if k < 2000 { 1800.0 } else { 1500.0 };
        plant.step(&[fast, fast, 1300.0, 1300.0], FRAME);
        let l = plant.angular_momentum();
        let rel = (l - l0).norm() / l0.norm();
        assert!(rel < 1e-9, "relative drift {rel:e} at t = {}", plant.time());
        rotor_momentum_seen |= (plant.state().omega[0] - plant.state().omega[2]).abs() > 100.0;
    }
    assert!(rotor_momentum_seen);
    // And the rotors really couple into the body motion.
    let mut af_still = af.clone();
    af_still.rotor.inertia = 0.0;
    let mut plain = Plant::new(&af_still, plant.options().clone(), 1).unwrap();
    run(&mut plain, 1800.0, 1.0);
    let mut gyro = Plant::new(&af, plant.options().clone(), 1).unwrap();
    for _ in 0..400 {
        gyro.step(&[1800.0, 1800.0, 1300.0, 1300.0], FRAME);
    }
    assert!((plain.state().rates - gyro.state().rates).norm() > 1e-3);
}

#[test]
fn bench_keeps_position_and_its_friction_damps_rotation_as_configured() {
    let mut af = Airframe::default_quad();
    af.bench.coulomb = Vector3::zeros();
    let opts = PlantOptions {
        bench: true,
        initial: InitialState {
            rates_dps: [0.0, 0.0, 90.0],
            ..InitialState::default()
        },
        ..quiet()
    };
    let mut plant = Plant::new(&af, opts.clone(), 1).unwrap();
    let p0 = plant.state().position;
    assert_eq!(p0.z, -af.bench.pivot_height);
    run(&mut plant, 1000.0, 1.0);
    // Viscous only: r(t) = r0 exp(−c t / Izz), the CoG offset lying on the yaw axis.
    let expected = 90f64.to_radians() * (-af.bench.viscous.z * 1.0 / af.inertia.z).exp();
    let r = plant.state().rates.z;
    assert!((r / expected - 1.0).abs() < 1e-6, "r {r} vs {expected}");
    assert_eq!(plant.state().position, p0);

    // With the shipped Coulomb friction the yaw spin stops in finite time.
    let mut with_coulomb = Plant::new(&Airframe::default_quad(), opts, 1).unwrap();
    run(&mut with_coulomb, 1000.0, 3.0);
    assert!(
        with_coulomb.state().rates.z.abs() < 0.02,
        "{}",
        with_coulomb.state().rates.z
    );
    assert_eq!(with_coulomb.state().position, p0);

    // The CoG below the pivot makes a pendulum: a tilted frame swings back toward level.
    let tilted = PlantOptions {
        bench: true,
        initial: InitialState {
            attitude_deg: [20.0, 0.0, 0.0],
            ..InitialState::default()
        },
        ..quiet()
    };
    let mut pendulum = Plant::new(&Airframe::default_quad(), tilted, 1).unwrap();
    run(&mut pendulum, 1000.0, 0.2);
    assert!(pendulum.state().rates.x < 0.0, "swings back toward level");
}

fn trajectory(seed: u64) -> Vec<[f64; 10]> {
    let af = Airframe::default_quad();
    let opts = PlantOptions {
        initial: airborne(-10.0),
        wind: WindConfig {
            speed: 8.0,
            from_deg: 270.0,
            gusts: vec![],
            turbulence: Turbulence::Moderate,
        },
        ..PlantOptions::default()
    };
    let mut plant = Plant::new(&af, opts, seed).unwrap();
    (0..800)
        .map(|_| {
            plant.step(&[af.hover_pwm(); 4], FRAME);
            let g = plant.sensors().gyro.unwrap();
            let a = plant.sensors().accel.unwrap();
            let p = plant.state().position;
            [g.x, g.y, g.z, a.x, a.y, a.z, p.x, p.y, p.z, plant.wind().x]
        })
        .collect()
}

#[test]
fn same_seed_is_bit_identical_and_another_seed_differs() {
    let a = trajectory(42);
    let b = trajectory(42);
    let c = trajectory(43);
    let bits = |t: &[[f64; 10]]| -> Vec<u64> { t.iter().flatten().map(|x| x.to_bits()).collect() };
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
}

/// Integrates the IMU as a strapdown navigator does (gyro into attitude, specific force turned
/// to NED plus gravity into velocity), one frame at a time.
struct Strapdown {
    q: nalgebra::UnitQuaternion<f64>,
    v: Vector3<f64>,
}

impl Strapdown {
    fn of(plant: &Plant) -> Self {
        Strapdown {
            q: plant.state().unit_attitude(),
            v: plant.state().velocity,
        }
    }

    fn step(&mut self, plant: &Plant, dt: f64) {
        let s = plant.sensors();
        let (w, f) = (s.gyro.unwrap(), s.accel.unwrap());
        let half = self.q * nalgebra::UnitQuaternion::from_scaled_axis(w * (0.5 * dt));
        self.v += (half * f + Vector3::new(0.0, 0.0, 9.81)) * dt;
        self.q *= nalgebra::UnitQuaternion::from_scaled_axis(w * dt);
    }
}

#[test]
fn the_imu_feels_a_touchdown_stop_and_level_the_vehicle() {
    // A tilted descent at 0.5 m/s with thrust below weight onto the ground: the
    // plant stops and levels the frame at contact; integrating the IMU must say the same (an
    // EKF on it otherwise keeps descending through the ground, and LAND never disarms).
    let af = Airframe::default_quad();
    let mut options = quiet();
    options.initial = InitialState {
        position_ned: [0.0, 0.0, -0.05],
        velocity_ned: [0.0, 0.0, 0.5],
        attitude_deg: [3.0, -4.0, 30.0],
        motors_at_hover: true,
        ..InitialState::default()
    };
    let mut plant = Plant::new(&af, options, 1).unwrap();
    let mut nav = Strapdown::of(&plant);
    let pwm = af.pwm_for_omega(0.9 * af.hover_omega());
    for _ in 0..200 {
        // The IMU sample a frame starts with is what the navigator integrates over it.
        plant.step(&[pwm; 4], FRAME);
        nav.step(&plant, FRAME);
    }
    assert!(plant.on_ground());
    let v_err = (nav.v - plant.state().velocity).norm();
    let tilt_err = nav.q.angle_to(&plant.state().unit_attitude()).to_degrees();
    assert!(
        v_err < 0.05,
        "IMU-integrated velocity off by {v_err} m/s: {:?}",
        nav.v
    );
    assert!(tilt_err < 0.5, "IMU-integrated attitude off by {tilt_err}°");
}
