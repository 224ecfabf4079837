//! The ground, landing and take-off as an ArduCopter user expects them:
//! LAND always ends disarmed within seconds of the touchdown, level on its legs with the motors
//! at idle; NAV_TAKEOFF-style climbs reach their height at WPNAV_SPEED_UP without overshoot;
//! the mode history before arming changes nothing.
//!
//! In process: the sitl `Plant` (noise, wind, turbulence) and the autopilot `Vehicle` stepped
//! together at 400 Hz on the scenario runner's `sensor_inputs`; EST_TRUTH 0 (the vehicle flies
//! on its sensors).

use autopilot_core::{AttitudeTarget, Micros, Mode, Params, PilotInput, Vehicle};
use nalgebra::{UnitQuaternion, Vector3};
use sitl::environment::{Turbulence, WindConfig};
use sitl::{Airframe, InitialState, Plant, PlantOptions};

const RATE_HZ: f64 = 400.0;

struct Rig {
    plant: Plant,
    vehicle: Vehicle,
}

impl Rig {
    fn new(options: PlantOptions, seed: u64, params: Params) -> Rig {
        let plant = Plant::new(&Airframe::default_quad(), options, seed).expect("valid options");
        Rig {
            plant,
            vehicle: Vehicle::new(params),
        }
    }

    fn now(&self) -> Micros {
        Micros((self.plant.time() * 1e6).round() as u64)
    }

    /// One step; the PWM sent.
    fn step(&mut self) -> [f64; 4] {
        let now = self.now();
        let s = sitl::scenario::runner::sensor_inputs(&self.plant);
        let out = self.vehicle.step(now, &s);
        self.plant.step(&out.pwm_us, 1.0 / RATE_HZ);
        out.pwm_us
    }

    fn height(&self) -> f64 {
        -self.plant.state().position[2]
    }

    fn tilt_deg(&self) -> f64 {
        let up = self.plant.state().unit_attitude() * Vector3::z();
        up.z.clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// A level climb-rate attitude target as the MAVLink NAV_TAKEOFF sends it (0.5 holds).
    fn level_target(&mut self, thrust: f64) {
        let yaw = self.vehicle.nav().solution().attitude.euler_angles().2;
        let now = self.now();
        self.vehicle.set_attitude_target(
            now,
            AttitudeTarget {
                attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
                body_rates: None,
                thrust,
            },
        );
    }
}

/// What one LAND in wind showed.
#[derive(Debug)]
struct Landing {
    /// Seconds from the first touchdown to disarmed (None: never).
    disarmed_after: Option<f64>,
    /// Worst true tilt from the touchdown on, °.
    tilt_after: f64,
    /// Highest PWM while the land detector said landed (armed), µs.
    pwm_landed: f64,
}

/// ALT_HOLD hover at 3 m in 4 m/s wind with light turbulence, then LAND; 30 s.
/// (At 6 m/s one seed in 20 still tips over on touching down: LAND has no position hold yet, so
/// it meets the ground sliding at the wind's speed.)
fn land_in_wind(seed: u64) -> Landing {
    let options = PlantOptions {
        initial: InitialState {
            position_ned: [0.0, 0.0, -3.0],
            motors_at_hover: true,
            ..InitialState::default()
        },
        wind: WindConfig {
            speed: 4.0,
            from_deg: (seed * 47 % 360) as f64,
            gusts: Vec::new(),
            turbulence: Turbulence::Light,
        },
        ..PlantOptions::default()
    };
    let mut rig = Rig::new(options, seed, Params::default());
    rig.vehicle.set_mode(Mode::AltHold);
    rig.step();
    rig.vehicle.arm_airborne();
    rig.vehicle.set_pilot_input(PilotInput {
        throttle: 0.5,
        ..PilotInput::default()
    });
    // Long enough for the GPS's cold start and the filter's velocity.
    for _ in 0..(7.0 * RATE_HZ) as usize {
        rig.step();
    }
    let mut touchdown = None;
    let mut disarmed_after = None;
    let (mut tilt_after, mut pwm_landed) = (0.0_f64, 0.0_f64);
    for k in 0..(30.0 * RATE_HZ) as usize {
        let t = k as f64 / RATE_HZ - 1.0;
        if k == RATE_HZ as usize {
            rig.vehicle.set_mode(Mode::Land);
        }
        let pwm = rig.step();
        if std::env::var("LAND_DEBUG").is_ok() && k % 100 == 0 {
            let st = rig.vehicle.status();
            eprintln!(
                "t {t:.2} h {:.2} armed {} landed {} thrust {:.1} spool {:?} tilt {:.1} target {:?} est {:.2} torque {:.2?} pwm {:.0?} alt {:.2?}",
                rig.height(),
                rig.vehicle.is_armed(),
                rig.vehicle.is_landed(),
                st.thrust,
                st.spool,
                rig.tilt_deg(),
                st.height_target,
                st.height,
                st.torque,
                st.pwm_us,
                st.altitude_pid
            );
        }
        if touchdown.is_none() && rig.plant.on_ground() {
            touchdown = Some(t);
        }
        let Some(td) = touchdown else { continue };
        tilt_after = tilt_after.max(rig.tilt_deg());
        if rig.vehicle.is_armed() && rig.vehicle.is_landed() {
            pwm_landed = pwm_landed.max(pwm.iter().cloned().fold(0.0, f64::max));
        }
        if disarmed_after.is_none() && !rig.vehicle.is_armed() {
            disarmed_after = Some(t - td);
        }
    }
    Landing {
        disarmed_after,
        tilt_after,
        pwm_landed,
    }
}

#[test]
fn land_in_wind_ends_disarmed_level_and_idle_over_20_seeds() {
    let idle = Params::default().get(autopilot_core::params::Id::MotPwmIdle);
    let mut bad = Vec::new();
    for seed in 1..=20 {
        let l = land_in_wind(seed);
        eprintln!("seed {seed}: {l:?}");
        let ok = l.disarmed_after.is_some_and(|t| t <= 5.0)
            && l.tilt_after <= 5.0
            && l.pwm_landed <= idle + 1e-6;
        if !ok {
            bad.push((seed, l));
        }
    }
    assert!(bad.is_empty(), "landings that failed: {bad:?}");
}

/// GUIDED take-off to 3 m after `history` (modes set while disarmed, a GUIDED_NOGPS target
/// sent on the way); the PWM from arming on, and the peak true height.
fn take_off_after(history: &[Mode]) -> (Vec<[u64; 4]>, f64) {
    let mut rig = Rig::new(PlantOptions::default(), 5, Params::default());
    rig.vehicle.set_param("ARMING_CHECK", 0.0).unwrap();
    for (k, mode) in history.iter().chain([&Mode::Guided]).enumerate() {
        rig.vehicle.set_mode(*mode);
        if *mode == Mode::GuidedNoGps {
            rig.level_target(0.2);
        }
        for _ in 0..(0.4 * RATE_HZ) as usize {
            rig.step();
        }
        let _ = k;
    }
    for _ in 0..(1.0 * RATE_HZ) as usize {
        rig.step();
    }
    rig.vehicle.arm(false).expect("GUIDED arms (no GPS checks)");
    let ground = rig.vehicle.nav().solution().height();
    assert!(rig.vehicle.takeoff(ground + 3.0));
    let mut pwm = Vec::new();
    let mut peak = f64::MIN;
    for _ in 0..(6.0 * RATE_HZ) as usize {
        pwm.push(rig.step().map(f64::to_bits));
        peak = peak.max(rig.height());
    }
    (pwm, peak)
}

#[test]
fn the_mode_history_before_arming_does_not_change_a_take_off() {
    // The sequence seen to stay on the ground: GUIDED_NOGPS → STABILIZE → GUIDED → arm →
    // NAV_TAKEOFF 3.
    let (direct, peak) = take_off_after(&[Mode::Stabilize, Mode::Stabilize, Mode::Stabilize]);
    let (history, peak_history) =
        take_off_after(&[Mode::GuidedNoGps, Mode::Stabilize, Mode::Stabilize]);
    eprintln!("take-off to 3 m: peak {peak:.2} m direct, {peak_history:.2} m after the history");
    assert!((peak - 3.0).abs() <= 0.3, "peak {peak} m");
    assert!(direct == history, "the mode history changed the take-off");
}

/// What one take-off showed: (peak true height above the ground, m; fastest true climb
/// averaged over 0.5 s, m/s; mean true height over the last 3 s, m; worst estimate error of
/// the hold, m).
fn take_off(target: f64, seed: u64) -> (f64, f64, f64, f64) {
    let mut rig = Rig::new(PlantOptions::default(), seed, Params::default());
    rig.vehicle.set_mode(Mode::Guided);
    rig.vehicle.set_param("ARMING_CHECK", 0.0).unwrap();
    rig.step();
    for _ in 0..(1.0 * RATE_HZ) as usize {
        rig.step();
    }
    rig.vehicle.arm(false).expect("GUIDED arms (no GPS checks)");
    // The datum: the estimate's height on the ground at arming.
    let ground = rig.vehicle.nav().solution().height();
    let mut heights = Vec::new();
    let steps = ((target / 2.5 + 12.0) * RATE_HZ) as usize;
    let mut tail = Vec::new();
    let mut hold_error: f64 = 0.0;
    assert!(rig.vehicle.takeoff(ground + target));
    for k in 0..steps {
        let est = rig.vehicle.nav().solution().height() - ground;
        rig.step();
        heights.push(rig.height());
        if k >= steps - (3.0 * RATE_HZ) as usize {
            tail.push(rig.height());
            hold_error = hold_error.max((est - target).abs());
        }
    }
    let peak = heights.iter().cloned().fold(f64::MIN, f64::max);
    let w = (0.5 * RATE_HZ) as usize;
    let fastest = heights
        .windows(w + 1)
        .map(|h| (h[w] - h[0]) / 0.5)
        .fold(f64::MIN, f64::max);
    (
        peak,
        fastest,
        tail.iter().sum::<f64>() / tail.len() as f64,
        hold_error,
    )
}

#[test]
fn take_off_to_3_5_and_10_m_peaks_within_0_3_m_at_wpnav_speed_up() {
    let up = Params::default().get(autopilot_core::params::Id::WpnavSpeedUp) * 0.01;
    for target in [3.0, 5.0, 10.0] {
        for seed in [1, 2] {
            let (peak, fastest, held, hold_error) = take_off(target, seed);
            eprintln!(
                "take-off to {target} m, seed {seed}: peak {peak:.2} m, fastest climb {fastest:.2} m/s, held {held:.2} m, estimate off by {hold_error:.2} m"
            );
            assert!(
                peak <= target + 0.3 && peak >= target - 0.3,
                "peak {peak} m for {target} m"
            );
            assert!(
                fastest <= 1.1 * up,
                "climbed at {fastest} m/s, WPNAV_SPEED_UP {up} m/s"
            );
            // 3 m is too short to reach the climb rate at PILOT_ACCEL_Z and stop (as in
            // ArduCopter at its default WPNAV_ACCEL_Z); 5 and 10 m climb at it.
            if target >= 5.0 {
                assert!(
                    fastest >= 0.9 * up,
                    "climbed at only {fastest} m/s, WPNAV_SPEED_UP {up} m/s"
                );
            }
            assert!(hold_error <= 0.2, "estimate {hold_error} m off {target} m");
        }
    }
}

/// GUIDED_NOGPS from the ground at climb-rate thrust 0.8 (1.5 m/s): the thrust ramp and the
/// lift-off hand the climb to the height loop within a second (test_flight.py's 1 m in 3 s).
#[test]
fn a_climb_rate_take_off_from_the_ground_climbs_at_once() {
    let mut rig = Rig::new(PlantOptions::default(), 3, Params::default());
    rig.vehicle.set_mode(Mode::GuidedNoGps);
    for _ in 0..(1.0 * RATE_HZ) as usize {
        rig.step();
    }
    rig.vehicle.arm(false).expect("GUIDED_NOGPS arms");
    for k in 0..(3.0 * RATE_HZ) as usize {
        rig.level_target(0.8);
        rig.step();
        if k % 100 == 0 {
            let st = rig.vehicle.status();
            eprintln!(
                "t {:.2} h {:.2} landed {} thrust {:.1} spool {:?} est {:.2}",
                k as f64 / RATE_HZ,
                rig.height(),
                rig.vehicle.is_landed(),
                st.thrust,
                st.spool,
                st.height
            );
        }
    }
    assert!(rig.height() > 2.0, "climbed only {} m in 3 s", rig.height());
}

/// What a LAND asked for during a GUIDED take-off showed: (the highest true height at which
/// the land detector said landed, m; the true descent rate when the legs touched, m/s).
fn land_during_take_off(switch_at: f64, seed: u64) -> (f64, f64) {
    let mut rig = Rig::new(PlantOptions::default(), seed, Params::default());
    rig.vehicle.set_mode(Mode::Guided);
    rig.vehicle.set_param("ARMING_CHECK", 0.0).unwrap();
    for _ in 0..(1.0 * RATE_HZ) as usize {
        rig.step();
    }
    rig.vehicle.arm(false).expect("GUIDED arms (no GPS checks)");
    let ground = rig.vehicle.nav().solution().height();
    assert!(rig.vehicle.takeoff(ground + 2.0));
    let (mut landed_at, mut touchdown_rate) = (f64::MIN, None);
    let mut switched = false;
    for _ in 0..(20.0 * RATE_HZ) as usize {
        let descent = rig.plant.state().velocity[2];
        rig.step();
        if !switched && rig.vehicle.nav().solution().height() - ground >= switch_at {
            rig.vehicle.set_mode(Mode::Land);
            switched = true;
        }
        if switched && rig.vehicle.is_landed() {
            landed_at = landed_at.max(rig.height());
        }
        if switched && touchdown_rate.is_none() && rig.plant.on_ground() {
            touchdown_rate = Some(descent);
        }
    }
    (landed_at, touchdown_rate.unwrap_or(f64::NAN))
}

/// MAVSDK's take-off-and-land (NAV_TAKEOFF 2 m, NAV_LAND once past 1.8 m): LAND from a climb
/// turns it round and lands it; the land detector waits for the ground. (It said landed at
/// 1.9 m once the height loop's ask sat at its floor for LAND_DET_TIME while the mixer still
/// gave near-hover thrust: LAND disarmed and the vehicle fell.)
#[test]
fn land_from_a_climbing_take_off_is_detected_on_the_ground_only() {
    let mut bad = Vec::new();
    for seed in 1..=3 {
        for switch_at in [0.8, 1.5, 1.8, 1.95] {
            let (landed_at, rate) = land_during_take_off(switch_at, seed);
            eprintln!(
                "seed {seed}, LAND at {switch_at} m: landed seen at up to {landed_at:.2} m, touched at {rate:.2} m/s"
            );
            if landed_at > 0.2 || rate.is_nan() || rate > 1.0 {
                bad.push((seed, switch_at, landed_at, rate));
            }
        }
    }
    assert!(
        bad.is_empty(),
        "(seed, LAND at, landed at, touchdown m/s): {bad:?}"
    );
}
