//! Closed loop: the autopilot core flying the real plant in process, against docs/design.md §7's bounds
//! (default airframe, tau_m 0.26 s, 400 Hz control, 1.2 kHz physics).
//!
//! The step-response metrics here are the tests' own small helpers; the scenario runner owns
//! the real ones. Unless a test says otherwise the sensors are ideal and the controller uses
//! the true attitude (EST_TRUTH), so the figures compare with the physical bounds.

use autopilot_core::design::{self, AxisGains};
use autopilot_core::{AttitudeTarget, Micros, Mode, Params, PilotInput, SensorInputs, Vehicle};
use nalgebra::UnitQuaternion;
use sitl::environment::{Disturbance, Gust, Turbulence, WindConfig};
use sitl::{Airframe, InitialState, Plant, PlantOptions};

const RATE_HZ: f64 = 400.0;
const STEP_AT: f64 = 1.0;

/// Plant and vehicle stepped together, with the true attitude logged every control step.
struct Rig {
    plant: Plant,
    vehicle: Vehicle,
    log: Vec<(f64, [f64; 3])>,
    pwm_log: Vec<[f64; 4]>,
    estimate_error_deg: Vec<f64>,
}

/// How a run is set up.
struct Setup {
    airframe: Airframe,
    options: PlantOptions,
    params: Vec<(&'static str, f64)>,
    mode: Mode,
    /// Arm without the pre-arm checks (a start leaning past ANGLE_MAX).
    force_arm: bool,
}

impl Default for Setup {
    fn default() -> Self {
        Setup {
            airframe: Airframe::default_quad(),
            options: PlantOptions {
                sensor_noise: false,
                initial: InitialState {
                    position_ned: [0.0, 0.0, -20.0],
                    motors_at_hover: true,
                    ..Default::default()
                },
                ..Default::default()
            },
            params: vec![("EST_TRUTH", 1.0)],
            mode: Mode::GuidedNoGps,
            force_arm: false,
        }
    }
}

fn euler(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let (r, p, y) = q.euler_angles();
    [r, p, y]
}

impl Rig {
    fn new(setup: Setup) -> Rig {
        let plant = Plant::new(&setup.airframe, setup.options, 7).expect("valid plant options");
        let mut params = Params::default();
        for (name, value) in &setup.params {
            params.set(name, *value).expect("valid test parameter");
        }
        let mut vehicle = Vehicle::new(params);
        vehicle.set_mode(setup.mode);
        let mut rig = Rig {
            plant,
            vehicle,
            log: vec![],
            pwm_log: vec![],
            estimate_error_deg: vec![],
        };
        // One step to let the estimator see gravity, then arm through the pre-arm checks.
        rig.step(None);
        rig.vehicle
            .arm(setup.force_arm)
            .expect("pre-arm checks pass in a calm hover");
        rig
    }

    fn now(&self) -> Micros {
        Micros((self.plant.time() * 1e6).round() as u64)
    }

    fn sensors(&self) -> SensorInputs {
        sitl::scenario::runner::sensor_inputs(&self.plant)
    }

    /// One control frame; `target` (if any) is sent as a GUIDED attitude target first.
    fn step(&mut self, target: Option<[f64; 3]>) {
        let now = self.now();
        if let Some([r, p, y]) = target {
            let attitude = UnitQuaternion::from_euler_angles(r, p, y);
            self.vehicle.set_attitude_target(
                now,
                AttitudeTarget {
                    attitude,
                    body_rates: None,
                    thrust: 0.5,
                },
            );
        }
        let out = self.vehicle.step(now, &self.sensors());
        let truth = self.plant.state().unit_attitude();
        self.estimate_error_deg
            .push(self.vehicle.status().estimate.angle_to(&truth).to_degrees());
        self.plant.step(&out.pwm_us, 1.0 / RATE_HZ);
        self.log.push((
            self.plant.time(),
            euler(&self.plant.state().unit_attitude()),
        ));
        self.pwm_log.push(out.pwm_us);
    }

    /// Fly for `seconds` with a target given by time.
    fn fly(&mut self, seconds: f64, target: impl Fn(f64) -> [f64; 3]) {
        let n = (seconds * RATE_HZ).round() as usize;
        for _ in 0..n {
            let t = self.plant.time();
            self.step(Some(target(t)));
        }
    }

    fn height(&self) -> f64 {
        -self.plant.state().position.z
    }
}

/// Step-response figures of one axis, after a step of `size` at `STEP_AT`.
#[derive(Debug)]
struct StepFigures {
    rise_s: f64,
    overshoot_pct: f64,
    settling_s: f64,
    steady_error_deg: f64,
}

fn step_figures(log: &[(f64, [f64; 3])], axis: usize, size: f64) -> StepFigures {
    let after: Vec<(f64, f64)> = log
        .iter()
        .filter(|(t, _)| *t >= STEP_AT)
        .map(|(t, a)| (t - STEP_AT, a[axis]))
        .collect();
    let first = |frac: f64| {
        after
            .iter()
            .find(|(_, y)| *y >= frac * size)
            .map_or(f64::INFINITY, |p| p.0)
    };
    let peak = after.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let settling = after
        .iter()
        .rev()
        .find(|(_, y)| (y - size).abs() > 0.02 * size)
        .map_or(0.0, |p| p.0);
    let tail = &after[after.len() - 100..];
    let steady = tail
        .iter()
        .map(|(_, y)| (y - size).abs())
        .fold(0.0, f64::max);
    StepFigures {
        rise_s: first(0.9) - first(0.1),
        overshoot_pct: ((peak / size - 1.0) * 100.0).max(0.0),
        settling_s: settling,
        steady_error_deg: steady.to_degrees(),
    }
}

/// Fly a 10° step on `axis` at hover with extra parameters; returns the figures.
fn ten_degree_step(axis: usize, params: &[(&'static str, f64)]) -> StepFigures {
    let mut setup = Setup::default();
    setup.params.extend_from_slice(params);
    let mut rig = Rig::new(setup);
    let size = 10f64.to_radians();
    rig.fly(STEP_AT + 2.5, |t| {
        let mut target = [0.0; 3];
        if t >= STEP_AT {
            target[axis] = size;
        }
        target
    });
    let f = step_figures(&rig.log, axis, size);
    eprintln!("axis {axis} {params:?}: {f:?}");
    f
}

/// Roll deviation after a 0.1 N m roll torque step at hover: (peak °, recovery s, residual °).
fn torque_step(params: &[(&'static str, f64)]) -> (f64, f64, f64) {
    let mut setup = Setup::default();
    setup.params.extend_from_slice(params);
    setup.options.disturbances = vec![Disturbance {
        at_s: STEP_AT,
        duration_s: None,
        torque_nm: [0.1, 0.0, 0.0],
        force_n: [0.0; 3],
    }];
    let mut rig = Rig::new(setup);
    rig.fly(STEP_AT + 2.0, |_| [0.0; 3]);
    let after: Vec<(f64, f64)> = rig
        .log
        .iter()
        .filter(|(t, _)| *t >= STEP_AT)
        .map(|(t, a)| (t - STEP_AT, a[0].to_degrees()))
        .collect();
    let peak = after.iter().map(|p| p.1.abs()).fold(0.0, f64::max);
    let recovery = after
        .iter()
        .rev()
        .find(|p| p.1.abs() > 0.2)
        .map_or(0.0, |p| p.0);
    let residual = after.last().map_or(f64::INFINITY, |p| p.1.abs());
    eprintln!(
        "torque step {params:?}: peak {peak:.3} deg, recovery {recovery:.3} s, residual {residual:.4} deg"
    );
    (peak, recovery, residual)
}

#[test]
fn roll_and_pitch_steps_with_feed_forward_meet_the_bounds() {
    for axis in [0, 1] {
        let f = ten_degree_step(axis, &[]);
        assert!(f.rise_s <= 0.18, "axis {axis} rise {f:?}");
        assert!(f.overshoot_pct <= 2.0, "axis {axis} overshoot {f:?}");
        assert!(f.settling_s <= 0.33, "axis {axis} settling {f:?}");
        assert!(f.steady_error_deg <= 0.05, "axis {axis} steady error {f:?}");
    }
}

#[test]
fn roll_and_pitch_steps_with_feedback_only_meet_the_bounds() {
    for axis in [0, 1] {
        let f = ten_degree_step(axis, &[("ATC_RLL_FF", 0.0), ("ATC_PIT_FF", 0.0)]);
        assert!(f.rise_s <= 0.12, "axis {axis} rise {f:?}");
        assert!(f.overshoot_pct <= 10.0, "axis {axis} overshoot {f:?}");
        assert!(f.settling_s <= 0.7, "axis {axis} settling {f:?}");
        assert!(f.steady_error_deg <= 0.05, "axis {axis} steady error {f:?}");
    }
}

#[test]
fn yaw_steps_meet_the_bounds_with_and_without_feed_forward() {
    let f = ten_degree_step(2, &[]);
    assert!(
        f.overshoot_pct <= 5.0 && f.settling_s <= 1.0,
        "yaw with feed-forward {f:?}"
    );
    let f = ten_degree_step(2, &[("ATC_YAW_FF", 0.0)]);
    assert!(
        f.overshoot_pct <= 5.0 && f.settling_s <= 1.7,
        "yaw feedback only {f:?}"
    );
}

#[test]
fn a_roll_torque_step_at_hover_is_rejected_quickly_with_no_residual() {
    let (peak, recovery, residual) = torque_step(&[]);
    assert!(peak <= 0.35, "peak {peak}°");
    assert!(recovery <= 0.15, "recovery {recovery} s");
    assert!(residual < 0.02, "residual {residual}°");
}

/// The classical PID with gains from the same pole-placement method (all poles at −1/(4τ_m)).
fn classical_params() -> Vec<(&'static str, f64)> {
    let a = Airframe::default_quad();
    let g = |i: f64| -> AxisGains { design::classical_pid(i, a.motor.tau) };
    let (r, p, y) = (g(a.inertia.x), g(a.inertia.y), g(a.inertia.z));
    vec![
        ("ATC_LAW", 1.0),
        ("ATC_RLL_KP", r.kp),
        ("ATC_RLL_KI", r.ki),
        ("ATC_RLL_KD", r.kd),
        ("ATC_PIT_KP", p.kp),
        ("ATC_PIT_KI", p.ki),
        ("ATC_PIT_KD", p.kd),
        ("ATC_YAW_KP", y.kp),
        ("ATC_YAW_KI", y.ki),
        ("ATC_YAW_KD", y.kd),
        ("ATC_RLL_FF", 0.0),
        ("ATC_PIT_FF", 0.0),
        ("ATC_YAW_FF", 0.0),
    ]
}

#[test]
fn the_classical_pid_tuned_the_same_way_fails_the_bounds_on_this_plant() {
    let params = classical_params();
    let f = ten_degree_step(0, &params);
    let (peak, recovery, _) = torque_step(&params);
    assert!(
        f.rise_s > 0.12 || f.settling_s > 0.7 || f.overshoot_pct > 10.0,
        "classical met the step bounds: {f:?}"
    );
    assert!(
        peak > 0.35 && recovery > 0.15,
        "classical met the torque-step bounds: {peak}° {recovery} s"
    );
}

#[test]
fn an_adverse_start_levels_within_two_degrees_in_one_and_a_half_seconds() {
    let mut setup = Setup::default();
    setup.options.initial.attitude_deg = [30.0, 20.0, 0.0];
    setup.force_arm = true;
    let mut rig = Rig::new(setup);
    let start = rig.plant.time();
    rig.fly(3.0, |_| [0.0; 3]);
    let tilt = |a: &[f64; 3]| {
        UnitQuaternion::from_euler_angles(a[0], a[1], 0.0)
            .angle()
            .to_degrees()
    };
    let last_out = rig
        .log
        .iter()
        .rev()
        .find(|(_, a)| tilt(a) > 2.0)
        .map_or(0.0, |p| p.0 - start);
    eprintln!("adverse start: within 2 deg of level after {last_out:.3} s");
    assert!(last_out <= 1.5, "still {last_out} s outside 2°");
}

#[test]
fn alt_hold_keeps_altitude_through_attitude_steps_and_gusty_wind() {
    let mut setup = Setup {
        mode: Mode::AltHold,
        ..Default::default()
    };
    setup.options.wind = WindConfig {
        speed: 8.0,
        from_deg: 270.0,
        gusts: vec![Gust {
            at_s: 3.0,
            duration_s: 2.0,
            amplitude: 4.0,
            from_deg: None,
        }],
        turbulence: Turbulence::Light,
    };
    let mut rig = Rig::new(setup);
    let h0 = rig.height();
    let mut worst: f64 = 0.0;
    // Mid throttle holds; the sticks lean 10° in roll, then pitch, then back.
    let lean = 10.0 / 30.0;
    for k in 0..(8.0 * RATE_HZ) as usize {
        let t = k as f64 / RATE_HZ;
        let (roll, pitch) = match t {
            t if t < 1.0 => (0.0, 0.0),
            t if t < 2.5 => (lean, 0.0),
            t if t < 4.0 => (0.0, lean),
            t if t < 5.5 => (-lean, -lean),
            _ => (0.0, 0.0),
        };
        rig.vehicle.set_pilot_input(PilotInput {
            roll,
            pitch,
            yaw_rate: 0.0,
            throttle: 0.5,
        });
        rig.step(None);
        worst = worst.max((rig.height() - h0).abs());
    }
    eprintln!("ALT_HOLD: worst altitude deviation {worst:.3} m");
    assert!(worst <= 0.3, "altitude strayed {worst} m");
}

/// Roll step of `deg` on an airframe with motor lag `tau` and inertia scaled by `scale`.
fn mismatched_step(tau: f64, scale: f64, deg: f64) -> StepFigures {
    let mut setup = Setup::default();
    setup.airframe.motor.tau = tau;
    setup.airframe.inertia *= scale;
    let mut rig = Rig::new(setup);
    let size = deg.to_radians();
    rig.fly(STEP_AT + 3.0, |t| {
        [if t >= STEP_AT { size } else { 0.0 }, 0.0, 0.0]
    });
    step_figures(&rig.log, 0, size)
}

#[test]
fn default_gains_stay_stable_over_motor_lag_and_inertia_errors() {
    // A 10° step saturates the torque command: the large-signal case, where a slower, heavier
    // plant than designed for used to be lost (docs/autopilot-core.md, robustness).
    let mut worst = (0.0, String::new());
    for tau in [0.15, 0.26, 0.40] {
        for scale in [0.7, 1.0, 1.3] {
            let f = mismatched_step(tau, scale, 10.0);
            eprintln!("tau_m {tau} inertia x{scale}: 10 deg {f:?}");
            assert!(
                f.steady_error_deg < 0.01 && f.settling_s < 2.0,
                "tau_m {tau}, inertia x{scale}: {f:?}"
            );
            if f.settling_s > worst.0 {
                worst = (f.settling_s, format!("tau_m {tau} inertia x{scale}: {f:?}"));
            }
        }
    }
    eprintln!("robustness sweep worst case (10 deg): {}", worst.1);
}

#[test]
fn with_noise_and_the_estimator_in_the_loop_the_step_still_meets_its_bounds() {
    let mut setup = Setup {
        params: vec![("EST_TRUTH", 0.0)],
        ..Default::default()
    };
    setup.options.sensor_noise = true;
    let mut rig = Rig::new(setup);
    let size = 10f64.to_radians();
    // An airborne start knows no gyro bias and the GPS has its 3 s cold start: until the fix
    // the tilt is unobservable (a multirotor's accelerometer reads "level" whatever the lean)
    // and the vehicle drifts; with the GPS velocity the filter learns the bias and the tilt
    // (≈ 15 s here). A vehicle that sat on the ground with a fix before arming starts there.
    rig.fly(20.0, |_| [0.0; 3]);
    let from = rig.estimate_error_deg.len();
    rig.fly(2.0, |_| [0.0; 3]);
    let hover = &rig.estimate_error_deg[from..];
    let rms = (hover.iter().map(|e| e * e).sum::<f64>() / hover.len() as f64).sqrt();
    rig.log.clear();
    let t0 = rig.plant.time();
    rig.fly(3.0, |t| [if t >= t0 + 0.5 { size } else { 0.0 }, 0.0, 0.0]);
    let shifted: Vec<(f64, [f64; 3])> = rig
        .log
        .iter()
        .map(|(t, a)| (t - t0 - 0.5 + STEP_AT, *a))
        .collect();
    let f = step_figures(&shifted, 0, size);
    eprintln!("noisy roll step: {f:?}; estimator hover RMS error {rms:.3} deg");
    assert!(f.rise_s <= 0.19 && f.overshoot_pct <= 10.0, "{f:?}");
    assert!(rms <= 0.5, "estimator RMS {rms}°");
}

#[test]
fn the_same_run_twice_is_bit_identical() {
    let run = || {
        let mut setup = Setup::default();
        setup.options.sensor_noise = true;
        setup.params = vec![("EST_TRUTH", 0.0)];
        let mut rig = Rig::new(setup);
        rig.fly(1.5, |t| [if t >= 0.5 { 0.1 } else { 0.0 }, 0.0, 0.0]);
        rig.pwm_log
    };
    let (a, b) = (run(), run());
    assert!(
        a.iter()
            .zip(&b)
            .all(|(x, y)| x.iter().zip(y).all(|(p, q)| p.to_bits() == q.to_bits()))
    );
    assert_eq!(a.len(), b.len());
}

#[test]
fn land_descends_at_land_speed_and_disarms_on_touchdown() {
    let mut setup = Setup::default();
    setup.options.initial.position_ned = [0.0, 0.0, -3.0];
    let mut rig = Rig::new(setup);
    rig.fly(0.5, |_| [0.0; 3]);
    rig.vehicle.set_mode(Mode::Land);
    let mut speeds = vec![];
    for _ in 0..(20.0 * RATE_HZ) as usize {
        rig.step(None);
        if rig.height() > 0.5 && rig.height() < 2.0 {
            speeds.push(rig.plant.state().velocity.z);
        }
        if !rig.vehicle.is_armed() {
            break;
        }
    }
    let mean = speeds.iter().sum::<f64>() / speeds.len() as f64;
    eprintln!(
        "LAND: mean descent {mean:.3} m/s between 2 m and 0.5 m, disarmed at {:.2} s",
        rig.plant.time()
    );
    assert!(
        (mean - 0.5).abs() < 0.1,
        "descent {mean} m/s, LAND_SPEED is 0.5 m/s"
    );
    assert!(!rig.vehicle.is_armed(), "still armed after 20 s");
    assert!(
        rig.height() < 0.05,
        "disarmed in the air at {} m",
        rig.height()
    );
    rig.step(None);
    assert!(rig.pwm_log.last().unwrap().iter().all(|p| *p == 1000.0));
}
