//! The closed loop: the plant and the autopilot core stepped together in one process, one
//! control frame at a time, at full speed. A run is a function from a scenario to an outcome.
//!
//! Per frame at time `t`: the schedule gives the targets; the vehicle gets them (as an attitude
//! target in GUIDED and GUIDED_NOGPS, as pilot sticks in STABILIZE and ALT_HOLD) and this
//! frame's sensor samples; its PWM drives the plant for one frame. The sample recorded for `t`
//! is the state at `t` with the PWM computed from it.

use std::path::PathBuf;

use autopilot_core::mission::auto::{Auto, AutoEvent};
use autopilot_core::mission::{self, Item};
use autopilot_core::nav::{GeoPoint, NavFilter};
use autopilot_core::vehicle::PositionTarget;
use autopilot_core::{
    AttitudeTarget, Micros, Mode, ParamError, Params, PilotInput, SensorInputs, Vehicle,
};
use nalgebra::{UnitQuaternion, Vector3};

use super::announce::{EkfWatch, FenceWatch};
use super::evaluate::Waypoint;
use super::evaluate::{self, RunInfo};
use super::figures::Axis;
use super::report::Outcome;
use super::schedule::Channel;
use super::schema::{Action, AttitudeSource, FlightMode, Goal, Law, Scenario};
use super::trajectory::{Sample, Trajectory, unwrap_deg};
use crate::airframe::{Airframe, AirframeError};
use crate::faults::Fault;
use crate::plant::{OptionsError, Plant};
use autopilot_core::fence::Zones;

/// Why a scenario could not be run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The airframe file was refused.
    #[error(transparent)]
    Airframe(#[from] AirframeError),
    /// The plant refused the `[plant]` options.
    #[error("{file}: [plant]: {error}")]
    Plant {
        /// The scenario file.
        file: PathBuf,
        /// The plant's reason.
        error: OptionsError,
    },
    /// A parameter override was refused by the autopilot.
    #[error("{file}:{line}: [params]: {error}")]
    Param {
        /// The scenario file.
        file: PathBuf,
        /// Line of the override.
        line: usize,
        /// The autopilot's reason.
        error: ParamError,
    },
    /// The scenario asks for something its mode cannot do, or the vehicle would not arm.
    #[error("{file}: {reason}")]
    Setup {
        /// The scenario file.
        file: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

impl FlightMode {
    /// The autopilot's mode.
    fn mode(self) -> Mode {
        match self {
            FlightMode::Stabilize => Mode::Stabilize,
            FlightMode::AltHold => Mode::AltHold,
            FlightMode::Guided => Mode::Guided,
            FlightMode::GuidedNogps => Mode::GuidedNoGps,
            FlightMode::Land => Mode::Land,
            FlightMode::Loiter => Mode::Loiter,
            FlightMode::Rtl => Mode::Rtl,
            FlightMode::PosHold => Mode::PosHold,
            FlightMode::Brake => Mode::Brake,
            FlightMode::Auto => Mode::Auto,
        }
    }
}

/// The parameters the `[controller]` table stands for, before the `[params]` overrides.
fn controller_params(scenario: &Scenario, params: &Params) -> Vec<(String, f64)> {
    let c = &scenario.controller;
    let mut out = vec![
        ("SCHED_LOOP_RATE".to_string(), c.rate_hz.get()),
        (
            "EST_TRUTH".to_string(),
            f64::from(u8::from(c.attitude == AttitudeSource::Truth)),
        ),
    ];
    if !c.feed_forward {
        out.extend(["RLL", "PIT", "YAW"].map(|axis| (format!("ATC_{axis}_FF"), 0.0)));
    }
    if c.law == Law::Classical {
        // The classical PID tuned by the same pole-placement method as the default gains, for
        // the autopilot's default inertias and motor lag ([params] can override any of it).
        let tau = get(params, "MOT_TAU");
        out.push(("ATC_LAW".to_string(), 1.0));
        for (axis, inertia) in [("RLL", "VEH_IXX"), ("PIT", "VEH_IYY"), ("YAW", "VEH_IZZ")] {
            let g = autopilot_core::design::classical_pid(get(params, inertia), tau);
            let gains = [("KP", g.kp), ("KI", g.ki), ("KD", g.kd), ("KD2", g.kd2)];
            out.extend(gains.map(|(k, v)| (format!("ATC_{axis}_{k}"), v)));
        }
    }
    out
}

fn get(params: &Params, name: &str) -> f64 {
    params
        .get_by_name(name)
        .unwrap_or_else(|| panic!("the autopilot has no parameter {name}"))
}

/// The autopilot's parameters for `scenario`: defaults, then `[controller]`, then `[params]`.
fn parameters(scenario: &Scenario) -> Result<Params, RunError> {
    let mut params = Params::default();
    for (name, value) in controller_params(scenario, &params) {
        params.set(&name, value).map_err(|source| RunError::Setup {
            file: scenario.file.clone(),
            reason: format!("[controller]: {source}"),
        })?;
    }
    for p in &scenario.params {
        params
            .set(&p.name, p.value)
            .map_err(|error| RunError::Param {
                file: scenario.file.clone(),
                line: p.line,
                error,
            })?;
    }
    Ok(params)
}

/// The 0…1 stick (or GUIDED thrust) that asks the core for `climb` m/s: the inverse of its
/// mapping, mid-stick holding, with a dead band of `dead_zone` either side of mid.
fn climb_stick(climb: f64, dead_zone: f64, up: f64, down: f64) -> f64 {
    let span = 0.5 - dead_zone;
    if climb > 0.0 {
        0.5 + dead_zone + span * (climb / up).min(1.0)
    } else if climb < 0.0 {
        0.5 - dead_zone - span * (-climb / down).min(1.0)
    } else {
        0.5
    }
}

/// How the vehicle is told the targets in one mode.
#[derive(Debug, Clone, Copy)]
enum Command {
    /// GUIDED modes: an attitude target, thrust as climb rate.
    Guided {
        /// Climb rate per unit of thrust above mid, m/s (and below mid).
        up: f64,
        down: f64,
    },
    /// STABILIZE, ALT_HOLD, LOITER and POSHOLD: pilot sticks.
    Sticks {
        /// Lean angle at full stick, degrees.
        angle_max_deg: f64,
        /// The climb mapping (dead zone, up, down), or STABILIZE's hover throttle.
        throttle: Throttle,
    },
    /// LAND, RTL, BRAKE, AUTO: the core flies itself; targets are refused.
    None,
}

/// The throttle stick in STABILIZE and the climb-rate modes.
#[derive(Debug, Clone, Copy)]
enum Throttle {
    /// ALT_HOLD, LOITER, POSHOLD: climb rate from the stick.
    Climb { dead_zone: f64, up: f64, down: f64 },
    /// STABILIZE: the share of full thrust that holds the vehicle's weight.
    Hover(f64),
}

/// The commands of every kind of mode, chosen each frame by the mode the vehicle is in (a
/// `[[command]]` or a failsafe may change it).
struct Commands {
    guided: Command,
    climb_sticks: Command,
    stabilize: Command,
}

impl Commands {
    fn new(scenario: &Scenario, params: &Params) -> Result<Commands, RunError> {
        let refuse = |what: &str| RunError::Setup {
            file: scenario.file.clone(),
            reason: format!(
                "{what} targets cannot be flown in mode {}",
                scenario.mode.name()
            ),
        };
        let has = |c: Channel| scenario.schedule.events().iter().any(|e| e.channel == c);
        let cm = |name| get(params, name) / 100.0;
        let angle_max_deg = get(params, "ANGLE_MAX") / 100.0;
        let weight = get(params, "VEH_MASS") * get(params, "VEH_GRAVITY");
        let max = 4.0 * get(params, "MOT_KT") * get(params, "MOT_OMEGA_MAX").powi(2);
        let commands = Commands {
            guided: Command::Guided {
                up: cm("WPNAV_SPEED_UP"),
                down: cm("WPNAV_SPEED_DN"),
            },
            climb_sticks: Command::Sticks {
                angle_max_deg,
                throttle: Throttle::Climb {
                    dead_zone: get(params, "THR_DZ") / 1000.0,
                    up: cm("PILOT_SPEED_UP"),
                    down: cm("PILOT_SPEED_DN"),
                },
            },
            stabilize: Command::Sticks {
                angle_max_deg,
                throttle: Throttle::Hover(weight / max),
            },
        };
        // The targets are checked against the mode the run starts in.
        match scenario.mode {
            FlightMode::Guided | FlightMode::GuidedNogps => {}
            FlightMode::Stabilize
            | FlightMode::AltHold
            | FlightMode::Loiter
            | FlightMode::PosHold => {
                // The sticks command yaw rate, not heading: a yaw target cannot be flown.
                if has(Channel::Yaw) {
                    return Err(refuse("yaw"));
                }
                if scenario.mode == FlightMode::Stabilize && has(Channel::Climb) {
                    return Err(refuse("climb"));
                }
            }
            FlightMode::Land | FlightMode::Rtl | FlightMode::Brake | FlightMode::Auto => {
                if let Some(e) = scenario.schedule.events().first() {
                    return Err(refuse(&format!("{:?}", e.channel).to_lowercase()));
                }
            }
        }
        Ok(commands)
    }

    /// What the vehicle in `mode` is sent; GUIDED with a position target takes no attitude
    /// targets (they would take over from it).
    fn for_mode(&self, mode: Mode, position_target: bool) -> Command {
        match mode {
            Mode::Guided if position_target => Command::None,
            Mode::Guided | Mode::GuidedNoGps => self.guided,
            Mode::AltHold | Mode::Loiter | Mode::PosHold => self.climb_sticks,
            Mode::Stabilize => self.stabilize,
            _ => Command::None,
        }
    }
}

impl Command {
    /// Hands this frame's targets (degrees; climb m/s) to the vehicle.
    fn send(&self, vehicle: &mut Vehicle, now: Micros, target_deg: [f64; 3], climb: f64) {
        match *self {
            Command::Guided { up, down } => {
                let [r, p, y] = target_deg.map(f64::to_radians);
                vehicle.set_attitude_target(
                    now,
                    AttitudeTarget {
                        attitude: UnitQuaternion::from_euler_angles(r, p, y),
                        body_rates: None,
                        thrust: climb_stick(climb, 0.0, up, down),
                    },
                );
            }
            Command::Sticks {
                angle_max_deg,
                throttle,
            } => {
                let throttle = match throttle {
                    Throttle::Climb {
                        dead_zone,
                        up,
                        down,
                    } => climb_stick(climb, dead_zone, up, down),
                    Throttle::Hover(share) => share,
                };
                vehicle.set_pilot_input(PilotInput {
                    roll: target_deg[0] / angle_max_deg,
                    pitch: target_deg[1] / angle_max_deg,
                    yaw_rate: 0.0,
                    throttle,
                });
            }
            Command::None => {}
        }
    }
}

/// Times of every disturbance and fault onset in the plant options.
fn upsets(scenario: &Scenario) -> Vec<f64> {
    let faults = scenario.plant.faults.iter().filter_map(|f| match *f {
        Fault::Motor { at_s, .. }
        | Fault::Sensor { at_s, .. }
        | Fault::GpsGlitch { at_s, .. }
        | Fault::GpsSats { at_s, .. } => Some(at_s),
        // Wrong truth keys upset nothing the vehicle should fly on.
        Fault::TruthOffset { .. } => None,
    });
    scenario
        .plant
        .disturbances
        .iter()
        .map(|d| d.at_s)
        .chain(faults)
        .collect()
}

/// This frame's inputs to the core from the plant: its physics-link reply (the sensor samples,
/// the GPS's solution held between its epochs, and the true state as the link reports it, wrong
/// under a test-only `truth_offset` fault) through the shell's own mapper, so a scenario flies
/// the inputs the autopilot would. The truth always goes along: the core flies on it only with
/// `EST_TRUTH`.
pub fn sensor_inputs(plant: &Plant) -> SensorInputs {
    autopilot_core::plant_inputs::from_reply(&plant.reply()).0
}

/// The plant's home as a geodetic point: where the plant's NED frame is anchored.
fn plant_home(plant: &Plant) -> GeoPoint {
    plant.options().home.point()
}

/// The filter's estimate set against the truth, both in the plant's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Compared {
    /// The estimate, NED from the plant's home, m; north and east NaN without a horizontal
    /// position.
    position: Vector3<f64>,
    /// The estimated velocity, NED, m/s; north and east NaN without a horizontal velocity.
    velocity: Vector3<f64>,
    /// Horizontal distance estimate − truth, m; NaN without a horizontal position.
    horizontal_error: f64,
    /// Estimated minus true height, m.
    vertical_error: f64,
    /// |estimated − true velocity| (3-D), m/s; NaN without a horizontal velocity.
    velocity_error: f64,
}

/// How the filter's frame sits in the plant's: its horizontal origin is a geodetic point (set
/// at its first good fix), mapped through the plant's home; its height datum is where the
/// vehicle booted (the filter's first barometer sample, `nav` module docs), so the truth's
/// height is taken from there.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TruthFrame {
    home: GeoPoint,
    boot_height_m: f64,
}

impl TruthFrame {
    /// The frame of a vehicle that has just taken its first (boot) step on `plant`.
    fn new(plant: &Plant) -> TruthFrame {
        TruthFrame {
            home: plant_home(plant),
            boot_height_m: -plant.state().position.z,
        }
    }

    /// The estimate's horizontal error (NED, z 0; NaN without a horizontal estimate or an
    /// origin) and height error, m, for a filter position `estimate` in its own frame about
    /// `origin` against the true position `truth` (NED from home).
    fn errors(
        &self,
        origin: Option<GeoPoint>,
        estimate: &Vector3<f64>,
        truth: &Vector3<f64>,
        horizontal: bool,
    ) -> (Vector3<f64>, f64) {
        let vertical = (-estimate.z + self.boot_height_m) - (-truth.z);
        let horizontal =
            origin
                .filter(|_| horizontal)
                .map_or(Vector3::new(f64::NAN, f64::NAN, 0.0), |origin| {
                    // The truth as a geodetic point, then in the filter's frame.
                    let e = estimate - self.home.offset(truth).ned_from(&origin);
                    Vector3::new(e.x, e.y, 0.0)
                });
        (horizontal, vertical)
    }

    /// A point NED from the plant's home (m) in the filter's frame about `origin`.
    fn in_filter_frame(&self, origin: &GeoPoint, ned: &Vector3<f64>) -> Vector3<f64> {
        let h = self
            .home
            .offset(&Vector3::new(ned.x, ned.y, 0.0))
            .ned_from(origin);
        Vector3::new(h.x, h.y, ned.z + self.boot_height_m)
    }

    /// A point of the filter's frame about `origin` NED from the plant's home, m.
    fn in_plant_frame(&self, origin: &GeoPoint, v: &Vector3<f64>) -> Vector3<f64> {
        let h = origin
            .offset(&Vector3::new(v.x, v.y, 0.0))
            .ned_from(&self.home);
        Vector3::new(h.x, h.y, v.z - self.boot_height_m)
    }

    /// The filter's solution against the true position and velocity (NED from home).
    fn compare(
        &self,
        nav: &NavFilter,
        position: &Vector3<f64>,
        velocity: &Vector3<f64>,
    ) -> Compared {
        let solution = nav.solution();
        let flags = solution.flags;
        let (e, vertical_error) = self.errors(
            nav.origin(),
            &solution.position_ned,
            position,
            flags.pos_horiz_rel || flags.pos_horiz_abs,
        );
        let v = solution.velocity_ned;
        let (velocity_est, velocity_error) = if flags.velocity_horiz {
            (v, (v - velocity).norm())
        } else {
            (Vector3::new(f64::NAN, f64::NAN, v.z), f64::NAN)
        };
        // The estimate in the plant's frame: the truth plus the error.
        let height = -position.z + vertical_error;
        Compared {
            position: Vector3::new(position.x + e.x, position.y + e.y, -height),
            velocity: velocity_est,
            horizontal_error: e.norm(),
            vertical_error,
            velocity_error,
        }
    }
}

/// What the vehicle is handed each frame: the plant's sensor samples and, only in a truth
/// scenario (`EST_TRUTH = 1`), its true state. A scenario on sensors hands the vehicle no truth
/// at all, whatever the core would do with it: it flies on its sensors by construction.
pub fn vehicle_inputs(plant: &Plant, use_truth: bool) -> SensorInputs {
    let mut inputs = sensor_inputs(plant);
    if !use_truth {
        inputs.truth = None;
    }
    inputs
}

/// The mission's NAV_WAYPOINTs in the plant's frame (north, east of `home`), each with its
/// acceptance radius (param2, else WPNAV_RADIUS `default_radius_m`).
pub fn waypoints(items: &[Item], home: &GeoPoint, default_radius_m: f64) -> Vec<Waypoint> {
    items
        .iter()
        .enumerate()
        .skip(1)
        .filter(|(_, it)| it.command == mission::cmd::NAV_WAYPOINT && mission::is_global(it.frame))
        .map(|(seq, it)| {
            let point = GeoPoint {
                latitude_deg: f64::from(it.x) * 1e-7,
                longitude_deg: f64::from(it.y) * 1e-7,
                altitude_m: home.altitude_m,
            };
            let ne = point.ned_from(home);
            let radius = f64::from(it.params[1]);
            Waypoint {
                item: seq as u16,
                ne_m: [ne.x, ne.y],
                radius_m: if radius > 0.0 {
                    radius
                } else {
                    default_radius_m
                },
            }
        })
        .collect()
}

/// A `[[command]]`'s goal as NED from the plant's home, m.
fn goal_ned(goal: &Goal, home: &GeoPoint) -> Vector3<f64> {
    match *goal {
        Goal::Ned(p) => Vector3::from(p),
        Goal::Global(g) => {
            let point = GeoPoint {
                latitude_deg: g.latitude_deg,
                longitude_deg: g.longitude_deg,
                altitude_m: home.altitude_m,
            };
            let ne = point.ned_from(home);
            Vector3::new(ne.x, ne.y, -g.altitude_m)
        }
    }
}

fn euler_deg(q: &UnitQuaternion<f64>) -> [f64; 3] {
    let (r, p, y) = q.euler_angles();
    [r, p, y].map(f64::to_degrees)
}

/// Flies `scenario` with `seed` and judges it.
pub fn run(scenario: &Scenario, seed: u64) -> Result<Outcome, RunError> {
    let airframe = match &scenario.airframe {
        Some(path) => Airframe::load(path)?,
        None => Airframe::default_quad(),
    };
    run_on(scenario, &airframe, seed)
}

/// Flies `scenario` on `airframe` (instead of the scenario's own) with `seed` and judges it.
pub fn run_on(scenario: &Scenario, airframe: &Airframe, seed: u64) -> Result<Outcome, RunError> {
    let mut plant =
        Plant::new(airframe, scenario.plant.clone(), seed).map_err(|error| RunError::Plant {
            file: scenario.file.clone(),
            error,
        })?;
    let params = parameters(scenario)?;
    let commands = Commands::new(scenario, &params)?;
    let wp_limits = [
        get(&params, "WPNAV_SPEED") / 100.0,
        get(&params, "WPNAV_ACCEL") / 100.0,
        get(&params, "PSC_JERK_XY"),
    ];
    let wp_radius_m = get(&params, "WPNAV_RADIUS") / 100.0;
    let use_truth = scenario.controller.attitude == AttitudeSource::Truth;
    let mut vehicle = Vehicle::new(params);
    vehicle.set_mode(scenario.mode.mode());
    // AUTO's mission executor, over the mission file's items (home's slot first).
    let items: &[Item] = scenario.mission.as_ref().map_or(&[], |m| &m.set.mission);
    let mut auto = Auto::default();

    let now = |plant: &Plant| Micros((plant.time() * 1e6).round() as u64);
    let inputs = |plant: &Plant| vehicle_inputs(plant, use_truth);

    // One disarmed step lets the estimator see gravity. An airborne start was armed long
    // before the run begins, so it skips the pre-arm checks (an adverse start leans past
    // ANGLE_MAX); a start on the ground arms like a pilot would.
    vehicle.step(now(&plant), &inputs(&plant));
    let airborne = scenario.plant.initial.motors_at_hover;
    if airborne {
        vehicle.arm_airborne();
    } else if scenario.mode != FlightMode::Land {
        vehicle.arm(false).map_err(|e| RunError::Setup {
            file: scenario.file.clone(),
            reason: format!("the vehicle would not arm: {e}"),
        })?;
    }
    let truth_frame = TruthFrame::new(&plant);
    let mut watch = EkfWatch::default();
    let mut fence_watch = FenceWatch::new(
        scenario
            .mission
            .as_ref()
            .map(|m| Zones::from_items(&m.set.fence, &plant_home(&plant)))
            .unwrap_or_default(),
    );
    let rejected_at_start = vehicle.nav().counts().gps_rejected;

    let rate_hz = scenario.controller.rate_hz.get();
    let frame_s = 1.0 / rate_hz;
    let frames = (scenario.duration_s * rate_hz).round() as usize;
    let initial_target_deg = [0.0, 0.0, euler_deg(&plant.state().unit_attitude())[2]];
    let mut altitude_target = 0.0 - plant.state().position.z;
    let mut yaw_prev = initial_target_deg[2];
    let mut estimate_yaw_prev = yaw_prev;
    let home = plant_home(&plant);
    let mut samples = Vec::with_capacity(frames);
    let mut pending = scenario.commands.iter().peekable();
    let mut position_target = false;
    let mut mode_commands_s = Vec::new();
    let mut commands_refused = 0;
    for _ in 0..frames {
        let t = plant.time();
        let at = now(&plant);
        // Home is the plant's (the ground under its NED origin), in the filter's frame once it
        // has an origin: an airborne start was never armed where a vehicle sets its home.
        if vehicle.home_ned().is_none()
            && let Some(origin) = vehicle.nav().origin()
        {
            vehicle.set_home_ned(truth_frame.in_filter_frame(&origin, &Vector3::zeros()));
        }
        while let Some(c) = pending.next_if(|c| c.at_s <= t) {
            let refusal = match c.action {
                Action::Mode(m) => {
                    let mode = m.mode();
                    let before = vehicle.mode();
                    let entry = if mode == Mode::Auto && before != Mode::Auto {
                        Auto::check_entry(&vehicle, items)
                    } else {
                        Ok(())
                    };
                    match entry.and_then(|()| vehicle.try_set_mode(mode).map_err(|e| e.to_string()))
                    {
                        Ok(()) => {
                            if vehicle.mode() != before {
                                mode_commands_s.push(t);
                                position_target = false;
                            }
                            None
                        }
                        Err(e) => Some(format!("Mode change to {} failed: {e}", mode.name())),
                    }
                }
                Action::Goto(goal) => match vehicle.nav().origin() {
                    None => Some("Position target refused: requires position".to_string()),
                    Some(origin) => {
                        let target = PositionTarget {
                            position: Some(
                                truth_frame.in_filter_frame(&origin, &goal_ned(&goal, &home)),
                            ),
                            yaw: c.yaw_deg.map(f64::to_radians),
                            ..PositionTarget::default()
                        };
                        match vehicle.set_position_target(at, target) {
                            Ok(()) => {
                                position_target = true;
                                None
                            }
                            Err(e) => Some(format!("Position target refused: {e}")),
                        }
                    }
                },
            };
            if let Some(text) = refusal {
                commands_refused += 1;
                watch.say(t, super::announce::Kind::Other, text);
            }
        }
        let target_deg: [f64; 3] = std::array::from_fn(|i| {
            let channel = Axis::ALL[i].channel();
            scenario.schedule.value(channel, initial_target_deg[i], t)
        });
        let climb = scenario.schedule.value(Channel::Climb, 0.0, t);
        commands.for_mode(vehicle.mode(), position_target).send(
            &mut vehicle,
            at,
            target_deg,
            climb,
        );
        // The executor steps before the vehicle, as the services run it.
        for event in auto.step(at, &mut vehicle, items) {
            if let AutoEvent::Text(_, text) = event {
                watch.say(t, super::announce::Kind::Other, text);
            }
        }
        let out = vehicle.step(at, &inputs(&plant));
        watch.update(&mut vehicle, at, t);
        for (kind, text) in fence_watch.update(&mut vehicle, at) {
            watch.say(t, kind, text);
        }
        let state = plant.state();
        let truth = state.unit_attitude();
        let status = vehicle.status();
        let nav = vehicle.nav();
        let solution = nav.solution();
        let mut attitude_deg = euler_deg(&truth);
        attitude_deg[2] = unwrap_deg(attitude_deg[2], yaw_prev);
        yaw_prev = attitude_deg[2];
        let mut estimate_deg = euler_deg(&solution.attitude);
        estimate_deg[2] = unwrap_deg(estimate_deg[2], estimate_yaw_prev);
        estimate_yaw_prev = estimate_deg[2];
        let compared = truth_frame.compare(nav, &state.position, &state.velocity);
        let position_target_m = nav
            .origin()
            .zip(status.position_target)
            .map_or([f64::NAN; 3], |(origin, p)| {
                truth_frame.in_plant_frame(&origin, &p).into()
            });
        samples.push(Sample {
            t,
            target_deg,
            attitude_deg,
            estimate_deg,
            estimate_error_deg: solution.attitude.angle_to(&truth).to_degrees(),
            rates_deg_s: state.rates.map(f64::to_degrees).into(),
            pwm_us: out.pwm_us,
            // 0 − z rather than −z: on the ground z is 0.0 and the CSV would read "-0".
            altitude_m: 0.0 - state.position.z,
            altitude_target_m: altitude_target,
            saturated: status.saturated,
            torque_nm: status.torque.into(),
            position_ned_m: state.position.into(),
            position_est_m: compared.position.into(),
            altitude_est_m: 0.0 - compared.position.z,
            velocity_ned_m_s: state.velocity.into(),
            velocity_est_m_s: compared.velocity.into(),
            horizontal_error_m: compared.horizontal_error,
            vertical_error_m: compared.vertical_error,
            velocity_error_m_s: compared.velocity_error,
            gps_glitching: solution.flags.gps_glitching,
            gps_rejected: nav.counts().gps_rejected - rejected_at_start,
            mode: status.mode.number(),
            armed: status.armed,
            position_target_m,
            wp_distance_m: status.wp_distance.unwrap_or(f64::NAN),
            xtrack_error_m: status.xtrack_error,
            mission_item: auto.current(),
        });
        plant.step(&out.pwm_us, frame_s);
        altitude_target += climb * frame_s;
    }

    let trajectory = Trajectory { samples };
    let info = RunInfo {
        schedule: &scenario.schedule,
        initial_target_deg,
        upsets_s: upsets(scenario),
        estimator_in_loop: !use_truth,
        announcements: &watch.announcements,
        frame_s,
        duration_s: scenario.duration_s,
        estimator_from_s: scenario.estimator_from_s,
        position_from_s: scenario.position_from_s,
        mode_commands_s,
        commands_refused,
        waypoints: scenario
            .mission
            .as_ref()
            .map(|m| waypoints(&m.set.mission, &home, wp_radius_m))
            .unwrap_or_default(),
        wp_limits,
    };
    let figures = evaluate::figures(&trajectory, &info);
    let verdict = scenario.expect.judge(&figures);
    Ok(Outcome {
        name: scenario.name.clone(),
        seed,
        duration_s: scenario.duration_s,
        description: scenario.description.clone(),
        estimator_in_loop: !use_truth,
        trajectory,
        figures,
        verdict,
        announcements: watch.announcements,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn a_target_the_mode_cannot_fly_is_refused() {
        let text = "duration_s = 1\nmode = \"alt_hold\"\n[[target]]\nkind = \"step\"\naxis = \"yaw\"\nat_s = 0.1\nvalue = 10\n";
        let scenario = Scenario::parse(Path::new("yaw.toml"), text).unwrap();
        let err = run(&scenario, 0).unwrap_err().to_string();
        assert_eq!(
            err,
            "yaw.toml: yaw targets cannot be flown in mode alt_hold"
        );
    }

    #[test]
    fn a_scenario_on_sensors_hands_the_vehicle_no_truth() {
        let plant = Plant::new(
            &Airframe::default_quad(),
            crate::plant::PlantOptions::default(),
            1,
        )
        .unwrap();
        assert!(vehicle_inputs(&plant, false).truth.is_none());
        assert!(vehicle_inputs(&plant, false).gyro.is_some());
        assert!(vehicle_inputs(&plant, true).truth.is_some());
    }

    /// The runner and the autopilot's shell map one plant reply to the same inputs (the shell
    /// gets the reply as bytes over the physics link: the same up to the JSON's last digit).
    /// Under EST_TRUTH the rates are the gyro's, as the shell has them (the runner once handed
    /// the vehicle the true rates, which the link does not carry).
    #[test]
    fn the_runner_and_the_shell_map_one_reply_to_the_same_inputs() {
        let mut plant = Plant::new(
            &Airframe::default_quad(),
            crate::plant::PlantOptions::default(),
            7,
        )
        .unwrap();
        for _ in 0..400 {
            plant.step(&[1500.0; 4], 1.0 / 400.0);
        }
        let reply = plant.reply();
        let runner = vehicle_inputs(&plant, true);
        assert_eq!(runner, autopilot_core::plant_inputs::from_reply(&reply).0);
        let truth = runner.truth.unwrap();
        assert_eq!(Some(truth.rates), runner.gyro);
        assert_ne!(
            truth.rates,
            plant.state().rates,
            "the gyro is noisy and biased"
        );

        let mut bytes = Vec::new();
        reply.encode_into(&mut bytes);
        let received = physics_link::StateReply::decode(&bytes).unwrap();
        let shell = autopilot_core::plant_inputs::from_reply(&received).0;
        let shell_truth = shell.truth.unwrap();
        assert!((shell_truth.rates - truth.rates).norm() < 1e-15);
        assert!(shell_truth.attitude.angle_to(&truth.attitude) < 1e-12);
        assert!((shell_truth.position_ned - truth.position_ned).norm() < 1e-12);
        assert_eq!(shell.gps.is_some(), runner.gps.is_some());
        assert_eq!(shell.baro_pressure_pa, runner.baro_pressure_pa);
    }

    #[test]
    fn the_truth_is_compared_in_the_filters_frame() {
        // A filter whose origin is 30 m north and 40 m east of the plant's home, booted at
        // 10 m: its (0, 0, 0) is the truth at (30, 40, −10).
        let home = GeoPoint::CMAC;
        let frame = TruthFrame {
            home,
            boot_height_m: 10.0,
        };
        let origin = home.offset(&Vector3::new(30.0, 40.0, 0.0));
        let truth = Vector3::new(31.0, 40.0, -10.5);
        let (e, v) = frame.errors(Some(origin), &Vector3::zeros(), &truth, true);
        assert!((e.x + 1.0).abs() < 1e-3 && e.y.abs() < 1e-3, "{e:?}");
        assert!((v + 0.5).abs() < 1e-12, "height error {v}");
        assert!(
            frame
                .errors(None, &Vector3::zeros(), &truth, true)
                .0
                .x
                .is_nan()
        );
        assert!(
            frame
                .errors(Some(origin), &Vector3::zeros(), &truth, false)
                .0
                .x
                .is_nan()
        );
    }

    #[test]
    fn climb_stick_inverts_the_cores_mapping() {
        // Mid holds; full stick is full rate; the dead band is skipped either way.
        assert_eq!(climb_stick(0.0, 0.1, 2.5, 1.5), 0.5);
        assert_eq!(climb_stick(2.5, 0.1, 2.5, 1.5), 1.0);
        assert_eq!(climb_stick(-1.5, 0.1, 2.5, 1.5), 0.0);
        assert!((climb_stick(1.25, 0.0, 2.5, 1.5) - 0.75).abs() < 1e-12);
        assert!((climb_stick(1.25, 0.1, 2.5, 1.5) - 0.8).abs() < 1e-12);
    }
}
