//! The vehicle: modes, arming, the estimator and the loops stepped with explicit time.

use crate::altitude::{AltitudeConfig, AltitudeController, ThrustDemand};
use crate::attitude::{
    AttitudeConfig, AttitudeController, AttitudeDemand, Axis, AxisConfig, euler,
};
use crate::design::{self, AxisGains};
use crate::estimator::{Health, wrap_pi};
use crate::mixer::Mixer;
use crate::modes::{Mode, PilotInput};
use crate::motor::MotorLine;
use crate::nav::{NavConfig, NavFilter};
use crate::params::{AxisIds, Id, ParamError, Params};
use crate::pid::{Law, PidConfig, PidTerms};
use crate::position::{
    self, Limits, PositionConfig, PositionController, Shaper, TargetError, WaypointNav,
};
use crate::profile::AxisModel;
use crate::sensors::{Micros, MotorOutputs, SensorInputs};
use crate::spool::{Desired, Spool, SpoolState};
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use thiserror::Error;

/// GUID_OPTIONS bit 3: the attitude target's thrust is collective thrust, not climb rate.
pub(crate) const GUID_OPTION_THRUST: u32 = 1 << 3;

/// An attitude target (SET_ATTITUDE_TARGET) for GUIDED and GUIDED_NOGPS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTarget {
    /// Desired attitude body→NED.
    pub attitude: UnitQuaternion<f64>,
    /// Body-rate reference added to the rate terms, rad/s.
    pub body_rates: Option<Vector3<f64>>,
    /// 0…1: climb rate by default (0.5 holds, 0 descends at WPNAV_SPEED_DN, 1 climbs at
    /// WPNAV_SPEED_UP); with GUID_OPTIONS bit 3 the share of full collective thrust.
    pub thrust: f64,
}

/// A GUIDED position / velocity / acceleration target (SET_POSITION_TARGET_LOCAL_NED and
/// _GLOBAL_INT, DO_REPOSITION): NED about the navigation filter's origin, m, m/s, m/s²; what is
/// None was ignored by the sender's type_mask.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PositionTarget {
    /// Where to go and hold, m NED.
    pub position: Option<Vector3<f64>>,
    /// Velocity to fly (fed forward on a position; alone, flown until GUID_TIMEOUT), m/s NED.
    pub velocity: Option<Vector3<f64>>,
    /// Acceleration fed forward, m/s² NED (horizontal only).
    pub accel: Option<Vector3<f64>>,
    /// Heading to turn to, rad from north.
    pub yaw: Option<f64>,
    /// Yaw rate, rad/s.
    pub yaw_rate: Option<f64>,
}

/// Why a position target or a mode change was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum PositionError {
    /// A coordinate, rate or heading is not finite, or the target has nothing in it.
    #[error("target is not finite")]
    NotFinite,
    /// Position targets are flown in GUIDED only.
    #[error("not in GUIDED")]
    NotGuided,
    /// The mode needs a position estimate and there is none (ArduCopter: "requires position").
    #[error("requires position")]
    NoPosition,
    /// RTL needs home (set at arming with a position, or by DO_SET_HOME).
    #[error("requires home")]
    NoHome,
    /// AUTO's targets are flown in AUTO only.
    #[error("not in AUTO")]
    NotAuto,
}

/// What AUTO flies, set by the mission executor (`mission::auto::Auto`) item by item:
/// ArduCopter's mode_auto sub-modes, flown with the pieces GUIDED and RTL fly (the shaped
/// target, `WaypointNav`, the take-off climb, RTL's stages, LAND's descent). Points are m NED
/// about the navigation filter's origin; heights m up in its datum.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum AutoTarget {
    /// Hold where the target is at a steady height; landed, stay on the ground at idle
    /// (waiting for MISSION_START).
    Hold,
    /// Climb straight up to this height, holding position (NAV_TAKEOFF).
    Takeoff(f64),
    /// Fly the straight leg from where the target is to `to` at WPNAV_SPEED (DO_CHANGE_SPEED's),
    /// at `to`'s height; arrived within `radius` m of it, the leg's target there.
    Waypoint {
        /// Destination, m NED.
        to: Vector3<f64>,
        /// Acceptance radius, m.
        radius: f64,
    },
    /// Hold at this point (arrived within WPNAV_RADIUS).
    Loiter(Vector3<f64>),
    /// Circle `center` at its height, `radius` m, `rate` rad/s (positive clockwise seen from
    /// above), speeding up within WPNAV_ACCEL; [`AutoProgress::circled`] counts the angle.
    Circle {
        /// Centre, m NED.
        center: Vector3<f64>,
        /// Radius, m (> 0).
        radius: f64,
        /// Angular rate, rad/s.
        rate: f64,
    },
    /// Descend at LAND_SPEED over this point (None: where the target is), land and disarm.
    Land(Option<Vector2<f64>>),
    /// RTL's stages (climb to RTL_ALT, fly home, land, disarm).
    Rtl,
}

/// How the AUTO target is going, from the last step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AutoProgress {
    /// Take-off height reached; waypoint reached (within its radius and height, the leg's
    /// target there); loiter point within WPNAV_RADIUS.
    pub arrived: bool,
    /// Angle flown around a circle, rad.
    pub circled: f64,
    /// Where the vehicle is, m north and east, by the position its loops fly on.
    pub position: Option<Vector2<f64>>,
}

/// AUTO's state in the vehicle: the target, its leg or circle, its progress.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AutoState {
    target: AutoTarget,
    leg: Option<WaypointNav>,
    /// Circle: the angle (rad from north, clockwise) and rate (rad/s) now.
    circle: Option<(f64, f64)>,
    progress: AutoProgress,
}

impl Default for AutoState {
    fn default() -> Self {
        AutoState {
            target: AutoTarget::Hold,
            leg: None,
            circle: None,
            progress: AutoProgress::default(),
        }
    }
}

impl From<TargetError> for PositionError {
    fn from(_: TargetError) -> Self {
        PositionError::NotFinite
    }
}

/// BRAKE's deceleration, m/s² (ArduCopter's BRAKE_MODE_DECEL_RATE 750 cm/s²), cut to what the
/// lean can give.
const BRAKE_DECEL: f64 = 7.5;

/// Where RTL is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum RtlStage {
    /// Climbing (holding position) to this height, m up.
    Climb(f64),
    /// Flying the leg home at this height.
    Return(WaypointNav, f64),
    /// Descending over home at LAND_SPEED; disarms on the ground.
    Land,
}

/// Largest roll and pitch body-rate reference an attitude target may add, rad/s (yaw: PILOT_Y_RATE).
pub const BODY_RATE_MAX: f64 = 0.5;

/// Share of the hover authority a roll or pitch plan may brake with to stay inside ANGLE_MAX
/// (`attitude::keep_inside`): what the plans were flown with before ATC_RLL_FF/ATC_PIT_FF came
/// down to 0.25.
const BRAKE_SHARE: f64 = 0.85;

/// How far a roll or pitch rate reference may lean the vehicle past its angle target, rad (2°).
const RATE_LEAN_MARGIN: f64 = 0.035;

/// `q` with its lean (the angle between its body z axis and down) limited to `max` rad, its
/// heading kept: `q` is split into a swing about a horizontal axis and a twist about body z
/// (`q = swing · twist`), and the swing's angle is cut to `max`. An upside-down target has no
/// twist to keep (q = [0, x, y, 0]); its swing is the whole rotation.
pub fn limit_lean(q: &UnitQuaternion<f64>, max: f64) -> UnitQuaternion<f64> {
    let c = q.quaternion();
    let twist_norm = c.w.hypot(c.k);
    let twist = if twist_norm > 1e-9 {
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(
            c.w / twist_norm,
            0.0,
            0.0,
            c.k / twist_norm,
        ))
    } else {
        UnitQuaternion::identity()
    };
    let swing = q * twist.inverse();
    match swing.axis_angle() {
        Some((axis, angle)) if angle > max => UnitQuaternion::from_axis_angle(&axis, max) * twist,
        _ => *q,
    }
}

/// Roll and pitch sticks (−1…1 each) as lean angles (rad): each stick commands up to `max`,
/// and the combined lean is held to `max` as ArduCopter's circular limit does (full roll and
/// pitch together give `max/√2` on each axis, not `max` on both).
pub fn stick_lean(roll: f64, pitch: f64, max: f64) -> (f64, f64) {
    let finite = |v: f64| {
        if v.is_finite() {
            v.clamp(-1.0, 1.0)
        } else {
            0.0
        }
    };
    let (r, p) = (finite(roll) * max, finite(pitch) * max);
    let total = r.hypot(p);
    if total > max {
        (r * max / total, p * max / total)
    } else {
        (r, p)
    }
}

/// Why arming was refused.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum ArmError {
    /// LAND cannot be armed in.
    #[error("cannot arm in {}", .0.name())]
    Mode(Mode),
    /// No attitude estimate to fly on (no gyro, or never saw gravity).
    #[error("attitude estimate not ready (gyro {gyro}, initialised {initialised})")]
    Estimator {
        /// Gyro live.
        gyro: bool,
        /// Initialised from the accelerometer.
        initialised: bool,
    },
    /// Throttle must be low to arm in STABILIZE and ALT_HOLD.
    #[error("throttle not low ({0:.2})")]
    Throttle(f64),
    /// Leaning more than ANGLE_MAX.
    #[error("leaning {0:.1} deg, more than ANGLE_MAX")]
    Tilt(f64),
    /// A mode that needs a position, and no 3-D GPS fix (ARMING_CHECK GPS bit).
    #[error("Need 3D Fix")]
    NeedGpsFix,
    /// The navigation filter's attitude is not good (ARMING_CHECK INS bit).
    #[error("EKF attitude is bad")]
    EkfAttitude,
    /// The GPS is being refused as a glitch (ARMING_CHECK GPS bit).
    #[error("GPS glitching")]
    GpsGlitching,
    /// A fix, but the filter has no horizontal position yet (ARMING_CHECK GPS bit).
    #[error("Need Position Estimate")]
    NeedPosition,
    /// A setup procedure drives the outputs (the motor test, ESC calibration): never armed
    /// through, forced or not.
    #[error("{0} running")]
    OutputsBusy(&'static str),
}

/// Outputs a setup procedure drives while the vehicle is disarmed (the motor test, ESC
/// calibration; `mav::setup`): servo order, µs. The flight loop's disarmed guard lets only these
/// through, within MOT_PWM_MIN..=MOT_PWM_MAX.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TestOutputs {
    /// Pulse width per servo channel, µs.
    pub pwm_us: [f64; 4],
    /// What drives them, for the arming refusal ("Motor Test").
    pub what: &'static str,
}

/// ARMING_CHECK bits (ArduCopter's): all, GPS, INS.
const ARMING_CHECK_ALL: u32 = 1;
const ARMING_CHECK_GPS: u32 = 1 << 3;
const ARMING_CHECK_INS: u32 = 1 << 4;

/// Modes that fly on a horizontal position (ArduCopter's `requires_GPS`): their pre-arm checks
/// ask for a fix and the EKF failsafe acts in them.
pub fn needs_position(mode: Mode) -> bool {
    mode.needs_position()
}

/// Everything the inspection API shows about the last step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status {
    /// Current mode.
    pub mode: Mode,
    /// Armed.
    pub armed: bool,
    /// Attitude the controller used (the estimate, or the truth with EST_TRUTH).
    pub attitude: UnitQuaternion<f64>,
    /// The estimator's attitude.
    pub estimate: UnitQuaternion<f64>,
    /// Estimator health.
    pub health: Health,
    /// Attitude target of the last step.
    pub attitude_target: UnitQuaternion<f64>,
    /// Reference angles (feed-forward profile) roll, pitch, yaw, rad.
    pub reference: [f64; 3],
    /// PID terms roll, pitch, yaw (N m).
    pub pid: [PidTerms; 3],
    /// Altitude loop terms (N).
    pub altitude_pid: PidTerms,
    /// Height used by the altitude loop (m, up) and its target.
    pub height: f64,
    /// Climb rate used by the altitude loop, m/s (up).
    pub climb: f64,
    /// Height target, when the loop holds one.
    pub height_target: Option<f64>,
    /// Collective thrust demanded (N).
    pub thrust: f64,
    /// Torque demanded (N m, FRD).
    pub torque: Vector3<f64>,
    /// The mixer had to cut a demand this step.
    pub saturated: bool,
    /// Outputs of the step.
    pub pwm_us: [f64; 4],
    /// The motors' spool state (ArduCopter's AP_Motors).
    pub spool: SpoolState,
    /// The position controller's target this step, m NED (horizontal from the shaped
    /// target, down from the height target), in a mode flying one.
    pub position_target: Option<Vector3<f64>>,
    /// Horizontal distance to where the mode is going, m (NAV_CONTROLLER_OUTPUT.wp_dist).
    pub wp_distance: Option<f64>,
    /// Distance right of the leg being flown, m (NAV_CONTROLLER_OUTPUT.xtrack_error).
    pub xtrack_error: f64,
}

/// Everything derived from the parameters.
#[derive(Debug, Clone, PartialEq)]
struct Config {
    period: f64,
    attitude: AttitudeConfig,
    altitude: AltitudeConfig,
    nav: NavConfig,
    gravity: f64,
    mixer: Mixer,
    line: MotorLine,
    max_thrust: f64,
    use_truth: bool,
    arming_check: u32,
    thrust_is_collective: bool,
    guid_timeout: f64,
    land_speed: f64,
    land_det_time: f64,
    spool_time: f64,
    disarm_delay: f64,
    takeoff_slew: f64,
    pilot_takeoff_alt: f64,
    angle_max: f64,
    yaw_rate_max: f64,
    pilot_up: f64,
    pilot_down: f64,
    guided_up: f64,
    guided_down: f64,
    throttle_dead_zone: f64,
    position: PositionConfig,
    wp_limits: Limits,
    wp_radius: f64,
    loiter: Limits,
    loiter_brake: f64,
    rtl_alt: f64,
    /// COMPASS_OFS/DIA/ODI: the compass calibration's correction of the raw field.
    compass: crate::calibration::compass::Correction,
    /// The IMU calibration (INS_*, AHRS_TRIM_*), applied to every sample before the filter.
    imu_cal: crate::calibration::ImuCorrection,
}

impl Config {
    fn from_params(p: &Params) -> Config {
        let g = |id| p.get(id);
        let line = MotorLine {
            slope: g(Id::MotOmsqSlope),
            offset: g(Id::MotOmsqOffset),
            pwm_min: g(Id::MotPwmMin),
            pwm_max: g(Id::MotPwmMax),
        };
        let omega_sq_max =
            (g(Id::MotOmegaMax) * g(Id::MotOmegaMax)).min(line.omega_sq(line.pwm_max));
        let mixer = Mixer::new(
            g(Id::MotKt),
            g(Id::MotKq),
            g(Id::VehArm),
            line.omega_sq(g(Id::MotPwmIdle)),
            omega_sq_max,
        );
        use Id::*;
        Config {
            period: 1.0 / g(SchedLoopRate),
            attitude: attitude_config(p, &mixer),
            altitude: altitude_config(p),
            nav: NavConfig::from_params(p),
            gravity: g(VehGravity),
            max_thrust: 4.0 * g(MotKt) * omega_sq_max,
            mixer,
            line,
            use_truth: g(EstTruth) != 0.0,
            compass: crate::calibration::compass::Correction::from_params(p),
            arming_check: g(ArmingCheck) as u32,
            thrust_is_collective: (g(GuidOptions) as u32) & GUID_OPTION_THRUST != 0,
            guid_timeout: g(GuidTimeout),
            land_speed: g(LandSpeed) * 0.01,
            land_det_time: g(LandDetTime),
            spool_time: g(MotSpoolTime),
            disarm_delay: g(DisarmDelay),
            takeoff_slew: g(TkoffSlewTime),
            pilot_takeoff_alt: g(PilotTkoffAlt) * 0.01,
            angle_max: (g(AngleMax) * 0.01).to_radians(),
            yaw_rate_max: g(PilotYRate).to_radians(),
            pilot_up: g(PilotSpeedUp) * 0.01,
            pilot_down: g(PilotSpeedDn) * 0.01,
            guided_up: g(WpnavSpeedUp) * 0.01,
            guided_down: g(WpnavSpeedDn) * 0.01,
            throttle_dead_zone: g(ThrDz) * 1e-3,
            position: PositionConfig {
                pos_p: g(PscPosxyP),
                vel_p: g(PscVelxyP),
                vel_i: g(PscVelxyI),
                vel_d: g(PscVelxyD),
                vel_imax: g(PscVelxyImax) * 0.01,
                lean_max: position::lean_limit(
                    (g(AngleMax) * 0.01).to_radians(),
                    g(VehMass) * g(VehGravity),
                    4.0 * g(MotKt) * omega_sq_max,
                ),
                gravity: g(VehGravity),
            },
            wp_limits: Limits {
                speed: g(WpnavSpeed) * 0.01,
                accel: g(WpnavAccel) * 0.01,
                jerk: g(PscJerkXy),
            },
            wp_radius: g(WpnavRadius) * 0.01,
            loiter: Limits {
                speed: g(LoitSpeed) * 0.01,
                accel: g(LoitAccMax) * 0.01,
                jerk: g(PscJerkXy),
            },
            loiter_brake: g(LoitBrkAccel) * 0.01,
            rtl_alt: g(RtlAlt) * 0.01,
            imu_cal: crate::calibration::ImuCorrection::from_params(p),
        }
    }
}

/// The attitude loops: each axis's gains from its ATC_* parameters, its plant model from the
/// airframe (roll and pitch lag by the motor's time constant, yaw by the short effective lag
/// of `design::yaw_lag`).
fn attitude_config(p: &Params, mixer: &Mixer) -> AttitudeConfig {
    let g = |id| p.get(id);
    let hover = g(Id::VehMass) * g(Id::VehGravity);
    let law = if g(Id::AtcLaw) == 0.0 {
        Law::Modified
    } else {
        Law::Classical
    };
    let tau = g(Id::MotTau);
    let yaw_lag = design::yaw_lag(tau, g(Id::MotJRotor), g(Id::MotKq), g(Id::MotKt), hover);
    let axis = |ids: AxisIds, inertia: f64, tau: f64, k: usize| AxisConfig {
        pid: PidConfig {
            gains: AxisGains {
                kp: g(ids.kp),
                ki: g(ids.ki),
                kd: g(ids.kd),
                kd2: g(ids.kd2),
            },
            imax: g(ids.imax),
            out_max: g(ids.tmax),
            setpoint_weight: g(ids.spw),
            law,
            // Roll and pitch only: their clip is what binds on a slow plant (the yaw lag is
            // the short effective one of `design::yaw_lag`).
            overdrive: if k < 2 { g(Id::AtcOverdrive) } else { 0.0 },
            lag: tau,
        },
        model: AxisModel {
            inertia,
            tau,
            u_max: g(ids.ff) * mixer.authority(k, hover),
        },
        brake_max: BRAKE_SHARE * mixer.authority(k, hover),
    };
    AttitudeConfig {
        axes: [
            axis(AxisIds::ROLL, g(Id::VehIxx), tau, 0),
            axis(AxisIds::PITCH, g(Id::VehIyy), tau, 1),
            axis(AxisIds::YAW, g(Id::VehIzz), yaw_lag, 2),
        ],
        accel_hz: g(Id::AtcAccFltHz),
        lean_max: (g(Id::AngleMax) * 0.01).to_radians(),
    }
}

/// The altitude loop: the ALT_* gains on the modified law, the vehicle's mass and gravity.
fn altitude_config(p: &Params) -> AltitudeConfig {
    let g = |id| p.get(id);
    use Id::*;
    AltitudeConfig {
        pid: PidConfig {
            gains: AxisGains {
                kp: g(AltKp),
                ki: g(AltKi),
                kd: g(AltKd),
                kd2: g(AltKd2),
            },
            imax: g(AltImax),
            out_max: g(AltTmax),
            setpoint_weight: 1.0,
            law: Law::Modified,
            overdrive: 0.0,
            lag: 0.0,
        },
        mass: g(VehMass),
        gravity: g(VehGravity),
        accel_hz: g(AtcAccFltHz),
        leash: g(AltLeash),
        accel_max: g(PilotAccelZ) * 0.01,
    }
}

/// The vehicle core: explicit time in, motor PWM out (docs/design.md §1).
#[derive(Debug, Clone)]
pub struct Vehicle {
    params: Params,
    cfg: Config,
    mode: Mode,
    armed: bool,
    last_step: Option<Micros>,
    nav: NavFilter,
    attitude: AttitudeController,
    altitude: AltitudeController,
    pilot: PilotInput,
    guided: Option<(Micros, AttitudeTarget)>,
    yaw_hold: Option<f64>,
    on_ground_for: f64,
    /// On the ground by the land detector (true from arming until a climb or hover thrust).
    landed: bool,
    /// Height where the vehicle was last known on the ground (lift-off is judged from it).
    ground_height: Option<f64>,
    /// How long the thrust has been low and the height steady, s (the land detector).
    low_for: f64,
    /// How long of `low_for` the vehicle has not been accelerating either, s (landed after
    /// LAND_DET_TIME of it).
    still_for: f64,
    /// How long the accelerometer has shown the ground holding the vehicle up while landed, s.
    supported_for: f64,
    /// Sitting on the ground since arming or landing (the ground seen holding it, not yet flown):
    /// the attitude loop idles or is relaxed. Never set by an airborne arming at hover thrust.
    on_ground: bool,
    /// The land detector saw this touchdown from flight (so the ground, not a pivot, holds it).
    touched_down: bool,
    /// The land detector's "maybe landed": low thrust and no vertical motion for
    /// MAYBE_LANDED_S; the attitude loop is relaxed (touching down, it cannot turn the frame).
    maybe_landed: bool,
    spool: Spool,
    /// GUIDED NAV_TAKEOFF goal, m up in the estimate's datum.
    takeoff: Option<f64>,
    /// ALT_HOLD PILOT_TKOFF_ALT goal, m up.
    pilot_takeoff: Option<f64>,
    /// Thrust of a climb-rate take-off from the ground until lift-off, N (TKOFF_SLEW_TIME ramp).
    takeoff_thrust: f64,
    /// When the vehicle last started sitting landed at zero throttle (DISARM_DELAY).
    idle_since: Option<Micros>,
    /// LAND's climb rate, ramping to −LAND_SPEED, m/s; None until the descent starts (from the
    /// climb rate the vehicle has then).
    land_rate: Option<f64>,
    /// The earth-frame acceleration without gravity, low-passed at LAND_ACCEL_CUTOFF_HZ, m/s²
    /// (ArduCopter's land_accel_ef_filter).
    land_accel: Vector3<f64>,
    saturated: bool,
    truth_seen: bool,
    /// Euler angles `status.attitude_target` was built from: the quaternion costs three sine
    /// and cosine pairs a step, and targets rarely change.
    target_euler: Option<[f64; 3]>,
    /// The horizontal loop and its shaped target (None: re-anchored at the vehicle next time).
    pos_ctl: PositionController,
    shaper: Option<Shaper>,
    /// GUIDED's position / velocity target and when it came.
    guided_pos: Option<(Micros, PositionTarget)>,
    /// DO_CHANGE_SPEED's horizontal speed, m/s (replaces WPNAV_SPEED until the mode changes).
    speed_override: Option<f64>,
    /// CONDITION_YAW: heading to turn to (rad) at this rate (rad/s).
    yaw_goal: Option<(f64, f64)>,
    /// Home, m NED about the filter's origin (set at arming with a position, or by the GCS).
    home: Option<Vector3<f64>>,
    rtl: Option<RtlStage>,
    /// Rally points, m NED about the filter's origin ([`Vehicle::set_rally_points`]), and
    /// where the RTL in progress goes: home or one of them, chosen as RTL starts.
    rally: Vec<Vector3<f64>>,
    rtl_dest: Option<Vector3<f64>>,
    auto: AutoState,
    /// Horizontal distance to the goal and cross-track error of the last step.
    nav_report: (Option<f64>, f64),
    status: Status,
    /// The outputs a setup procedure drives while disarmed.
    test_outputs: Option<TestOutputs>,
}

impl Vehicle {
    /// A disarmed vehicle in STABILIZE with these parameters.
    pub fn new(params: Params) -> Vehicle {
        let cfg = Config::from_params(&params);
        let pwm_min = cfg.line.pwm_min;
        Vehicle {
            params,
            cfg,
            mode: Mode::Stabilize,
            armed: false,
            last_step: None,
            nav: NavFilter::default(),
            attitude: AttitudeController::default(),
            altitude: AltitudeController::default(),
            pilot: PilotInput::default(),
            guided: None,
            yaw_hold: None,
            on_ground_for: 0.0,
            landed: true,
            ground_height: None,
            land_accel: Vector3::zeros(),
            low_for: 0.0,
            still_for: 0.0,
            supported_for: 0.0,
            on_ground: false,
            touched_down: false,
            maybe_landed: false,
            spool: Spool::default(),
            takeoff: None,
            pilot_takeoff: None,
            takeoff_thrust: 0.0,
            idle_since: None,
            land_rate: None,
            saturated: false,
            truth_seen: false,
            target_euler: None,
            pos_ctl: PositionController::default(),
            shaper: None,
            guided_pos: None,
            speed_override: None,
            yaw_goal: None,
            home: None,
            rtl: None,
            rally: Vec::new(),
            rtl_dest: None,
            auto: AutoState::default(),
            nav_report: (None, 0.0),
            status: Status {
                mode: Mode::Stabilize,
                armed: false,
                attitude: UnitQuaternion::identity(),
                estimate: UnitQuaternion::identity(),
                health: Health::default(),
                attitude_target: UnitQuaternion::identity(),
                reference: [0.0; 3],
                pid: [PidTerms::default(); 3],
                altitude_pid: PidTerms::default(),
                height: 0.0,
                climb: 0.0,
                height_target: None,
                thrust: 0.0,
                torque: Vector3::zeros(),
                saturated: false,
                pwm_us: [pwm_min; 4],
                spool: SpoolState::ShutDown,
                position_target: None,
                wp_distance: None,
                xtrack_error: 0.0,
            },
            test_outputs: None,
        }
    }

    /// A setup procedure's outputs while disarmed (None: it ended); arming is refused while
    /// they are set.
    pub fn set_test_outputs(&mut self, outputs: Option<TestOutputs>) {
        self.test_outputs = outputs;
    }

    /// The setup procedure's outputs in force (never while armed).
    pub fn test_outputs(&self) -> Option<TestOutputs> {
        self.test_outputs.filter(|_| !self.armed)
    }

    /// Collective thrust at full motor speed, N (what CTUN's throttle figures are shares of).
    pub fn max_thrust(&self) -> f64 {
        self.cfg.max_thrust
    }

    /// The parameter table's current values.
    pub fn params(&self) -> &Params {
        &self.params
    }

    /// Set a parameter (refused values keep the old one); takes effect on the next step.
    pub fn set_param(&mut self, name: &str, value: f64) -> Result<(), ParamError> {
        self.params.set(name, value)?;
        self.cfg = Config::from_params(&self.params);
        Ok(())
    }

    /// Current mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Armed.
    pub fn is_armed(&self) -> bool {
        self.armed
    }

    /// On the ground, as ArduCopter's land detector means it: disarmed, or armed and not yet
    /// lifted off (thrust below half of hover and not climbing), or back down (low thrust
    /// and no vertical motion for LAND_DET_TIME). A GCS disarm is refused otherwise.
    pub fn is_landed(&self) -> bool {
        !self.armed || self.landed
    }

    /// The navigation filter: its solution, origin, last GPS epoch and counts.
    pub fn nav(&self) -> &NavFilter {
        &self.nav
    }

    /// The barometer calibration: `pressure_pa` is the height datum from now on (height 0 here).
    pub fn reset_height_datum(&mut self, pressure_pa: f64) {
        self.nav.reset_height_datum(pressure_pa);
    }

    /// The IMU's corrections changed under a calibration: the filter's learned gyro and
    /// accelerometer biases are of the old ones (ArduPilot resets the AHRS' gyro drift).
    pub fn imu_recalibrated(&mut self) {
        self.nav.reset_imu_biases();
    }

    /// Inspection: the last step's estimate, targets, PID terms, saturation, outputs.
    pub fn status(&self) -> &Status {
        &self.status
    }

    /// PID terms of one axis from the last step.
    pub fn pid_terms(&self, axis: Axis) -> PidTerms {
        self.status.pid[axis as usize]
    }

    /// Change mode; the loops re-anchor (height target and heading held from here).
    pub fn set_mode(&mut self, mode: Mode) {
        if mode != self.mode {
            self.mode = mode;
            // A mode starts from its own targets: none left over from an earlier GUIDED.
            self.guided = None;
            self.altitude.reset();
            self.yaw_hold = None;
            self.on_ground_for = 0.0;
            self.takeoff = None;
            self.pilot_takeoff = None;
            self.land_rate = None;
            self.guided_pos = None;
            self.speed_override = None;
            self.yaw_goal = None;
            self.rtl = None;
            self.auto = AutoState::default();
            self.shaper = None;
            self.pos_ctl.reset();
        }
    }

    /// Change mode as a pilot or GCS asks (ArduCopter's `set_mode`): armed, a mode that flies
    /// on a position needs a healthy position estimate (RTL also home); disarmed any mode may be
    /// chosen (arming checks it). Refused: the mode stays.
    pub fn try_set_mode(&mut self, mode: Mode) -> Result<(), PositionError> {
        self.mode_allowed(mode)?;
        self.set_mode(mode);
        Ok(())
    }

    /// Whether [`Vehicle::try_set_mode`] would take `mode` now, and why not.
    pub fn mode_allowed(&self, mode: Mode) -> Result<(), PositionError> {
        if self.armed && mode != self.mode {
            if mode.needs_position() && !self.position_ok() {
                return Err(PositionError::NoPosition);
            }
            if mode == Mode::Rtl && self.home.is_none() {
                return Err(PositionError::NoHome);
            }
        }
        Ok(())
    }

    /// The navigation filter (or the truth with EST_TRUTH) has a horizontal position and
    /// velocity to fly on.
    pub fn position_ok(&self) -> bool {
        let f = self.nav.solution().flags;
        self.cfg.use_truth && self.truth_seen || f.pos_horiz_abs && f.velocity_horiz
    }

    /// Home for RTL, m NED about the filter's origin (the shell's DO_SET_HOME).
    pub fn set_home_ned(&mut self, home: Vector3<f64>) -> bool {
        if !home.iter().all(|v| v.is_finite()) {
            return false;
        }
        self.home = Some(home);
        true
    }

    /// Home for RTL, m NED, if known.
    pub fn home_ned(&self) -> Option<Vector3<f64>> {
        self.home
    }

    /// The rally points (m NED about the filter's origin; not finite ones dropped): an RTL
    /// started after this goes to the nearest when it is nearer than home (RALLY_INCL_HOME,
    /// RALLY_LIMIT_KM; `fence::rtl_destination`) and lands there.
    pub fn set_rally_points(&mut self, points: Vec<Vector3<f64>>) {
        self.rally = points
            .into_iter()
            .filter(|p| p.iter().all(|v| v.is_finite()))
            .collect();
    }

    /// Where the RTL in progress returns to (home or a rally point), m NED.
    pub fn rtl_destination(&self) -> Option<Vector3<f64>> {
        self.rtl_dest
            .filter(|_| self.mode == Mode::Rtl && self.rtl.is_some())
    }

    /// GUIDED position / velocity / acceleration target received at `now` (NED about the
    /// filter's origin). Refused (the last target kept) outside GUIDED, without a position, or
    /// when anything given is not finite; an empty target (all ignored) is refused too.
    pub fn set_position_target(
        &mut self,
        now: Micros,
        target: PositionTarget,
    ) -> Result<(), PositionError> {
        let finite3 = |v: Option<Vector3<f64>>| v.is_none_or(|v| v.iter().all(|x| x.is_finite()));
        let finite = |v: Option<f64>| v.is_none_or(f64::is_finite);
        if !(finite3(target.position)
            && finite3(target.velocity)
            && finite3(target.accel)
            && finite(target.yaw)
            && finite(target.yaw_rate))
        {
            return Err(PositionError::NotFinite);
        }
        if target == PositionTarget::default() {
            return Err(PositionError::NotFinite);
        }
        if self.mode != Mode::Guided {
            return Err(PositionError::NotGuided);
        }
        if !self.position_ok() {
            return Err(PositionError::NoPosition);
        }
        self.guided = None;
        self.takeoff = None;
        if target.yaw.is_some() || target.yaw_rate.is_some() {
            self.yaw_goal = None;
        }
        self.guided_pos = Some((now, target));
        Ok(())
    }

    /// AUTO's target (from the mission executor); refused outside AUTO, without a position, or
    /// when not finite. A new target starts from where the last one's target is.
    pub fn set_auto_target(&mut self, target: AutoTarget) -> Result<(), PositionError> {
        let finite = match target {
            AutoTarget::Hold | AutoTarget::Rtl | AutoTarget::Land(None) => true,
            AutoTarget::Takeoff(h) => h.is_finite(),
            AutoTarget::Waypoint { to, radius } => {
                to.iter().all(|v| v.is_finite()) && radius.is_finite() && radius > 0.0
            }
            AutoTarget::Loiter(p) => p.iter().all(|v| v.is_finite()),
            AutoTarget::Circle {
                center,
                radius,
                rate,
            } => center.iter().all(|v| v.is_finite()) && radius > 0.0 && rate.is_finite(),
            AutoTarget::Land(Some(p)) => p.iter().all(|v| v.is_finite()),
        };
        if !finite {
            return Err(PositionError::NotFinite);
        }
        if self.mode != Mode::Auto {
            return Err(PositionError::NotAuto);
        }
        if !self.position_ok() {
            return Err(PositionError::NoPosition);
        }
        if target == AutoTarget::Rtl && self.home.is_none() {
            return Err(PositionError::NoHome);
        }
        if target != self.auto.target {
            let position = self.auto.progress.position;
            self.auto = AutoState {
                target,
                progress: AutoProgress {
                    position,
                    ..AutoProgress::default()
                },
                ..AutoState::default()
            };
            self.rtl = None;
            self.land_rate = None;
        }
        Ok(())
    }

    /// AUTO's target and how it is going (arrived, angle circled).
    pub fn auto_target(&self) -> (AutoTarget, AutoProgress) {
        (self.auto.target, self.auto.progress)
    }

    /// The pilot's sticks as last set.
    pub fn pilot_input(&self) -> PilotInput {
        self.pilot
    }

    /// The GUIDED position target being flown, if any.
    pub fn position_target(&self) -> Option<PositionTarget> {
        self.guided_pos.map(|(_, t)| t)
    }

    /// DO_CHANGE_SPEED: horizontal speed for GUIDED's targets and RTL until the mode changes,
    /// m/s; refused (false) unless finite and within WPNAV_SPEED's range.
    pub fn set_speed(&mut self, speed: f64) -> bool {
        if !(speed.is_finite() && (0.2..=20.0).contains(&speed)) {
            return false;
        }
        self.speed_override = Some(speed);
        true
    }

    /// CONDITION_YAW: turn to `heading` (rad from north) at `rate` (rad/s, 0: PILOT_Y_RATE).
    pub fn set_yaw_goal(&mut self, heading: f64, rate: f64) -> bool {
        if !heading.is_finite() || !rate.is_finite() || rate < 0.0 {
            return false;
        }
        let rate = if rate == 0.0 {
            self.cfg.yaw_rate_max
        } else {
            rate.min(self.cfg.yaw_rate_max)
        };
        self.yaw_goal = Some((wrap_pi(heading), rate));
        true
    }

    /// GUIDED take-off (NAV_TAKEOFF) to `height` (m, up, the estimate's datum): level, climbing
    /// at WPNAV_SPEED_UP and slowing to stop there, then holding it until a new target or mode.
    /// False (nothing changes) unless armed in GUIDED or GUIDED_NOGPS, or `height` not finite.
    pub fn takeoff(&mut self, height: f64) -> bool {
        if !self.armed || !self.mode.is_guided() || !height.is_finite() {
            return false;
        }
        self.takeoff = Some(height);
        true
    }

    /// The GUIDED take-off goal being flown (m, up), if one is.
    pub fn takeoff_target(&self) -> Option<f64> {
        self.takeoff
    }

    /// Pilot sticks for STABILIZE and ALT_HOLD (held until the next call).
    pub fn set_pilot_input(&mut self, input: PilotInput) {
        self.pilot = input;
    }

    /// Attitude target for GUIDED and GUIDED_NOGPS, received at `now`. Every target is made
    /// safe to fly here, whoever sends it: a non-finite attitude or thrust is refused (false,
    /// the last target kept); the attitude is renormalised, its lean limited to ANGLE_MAX with
    /// its heading kept ([`limit_lean`]); body rates are bounded ([`BODY_RATE_MAX`], yaw
    /// PILOT_Y_RATE), a non-finite one reads as 0.
    pub fn set_attitude_target(&mut self, now: Micros, target: AttitudeTarget) -> bool {
        let q = target.attitude.into_inner();
        if !q.coords.iter().all(|c| c.is_finite()) || q.norm() < 1e-3 || !target.thrust.is_finite()
        {
            return false;
        }
        // A target takes over from a take-off (as ArduCopter's GUIDED does).
        self.takeoff = None;
        let attitude = limit_lean(&UnitQuaternion::new_normalize(q), self.cfg.angle_max);
        // A roll or pitch rate reference against a still angle target leans the vehicle by
        // Kd/Kp·ω past the target: bounded so that is at most RATE_LEAN_MARGIN.
        let lean_bound = |k: usize| {
            let g = self.cfg.attitude.axes[k].pid.gains;
            if g.kd > 0.0 {
                BODY_RATE_MAX.min(RATE_LEAN_MARGIN * g.kp / g.kd)
            } else {
                BODY_RATE_MAX
            }
        };
        let max = [lean_bound(0), lean_bound(1), self.cfg.yaw_rate_max];
        let body_rates = target.body_rates.map(|w| {
            Vector3::from_fn(|i, _| {
                if w[i].is_finite() {
                    w[i].clamp(-max[i], max[i])
                } else {
                    0.0
                }
            })
        });
        self.guided = Some((
            now,
            AttitudeTarget {
                attitude,
                body_rates,
                thrust: target.thrust.clamp(0.0, 1.0),
            },
        ));
        true
    }

    /// Arm, after the pre-arm checks unless `force`.
    pub fn arm(&mut self, force: bool) -> Result<(), ArmError> {
        if let Some(t) = self.test_outputs {
            return Err(ArmError::OutputsBusy(t.what));
        }
        if !force {
            self.pre_arm_checks()?;
        }
        self.armed = true;
        self.landed = true;
        self.ground_height = None;
        self.low_for = 0.0;
        self.still_for = 0.0;
        // `on_ground` and `supported_for` are kept: judged while disarmed too, they say
        // whether the ground (not rotors still spinning in the air) holds the vehicle.
        self.touched_down = false;
        self.maybe_landed = false;
        self.takeoff_thrust = 0.0;
        self.idle_since = None;
        self.reset_loops();
        if self.position_ok() {
            self.home = Some(self.nav.solution().position_ned);
        }
        Ok(())
    }

    /// Arm a vehicle that is already flying (a simulation that starts in the air, or a rig that
    /// holds it): no pre-arm checks, and the land detector starts from "flying", so the ground
    /// handling (ground idle, relaxed loop) never takes a pivot's support for the ground.
    pub fn arm_airborne(&mut self) {
        let _ = self.arm(true);
        self.landed = false;
        self.on_ground = false;
        self.supported_for = 0.0;
    }

    /// Disarm: every motor to MOT_PWM_MIN from the next step.
    pub fn disarm(&mut self) {
        self.armed = false;
        self.reset_loops();
    }

    fn reset_loops(&mut self) {
        self.attitude.reset();
        self.altitude.reset();
        self.yaw_hold = None;
        self.on_ground_for = 0.0;
        self.saturated = false;
        self.takeoff = None;
        self.pilot_takeoff = None;
        self.shaper = None;
        self.pos_ctl.reset();
        self.rtl = None;
        self.auto.leg = None;
        self.auto.circle = None;
    }

    fn pre_arm_checks(&self) -> Result<(), ArmError> {
        match self.pre_arm_failures().first() {
            Some(&e) => Err(e),
            None => Ok(()),
        }
    }

    /// Every pre-arm check that fails now, in the order arming meets them (ArduPilot's
    /// `pre_arm_checks(true)` runs them all and reports each: MAV_CMD_RUN_PREARM_CHECKS).
    pub fn pre_arm_failures(&self) -> Vec<ArmError> {
        let mut failed = Vec::new();
        if let Some(t) = self.test_outputs {
            failed.push(ArmError::OutputsBusy(t.what));
        }
        if matches!(self.mode, Mode::Land | Mode::Rtl | Mode::Brake) {
            failed.push(ArmError::Mode(self.mode));
        }
        let h = self.nav.health();
        if !(h.ok() || self.cfg.use_truth && self.truth_seen) {
            failed.push(ArmError::Estimator {
                gyro: h.gyro,
                initialised: h.initialised,
            });
        }
        if (self.mode == Mode::Stabilize || self.mode.throttle_is_climb_rate())
            && self.pilot.throttle > 0.05
        {
            failed.push(ArmError::Throttle(self.pilot.throttle));
        }
        let up = self.status.attitude * Vector3::z();
        let tilt = up.z.clamp(-1.0, 1.0).acos();
        if tilt > self.cfg.angle_max {
            failed.push(ArmError::Tilt(tilt.to_degrees()));
        }
        if needs_position(self.mode)
            && let Err(e) = self.position_checks()
        {
            failed.push(e);
        }
        failed
    }

    /// ArduCopter's GPS and EKF pre-arm checks, for modes that fly on a position.
    fn position_checks(&self) -> Result<(), ArmError> {
        let bits = self.cfg.arming_check;
        let enabled = |bit| bits & (ARMING_CHECK_ALL | bit) != 0;
        let flags = self.nav.solution().flags;
        if enabled(ARMING_CHECK_INS) && !flags.attitude {
            return Err(ArmError::EkfAttitude);
        }
        if enabled(ARMING_CHECK_GPS) {
            let fix = self
                .nav
                .gps()
                .is_some_and(|g| g.fix >= crate::sensors::GpsFixType::Fix3d);
            if !fix {
                return Err(ArmError::NeedGpsFix);
            }
            if flags.gps_glitching {
                return Err(ArmError::GpsGlitching);
            }
            if !flags.pos_horiz_abs {
                return Err(ArmError::NeedPosition);
            }
        }
        Ok(())
    }

    /// The compass correction changed: the navigation filter aligns its heading to the next
    /// corrected field at once.
    pub fn realign_heading(&mut self) {
        self.nav.realign_yaw();
    }

    /// This step's samples as the vehicle uses them: the IMU corrected by its calibration
    /// (INS_GYROFFS, INS_ACCOFFS/ACCSCAL, AHRS_TRIM), the raw magnetometer field by the compass
    /// calibration (COMPASS_OFS/DIA/ODI); what the filter and telemetry get.
    pub fn corrected(&self, sensors: &SensorInputs) -> SensorInputs {
        let mut s = self.cfg.imu_cal.apply(sensors);
        s.mag = sensors.mag.map(|m| self.cfg.compass.apply(m));
        s
    }

    /// One control step at `now` with this step's samples.
    pub fn step(&mut self, now: Micros, sensors: &SensorInputs) -> MotorOutputs {
        // The calibrations' corrections, before anything reads a sample (docs/autopilot-core.md).
        let sensors = &self.corrected(sensors);
        let dt = match self.last_step {
            Some(last) if now > last => now.secs_since(last).min(0.1),
            _ => self.cfg.period,
        };
        self.last_step = Some(now);
        self.nav.set_armed(self.armed);
        self.nav.update(&self.cfg.nav, now, sensors, dt);
        let truth = sensors.truth.filter(|_| self.cfg.use_truth);
        self.truth_seen = truth.is_some();
        let nav = self.nav.solution();
        let (attitude, rates) = match truth {
            Some(t) => (t.attitude, t.rates),
            None => (nav.attitude, nav.rates),
        };
        // Only EST_TRUTH flies on the simulator's state; otherwise nothing here reads it.
        let (height, climb) = match truth {
            Some(t) => (-t.position_ned.z, -t.velocity_ned.z),
            None => (nav.height(), nav.climb_rate()),
        };
        self.status.attitude = attitude;
        self.status.estimate = nav.attitude;
        self.status.health = self.nav.health();
        self.status.height = height;
        self.status.climb = climb;
        self.land_accel = land_accel(self.land_accel, &attitude, sensors.accel, &self.cfg, dt);
        if !self.armed {
            // Judged disarmed too (no thrust): a vehicle armed on the ground it has sat on
            // idles from the first step.
            let still = rates.norm() < GROUND_STILL_RATE && climb.abs() < 0.3;
            self.landed = true;
            self.judge_ground(0.0, sensors.accel, still, dt);
            self.spool
                .update(Desired::ShutDown, dt, self.cfg.spool_time);
            let idle = self.idle_output(attitude);
            return match self.test_outputs {
                Some(t) => {
                    self.status.pwm_us = t.pwm_us;
                    MotorOutputs { pwm_us: t.pwm_us }
                }
                None => idle,
            };
        }
        let measured = euler(&attitude);
        // The horizontal state the position controller flies on, when there is one.
        let horizontal = match truth {
            Some(t) => Some((t.position_ned.xy(), t.velocity_ned.xy())),
            None => self
                .position_ok()
                .then(|| (nav.position_ned.xy(), nav.velocity_ned.xy())),
        };
        if self.landed && (self.on_ground || self.touched_down) {
            // On the ground the target stays where the vehicle is (ArduCopter's soft reset of
            // the xy controller before take-off): no integrator wound up against the ground.
            // (Landed alone is not the ground: an airborne arming counts as landed until the
            // land detector sees a climb.)
            self.shaper = None;
            self.pos_ctl.reset();
        }
        self.nav_report = (None, 0.0);
        let (demand, thrust_demand) =
            self.targets(now, measured[2], (height, climb), horizontal, dt);
        if self.target_euler != Some(demand.euler) {
            let [r, p, y] = demand.euler;
            self.status.attitude_target = UnitQuaternion::from_euler_angles(r, p, y);
            self.target_euler = Some(demand.euler);
        }
        let asks = asks_for_thrust(thrust_demand, height);
        // On the ground: the ground seen holding the vehicle (since arming) or a touchdown seen
        // from flight. Armed in the air with the land detector's "landed" (a rig, a scenario
        // that starts airborne) the loops keep flying until the ground shows.
        // A touchdown judged by thrust and climb alone counts only in LAND, which expects one;
        // elsewhere (a push, a gust cutting the collective) the ground must be seen.
        let in_land = self.landing();
        let grounded = self.landed && (self.on_ground || self.touched_down && in_land);
        let desired = if grounded && !asks {
            Desired::GroundIdle
        } else {
            Desired::ThrottleUnlimited
        };
        self.spool.update(desired, dt, self.cfg.spool_time);
        let hold = self.saturated;
        let mut relax = self.maybe_landed && in_land;
        let thrust = if grounded && !asks {
            // ArduCopter's make_safe_ground_handling: ground idle, the loops reset (their
            // integrators would only wind up against the ground).
            self.attitude.reset();
            self.altitude.reset();
            self.takeoff_thrust = 0.0;
            0.0
        } else if grounded {
            // Taking off (ArduCopter's take-off from land_complete): the thrust rises within
            // the spool-up ceiling, the attitude loop relaxed until lift-off; in the climb-rate
            // modes the height loop waits (its target would lead the grounded vehicle by a
            // leash and throw it up past the climb rate) while the thrust ramps over
            // TKOFF_SLEW_TIME.
            relax = true;
            let ceiling = self.spool.ceiling() * self.cfg.max_thrust;
            match thrust_demand {
                ThrustDemand::Collective(t) => t.min(ceiling),
                _ => {
                    self.altitude.reset();
                    // Up to a little over hover: the vehicle lifts gently and the height loop
                    // takes it from there, instead of the ramp throwing it up.
                    let hover = self.cfg.altitude.mass * self.cfg.altitude.gravity;
                    self.takeoff_thrust += self.cfg.max_thrust * dt / self.cfg.takeoff_slew;
                    self.takeoff_thrust = self
                        .takeoff_thrust
                        .min(ceiling)
                        .min(TAKEOFF_THRUST_MAX * hover / tilt_of(&attitude));
                    self.takeoff_thrust
                }
            }
        } else {
            self.altitude.update(
                &self.cfg.altitude,
                thrust_demand,
                (height, climb),
                &attitude,
                dt,
                hold,
            )
        };
        self.judge_ground(
            thrust,
            sensors.accel,
            rates.norm() < GROUND_STILL_RATE && climb.abs() < 0.3,
            dt,
        );
        let torque = if grounded && !asks {
            Vector3::zeros()
        } else if relax {
            // ArduCopter's relax_attitude_controllers: the target is the attitude it has, the
            // integrators reset; only the rates are damped. Sitting on (or touching down on)
            // its legs the vehicle cannot turn to a target, and the full-authority torque of a
            // 1° estimate error would only rock it on them.
            self.attitude.reset();
            let relaxed = AttitudeDemand {
                euler: measured,
                body_rates: None,
            };
            self.attitude.update(
                &self.cfg.attitude,
                now.as_secs_f64(),
                &relaxed,
                measured,
                &rates,
                dt,
                true,
            )
        } else {
            self.attitude.update(
                &self.cfg.attitude,
                now.as_secs_f64(),
                &demand,
                measured,
                &rates,
                dt,
                hold,
            )
        };
        let mut pwm_us = if grounded && !asks {
            self.saturated = false;
            self.idle_pwm()
        } else {
            let mix =
                self.cfg
                    .mixer
                    .mix_within(thrust, &torque, self.thrust_ceiling(thrust, in_land));
            self.saturated = mix.saturated;
            mix.omega_sq.map(|w| self.cfg.line.pwm(w))
        };
        let was_landed = self.landed;
        // A vehicle leaning past LAND_LARGE_ANGLE is not sitting on the ground, whatever its
        // thrust (ArduCopter's land detector checks the same).
        let lean = (attitude * Vector3::z()).z.clamp(-1.0, 1.0).acos();
        let judged = if lean > LAND_LARGE_ANGLE && !was_landed {
            f64::INFINITY
        } else {
            thrust
        };
        // Only a held collective (STABILIZE, GUID_OPTIONS 8) counts as pushing to lift off: the
        // climb-rate modes ramp their own take-off thrust.
        let collective = matches!(thrust_demand, ThrustDemand::Collective(_));
        let stationary = self.land_accel.norm() <= LAND_ACCEL_MAX;
        self.detect_landed(judged, collective, (height, climb), stationary, dt);

        if was_landed && !self.landed {
            // Lift-off: the height loop takes the climb from here.
            self.altitude.anchor(height, climb);
            self.touched_down = false;
            self.on_ground = false;
            self.supported_for = 0.0;
        }
        if !was_landed && self.landed {
            // Touchdown: ground idle from this step.
            self.touched_down = true;
            if !asks {
                pwm_us = self.idle_pwm();
                self.attitude.reset();
                self.altitude.reset();
            }
        }
        if self.landing() && self.landed && self.spool.state() == SpoolState::GroundIdle {
            // ArduCopter's LAND: disarm once landed with the motors at ground idle.
            self.armed = false;
        }
        self.auto_disarm(now, grounded && !asks);
        let s = &mut self.status;
        s.reference = self.attitude.reference();
        s.pid = Axis::ALL.map(|a| self.attitude.terms(a));
        s.altitude_pid = self.altitude.terms();
        s.height_target = self.altitude.target();
        s.thrust = thrust;
        s.torque = torque;
        s.saturated = self.saturated;
        s.pwm_us = pwm_us;
        s.mode = self.mode;
        s.armed = self.armed;
        s.spool = self.spool.state();
        s.position_target = self
            .shaper
            .filter(|_| horizontal.is_some())
            .map(|t| Vector3::new(t.pos.x, t.pos.y, -s.height_target.unwrap_or(height)));
        (s.wp_distance, s.xtrack_error) = self.nav_report;
        if !self.armed {
            // Touchdown this step: the motors stop from here.
            return self.idle_output(attitude);
        }
        MotorOutputs { pwm_us }
    }

    /// The most collective the mixer may give to keep attitude authority, N (ArduCopter's
    /// throttle_avg_max: the ask mixed toward hover by the throttle-RPY mix). Landing, the
    /// mix is ATC_THR_MIX_MAX's, once maybe landed ATC_THR_MIX_MIN's: a collective the height
    /// loop cut to its floor must not be lifted back past hover by torque (it held a vehicle up
    /// in the air at the floor, and the land detector took that for the ground). Elsewhere the
    /// mixer raises it as far as the torque needs.
    fn thrust_ceiling(&self, ask: f64, landing: bool) -> f64 {
        if !landing {
            return f64::INFINITY;
        }
        let hover = self.cfg.altitude.mass * self.cfg.altitude.gravity;
        let mix = if self.maybe_landed || self.landed {
            THR_MIX_MIN
        } else {
            THR_MIX_MAX
        };
        ask.max(ask * (1.0 - mix) + hover * mix)
    }

    /// Every motor at ground idle (MOT_PWM_IDLE through the motor line).
    fn idle_pwm(&self) -> [f64; 4] {
        [self.cfg
            .line
            .pwm(self.cfg.mixer.mix(0.0, &Vector3::zeros()).omega_sq[0]); 4]
    }

    fn idle_output(&mut self, attitude: UnitQuaternion<f64>) -> MotorOutputs {
        self.reset_loops();
        let pwm_us = [self.cfg.line.pwm_min; 4];
        let s = &mut self.status;
        s.mode = self.mode;
        s.armed = false;
        s.attitude_target = attitude;
        self.target_euler = None;
        s.pid = [PidTerms::default(); 3];
        s.altitude_pid = PidTerms::default();
        s.height_target = None;
        s.thrust = 0.0;
        s.torque = Vector3::zeros();
        s.saturated = false;
        s.pwm_us = pwm_us;
        s.spool = self.spool.state();
        s.position_target = None;
        s.wp_distance = None;
        s.xtrack_error = 0.0;
        MotorOutputs { pwm_us }
    }

    /// LAND, or RTL's final descent: a touchdown is expected and ends in a disarm.
    fn landing(&self) -> bool {
        let rtl_landing = self.rtl == Some(RtlStage::Land);
        match self.mode {
            Mode::Land => true,
            Mode::Rtl => rtl_landing,
            Mode::Auto => match self.auto.target {
                AutoTarget::Land(_) => true,
                AutoTarget::Rtl => rtl_landing,
                _ => false,
            },
            _ => false,
        }
    }

    /// The horizontal speed limits of GUIDED's targets and RTL: WPNAV_*, DO_CHANGE_SPEED's
    /// speed in place of WPNAV_SPEED.
    fn wp_limits(&self) -> Limits {
        Limits {
            speed: self.speed_override.unwrap_or(self.cfg.wp_limits.speed),
            ..self.cfg.wp_limits
        }
    }

    /// Step the shaped target toward `goal` / `goal_vel` within `lim` (anchored at the vehicle
    /// when there is none yet) and the position loop after it: roll and pitch, rad.
    fn fly_to(
        &mut self,
        goal: Option<Vector2<f64>>,
        goal_vel: Vector2<f64>,
        lim: &Limits,
        (pos, vel): (Vector2<f64>, Vector2<f64>),
        yaw: f64,
        dt: f64,
    ) -> (f64, f64) {
        let shaper = self.shaper.get_or_insert(Shaper::at(pos, vel));
        shaper.step(goal, goal_vel, lim, dt);
        self.track((pos, vel), yaw, dt)
    }

    /// The position loop on the current target: roll and pitch, rad.
    fn track(&mut self, (pos, vel): (Vector2<f64>, Vector2<f64>), yaw: f64, dt: f64) -> (f64, f64) {
        let target = *self.shaper.get_or_insert(Shaper::at(pos, vel));
        let d = self
            .pos_ctl
            .update(&self.cfg.position, &target, (pos, vel), yaw, dt);
        (d.roll, d.pitch)
    }

    /// The heading under the pilot's yaw stick (±PILOT_Y_RATE).
    fn pilot_heading(&mut self, yaw_hold: f64, dt: f64) -> f64 {
        let rate = self.pilot.yaw_rate.clamp(-1.0, 1.0) * self.cfg.yaw_rate_max;
        self.heading(yaw_hold, rate, dt)
    }

    /// The heading to hold this step: CONDITION_YAW's goal approached at its rate, else the
    /// held heading moved by `rate` (rad/s).
    fn heading(&mut self, yaw_hold: f64, rate: f64, dt: f64) -> f64 {
        let yaw = match self.yaw_goal {
            Some((goal, max)) => {
                let step = wrap_pi(goal - yaw_hold).clamp(-max * dt, max * dt);
                if wrap_pi(goal - yaw_hold).abs() <= max * dt {
                    self.yaw_goal = None;
                }
                wrap_pi(yaw_hold + step)
            }
            None => {
                wrap_pi(yaw_hold + rate.clamp(-self.cfg.yaw_rate_max, self.cfg.yaw_rate_max) * dt)
            }
        };
        self.yaw_hold = Some(yaw);
        yaw
    }

    /// Attitude and thrust demands of the current mode.
    fn targets(
        &mut self,
        now: Micros,
        yaw_now: f64,
        (height, _climb): (f64, f64),
        horizontal: Option<(Vector2<f64>, Vector2<f64>)>,
        dt: f64,
    ) -> (AttitudeDemand, ThrustDemand) {
        let yaw_hold = *self.yaw_hold.get_or_insert(yaw_now);
        let level = |yaw| AttitudeDemand {
            euler: [0.0, 0.0, yaw],
            body_rates: None,
        };
        let lean = |(roll, pitch): (f64, f64), yaw| AttitudeDemand {
            euler: [roll, pitch, yaw],
            body_rates: None,
        };
        let (guided_up, guided_down) = (self.cfg.guided_up, self.cfg.guided_down);
        match self.mode {
            Mode::Stabilize | Mode::AltHold => {
                let p = self.pilot;
                let yaw = self.pilot_heading(yaw_hold, dt);
                let (roll, pitch) = stick_lean(p.roll, p.pitch, self.cfg.angle_max);
                let thrust = if self.mode == Mode::Stabilize {
                    ThrustDemand::Collective(p.throttle.clamp(0.0, 1.0) * self.cfg.max_thrust)
                } else {
                    self.pilot_climb(height)
                };
                (lean((roll, pitch), yaw), thrust)
            }
            Mode::Loiter | Mode::PosHold => {
                let p = self.pilot;
                let yaw = self.pilot_heading(yaw_hold, dt);
                let thrust = self.pilot_climb(height);
                let Some(state) = horizontal else {
                    // No position (the EKF failsafe takes over within a second): level.
                    return (level(yaw), thrust);
                };
                let (sr, sp) = stick_lean(p.roll, p.pitch, 1.0);
                let sticks = sr != 0.0 || sp != 0.0;
                let angles = if self.mode == Mode::Loiter {
                    // The sticks ask for a velocity in the heading's frame (pitch forward is
                    // nose down: stick −1), up to LOIT_SPEED; released, the target brakes at
                    // LOIT_BRK_ACCEL and holds where it stopped.
                    let (s, c) = yaw.sin_cos();
                    let (fwd, right) = (-sp * self.cfg.loiter.speed, sr * self.cfg.loiter.speed);
                    let want = Vector2::new(fwd * c - right * s, fwd * s + right * c);
                    let lim = Limits {
                        accel: if sticks {
                            self.cfg.loiter.accel
                        } else {
                            self.cfg.loiter_brake
                        },
                        ..self.cfg.loiter
                    };
                    self.fly_to(None, want, &lim, state, yaw, dt)
                } else if sticks {
                    // POSHOLD: the sticks lean the vehicle as STABILIZE's; the target follows
                    // the vehicle so that on release it brakes from the speed flown.
                    self.shaper = Some(Shaper::at(state.0, state.1));
                    self.pos_ctl.reset();
                    stick_lean(p.roll, p.pitch, self.cfg.angle_max)
                } else {
                    let lim = Limits {
                        accel: self.cfg.loiter_brake,
                        ..self.cfg.loiter
                    };
                    self.fly_to(None, Vector2::zeros(), &lim, state, yaw, dt)
                };
                (lean(angles, yaw), thrust)
            }
            Mode::Brake => {
                let yaw = self.heading(yaw_hold, 0.0, dt);
                let Some(state) = horizontal else {
                    return (level(yaw), ThrustDemand::ClimbRate(0.0));
                };
                let a = self.cfg.position.gravity * self.cfg.position.lean_max.tan();
                let decel = BRAKE_DECEL.min(0.8 * a);
                let lim = Limits {
                    speed: f64::INFINITY,
                    accel: decel,
                    jerk: 2.0 * decel,
                };
                let angles = self.fly_to(None, Vector2::zeros(), &lim, state, yaw, dt);
                (lean(angles, yaw), ThrustDemand::ClimbRate(0.0))
            }
            Mode::Rtl => self.rtl_targets(yaw_hold, height, horizontal, dt),
            Mode::Auto if self.auto.target == AutoTarget::Rtl => {
                self.rtl_targets(yaw_hold, height, horizontal, dt)
            }
            Mode::Auto => self.auto_targets(yaw_hold, height, horizontal, dt),
            Mode::Guided | Mode::GuidedNoGps if self.takeoff.is_some() => {
                let yaw = self.heading(yaw_hold, 0.0, dt);
                let thrust = ThrustDemand::Height {
                    height: self.takeoff.unwrap_or(height),
                    up: guided_up,
                    down: guided_down,
                };
                match horizontal.filter(|_| self.mode == Mode::Guided) {
                    // Straight up: the position held while climbing.
                    Some(state) => {
                        let lim = self.wp_limits();
                        let angles = self.fly_to(None, Vector2::zeros(), &lim, state, yaw, dt);
                        (lean(angles, yaw), thrust)
                    }
                    None => (level(yaw), thrust),
                }
            }
            Mode::Guided if self.guided_pos.is_some() && horizontal.is_some() => {
                self.guided_position(now, yaw_hold, horizontal, dt)
            }
            Mode::Guided | Mode::GuidedNoGps => match self.guided {
                None => {
                    let yaw = self.heading(yaw_hold, 0.0, dt);
                    match horizontal.filter(|_| self.mode == Mode::Guided) {
                        // GUIDED with no target holds its position (it drifted before).
                        Some(state) => {
                            let lim = self.wp_limits();
                            let angles = self.fly_to(None, Vector2::zeros(), &lim, state, yaw, dt);
                            (lean(angles, yaw), ThrustDemand::ClimbRate(0.0))
                        }
                        None => (level(yaw), ThrustDemand::ClimbRate(0.0)),
                    }
                }
                Some((at, t)) => {
                    let c = &self.cfg;
                    let thrust = if c.thrust_is_collective {
                        ThrustDemand::Collective(t.thrust.clamp(0.0, 1.0) * c.max_thrust)
                    } else {
                        ThrustDemand::ClimbRate(stick_climb_rate(
                            t.thrust,
                            0.0,
                            c.guided_up,
                            c.guided_down,
                        ))
                    };
                    if now.secs_since(at) > c.guid_timeout {
                        // Stale target: hold level at the current thrust.
                        (level(yaw_hold), thrust)
                    } else {
                        let target = euler(&t.attitude);
                        self.yaw_hold = Some(target[2]);
                        (
                            AttitudeDemand {
                                euler: target,
                                body_rates: t.body_rates,
                            },
                            thrust,
                        )
                    }
                }
            },
            Mode::Land => {
                // Level: ArduCopter's LAND holds its position where it has one; here holding it
                // tipped landings in a 4 m/s wind over (sitl/tests/landing.rs: leaning into
                // the wind at touchdown, the attitude loop saturated on the legs), so LAND
                // still drifts with the wind as ArduCopter's does without a GPS.
                let yaw = self.heading(yaw_hold, 0.0, dt);
                (level(yaw), self.land_descent(dt))
            }
        }
    }

    /// LAND's climb rate: −LAND_SPEED, reached at PILOT_ACCEL_Z from the climb rate the
    /// vehicle has when the descent starts (ArduCopter's init_z_controller), not as a step (the
    /// height loop's rate term would otherwise cut the collective to its floor, where the
    /// mixer's torque priority lifts the vehicle and the attitude loop runs out of authority;
    /// from a climb, the land detector took the floor for a touchdown and LAND disarmed in the
    /// air).
    fn land_descent(&mut self, dt: f64) -> ThrustDemand {
        let a = self.cfg.altitude.accel_max.max(0.1) * dt;
        let rate = self.land_rate.get_or_insert(self.status.climb);
        *rate += (-self.cfg.land_speed - *rate).clamp(-a, a);
        ThrustDemand::ClimbRate(*rate)
    }

    /// ALT_HOLD's, LOITER's and POSHOLD's throttle: a climb rate around mid stick, and
    /// PILOT_TKOFF_ALT's take-off from the ground.
    fn pilot_climb(&mut self, height: f64) -> ThrustDemand {
        let c = &self.cfg;
        let rate = stick_climb_rate(
            self.pilot.throttle,
            c.throttle_dead_zone,
            c.pilot_up,
            c.pilot_down,
        );
        // PILOT_TKOFF_ALT (ArduCopter's pilot take-off): the stick raised from the ground
        // climbs that high at PILOT_SPEED_UP; lowering it ends the climb.
        if self.landed && rate > 0.0 && c.pilot_takeoff_alt > 0.0 {
            self.pilot_takeoff
                .get_or_insert(height + c.pilot_takeoff_alt);
        }
        if rate < 0.0 {
            self.pilot_takeoff = None;
        }
        match self.pilot_takeoff {
            Some(goal) if self.altitude.target() != Some(goal) => ThrustDemand::Height {
                height: goal,
                up: c.pilot_up,
                down: c.pilot_down,
            },
            Some(_) => {
                self.pilot_takeoff = None;
                ThrustDemand::ClimbRate(rate)
            }
            None => ThrustDemand::ClimbRate(rate),
        }
    }

    /// GUIDED flying a position / velocity target (ArduCopter's guided pos_vel_accel): the
    /// shaped target runs to the position at WPNAV_SPEED (or DO_CHANGE_SPEED's), the velocity
    /// and acceleration fed forward; a velocity-only target older than GUID_TIMEOUT stops.
    fn guided_position(
        &mut self,
        now: Micros,
        yaw_hold: f64,
        horizontal: Option<(Vector2<f64>, Vector2<f64>)>,
        dt: f64,
    ) -> (AttitudeDemand, ThrustDemand) {
        let Some(((at, t), state)) = self.guided_pos.zip(horizontal) else {
            return (
                AttitudeDemand {
                    euler: [0.0, 0.0, yaw_hold],
                    body_rates: None,
                },
                ThrustDemand::ClimbRate(0.0),
            );
        };
        let stale = t.position.is_none() && now.secs_since(at) > self.cfg.guid_timeout;
        let vel = t.velocity.filter(|_| !stale).unwrap_or_else(Vector3::zeros);
        let yaw = match (t.yaw, t.yaw_rate) {
            (Some(y), _) if self.yaw_goal.is_none() => {
                self.yaw_goal = Some((wrap_pi(y), self.cfg.yaw_rate_max));
                self.heading(yaw_hold, 0.0, dt)
            }
            (None, Some(r)) if !stale => self.heading(yaw_hold, r, dt),
            _ => self.heading(yaw_hold, 0.0, dt),
        };
        let lim = self.wp_limits();
        let goal = t.position.map(|p| p.xy());
        let shaper = self.shaper.get_or_insert(Shaper::at(state.0, state.1));
        shaper.step(goal, vel.xy(), &lim, dt);
        let mut target = *shaper;
        if let Some(a) = t.accel.filter(|_| !stale) {
            // The sender's acceleration fed forward on top of the shaped target's, within
            // WPNAV_ACCEL (the controller's lean limit still caps the sum).
            let a = a.xy();
            let n = a.norm();
            target.accel += if n > lim.accel {
                a * (lim.accel / n)
            } else {
                a
            };
        }
        let d = self
            .pos_ctl
            .update(&self.cfg.position, &target, state, yaw, dt);
        let angles = (d.roll, d.pitch);
        if let Some(g) = goal {
            self.nav_report = (Some((g - state.0).norm()), 0.0);
        }
        let thrust = match (t.position, t.velocity.filter(|_| !stale)) {
            (Some(p), _) => ThrustDemand::Height {
                height: -p.z,
                up: self.cfg.guided_up,
                down: self.cfg.guided_down,
            },
            (None, Some(v)) => {
                ThrustDemand::ClimbRate((-v.z).clamp(-self.cfg.guided_down, self.cfg.guided_up))
            }
            (None, None) => ThrustDemand::ClimbRate(0.0),
        };
        (
            AttitudeDemand {
                euler: [angles.0, angles.1, yaw],
                body_rates: None,
            },
            thrust,
        )
    }

    /// RTL (ArduCopter's mode_rtl): climb to RTL_ALT above home if lower, holding position;
    /// fly the leg home (or to a nearer rally point) at WPNAV_SPEED at that height; descend at
    /// LAND_SPEED over it, land and disarm. Without a position it descends level (the EKF
    /// failsafe lands it anyway).
    fn rtl_targets(
        &mut self,
        yaw_hold: f64,
        height: f64,
        horizontal: Option<(Vector2<f64>, Vector2<f64>)>,
        dt: f64,
    ) -> (AttitudeDemand, ThrustDemand) {
        let yaw = self.heading(yaw_hold, 0.0, dt);
        let (Some(state), Some(home)) = (horizontal, self.home) else {
            let thrust = self.land_descent(dt);
            return (
                AttitudeDemand {
                    euler: [0.0, 0.0, yaw],
                    body_rates: None,
                },
                thrust,
            );
        };
        if self.rtl.is_none() {
            use crate::params::Id;
            let incl_home = self.params.get(Id::RallyInclHome) != 0.0;
            let limit_m = self.params.get(Id::RallyLimitKm) * 1000.0;
            self.rtl_dest = Some(crate::fence::rtl_destination(
                state.0,
                home,
                &self.rally,
                incl_home,
                limit_m,
            ));
        }
        let dest = self.rtl_dest.unwrap_or(home);
        // ArduCopter's return height: RTL_ALT above home, the height flown, a rally point's.
        let home_height = -home.z;
        let stage = *self.rtl.get_or_insert(RtlStage::Climb(
            height.max(home_height + self.cfg.rtl_alt).max(-dest.z),
        ));
        let lim = self.wp_limits();
        let (up, down) = (self.cfg.guided_up, self.cfg.guided_down);
        let lean = |angles: (f64, f64)| AttitudeDemand {
            euler: [angles.0, angles.1, yaw],
            body_rates: None,
        };
        match stage {
            RtlStage::Climb(goal) => {
                let angles = self.fly_to(None, Vector2::zeros(), &lim, state, yaw, dt);
                if self.altitude.target() == Some(goal) || height >= goal - 0.1 {
                    let from = self.shaper.map_or(state.0, |s| s.pos);
                    if let Some(wp) = WaypointNav::new(from, dest.xy()) {
                        self.rtl = Some(RtlStage::Return(wp, goal));
                    }
                }
                self.nav_report = (Some((dest.xy() - state.0).norm()), 0.0);
                (
                    lean(angles),
                    ThrustDemand::Height {
                        height: goal,
                        up,
                        down,
                    },
                )
            }
            RtlStage::Return(mut wp, goal) => {
                self.shaper = Some(wp.step(&lim, dt));
                let angles = self.track(state, yaw, dt);
                if wp.reached(state.0, self.cfg.wp_radius) {
                    self.rtl = Some(RtlStage::Land);
                } else {
                    self.rtl = Some(RtlStage::Return(wp, goal));
                }
                self.nav_report = (
                    Some(wp.distance_to_destination(state.0)),
                    wp.cross_track_error(state.0),
                );
                (
                    lean(angles),
                    ThrustDemand::Height {
                        height: goal,
                        up,
                        down,
                    },
                )
            }
            RtlStage::Land => {
                let thrust = self.land_descent(dt);
                let angles = self.fly_to(Some(dest.xy()), Vector2::zeros(), &lim, state, yaw, dt);
                self.nav_report = (Some((dest.xy() - state.0).norm()), 0.0);
                (lean(angles), thrust)
            }
        }
    }

    /// AUTO (ArduCopter's mode_auto sub-modes) on the executor's target: GUIDED's hold and
    /// take-off, RTL's `WaypointNav` leg, a circle on the shaped target, LAND's descent holding
    /// position as RTL's does. Without a position it descends level (the EKF failsafe lands it).
    fn auto_targets(
        &mut self,
        yaw_hold: f64,
        height: f64,
        horizontal: Option<(Vector2<f64>, Vector2<f64>)>,
        dt: f64,
    ) -> (AttitudeDemand, ThrustDemand) {
        let yaw = self.heading(yaw_hold, 0.0, dt);
        let lean = |(roll, pitch): (f64, f64)| AttitudeDemand {
            euler: [roll, pitch, yaw],
            body_rates: None,
        };
        let Some(state) = horizontal else {
            return (lean((0.0, 0.0)), self.land_descent(dt));
        };
        let lim = self.wp_limits();
        let (up, down) = (self.cfg.guided_up, self.cfg.guided_down);
        let at = |height| ThrustDemand::Height { height, up, down };
        let mut progress = AutoProgress {
            circled: self.auto.progress.circled,
            position: Some(state.0),
            ..AutoProgress::default()
        };
        let out = match self.auto.target {
            AutoTarget::Hold | AutoTarget::Rtl => {
                let angles = self.fly_to(None, Vector2::zeros(), &lim, state, yaw, dt);
                (lean(angles), ThrustDemand::ClimbRate(0.0))
            }
            AutoTarget::Takeoff(goal) => {
                let angles = self.fly_to(None, Vector2::zeros(), &lim, state, yaw, dt);
                progress.arrived = height >= goal - TAKEOFF_REACHED_M;
                (lean(angles), at(goal))
            }
            AutoTarget::Waypoint { to, radius } => {
                let from = self.shaper.map_or(state.0, |s| s.pos);
                let mut wp = match self.auto.leg {
                    Some(wp) => wp,
                    None => WaypointNav::new(from, to.xy()).unwrap_or_else(|| {
                        WaypointNav::new(state.0, state.0).expect("the position is finite")
                    }),
                };
                self.shaper = Some(wp.step(&lim, dt));
                self.auto.leg = Some(wp);
                let angles = self.track(state, yaw, dt);
                // ArduCopter's reached_wp_destination: the leg's target at the end and the
                // vehicle within the radius. The target's last centimetres are an exponential
                // tail (the shaper's linear region), seconds long; within a quarter of the
                // radius (at most LEG_END_M) it counts as there, moving at a walk.
                let target_left = wp.distance_to_destination(wp.target().pos);
                progress.arrived = target_left <= (0.25 * radius).min(LEG_END_M)
                    && wp.distance_to_destination(state.0) <= radius
                    && (height + to.z).abs() <= radius;
                self.nav_report = (
                    Some(wp.distance_to_destination(state.0)),
                    wp.cross_track_error(state.0),
                );
                (lean(angles), at(-to.z))
            }
            AutoTarget::Loiter(p) => {
                let angles = self.fly_to(Some(p.xy()), Vector2::zeros(), &lim, state, yaw, dt);
                let dist = (p.xy() - state.0).norm();
                progress.arrived = dist <= self.cfg.wp_radius;
                self.nav_report = (Some(dist), 0.0);
                (lean(angles), at(-p.z))
            }
            AutoTarget::Circle {
                center,
                radius,
                rate,
            } => {
                // ArduCopter's AC_Circle: the rate is held to what WPNAV_SPEED and WPNAV_ACCEL
                // allow on this radius, and ramped up to at WPNAV_ACCEL.
                let max = (lim.speed / radius).min((lim.accel / radius).sqrt());
                let rate_goal = rate.clamp(-max, max);
                let rel = state.0 - center.xy();
                let (angle, w) = *self.auto.circle.get_or_insert((rel.y.atan2(rel.x), 0.0));
                let step = lim.accel / radius * dt;
                let w = w + (rate_goal - w).clamp(-step, step);
                let angle = wrap_pi(angle + w * dt);
                self.auto.circle = Some((angle, w));
                progress.circled += (w * dt).abs();
                let (s, c) = angle.sin_cos();
                let goal = center.xy() + Vector2::new(c, s) * radius;
                let vel = Vector2::new(-s, c) * (radius * w);
                let angles = self.fly_to(Some(goal), vel, &lim, state, yaw, dt);
                self.nav_report = (Some((goal - state.0).norm()), 0.0);
                (lean(angles), at(-center.z))
            }
            AutoTarget::Land(point) => {
                let thrust = self.land_descent(dt);
                let angles = self.fly_to(point, Vector2::zeros(), &lim, state, yaw, dt);
                if let Some(p) = point {
                    self.nav_report = (Some((p - state.0).norm()), 0.0);
                }
                (lean(angles), thrust)
            }
        };
        self.auto.progress = progress;
        out
    }

    /// ArduCopter's land detector (land_detector.cpp). Armed on the ground counts as landed
    /// until the vehicle lifts off (thrust at least half of hover and climbing, or a metre
    /// up); in flight, thrust below half of hover with no climb or descent beyond
    /// LAND_CLIMB_MAX is "maybe landed" after MAYBE_LANDED_S (the attitude loop relaxes: a
    /// touchdown in wind must not rock the frame on its legs), and landed after LAND_DET_TIME
    /// of that with the vehicle not accelerating either (`stationary`, LAND_ACCEL_MAX): the thrust
    /// asked sits at its floor in the air too while the vehicle turns from a climb to LAND's
    /// descent, and the mixer, keeping attitude authority first, still gives near-hover thrust.
    fn detect_landed(
        &mut self,
        thrust: f64,
        collective: bool,
        (height, climb): (f64, f64),
        stationary: bool,
        dt: f64,
    ) {
        let hover = self.cfg.altitude.mass * self.cfg.altitude.gravity;
        if self.landed {
            let ground = *self.ground_height.get_or_insert(height);
            // A metre above where it sat is flying whatever the thrust; below that it must be
            // pushing up and climbing, or have pushed its weight with a held collective for
            // HELD_DOWN_S without rising: then something holds it down (a test bench's pivot)
            // and the attitude loop must fly. (While landed, `low_for` times that push.)
            let climbing = thrust >= 0.5 * hover && climb > 0.2;
            self.low_for = if collective && thrust >= hover {
                self.low_for + dt
            } else {
                0.0
            };
            let held_down = self.low_for >= HELD_DOWN_S;
            self.landed = !(climbing || held_down || height - ground > 1.0);
            if !self.landed {
                self.low_for = 0.0;
            }
            // Landed, the ground handling (idle, or relaxed while taking off) applies once the
            // ground is seen; presumed landed at an airborne arming, the loops keep flying.
            self.maybe_landed = false;
        } else if thrust < 0.5 * hover && climb.abs() < LAND_CLIMB_MAX {
            self.low_for += dt;
            self.maybe_landed = self.low_for >= MAYBE_LANDED_S;
            self.still_for = if stationary { self.still_for + dt } else { 0.0 };
            if self.still_for >= self.cfg.land_det_time {
                self.landed = true;
                self.ground_height = Some(height);
            }
        } else {
            self.low_for = 0.0;
            self.still_for = 0.0;
            self.maybe_landed = false;
        }
    }

    /// ArduCopter's auto-disarm (DISARM_DELAY): armed, landed at ground idle with the
    /// throttle at zero for that long, in any mode.
    fn auto_disarm(&mut self, now: Micros, idle: bool) {
        if self.cfg.disarm_delay <= 0.0 || !idle || self.pilot.throttle > 0.0 {
            self.idle_since = None;
            return;
        }
        let since = *self.idle_since.get_or_insert(now);
        if now.secs_since(since) >= self.cfg.disarm_delay {
            self.armed = false;
        }
    }

    /// Whether the vehicle sits on the ground: landed by the land detector, still (no rotation,
    /// no climb), and the accelerometer reading 1 g, more lift than the motors give (the ground
    /// carries the rest), for `GROUND_SUPPORT_S`. The land detector alone cannot tell: it is set at arming, also for a
    /// vehicle armed in the air at hover thrust, whose attitude loop must keep working.
    fn judge_ground(&mut self, thrust: f64, accel: Option<Vector3<f64>>, still: bool, dt: f64) {
        if !self.landed {
            self.on_ground = false;
            self.supported_for = 0.0;
            return;
        }
        let hover = self.cfg.altitude.mass * self.cfg.altitude.gravity;
        let g = self.cfg.altitude.gravity;
        // The reading of a vehicle at rest: 1 g. (The motors lagging a falling command give
        // more lift than asked too, but not for long, and not at 1 g with no rotation.)
        let at_rest =
            accel.filter(|a| a.iter().all(|x| x.is_finite()) && (a.norm() - g).abs() < 0.05 * g);
        let lift = at_rest.map_or(0.0, |a| -a.z * self.cfg.altitude.mass);
        if still && lift > thrust + GROUND_SUPPORT_MARGIN * hover {
            self.supported_for += dt;
        } else {
            self.supported_for = 0.0;
        }
        if self.supported_for >= GROUND_SUPPORT_S {
            self.on_ground = true;
        }
    }
}

/// An AUTO leg's target this close to its end counts as there, m (see `auto_targets`).
const LEG_END_M: f64 = 0.5;

/// A take-off counts as done this close below its height, m.
const TAKEOFF_REACHED_M: f64 = 0.3;

/// How long the ground must be seen holding the vehicle up before the attitude loop idles, s.
const GROUND_SUPPORT_S: f64 = 0.5;
/// Body rate under which the vehicle counts as still, rad/s (≈ 3°/s: gyro noise, not motion).
const GROUND_STILL_RATE: f64 = 0.05;
/// The lift the accelerometer must show beyond the motors' to count as the ground's, as a share
/// of the weight (well above the accelerometer's noise and the motors' lag at idle).
const GROUND_SUPPORT_MARGIN: f64 = 0.25;

/// Leaning more than this is not landed (ArduCopter's LAND_CHECK_LARGE_ANGLE_CD, 15°), rad.
const LAND_LARGE_ANGLE: f64 = 0.26;
/// Landed, pushing at least the weight this long without rising means held down (a bench), s:
/// a take-off from the ground rises well within it.
const HELD_DOWN_S: f64 = 1.0;

/// A climb-rate take-off's thrust ramp stops at this share of hover until lift-off.
const TAKEOFF_THRUST_MAX: f64 = 1.2;

/// Cosine of the tilt (the vertical share of the collective), at least 0.5.
fn tilt_of(attitude: &UnitQuaternion<f64>) -> f64 {
    (attitude * Vector3::z()).z.max(0.5)
}

/// ArduCopter's ATC_THR_MIX_MIN and ATC_THR_MIX_MAX defaults: how far toward hover the
/// mixer may raise a low collective for attitude authority, landing and in flight.
const THR_MIX_MIN: f64 = 0.1;
const THR_MIX_MAX: f64 = 0.5;

/// The land detector's "not accelerating", m/s² (ArduCopter's LAND_DETECTOR_ACCEL_MAX): a
/// vehicle whose thrust is below its weight in the air falls faster and faster; on its legs
/// it does not.
const LAND_ACCEL_MAX: f64 = 1.0;
/// The land detector's acceleration filter, Hz (ArduCopter's LAND_DETECTOR_ACCEL_LPF_CUTOFF).
const LAND_ACCEL_CUTOFF_HZ: f64 = 1.0;

/// The land detector's acceleration after one step: the accelerometer's specific force turned
/// to the earth frame, gravity taken out, low-passed from `last`. A step with no usable sample
/// (none, or not finite) reads as no acceleration: a failed accelerometer must not keep LAND
/// from ever seeing the ground (the detector is then as it was without this check).
fn land_accel(
    last: Vector3<f64>,
    attitude: &UnitQuaternion<f64>,
    accel: Option<Vector3<f64>>,
    cfg: &Config,
    dt: f64,
) -> Vector3<f64> {
    let a = accel
        .filter(|a| a.iter().all(|x| x.is_finite()))
        .map_or(Vector3::zeros(), |f| {
            attitude * f + Vector3::new(0.0, 0.0, cfg.altitude.gravity)
        });
    let alpha = dt / (dt + 1.0 / (std::f64::consts::TAU * LAND_ACCEL_CUTOFF_HZ));
    last + (a - last) * alpha
}

/// The land detector's "maybe landed" time, s (ArduCopter's LAND_DETECTOR_MAYBE_TRIGGER_SEC).
const MAYBE_LANDED_S: f64 = 0.2;

/// Whether a demand asks the motors for thrust from the ground (ArduCopter's take-off
/// triggers: a throttle above zero, a climb rate above zero, a goal above the vehicle).
fn asks_for_thrust(demand: ThrustDemand, height: f64) -> bool {
    match demand {
        ThrustDemand::Collective(t) => t > 0.0,
        ThrustDemand::ClimbRate(rate) => rate > 0.0,
        ThrustDemand::Height { height: goal, .. } => goal > height + 0.05,
    }
}

/// The land detector's "not descending", m/s (ArduCopter's LAND_DETECTOR_VEL_Z_MAX, 1 m/s): the
/// low thrust already tells flight from the ground.
const LAND_CLIMB_MAX: f64 = 1.0;

/// Climb rate (m/s, up) for a 0…1 stick with a dead band around mid.
fn stick_climb_rate(stick: f64, dead_zone: f64, up: f64, down: f64) -> f64 {
    let x = stick.clamp(0.0, 1.0) - 0.5;
    if x.abs() <= dead_zone {
        0.0
    } else if x > 0.0 {
        (x - dead_zone) / (0.5 - dead_zone) * up
    } else {
        (x + dead_zone) / (0.5 - dead_zone) * down
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A level vehicle at rest: gravity, a field, no rotation.
    fn at_rest() -> SensorInputs {
        SensorInputs {
            gyro: Some(Vector3::zeros()),
            accel: Some(Vector3::new(0.0, 0.0, -9.81)),
            mag: Some(Vector3::new(0.27, -0.01, 0.04)),
            baro_pressure_pa: Some(101_325.0),
            baro_delay_s: 0.0,
            gps: None,
            truth: None,
        }
    }

    fn ready(mode: Mode) -> Vehicle {
        let mut v = Vehicle::new(Params::default());
        v.set_mode(mode);
        v.step(Micros(0), &at_rest());
        v
    }

    #[test]
    fn disarmed_means_pwm_minimum_on_every_motor() {
        let mut v = ready(Mode::Stabilize);
        v.set_pilot_input(PilotInput {
            throttle: 0.8,
            ..Default::default()
        });
        let out = v.step(Micros(2500), &at_rest());
        assert_eq!(out.pwm_us, [1000.0; 4]);
        assert!(!v.status().armed);
    }

    #[test]
    fn pre_arm_checks_refuse_with_a_reason_and_force_overrides() {
        let mut v = Vehicle::new(Params::default());
        assert!(
            matches!(v.arm(false), Err(ArmError::Estimator { .. })),
            "no IMU sample yet"
        );
        let mut v = ready(Mode::Stabilize);
        v.set_pilot_input(PilotInput {
            throttle: 0.5,
            ..Default::default()
        });
        assert_eq!(v.arm(false), Err(ArmError::Throttle(0.5)));
        v.set_pilot_input(PilotInput::default());
        assert!(v.arm(false).is_ok());
        let mut v = ready(Mode::Land);
        assert_eq!(v.arm(false), Err(ArmError::Mode(Mode::Land)));
        assert!(v.arm(true).is_ok() && v.is_armed());
    }

    /// A 10 Hz GPS epoch at rest over CMAC for vehicle time `t_us`.
    fn gps_at(t_us: u64) -> crate::sensors::GpsSample {
        crate::sensors::GpsSample::at_rest(t_us)
    }

    #[test]
    fn guided_needs_a_fix_and_a_position_stabilize_and_guided_nogps_do_not() {
        let mut v = ready(Mode::Guided);
        assert_eq!(v.arm(false), Err(ArmError::NeedGpsFix));
        assert_eq!(ArmError::NeedGpsFix.to_string(), "Need 3D Fix");
        assert_eq!(ArmError::GpsGlitching.to_string(), "GPS glitching");
        assert_eq!(ArmError::EkfAttitude.to_string(), "EKF attitude is bad");
        for mode in [Mode::Stabilize, Mode::AltHold, Mode::GuidedNoGps] {
            let mut v = ready(mode);
            assert!(v.arm(false).is_ok(), "{mode:?} arms without a GPS");
        }
        // ARMING_CHECK 0 skips them, as does a forced arm; the GPS bit alone keeps them.
        v.set_param("ARMING_CHECK", 0.0).unwrap();
        assert!(v.arm(false).is_ok());
        v.disarm();
        v.set_param("ARMING_CHECK", 8.0).unwrap();
        assert_eq!(v.arm(false), Err(ArmError::NeedGpsFix));
        v.set_param("ARMING_CHECK", 16.0).unwrap();
        assert!(v.arm(false).is_ok(), "INS bit only, the attitude is good");
        v.disarm();
        v.set_param("ARMING_CHECK", 1.0).unwrap();
        // A GPS at rest: after the first epochs the filter has a position and arming passes.
        let mut s = at_rest();
        for k in 1..=800u64 {
            s.gps = Some(gps_at(k * 2500));
            v.step(Micros(k * 2500), &s);
        }
        assert!(v.nav().solution().flags.pos_horiz_abs);
        assert_eq!(v.arm(false), Ok(()));
    }

    #[test]
    fn position_modes_need_a_position_when_armed_and_say_so() {
        let mut v = ready(Mode::AltHold);
        // Disarmed any mode may be chosen (arming checks it), as ArduCopter.
        assert_eq!(v.try_set_mode(Mode::Loiter), Ok(()));
        assert_eq!(v.arm(false), Err(ArmError::NeedGpsFix));
        v.set_mode(Mode::AltHold);
        v.arm(false).unwrap();
        for mode in [
            Mode::Loiter,
            Mode::PosHold,
            Mode::Brake,
            Mode::Guided,
            Mode::Rtl,
        ] {
            assert_eq!(
                v.try_set_mode(mode),
                Err(PositionError::NoPosition),
                "{mode:?}"
            );
            assert_eq!(v.mode(), Mode::AltHold);
        }
        assert_eq!(PositionError::NoPosition.to_string(), "requires position");
        assert_eq!(v.try_set_mode(Mode::GuidedNoGps), Ok(()));
        // With a position (a GPS at rest), LOITER is taken; RTL needs home too.
        let mut s = at_rest();
        for k in 1..=800u64 {
            s.gps = Some(gps_at(k * 2500));
            v.step(Micros(k * 2500), &s);
        }
        assert!(v.position_ok());
        assert_eq!(v.try_set_mode(Mode::Rtl), Err(PositionError::NoHome));
        assert_eq!(v.try_set_mode(Mode::Loiter), Ok(()));
        assert!(v.set_home_ned(Vector3::zeros()));
        assert_eq!(v.try_set_mode(Mode::Rtl), Ok(()));
    }

    #[test]
    fn position_targets_are_refused_when_not_finite_or_not_in_guided() {
        let mut v = ready(Mode::Guided);
        v.set_param("ARMING_CHECK", 0.0).unwrap();
        v.arm(false).unwrap();
        let mut s = at_rest();
        for k in 1..=800u64 {
            s.gps = Some(gps_at(k * 2500));
            v.step(Micros(k * 2500), &s);
        }
        let good = PositionTarget {
            position: Some(Vector3::new(5.0, 0.0, -3.0)),
            ..PositionTarget::default()
        };
        assert_eq!(v.set_position_target(Micros(2_000_000), good), Ok(()));
        for bad in [
            PositionTarget {
                position: Some(Vector3::new(f64::NAN, 0.0, -3.0)),
                ..PositionTarget::default()
            },
            PositionTarget {
                velocity: Some(Vector3::new(0.0, f64::INFINITY, 0.0)),
                ..PositionTarget::default()
            },
            PositionTarget {
                yaw: Some(f64::NAN),
                ..good
            },
            PositionTarget::default(),
        ] {
            assert_eq!(
                v.set_position_target(Micros(2_000_000), bad),
                Err(PositionError::NotFinite)
            );
        }
        assert_eq!(v.position_target(), Some(good), "the last good target kept");
        v.set_mode(Mode::AltHold);
        assert_eq!(
            v.set_position_target(Micros(2_000_000), good),
            Err(PositionError::NotGuided)
        );
        assert!(!v.set_speed(f64::NAN) && !v.set_speed(-1.0) && v.set_speed(5.0));
    }

    #[test]
    fn a_glitching_gps_refuses_guided_arming() {
        let mut v = ready(Mode::Guided);
        let mut s = at_rest();
        let mut k = 1u64;
        let mut fly = |v: &mut Vehicle, seconds: f64, north_m: f64| {
            for _ in 0..(seconds * 400.0) as u64 {
                let mut g = gps_at(k * 2500);
                g.latitude_deg += (north_m / crate::nav::geo::EARTH_RADIUS_M).to_degrees();
                s.gps = Some(g);
                v.step(Micros(k * 2500), &s);
                k += 1;
            }
        };
        fly(&mut v, 5.0, 0.0);
        fly(&mut v, 2.0, 40.0);
        assert!(v.nav().solution().flags.gps_glitching);
        assert_eq!(v.arm(false), Err(ArmError::GpsGlitching));
    }

    #[test]
    fn without_est_truth_the_simulator_truth_changes_nothing() {
        let run = |truth: Option<crate::sensors::Truth>, est_truth: f64| {
            let mut v = Vehicle::new(Params::default());
            v.set_param("EST_TRUTH", est_truth).unwrap();
            v.set_mode(Mode::AltHold);
            let mut s = at_rest();
            s.truth = truth;
            v.step(Micros(0), &s);
            v.arm(true).unwrap();
            v.set_pilot_input(PilotInput {
                roll: 0.2,
                throttle: 0.6,
                ..Default::default()
            });
            let out: Vec<_> = (1..400u64)
                .map(|k| v.step(Micros(k * 2500), &s).pwm_us.map(f64::to_bits))
                .collect();
            (out, v.status().height)
        };
        let wrong = crate::sensors::Truth {
            attitude: UnitQuaternion::from_euler_angles(0.5, -0.4, 2.0),
            rates: Vector3::new(1.0, 2.0, 3.0),
            position_ned: Vector3::new(100.0, -50.0, -30.0),
            velocity_ned: Vector3::new(5.0, 5.0, -5.0),
        };
        let (none, h_none) = run(None, 0.0);
        let (offset, h_offset) = run(Some(wrong), 0.0);
        assert_eq!(none, offset, "motors bit-identical whatever the truth says");
        assert_eq!(h_none, h_offset);
        // EST_TRUTH 1: the controller's attitude and height are the truth's.
        let (studied, h_studied) = run(Some(wrong), 1.0);
        assert_ne!(none, studied);
        assert_eq!(h_studied, 30.0);
    }

    #[test]
    fn armed_at_zero_throttle_the_motors_idle_and_never_stop() {
        let mut v = ready(Mode::Stabilize);
        v.arm(false).unwrap();
        let out = v.step(Micros(2500), &at_rest());
        for pwm in out.pwm_us {
            assert!((pwm - 1071.0).abs() < 1e-6, "{pwm}");
        }
    }

    #[test]
    fn landed_at_zero_throttle_it_idles_then_disarms_after_disarm_delay() {
        let run = |delay: f64| {
            let mut v = ready(Mode::Stabilize);
            v.set_param("DISARM_DELAY", delay).unwrap();
            // Sitting disarmed first: the ground is seen holding it.
            for k in 1..=400u64 {
                v.step(Micros(k * 2500), &at_rest());
            }
            v.arm(false).unwrap();
            let mut disarmed_at = None;
            for k in 401..=(401 + 12 * 400u64) {
                let out = v.step(Micros(k * 2500), &at_rest());
                if v.is_armed() {
                    assert!(
                        out.pwm_us.iter().all(|p| (p - 1071.0).abs() < 1e-6),
                        "{out:?}"
                    );
                    assert_eq!(v.status().spool, SpoolState::GroundIdle);
                } else if disarmed_at.is_none() {
                    disarmed_at = Some((k - 401) as f64 * 0.0025);
                }
            }
            disarmed_at
        };
        let at = run(10.0).expect("DISARM_DELAY 10 disarms");
        assert!((10.0..10.1).contains(&at), "disarmed after {at} s");
        assert_eq!(run(0.0), None, "DISARM_DELAY 0 never disarms");
    }

    #[test]
    fn stale_guided_targets_fall_back_to_level() {
        let mut v = ready(Mode::GuidedNoGps);
        v.arm(false).unwrap();
        let lean = UnitQuaternion::from_euler_angles(0.2, 0.0, 0.0);
        v.set_attitude_target(
            Micros(0),
            AttitudeTarget {
                attitude: lean,
                body_rates: None,
                thrust: 0.5,
            },
        );
        v.step(Micros(2500), &at_rest());
        assert!(v.status().attitude_target.angle_to(&lean) < 1e-9);
        // GUID_TIMEOUT is 3 s by default.
        v.step(Micros(3_100_000), &at_rest());
        let (r, p, _) = v.status().attitude_target.euler_angles();
        assert_eq!((r, p), (0.0, 0.0));
    }

    #[test]
    fn guided_thrust_is_climb_rate_unless_guid_options_bit_3() {
        let mut v = ready(Mode::Guided);
        // About the thrust mapping, not the GPS pre-arm checks (no GPS here).
        v.set_param("ARMING_CHECK", 0.0).unwrap();
        v.arm(false).unwrap();
        let level = UnitQuaternion::identity();
        v.set_attitude_target(
            Micros(0),
            AttitudeTarget {
                attitude: level,
                body_rates: None,
                thrust: 0.5,
            },
        );
        v.step(Micros(2500), &at_rest());
        let hover = 1.295 * 9.81;
        assert!(
            (v.status().thrust - hover).abs() < 0.5,
            "0.5 holds: {}",
            v.status().thrust
        );
        v.set_param("GUID_OPTIONS", 8.0).unwrap();
        v.set_attitude_target(
            Micros(2500),
            AttitudeTarget {
                attitude: level,
                body_rates: None,
                thrust: 0.25,
            },
        );
        v.step(Micros(5000), &at_rest());
        let full = 4.0 * 1.52e-5 * 750.0 * 750.0;
        assert!(
            (v.status().thrust - 0.25 * full).abs() < 1e-9,
            "{}",
            v.status().thrust
        );
    }

    #[test]
    fn refused_parameters_leave_the_vehicle_unchanged() {
        let mut v = ready(Mode::Stabilize);
        let before = v.params().clone();
        assert!(v.set_param("ATC_RLL_KP", f64::INFINITY).is_err());
        assert!(v.set_param("MOT_PWM_MIN", 5000.0).is_err());
        assert_eq!(v.params(), &before);
    }

    #[test]
    fn the_same_inputs_give_bit_identical_outputs() {
        let run = || {
            let mut v = ready(Mode::AltHold);
            v.set_pilot_input(PilotInput {
                throttle: 0.0,
                ..Default::default()
            });
            v.arm(false).unwrap();
            v.set_pilot_input(PilotInput {
                roll: 0.3,
                pitch: -0.2,
                yaw_rate: 0.5,
                throttle: 0.7,
            });
            let mut s = at_rest();
            (1..400u64)
                .map(|k| {
                    s.gyro = Some(Vector3::new(0.01 * (k as f64).sin(), 0.002, -0.003));
                    v.step(Micros(k * 2500), &s).pwm_us.map(f64::to_bits)
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
    }
}
