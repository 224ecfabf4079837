//! The parameter table (docs/design.md §10): every gain, limit and constant of the core, by name.
//!
//! One table, in a stable index order (new parameters go at the end of their group only before
//! a release; the index is what MAVLink's PARAM_VALUE reports). Names are at most 16 characters,
//! ArduPilot's where the meaning is the same, in ArduPilot's units then (cm/s, centidegrees).
//! Defaults describe the default airframe (docs/design.md §8); the attitude and altitude gains
//! are computed from it by pole placement ([`crate::design`]).

use crate::design::{self, AxisGains};
use thiserror::Error;

/// A parameter's storage type, as ArduPilot's (`AP_Int8` … `AP_Float`): integer parameters
/// refuse fractions. On the wire every value still goes out as REAL32 (see `mav::params`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamType {
    /// Integer, −128..=127.
    Int8,
    /// Integer, −32768..=32767.
    Int16,
    /// Integer, 32 bits.
    Int32,
    /// 32-bit float.
    Real32,
}

impl ParamType {
    /// Whether values of this type must be whole numbers.
    pub fn is_integer(self) -> bool {
        self != ParamType::Real32
    }
}

/// One parameter's definition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamDef {
    /// MAVLink name, at most 16 characters.
    pub name: &'static str,
    /// Storage type: integer parameters take whole numbers only.
    pub kind: ParamType,
    /// Value at boot.
    pub default: f64,
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
    /// Unit as shown to the user ("" for dimensionless).
    pub unit: &'static str,
    /// One-line description.
    pub doc: &'static str,
}

const MASS: f64 = 1.295;
const GRAVITY: f64 = 9.81;
const IXX: f64 = 15.19e-3;
const IYY: f64 = 15.06e-3;
const IZZ: f64 = 28.37e-3;
const TAU_M: f64 = 0.26;
const ROLL: AxisGains = design::modified_pid(IXX, TAU_M, design::ROLL_PITCH_POLES);
const PITCH: AxisGains = design::modified_pid(IYY, TAU_M, design::ROLL_PITCH_POLES);
const J_ROTOR: f64 = 6e-5;
const KT: f64 = 1.52e-5;
const KQ: f64 = 2.48e-7;
const YAW_LAG: f64 = design::yaw_lag(TAU_M, J_ROTOR, KQ, KT, MASS * GRAVITY);
const YAW: AxisGains = design::modified_pid(IZZ, YAW_LAG, design::YAW_POLES);
const ALT: AxisGains = design::modified_pid(MASS, TAU_M, design::ALTITUDE_POLES);

macro_rules! param_table {
    ($( $id:ident = $name:literal, $kind:ident, $default:expr, $min:expr, $max:expr, $unit:literal, $doc:literal; )*) => {
        /// Identifies a parameter; `id as usize` is its index in [`TABLE`].
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum Id {
            $( #[doc = $doc] $id, )*
        }

        /// Every parameter, in index order.
        pub const TABLE: &[ParamDef] = &[
            $( ParamDef { name: $name, kind: ParamType::$kind, default: $default, min: $min, max: $max, unit: $unit, doc: $doc }, )*
        ];
    };
}

param_table! {
    SysidThismav = "SYSID_THISMAV", Int16, 1.0, 1.0, 255.0, "", "MAVLink system id of this vehicle";
    FrameClass = "FRAME_CLASS", Int8, 1.0, 1.0, 1.0, "", "Frame class: 1 quad (the only one built)";
    FrameType = "FRAME_TYPE", Int8, 1.0, 1.0, 1.0, "", "Frame type: 1 X (ArduPilot Quad-X motor order)";
    SchedLoopRate = "SCHED_LOOP_RATE", Int16, 400.0, 50.0, 2000.0, "Hz", "Control loop rate the core is stepped at";
    FsGcsEnable = "FS_GCS_ENABLE", Int8, 0.0, 0.0, 7.0, "", "GCS failsafe: 0 off; 1, 2, 3, 6 RTL on loss of the GCS (LAND without a position or home; SmartRTL is not built); 4, 5, 7 LAND";
    FsGcsTimeout = "FS_GCS_TIMEOUT", Real32, 5.0, 2.0, 120.0, "s", "Silence from the GCS before its failsafe triggers";
    GuidOptions = "GUID_OPTIONS", Int32, 0.0, 0.0, 65535.0, "", "GUIDED options bitmask; bit 3 (8): attitude-target thrust is collective thrust, not climb rate";
    GuidTimeout = "GUID_TIMEOUT", Real32, 3.0, 0.1, 5.0, "s", "Attitude target age after which GUIDED holds level at the current thrust";
    LandSpeed = "LAND_SPEED", Int16, 50.0, 30.0, 200.0, "cm/s", "Descent rate in LAND";
    LandDetTime = "LAND_DET_TIME", Real32, 1.0, 0.2, 5.0, "s", "Time on the ground (no descent at minimum thrust) before LAND disarms";
    AngleMax = "ANGLE_MAX", Int16, 3000.0, 1000.0, 8000.0, "cdeg", "Largest lean angle the pilot sticks command";
    PilotYRate = "PILOT_Y_RATE", Real32, 90.0, 1.0, 500.0, "deg/s", "Yaw rate at full yaw stick";
    PilotSpeedUp = "PILOT_SPEED_UP", Int16, 250.0, 50.0, 500.0, "cm/s", "ALT_HOLD climb rate at full throttle";
    PilotSpeedDn = "PILOT_SPEED_DN", Int16, 150.0, 50.0, 500.0, "cm/s", "ALT_HOLD descent rate at zero throttle";
    ThrDz = "THR_DZ", Int16, 100.0, 0.0, 300.0, "PWM", "ALT_HOLD throttle dead band around mid stick (of 1000)";
    WpnavSpeedUp = "WPNAV_SPEED_UP", Real32, 250.0, 10.0, 1000.0, "cm/s", "GUIDED climb rate at attitude-target thrust 1";
    WpnavSpeedDn = "WPNAV_SPEED_DN", Real32, 150.0, 10.0, 500.0, "cm/s", "GUIDED descent rate at attitude-target thrust 0";
    VehMass = "VEH_MASS", Real32, MASS, 0.1, 20.0, "kg", "Take-off mass";
    VehGravity = "VEH_GRAVITY", Real32, GRAVITY, 9.7, 9.9, "m/s/s", "Local gravity";
    VehIxx = "VEH_IXX", Real32, IXX, 1e-4, 1.0, "kg m^2", "Roll inertia";
    VehIyy = "VEH_IYY", Real32, IYY, 1e-4, 1.0, "kg m^2", "Pitch inertia";
    VehIzz = "VEH_IZZ", Real32, IZZ, 1e-4, 1.0, "kg m^2", "Yaw inertia";
    VehArm = "VEH_ARM", Real32, 0.267, 0.05, 2.0, "m", "Centre-to-motor distance (X frame, motors at 45 deg)";
    MotKt = "MOT_KT", Real32, KT, 1e-7, 1e-3, "N s^2/rad^2", "Rotor thrust factor (thrust = KT * omega^2)";
    MotKq = "MOT_KQ", Real32, KQ, 1e-9, 1e-4, "N m s^2/rad^2", "Rotor drag-torque factor (torque = KQ * omega^2)";
    MotTau = "MOT_TAU", Real32, TAU_M, 0.005, 1.0, "s", "Motor time constant of eq. (21)";
    MotJRotor = "MOT_J_ROTOR", Real32, J_ROTOR, 0.0, 0.01, "kg m^2", "Rotor + bell inertia (its spin-up reaction speeds up the yaw axis)";
    MotOmsqSlope = "MOT_OMSQ_SLOPE", Real32, 562.5, 1.0, 1e4, "(rad/s)^2/us", "a_Omega of the motor line omega^2 = a * PWM - b (eq. 16)";
    MotOmsqOffset = "MOT_OMSQ_OFFSET", Real32, 562_500.0, 0.0, 1e7, "(rad/s)^2", "b_Omega of the motor line (eq. 16)";
    MotPwmMin = "MOT_PWM_MIN", Int16, 1000.0, 800.0, 1500.0, "us", "PWM sent to every motor while disarmed; bottom of the PWM range";
    MotPwmMax = "MOT_PWM_MAX", Int16, 2000.0, 1500.0, 2200.0, "us", "Top of the PWM range";
    MotPwmIdle = "MOT_PWM_IDLE", Real32, 1071.0, 1000.0, 1500.0, "us", "Least PWM while armed: idle near 200 rad/s, above the ESC start (1050 us)";
    MotOmegaMax = "MOT_OMEGA_MAX", Real32, 750.0, 10.0, 5000.0, "rad/s", "Largest rotor speed";
    AtcLaw = "ATC_LAW", Int8, 0.0, 0.0, 1.0, "", "Attitude law: 0 modified PID of eq. (23), 1 classical PID (D on the error, no D2)";
    AtcAccFltHz = "ATC_ACC_FLT_HZ", Real32, 100.0, 1.0, 1000.0, "Hz", "Low-pass cut-off of the angular-acceleration estimate fed to the D2 term";
    AtcRllKp = "ATC_RLL_KP", Real32, ROLL.kp, 0.0, 5000.0, "N m/rad", "Roll proportional gain";
    AtcRllKi = "ATC_RLL_KI", Real32, ROLL.ki, 0.0, 50000.0, "N m/rad/s", "Roll integral gain";
    AtcRllKd = "ATC_RLL_KD", Real32, ROLL.kd, 0.0, 500.0, "N m s/rad", "Roll gain on the measured rate";
    AtcRllKd2 = "ATC_RLL_KD2", Real32, ROLL.kd2, 0.0, 50.0, "N m s^2/rad", "Roll gain on the measured angular acceleration";
    AtcRllImax = "ATC_RLL_IMAX", Real32, 0.5, 0.0, 10.0, "N m", "Roll integrator limit";
    AtcRllTmax = "ATC_RLL_TMAX", Real32, 2.2, 0.01, 20.0, "N m", "Roll torque command limit";
    AtcRllSpw = "ATC_RLL_SPW", Real32, 1.0, 0.0, 1.0, "", "Roll set-point weight on P (1: the paper's law)";
    AtcRllFf = "ATC_RLL_FF", Real32, 0.25, 0.0, 1.0, "", "Roll feed-forward share of the hover authority (0: off, feedback only)";
    AtcPitKp = "ATC_PIT_KP", Real32, PITCH.kp, 0.0, 5000.0, "N m/rad", "Pitch proportional gain";
    AtcPitKi = "ATC_PIT_KI", Real32, PITCH.ki, 0.0, 50000.0, "N m/rad/s", "Pitch integral gain";
    AtcPitKd = "ATC_PIT_KD", Real32, PITCH.kd, 0.0, 500.0, "N m s/rad", "Pitch gain on the measured rate";
    AtcPitKd2 = "ATC_PIT_KD2", Real32, PITCH.kd2, 0.0, 50.0, "N m s^2/rad", "Pitch gain on the measured angular acceleration";
    AtcPitImax = "ATC_PIT_IMAX", Real32, 0.5, 0.0, 10.0, "N m", "Pitch integrator limit";
    AtcPitTmax = "ATC_PIT_TMAX", Real32, 2.2, 0.01, 20.0, "N m", "Pitch torque command limit";
    AtcPitSpw = "ATC_PIT_SPW", Real32, 1.0, 0.0, 1.0, "", "Pitch set-point weight on P (1: the paper's law)";
    AtcPitFf = "ATC_PIT_FF", Real32, 0.25, 0.0, 1.0, "", "Pitch feed-forward share of the hover authority (0: off)";
    AtcYawKp = "ATC_YAW_KP", Real32, YAW.kp, 0.0, 5000.0, "N m/rad", "Yaw proportional gain";
    AtcYawKi = "ATC_YAW_KI", Real32, YAW.ki, 0.0, 50000.0, "N m/rad/s", "Yaw integral gain";
    AtcYawKd = "ATC_YAW_KD", Real32, YAW.kd, 0.0, 500.0, "N m s/rad", "Yaw gain on the measured rate";
    AtcYawKd2 = "ATC_YAW_KD2", Real32, YAW.kd2, 0.0, 50.0, "N m s^2/rad", "Yaw gain on the measured angular acceleration";
    AtcYawImax = "ATC_YAW_IMAX", Real32, 0.08, 0.0, 10.0, "N m", "Yaw integrator limit";
    AtcYawTmax = "ATC_YAW_TMAX", Real32, 0.3, 0.01, 20.0, "N m", "Yaw torque command limit";
    AtcYawSpw = "ATC_YAW_SPW", Real32, 1.0, 0.0, 1.0, "", "Yaw set-point weight on P (1: the paper's law)";
    AtcYawFf = "ATC_YAW_FF", Real32, 0.75, 0.0, 1.0, "", "Yaw feed-forward share of the hover authority (0: off)";
    AltKp = "ALT_KP", Real32, ALT.kp, 0.0, 5000.0, "N/m", "Altitude proportional gain";
    AltKi = "ALT_KI", Real32, ALT.ki, 0.0, 5000.0, "N/m/s", "Altitude integral gain";
    AltKd = "ALT_KD", Real32, ALT.kd, 0.0, 500.0, "N s/m", "Altitude gain on the measured climb rate";
    AltKd2 = "ALT_KD2", Real32, ALT.kd2, 0.0, 50.0, "N s^2/m", "Altitude gain on the measured vertical acceleration";
    AltImax = "ALT_IMAX", Real32, 4.0, 0.0, 50.0, "N", "Altitude integrator limit";
    AltTmax = "ALT_TMAX", Real32, 12.0, 0.1, 100.0, "N", "Altitude thrust-correction limit";
    AltLeash = "ALT_LEASH", Real32, 1.0, 0.1, 10.0, "m", "Largest lead of the height target over the height (climb-rate modes)";
    PilotAccelZ = "PILOT_ACCEL_Z", Int16, 250.0, 50.0, 500.0, "cm/s/s", "Vertical acceleration used to reach a new climb rate";
    AltEstTc = "ALT_EST_TC", Real32, 1.0, 0.05, 20.0, "s", "Unused since the navigation EKF (was the baro/accelerometer height filter's time constant); kept so parameter files load";
    EstTruth = "EST_TRUTH", Int8, 0.0, 0.0, 1.0, "", "1: attitude, rates, height and climb from the simulator's true state when it is given (controller-only studies); 0 flies on the navigation filter";
    EstKpAcc = "EST_KP_ACC", Real32, 4.0, 0.0, 20.0, "1/s", "Unused since the navigation EKF (was the Mahony filter's accelerometer gain); kept so parameter files load";
    EstKiBias = "EST_KI_BIAS", Real32, 0.5, 0.0, 5.0, "1/s^2", "Unused since the navigation EKF (was the Mahony filter's gyro-bias gain); kept so parameter files load";
    EstKpMag = "EST_KP_MAG", Real32, 4.0, 0.0, 20.0, "1/s", "Unused since the navigation EKF (was the Mahony filter's heading gain); kept so parameter files load";
    CompassDec = "COMPASS_DEC", Real32, -0.037_02, -std::f64::consts::PI, std::f64::consts::PI, "rad", "Magnetic declination at the flying site";
    AtcOverdrive = "ATC_OVERDRIVE", Real32, 0.6, 0.0, 3.0, "", "Roll/pitch: how far past TMAX the torque command may go to reverse the torque the motors hold, as a share of it (0: plain clip)";
    Ek3VelneMNse = "EK3_VELNE_M_NSE", Real32, 0.3, 0.05, 5.0, "m/s", "EKF: GPS horizontal velocity noise (the receiver's speed accuracy when larger)";
    Ek3VeldMNse = "EK3_VELD_M_NSE", Real32, 0.5, 0.05, 5.0, "m/s", "EKF: GPS vertical velocity noise";
    Ek3PosneMNse = "EK3_POSNE_M_NSE", Real32, 0.5, 0.1, 10.0, "m", "EKF: GPS horizontal position noise (the receiver's accuracy when larger)";
    Ek3AltMNse = "EK3_ALT_M_NSE", Real32, 2.0, 0.1, 100.0, "m", "EKF: barometer height noise";
    Ek3YawMNse = "EK3_YAW_M_NSE", Real32, 0.5, 0.05, 1.0, "rad", "EKF: magnetometer heading noise";
    Ek3GyroPNse = "EK3_GYRO_P_NSE", Real32, 0.015, 0.0001, 0.1, "rad/s", "EKF: gyro process noise";
    Ek3AccPNse = "EK3_ACC_P_NSE", Real32, 0.35, 0.01, 1.0, "m/s/s", "EKF: accelerometer process noise";
    Ek3GbiasPNse = "EK3_GBIAS_P_NSE", Real32, 0.001, 0.00001, 0.001, "rad/s/s", "EKF: gyro bias random walk";
    Ek3AbiasPNse = "EK3_ABIAS_P_NSE", Real32, 0.02, 0.00001, 0.02, "m/s/s/s", "EKF: accelerometer bias random walk";
    Ek3VelIGate = "EK3_VEL_I_GATE", Int16, 500.0, 100.0, 1000.0, "", "EKF: GPS velocity innovation gate, standard deviations x100";
    Ek3PosIGate = "EK3_POS_I_GATE", Int16, 500.0, 100.0, 1000.0, "", "EKF: GPS position innovation gate, standard deviations x100";
    Ek3HgtIGate = "EK3_HGT_I_GATE", Int16, 500.0, 100.0, 1000.0, "", "EKF: height innovation gate, standard deviations x100";
    Ek3MagIGate = "EK3_MAG_I_GATE", Int16, 300.0, 100.0, 1000.0, "", "EKF: heading innovation gate, standard deviations x100";
    Ek3GlitchRad = "EK3_GLITCH_RAD", Int8, 25.0, 0.0, 100.0, "m", "EKF: position uncertainty past which a refused GPS is taken (0: only after the retry time)";
    Ek3NoaidMNse = "EK3_NOAID_M_NSE", Real32, 10.0, 0.5, 50.0, "m", "EKF: constant-position noise in flight without GPS (on the ground 0.5 m)";
    ArmingCheck = "ARMING_CHECK", Int32, 1.0, 0.0, 524_287.0, "", "Pre-arm checks (ArduCopter bits): 1 all, 8 GPS (3-D fix, glitch, position), 16 INS (EKF attitude), 64 RC (calibration, receiver failsafe, throttle above FS_THR_VALUE); 0 skips them (throttle, lean and an initialised estimator are always checked)";
    FsEkfAction = "FS_EKF_ACTION", Int8, 1.0, 1.0, 3.0, "", "EKF failsafe: 1 LAND, 2 ALT_HOLD, 3 LAND even in STABILIZE and ALT_HOLD";
    FsEkfThresh = "FS_EKF_THRESH", Real32, 0.8, 0.0, 1.0, "", "EKF failsafe test-ratio threshold (0: variance check off)";
    Sr0RawSens = "SR0_RAW_SENS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 0 (the 1st --link) stream rate of HIGHRES_IMU; 0 off";
    Sr0ExtStat = "SR0_EXT_STAT", Int16, 2.0, 0.0, 50.0, "Hz", "Link 0 (the 1st --link) stream rate of SYS_STATUS, EXTENDED_SYS_STATE and GPS_RAW_INT; 0 off";
    Sr0RcChan = "SR0_RC_CHAN", Int16, 2.0, 0.0, 50.0, "Hz", "Link 0 (the 1st --link) stream rate of SERVO_OUTPUT_RAW and RC_CHANNELS; 0 off";
    Sr0RawCtrl = "SR0_RAW_CTRL", Int16, 0.0, 0.0, 50.0, "Hz", "Link 0 (the 1st --link) stream rate of the raw-control group, which holds no message (as in ArduCopter); 0 off";
    Sr0Position = "SR0_POSITION", Int16, 4.0, 0.0, 50.0, "Hz", "Link 0 (the 1st --link) stream rate of GLOBAL_POSITION_INT and LOCAL_POSITION_NED; 0 off";
    Sr0Extra1 = "SR0_EXTRA1", Int16, 10.0, 0.0, 50.0, "Hz", "Link 0 (the 1st --link) stream rate of ATTITUDE; 0 off";
    Sr0Extra2 = "SR0_EXTRA2", Int16, 4.0, 0.0, 50.0, "Hz", "Link 0 (the 1st --link) stream rate of VFR_HUD; 0 off";
    Sr0Extra3 = "SR0_EXTRA3", Int16, 1.0, 0.0, 50.0, "Hz", "Link 0 (the 1st --link) stream rate of BATTERY_STATUS, SYSTEM_TIME and EKF_STATUS_REPORT; 0 off";
    Sr0Params = "SR0_PARAMS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 0 (the 1st --link) stream rate of the parameter group, which holds no message here (a PARAM_REQUEST_LIST download runs at the link's budget); 0 off";
    Sr0Adsb = "SR0_ADSB", Int16, 0.0, 0.0, 50.0, "Hz", "Link 0 (the 1st --link) stream rate of the ADS-B group, which holds no message (no ADS-B receiver); 0 off";
    Sr1RawSens = "SR1_RAW_SENS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 1 (the 2nd --link) stream rate of HIGHRES_IMU; 0 off";
    Sr1ExtStat = "SR1_EXT_STAT", Int16, 2.0, 0.0, 50.0, "Hz", "Link 1 (the 2nd --link) stream rate of SYS_STATUS, EXTENDED_SYS_STATE and GPS_RAW_INT; 0 off";
    Sr1RcChan = "SR1_RC_CHAN", Int16, 2.0, 0.0, 50.0, "Hz", "Link 1 (the 2nd --link) stream rate of SERVO_OUTPUT_RAW and RC_CHANNELS; 0 off";
    Sr1RawCtrl = "SR1_RAW_CTRL", Int16, 0.0, 0.0, 50.0, "Hz", "Link 1 (the 2nd --link) stream rate of the raw-control group, which holds no message (as in ArduCopter); 0 off";
    Sr1Position = "SR1_POSITION", Int16, 4.0, 0.0, 50.0, "Hz", "Link 1 (the 2nd --link) stream rate of GLOBAL_POSITION_INT and LOCAL_POSITION_NED; 0 off";
    Sr1Extra1 = "SR1_EXTRA1", Int16, 10.0, 0.0, 50.0, "Hz", "Link 1 (the 2nd --link) stream rate of ATTITUDE; 0 off";
    Sr1Extra2 = "SR1_EXTRA2", Int16, 4.0, 0.0, 50.0, "Hz", "Link 1 (the 2nd --link) stream rate of VFR_HUD; 0 off";
    Sr1Extra3 = "SR1_EXTRA3", Int16, 1.0, 0.0, 50.0, "Hz", "Link 1 (the 2nd --link) stream rate of BATTERY_STATUS, SYSTEM_TIME and EKF_STATUS_REPORT; 0 off";
    Sr1Params = "SR1_PARAMS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 1 (the 2nd --link) stream rate of the parameter group, which holds no message here (a PARAM_REQUEST_LIST download runs at the link's budget); 0 off";
    Sr1Adsb = "SR1_ADSB", Int16, 0.0, 0.0, 50.0, "Hz", "Link 1 (the 2nd --link) stream rate of the ADS-B group, which holds no message (no ADS-B receiver); 0 off";
    Sr2RawSens = "SR2_RAW_SENS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 2 (the 3rd --link) stream rate of HIGHRES_IMU; 0 off";
    Sr2ExtStat = "SR2_EXT_STAT", Int16, 2.0, 0.0, 50.0, "Hz", "Link 2 (the 3rd --link) stream rate of SYS_STATUS, EXTENDED_SYS_STATE and GPS_RAW_INT; 0 off";
    Sr2RcChan = "SR2_RC_CHAN", Int16, 2.0, 0.0, 50.0, "Hz", "Link 2 (the 3rd --link) stream rate of SERVO_OUTPUT_RAW and RC_CHANNELS; 0 off";
    Sr2RawCtrl = "SR2_RAW_CTRL", Int16, 0.0, 0.0, 50.0, "Hz", "Link 2 (the 3rd --link) stream rate of the raw-control group, which holds no message (as in ArduCopter); 0 off";
    Sr2Position = "SR2_POSITION", Int16, 4.0, 0.0, 50.0, "Hz", "Link 2 (the 3rd --link) stream rate of GLOBAL_POSITION_INT and LOCAL_POSITION_NED; 0 off";
    Sr2Extra1 = "SR2_EXTRA1", Int16, 10.0, 0.0, 50.0, "Hz", "Link 2 (the 3rd --link) stream rate of ATTITUDE; 0 off";
    Sr2Extra2 = "SR2_EXTRA2", Int16, 4.0, 0.0, 50.0, "Hz", "Link 2 (the 3rd --link) stream rate of VFR_HUD; 0 off";
    Sr2Extra3 = "SR2_EXTRA3", Int16, 1.0, 0.0, 50.0, "Hz", "Link 2 (the 3rd --link) stream rate of BATTERY_STATUS, SYSTEM_TIME and EKF_STATUS_REPORT; 0 off";
    Sr2Params = "SR2_PARAMS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 2 (the 3rd --link) stream rate of the parameter group, which holds no message here (a PARAM_REQUEST_LIST download runs at the link's budget); 0 off";
    Sr2Adsb = "SR2_ADSB", Int16, 0.0, 0.0, 50.0, "Hz", "Link 2 (the 3rd --link) stream rate of the ADS-B group, which holds no message (no ADS-B receiver); 0 off";
    Sr3RawSens = "SR3_RAW_SENS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 3 (the 4th --link) stream rate of HIGHRES_IMU; 0 off";
    Sr3ExtStat = "SR3_EXT_STAT", Int16, 2.0, 0.0, 50.0, "Hz", "Link 3 (the 4th --link) stream rate of SYS_STATUS, EXTENDED_SYS_STATE and GPS_RAW_INT; 0 off";
    Sr3RcChan = "SR3_RC_CHAN", Int16, 2.0, 0.0, 50.0, "Hz", "Link 3 (the 4th --link) stream rate of SERVO_OUTPUT_RAW and RC_CHANNELS; 0 off";
    Sr3RawCtrl = "SR3_RAW_CTRL", Int16, 0.0, 0.0, 50.0, "Hz", "Link 3 (the 4th --link) stream rate of the raw-control group, which holds no message (as in ArduCopter); 0 off";
    Sr3Position = "SR3_POSITION", Int16, 4.0, 0.0, 50.0, "Hz", "Link 3 (the 4th --link) stream rate of GLOBAL_POSITION_INT and LOCAL_POSITION_NED; 0 off";
    Sr3Extra1 = "SR3_EXTRA1", Int16, 10.0, 0.0, 50.0, "Hz", "Link 3 (the 4th --link) stream rate of ATTITUDE; 0 off";
    Sr3Extra2 = "SR3_EXTRA2", Int16, 4.0, 0.0, 50.0, "Hz", "Link 3 (the 4th --link) stream rate of VFR_HUD; 0 off";
    Sr3Extra3 = "SR3_EXTRA3", Int16, 1.0, 0.0, 50.0, "Hz", "Link 3 (the 4th --link) stream rate of BATTERY_STATUS, SYSTEM_TIME and EKF_STATUS_REPORT; 0 off";
    Sr3Params = "SR3_PARAMS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 3 (the 4th --link) stream rate of the parameter group, which holds no message here (a PARAM_REQUEST_LIST download runs at the link's budget); 0 off";
    Sr3Adsb = "SR3_ADSB", Int16, 0.0, 0.0, 50.0, "Hz", "Link 3 (the 4th --link) stream rate of the ADS-B group, which holds no message (no ADS-B receiver); 0 off";
    Sr4RawSens = "SR4_RAW_SENS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 4 (the 5th --link) stream rate of HIGHRES_IMU; 0 off";
    Sr4ExtStat = "SR4_EXT_STAT", Int16, 2.0, 0.0, 50.0, "Hz", "Link 4 (the 5th --link) stream rate of SYS_STATUS, EXTENDED_SYS_STATE and GPS_RAW_INT; 0 off";
    Sr4RcChan = "SR4_RC_CHAN", Int16, 2.0, 0.0, 50.0, "Hz", "Link 4 (the 5th --link) stream rate of SERVO_OUTPUT_RAW and RC_CHANNELS; 0 off";
    Sr4RawCtrl = "SR4_RAW_CTRL", Int16, 0.0, 0.0, 50.0, "Hz", "Link 4 (the 5th --link) stream rate of the raw-control group, which holds no message (as in ArduCopter); 0 off";
    Sr4Position = "SR4_POSITION", Int16, 4.0, 0.0, 50.0, "Hz", "Link 4 (the 5th --link) stream rate of GLOBAL_POSITION_INT and LOCAL_POSITION_NED; 0 off";
    Sr4Extra1 = "SR4_EXTRA1", Int16, 10.0, 0.0, 50.0, "Hz", "Link 4 (the 5th --link) stream rate of ATTITUDE; 0 off";
    Sr4Extra2 = "SR4_EXTRA2", Int16, 4.0, 0.0, 50.0, "Hz", "Link 4 (the 5th --link) stream rate of VFR_HUD; 0 off";
    Sr4Extra3 = "SR4_EXTRA3", Int16, 1.0, 0.0, 50.0, "Hz", "Link 4 (the 5th --link) stream rate of BATTERY_STATUS, SYSTEM_TIME and EKF_STATUS_REPORT; 0 off";
    Sr4Params = "SR4_PARAMS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 4 (the 5th --link) stream rate of the parameter group, which holds no message here (a PARAM_REQUEST_LIST download runs at the link's budget); 0 off";
    Sr4Adsb = "SR4_ADSB", Int16, 0.0, 0.0, 50.0, "Hz", "Link 4 (the 5th --link) stream rate of the ADS-B group, which holds no message (no ADS-B receiver); 0 off";
    Sr5RawSens = "SR5_RAW_SENS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 5 (the 6th --link) stream rate of HIGHRES_IMU; 0 off";
    Sr5ExtStat = "SR5_EXT_STAT", Int16, 2.0, 0.0, 50.0, "Hz", "Link 5 (the 6th --link) stream rate of SYS_STATUS, EXTENDED_SYS_STATE and GPS_RAW_INT; 0 off";
    Sr5RcChan = "SR5_RC_CHAN", Int16, 2.0, 0.0, 50.0, "Hz", "Link 5 (the 6th --link) stream rate of SERVO_OUTPUT_RAW and RC_CHANNELS; 0 off";
    Sr5RawCtrl = "SR5_RAW_CTRL", Int16, 0.0, 0.0, 50.0, "Hz", "Link 5 (the 6th --link) stream rate of the raw-control group, which holds no message (as in ArduCopter); 0 off";
    Sr5Position = "SR5_POSITION", Int16, 4.0, 0.0, 50.0, "Hz", "Link 5 (the 6th --link) stream rate of GLOBAL_POSITION_INT and LOCAL_POSITION_NED; 0 off";
    Sr5Extra1 = "SR5_EXTRA1", Int16, 10.0, 0.0, 50.0, "Hz", "Link 5 (the 6th --link) stream rate of ATTITUDE; 0 off";
    Sr5Extra2 = "SR5_EXTRA2", Int16, 4.0, 0.0, 50.0, "Hz", "Link 5 (the 6th --link) stream rate of VFR_HUD; 0 off";
    Sr5Extra3 = "SR5_EXTRA3", Int16, 1.0, 0.0, 50.0, "Hz", "Link 5 (the 6th --link) stream rate of BATTERY_STATUS, SYSTEM_TIME and EKF_STATUS_REPORT; 0 off";
    Sr5Params = "SR5_PARAMS", Int16, 0.0, 0.0, 50.0, "Hz", "Link 5 (the 6th --link) stream rate of the parameter group, which holds no message here (a PARAM_REQUEST_LIST download runs at the link's budget); 0 off";
    Sr5Adsb = "SR5_ADSB", Int16, 0.0, 0.0, 50.0, "Hz", "Link 5 (the 6th --link) stream rate of the ADS-B group, which holds no message (no ADS-B receiver); 0 off";
    RcOverrideTime = "RC_OVERRIDE_TIME", Real32, 3.0, -1.0, 120.0, "s", "RC override and MANUAL_CONTROL channels expire this long after their last refresh (0: overrides off, -1: never expire)";
    SysidMygcs = "SYSID_MYGCS", Int16, 255.0, 1.0, 255.0, "", "System id of the GCS whose RC_CHANNELS_OVERRIDE and MANUAL_CONTROL are taken (others are refused)";
    FsThrEnable = "FS_THR_ENABLE", Int8, 1.0, 0.0, 7.0, "", "Radio failsafe when the board's RC receiver is lost or STABILIZE loses its throttle override: 0 off; 1, 2, 4, 6 RTL (LAND without a position or home); 3, 5, 7 LAND; disarms on the ground";
    BattCapacity = "BATT_CAPACITY", Int32, 3300.0, 0.0, 1_000_000.0, "mAh", "Battery capacity: remaining % is (capacity - used) / capacity (0: unknown, remaining not reported)";
    BattLowVolt = "BATT_LOW_VOLT", Real32, 10.5, 0.0, 100.0, "V", "Battery voltage below which, held BATT_LOW_TIMER, the low-battery failsafe triggers (0: off)";
    BattCrtVolt = "BATT_CRT_VOLT", Real32, 0.0, 0.0, 100.0, "V", "Battery voltage below which, held BATT_LOW_TIMER, the critical-battery failsafe triggers (0: off)";
    BattLowMah = "BATT_LOW_MAH", Real32, 0.0, 0.0, 1_000_000.0, "mAh", "Remaining capacity below which the low-battery failsafe triggers (0: off)";
    BattCrtMah = "BATT_CRT_MAH", Real32, 0.0, 0.0, 1_000_000.0, "mAh", "Remaining capacity below which the critical-battery failsafe triggers (0: off)";
    BattLowTimer = "BATT_LOW_TIMER", Int32, 10.0, 0.0, 120.0, "s", "How long the voltage must stay below BATT_LOW_VOLT or BATT_CRT_VOLT before its failsafe (0: voltage failsafes off)";
    BattFsLowAct = "BATT_FS_LOW_ACT", Int8, 0.0, 0.0, 4.0, "", "Low-battery failsafe action: 0 announce only, 1 LAND, 2 RTL, 3 SmartRTL or RTL (RTL), 4 SmartRTL or LAND (LAND); RTL lands where it cannot be entered";
    BattFsCrtAct = "BATT_FS_CRT_ACT", Int8, 0.0, 0.0, 4.0, "", "Critical-battery failsafe action: 0 announce only, 1 LAND, 2 RTL, 3 SmartRTL or RTL (RTL), 4 SmartRTL or LAND (LAND); RTL lands where it cannot be entered";
    MotSpoolTime = "MOT_SPOOL_TIME", Real32, 0.5, 0.05, 2.0, "s", "Time the motors take to spool up from ground idle (MOT_PWM_IDLE) to full throttle, and back down";
    DisarmDelay = "DISARM_DELAY", Int8, 10.0, 0.0, 127.0, "s", "Disarm after this long landed with the throttle at zero, in any mode (0: never)";
    TkoffSlewTime = "TKOFF_SLEW_TIME", Real32, 2.0, 0.25, 5.0, "s", "Take-off from the ground in the climb-rate modes: time the thrust takes to ramp from zero to full until lift-off";
    PilotTkoffAlt = "PILOT_TKOFF_ALT", Real32, 0.0, 0.0, 1000.0, "cm", "ALT_HOLD take-off: climb this high above the ground at PILOT_SPEED_UP once the stick is raised from the ground (0: the stick alone)";
    Ek3HgtDelay = "EK3_HGT_DELAY", Int16, 0.0, 0.0, 250.0, "ms", "EKF: barometer delay added to the age its driver reports (ArduPilot's 60 ms covers an unreported one; Kestrel's drivers and physics link report theirs)";
    FsThrValue = "FS_THR_VALUE", Int16, 975.0, 910.0, 1100.0, "PWM", "Radio failsafe: a receiver throttle (channel 3) below this, three frames running, is a lost transmitter (a receiver set to cut the throttle on signal loss)";
    GpsDelayMs = "GPS_DELAY_MS", Int16, 0.0, 0.0, 250.0, "ms", "GPS lag: 0 takes the lag the receiver's driver reports (a u-blox M7/M8's 120 ms on the Linux board, the plant's on the physics link); above 0 overrides it, as ArduPilot's does for a receiver it cannot identify";
    WpnavSpeed = "WPNAV_SPEED", Real32, 1000.0, 20.0, 2000.0, "cm/s", "Horizontal speed the waypoint navigator flies a leg at (RTL, AUTO, GUIDED position targets)";
    WpnavAccel = "WPNAV_ACCEL", Real32, 250.0, 50.0, 500.0, "cm/s/s", "Horizontal acceleration of the waypoint navigator's target";
    WpnavRadius = "WPNAV_RADIUS", Real32, 200.0, 5.0, 1000.0, "cm", "A waypoint counts as reached within this distance";
    LoitSpeed = "LOIT_SPEED", Real32, 1250.0, 20.0, 3500.0, "cm/s", "LOITER: horizontal speed at full stick";
    LoitAccMax = "LOIT_ACC_MAX", Real32, 500.0, 100.0, 981.0, "cm/s/s", "LOITER: largest horizontal acceleration of the target with the sticks moved";
    LoitBrkAccel = "LOIT_BRK_ACCEL", Real32, 250.0, 25.0, 250.0, "cm/s/s", "LOITER and POSHOLD: horizontal deceleration once the sticks are released";
    PscPosxyP = "PSC_POSXY_P", Real32, 1.0, 0.5, 2.0, "1/s", "Position controller: horizontal position error to velocity gain";
    PscVelxyP = "PSC_VELXY_P", Real32, 2.0, 0.1, 6.0, "1/s", "Position controller: horizontal velocity error to acceleration gain";
    PscVelxyI = "PSC_VELXY_I", Real32, 1.0, 0.02, 1.0, "1/s/s", "Position controller: horizontal velocity error integral gain";
    PscVelxyD = "PSC_VELXY_D", Real32, 0.5, 0.0, 1.0, "", "Position controller: horizontal velocity error derivative gain";
    PscVelxyImax = "PSC_VELXY_IMAX", Real32, 1000.0, 0.0, 4500.0, "cm/s/s", "Position controller: largest acceleration the velocity integrator holds";
    PscJerkXy = "PSC_JERK_XY", Real32, 5.0, 1.0, 20.0, "m/s/s/s", "Position controller: jerk limit of the horizontal target";
    RtlAlt = "RTL_ALT", Int32, 1500.0, 200.0, 300_000.0, "cm", "RTL: climb to this height above home (if lower) before flying home";
    FenceEnable = "FENCE_ENABLE", Int8, 0.0, 0.0, 1.0, "", "Geofence: 1 enforces the fences of FENCE_TYPE (MAV_CMD_DO_FENCE_ENABLE switches it until this changes)";
    FenceType = "FENCE_TYPE", Int8, 7.0, 0.0, 7.0, "", "Geofence types bitmask: 1 max altitude, 2 circle about home, 4 the uploaded inclusion/exclusion polygons and circles";
    FenceAction = "FENCE_ACTION", Int8, 1.0, 0.0, 5.0, "", "Geofence breach action: 0 report only, 1 RTL or LAND, 2 LAND, 3 SmartRTL or RTL or LAND (RTL), 4 BRAKE or LAND, 5 SmartRTL or LAND (LAND)";
    FenceAltMax = "FENCE_ALT_MAX", Real32, 100.0, 10.0, 1000.0, "m", "Geofence: highest altitude above home";
    FenceRadius = "FENCE_RADIUS", Real32, 300.0, 30.0, 10_000.0, "m", "Geofence: radius of the circle about home";
    FenceMargin = "FENCE_MARGIN", Real32, 2.0, 1.0, 10.0, "m", "Geofence: distance inside a fence that counts as close to it; inclusion circles must be larger to arm";
    RallyInclHome = "RALLY_INCL_HOME", Int8, 1.0, 0.0, 1.0, "", "RTL: 1 goes to the nearest of home and the rally points, 0 to the nearest rally point (home without one)";
    RallyLimitKm = "RALLY_LIMIT_KM", Real32, 0.3, 0.0, 100.0, "km", "RTL: when every rally point is farther than this, RTL goes home (0: no limit)";
    WpYawBehavior = "WP_YAW_BEHAVIOR", Int8, 2.0, 0.0, 3.0, "", "AUTO's heading: 0 never changed, 1 faces the next waypoint, 2 as 1 but not on RTL, 3 along the ground course";
    EscCalibration = "ESC_CALIBRATION", Int8, 0.0, 0.0, 9.0, "", "ESC calibration at the next boot (ArduCopter's): 0 none, 1 pilot throttle passed through if high at boot, 2 pilot throttle passed through, 3 auto (every output MOT_PWM_MAX 5 s, then MOT_PWM_MIN until restarted), 9 disabled; back to 0 once it starts";
    CompassOfsX = "COMPASS_OFS_X", Real32, 0.0, -3000.0, 3000.0, "mGauss", "Compass hard-iron offset, body x, added to the raw field (the compass calibration's result)";
    CompassOfsY = "COMPASS_OFS_Y", Real32, 0.0, -3000.0, 3000.0, "mGauss", "Compass hard-iron offset, body y, added to the raw field (the compass calibration's result)";
    CompassOfsZ = "COMPASS_OFS_Z", Real32, 0.0, -3000.0, 3000.0, "mGauss", "Compass hard-iron offset, body z, added to the raw field (the compass calibration's result)";
    CompassDiaX = "COMPASS_DIA_X", Real32, 1.0, 0.0, 5.0, "", "Compass soft-iron matrix, diagonal xx (all three 0: identity, as ArduPilot)";
    CompassDiaY = "COMPASS_DIA_Y", Real32, 1.0, 0.0, 5.0, "", "Compass soft-iron matrix, diagonal yy (all three 0: identity, as ArduPilot)";
    CompassDiaZ = "COMPASS_DIA_Z", Real32, 1.0, 0.0, 5.0, "", "Compass soft-iron matrix, diagonal zz (all three 0: identity, as ArduPilot)";
    CompassOdiX = "COMPASS_ODI_X", Real32, 0.0, -1.0, 1.0, "", "Compass soft-iron matrix, off-diagonal xy = yx";
    CompassOdiY = "COMPASS_ODI_Y", Real32, 0.0, -1.0, 1.0, "", "Compass soft-iron matrix, off-diagonal xz = zx";
    CompassOdiZ = "COMPASS_ODI_Z", Real32, 0.0, -1.0, 1.0, "", "Compass soft-iron matrix, off-diagonal yz = zy";
    CompassCalFit = "COMPASS_CAL_FIT", Real32, 16.0, 4.0, 32.0, "mGauss", "Compass calibration: largest RMS residual of the fit that is accepted (4 very strict, 8 strict, 16 default, 32 relaxed)";
    CompassOffsMax = "COMPASS_OFFS_MAX", Int16, 1800.0, 500.0, 3000.0, "mGauss", "Compass calibration: largest offset on any axis a fit may find";
    Rc1Min = "RC1_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 1: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc1Trim = "RC1_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 1: pulse at the stick's centre, from radio calibration";
    Rc1Max = "RC1_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 1: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc1Reversed = "RC1_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 1: 1 reverses the channel's sense";
    Rc1Dz = "RC1_DZ", Int16, 20.0, 0.0, 200.0, "PWM", "RC channel 1: dead zone about the trim (about RC1_MIN for the throttle) that reads as no input";
    Rc2Min = "RC2_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 2: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc2Trim = "RC2_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 2: pulse at the stick's centre, from radio calibration";
    Rc2Max = "RC2_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 2: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc2Reversed = "RC2_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 2: 1 reverses the channel's sense";
    Rc2Dz = "RC2_DZ", Int16, 20.0, 0.0, 200.0, "PWM", "RC channel 2: dead zone about the trim (about RC2_MIN for the throttle) that reads as no input";
    Rc3Min = "RC3_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 3: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc3Trim = "RC3_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 3: pulse at the stick's centre, from radio calibration";
    Rc3Max = "RC3_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 3: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc3Reversed = "RC3_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 3: 1 reverses the channel's sense";
    Rc3Dz = "RC3_DZ", Int16, 30.0, 0.0, 200.0, "PWM", "RC channel 3: dead zone about the trim (about RC3_MIN for the throttle) that reads as no input";
    Rc4Min = "RC4_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 4: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc4Trim = "RC4_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 4: pulse at the stick's centre, from radio calibration";
    Rc4Max = "RC4_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 4: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc4Reversed = "RC4_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 4: 1 reverses the channel's sense";
    Rc4Dz = "RC4_DZ", Int16, 20.0, 0.0, 200.0, "PWM", "RC channel 4: dead zone about the trim (about RC4_MIN for the throttle) that reads as no input";
    Rc5Min = "RC5_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 5: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc5Trim = "RC5_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 5: pulse at the stick's centre, from radio calibration";
    Rc5Max = "RC5_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 5: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc5Reversed = "RC5_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 5: 1 reverses the channel's sense";
    Rc5Dz = "RC5_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 5: dead zone about the trim (about RC5_MIN for the throttle) that reads as no input";
    Rc6Min = "RC6_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 6: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc6Trim = "RC6_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 6: pulse at the stick's centre, from radio calibration";
    Rc6Max = "RC6_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 6: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc6Reversed = "RC6_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 6: 1 reverses the channel's sense";
    Rc6Dz = "RC6_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 6: dead zone about the trim (about RC6_MIN for the throttle) that reads as no input";
    Rc7Min = "RC7_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 7: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc7Trim = "RC7_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 7: pulse at the stick's centre, from radio calibration";
    Rc7Max = "RC7_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 7: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc7Reversed = "RC7_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 7: 1 reverses the channel's sense";
    Rc7Dz = "RC7_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 7: dead zone about the trim (about RC7_MIN for the throttle) that reads as no input";
    Rc8Min = "RC8_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 8: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc8Trim = "RC8_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 8: pulse at the stick's centre, from radio calibration";
    Rc8Max = "RC8_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 8: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc8Reversed = "RC8_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 8: 1 reverses the channel's sense";
    Rc8Dz = "RC8_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 8: dead zone about the trim (about RC8_MIN for the throttle) that reads as no input";
    Rc9Min = "RC9_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 9: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc9Trim = "RC9_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 9: pulse at the stick's centre, from radio calibration";
    Rc9Max = "RC9_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 9: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc9Reversed = "RC9_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 9: 1 reverses the channel's sense";
    Rc9Dz = "RC9_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 9: dead zone about the trim (about RC9_MIN for the throttle) that reads as no input";
    Rc10Min = "RC10_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 10: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc10Trim = "RC10_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 10: pulse at the stick's centre, from radio calibration";
    Rc10Max = "RC10_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 10: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc10Reversed = "RC10_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 10: 1 reverses the channel's sense";
    Rc10Dz = "RC10_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 10: dead zone about the trim (about RC10_MIN for the throttle) that reads as no input";
    Rc11Min = "RC11_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 11: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc11Trim = "RC11_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 11: pulse at the stick's centre, from radio calibration";
    Rc11Max = "RC11_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 11: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc11Reversed = "RC11_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 11: 1 reverses the channel's sense";
    Rc11Dz = "RC11_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 11: dead zone about the trim (about RC11_MIN for the throttle) that reads as no input";
    Rc12Min = "RC12_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 12: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc12Trim = "RC12_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 12: pulse at the stick's centre, from radio calibration";
    Rc12Max = "RC12_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 12: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc12Reversed = "RC12_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 12: 1 reverses the channel's sense";
    Rc12Dz = "RC12_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 12: dead zone about the trim (about RC12_MIN for the throttle) that reads as no input";
    Rc13Min = "RC13_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 13: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc13Trim = "RC13_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 13: pulse at the stick's centre, from radio calibration";
    Rc13Max = "RC13_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 13: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc13Reversed = "RC13_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 13: 1 reverses the channel's sense";
    Rc13Dz = "RC13_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 13: dead zone about the trim (about RC13_MIN for the throttle) that reads as no input";
    Rc14Min = "RC14_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 14: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc14Trim = "RC14_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 14: pulse at the stick's centre, from radio calibration";
    Rc14Max = "RC14_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 14: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc14Reversed = "RC14_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 14: 1 reverses the channel's sense";
    Rc14Dz = "RC14_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 14: dead zone about the trim (about RC14_MIN for the throttle) that reads as no input";
    Rc15Min = "RC15_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 15: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc15Trim = "RC15_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 15: pulse at the stick's centre, from radio calibration";
    Rc15Max = "RC15_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 15: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc15Reversed = "RC15_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 15: 1 reverses the channel's sense";
    Rc15Dz = "RC15_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 15: dead zone about the trim (about RC15_MIN for the throttle) that reads as no input";
    Rc16Min = "RC16_MIN", Int16, 1100.0, 800.0, 2200.0, "PWM", "RC channel 16: pulse at the stick's (switch's) lowest end, from radio calibration";
    Rc16Trim = "RC16_TRIM", Int16, 1500.0, 800.0, 2200.0, "PWM", "RC channel 16: pulse at the stick's centre, from radio calibration";
    Rc16Max = "RC16_MAX", Int16, 1900.0, 800.0, 2200.0, "PWM", "RC channel 16: pulse at the stick's (switch's) highest end, from radio calibration";
    Rc16Reversed = "RC16_REVERSED", Int8, 0.0, 0.0, 1.0, "", "RC channel 16: 1 reverses the channel's sense";
    Rc16Dz = "RC16_DZ", Int16, 0.0, 0.0, 200.0, "PWM", "RC channel 16: dead zone about the trim (about RC16_MIN for the throttle) that reads as no input";
    RcmapRoll = "RCMAP_ROLL", Int8, 1.0, 1.0, 16.0, "", "RC channel of the pilot's roll stick";
    RcmapPitch = "RCMAP_PITCH", Int8, 2.0, 1.0, 16.0, "", "RC channel of the pilot's pitch stick";
    RcmapThrottle = "RCMAP_THROTTLE", Int8, 3.0, 1.0, 16.0, "", "RC channel of the pilot's throttle stick";
    RcmapYaw = "RCMAP_YAW", Int8, 4.0, 1.0, 16.0, "", "RC channel of the pilot's yaw stick";
    FltmodeCh = "FLTMODE_CH", Int8, 5.0, 0.0, 16.0, "", "RC channel of the flight-mode switch (0: none): its six PWM bands select FLTMODE1..6";
    Fltmode1 = "FLTMODE1", Int8, 0.0, 0.0, 28.0, "", "Flight mode (ArduCopter's number) of the mode switch's position 1 (PWM up to 1230)";
    Fltmode2 = "FLTMODE2", Int8, 0.0, 0.0, 28.0, "", "Flight mode (ArduCopter's number) of the mode switch's position 2 (PWM 1231 to 1360)";
    Fltmode3 = "FLTMODE3", Int8, 0.0, 0.0, 28.0, "", "Flight mode (ArduCopter's number) of the mode switch's position 3 (PWM 1361 to 1490)";
    Fltmode4 = "FLTMODE4", Int8, 0.0, 0.0, 28.0, "", "Flight mode (ArduCopter's number) of the mode switch's position 4 (PWM 1491 to 1620)";
    Fltmode5 = "FLTMODE5", Int8, 0.0, 0.0, 28.0, "", "Flight mode (ArduCopter's number) of the mode switch's position 5 (PWM 1621 to 1749)";
    Fltmode6 = "FLTMODE6", Int8, 0.0, 0.0, 28.0, "", "Flight mode (ArduCopter's number) of the mode switch's position 6 (PWM 1750 and above)";
    ArmingRudder = "ARMING_RUDDER", Int8, 2.0, 0.0, 2.0, "", "Arming from the sticks (throttle down, yaw right 2 s; disarm: yaw left 2 s): 0 off, 1 arm only, 2 arm and disarm";
    InsGyroffsX = "INS_GYROFFS_X", Real32, 0.0, -1.0, 1.0, "rad/s", "Gyro offset, X (forward) axis: subtracted from every gyro sample (gyro calibration, MAV_CMD_PREFLIGHT_CALIBRATION param1, and at boot with INS_GYR_CAL 1)";
    InsGyroffsY = "INS_GYROFFS_Y", Real32, 0.0, -1.0, 1.0, "rad/s", "Gyro offset, Y (right) axis";
    InsGyroffsZ = "INS_GYROFFS_Z", Real32, 0.0, -1.0, 1.0, "rad/s", "Gyro offset, Z (down) axis";
    InsGyrCal = "INS_GYR_CAL", Int8, 1.0, 0.0, 1.0, "", "Gyro calibration at boot: 0 never (the stored INS_GYROFFS_* are used), 1 at start-up while the vehicle is still";
    InsAccoffsX = "INS_ACCOFFS_X", Real32, 0.0, -3.5, 3.5, "m/s/s", "Accelerometer offset, X axis: a sample is corrected as (raw - offset) * scale (accelerometer calibration)";
    InsAccoffsY = "INS_ACCOFFS_Y", Real32, 0.0, -3.5, 3.5, "m/s/s", "Accelerometer offset, Y axis";
    InsAccoffsZ = "INS_ACCOFFS_Z", Real32, 0.0, -3.5, 3.5, "m/s/s", "Accelerometer offset, Z axis";
    InsAccscalX = "INS_ACCSCAL_X", Real32, 1.0, 0.8, 1.2, "", "Accelerometer scale, X axis (6-position calibration; 1 after the simple one)";
    InsAccscalY = "INS_ACCSCAL_Y", Real32, 1.0, 0.8, 1.2, "", "Accelerometer scale, Y axis";
    InsAccscalZ = "INS_ACCSCAL_Z", Real32, 1.0, 0.8, 1.2, "", "Accelerometer scale, Z axis";
    AhrsTrimX = "AHRS_TRIM_X", Real32, 0.0, -0.1745, 0.1745, "rad", "Board level, roll: the board's roll on a level vehicle, taken out of every IMU sample (level calibration, MAV_CMD_PREFLIGHT_CALIBRATION param5 2)";
    AhrsTrimY = "AHRS_TRIM_Y", Real32, 0.0, -0.1745, 0.1745, "rad", "Board level, pitch";
    Baro1GndPress = "BARO1_GND_PRESS", Real32, 0.0, 0.0, 120_000.0, "Pa", "Barometer ground pressure, the height datum: set from the first sample at boot and by the barometer calibration (MAV_CMD_PREFLIGHT_CALIBRATION param3); volatile, as ArduPilot's";
    LogBitmask = "LOG_BITMASK", Int32, 176_126.0, 0.0, 2_147_483_647.0, "", "On-board log messages, ArduCopter's bits: 0 ATTITUDE_FAST (ATT, RATE at the loop rate), 1 ATTITUDE_MED (at 10 Hz), 2 GPS, 3 PM, 4 CTUN, 6 RCIN, 7 IMU (25 Hz, and BARO), 8 CMD, 9 CURRENT (BAT), 10 RCOUT, 12 PID, 13 COMPASS, 18 IMU_FAST (IMU at the loop rate)";
    LogDisarmed = "LOG_DISARMED", Int8, 0.0, 0.0, 1.0, "", "On-board log while disarmed: 0 only while armed (and 15 s after disarming), the file opened at arming; 1 from boot";
    LogFileDsrmrot = "LOG_FILE_DSRMROT", Int8, 0.0, 0.0, 1.0, "", "1: close the log file 15 s after disarming, so the next arming starts a new one";
    LogMaxFiles = "LOG_MAX_FILES", Int16, 500.0, 2.0, 1024.0, "", "Log file numbers run 1..LOG_MAX_FILES, then from 1 again (the oldest replaced)";
    LogFileMbFree = "LOG_FILE_MB_FREE", Int16, 500.0, 10.0, 1000.0, "MB", "Free space kept on the log disk: old logs are removed to keep it, and logging stops if even then it is not free";
    LogBackendType = "LOG_BACKEND_TYPE", Int8, 1.0, 0.0, 1.0, "", "On-board log backend: 0 none (no logging), 1 file";
}

/// The parameters of one attitude axis's loop, by role: what the vehicle reads to build that
/// axis (the three axes share the roles, under ATC_RLL_*, ATC_PIT_*, ATC_YAW_*).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AxisIds {
    /// Proportional gain.
    pub kp: Id,
    /// Integral gain.
    pub ki: Id,
    /// Gain on the measured rate.
    pub kd: Id,
    /// Gain on the measured angular acceleration.
    pub kd2: Id,
    /// Integrator limit.
    pub imax: Id,
    /// Torque command limit.
    pub tmax: Id,
    /// Set-point weight on P.
    pub spw: Id,
    /// Feed-forward share of the hover authority.
    pub ff: Id,
}

impl AxisIds {
    /// Roll's (ATC_RLL_*).
    pub const ROLL: AxisIds = AxisIds {
        kp: Id::AtcRllKp,
        ki: Id::AtcRllKi,
        kd: Id::AtcRllKd,
        kd2: Id::AtcRllKd2,
        imax: Id::AtcRllImax,
        tmax: Id::AtcRllTmax,
        spw: Id::AtcRllSpw,
        ff: Id::AtcRllFf,
    };
    /// Pitch's (ATC_PIT_*).
    pub const PITCH: AxisIds = AxisIds {
        kp: Id::AtcPitKp,
        ki: Id::AtcPitKi,
        kd: Id::AtcPitKd,
        kd2: Id::AtcPitKd2,
        imax: Id::AtcPitImax,
        tmax: Id::AtcPitTmax,
        spw: Id::AtcPitSpw,
        ff: Id::AtcPitFf,
    };
    /// Yaw's (ATC_YAW_*).
    pub const YAW: AxisIds = AxisIds {
        kp: Id::AtcYawKp,
        ki: Id::AtcYawKi,
        kd: Id::AtcYawKd,
        kd2: Id::AtcYawKd2,
        imax: Id::AtcYawImax,
        tmax: Id::AtcYawTmax,
        spw: Id::AtcYawSpw,
        ff: Id::AtcYawFf,
    };
}

/// A value as a user would write it: the shortest decimal that reads back as the value, and
/// the float32 one when the value came off the wire as a float32 (0.1, not
/// 0.10000000149011612).
pub fn number(v: f64) -> String {
    let single = v as f32;
    if f64::from(single) == v {
        format!("{single}")
    } else {
        format!("{v}")
    }
}

/// " cm/s" for a unit, "" for none.
fn unit_suffix(unit: &str) -> String {
    if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    }
}

/// Why a parameter write was refused, in words a user reads on a GCS.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamError {
    /// No parameter has that name.
    #[error("no parameter named {0}")]
    Unknown(String),
    /// NaN or infinite.
    #[error("{name}: {value} is not a finite number")]
    NotFinite {
        /// The parameter.
        name: &'static str,
        /// The refused value.
        value: f64,
    },
    /// Outside the parameter's range.
    #[error("{name}: {} is out of range {} to {}{}", number(*value), number(*min), number(*max), unit_suffix(unit))]
    OutOfRange {
        /// The parameter.
        name: &'static str,
        /// The refused value.
        value: f64,
        /// Smallest accepted value.
        min: f64,
        /// Largest accepted value.
        max: f64,
        /// Unit.
        unit: &'static str,
    },
    /// A fraction for an integer parameter (ArduPilot would truncate it silently).
    #[error("{name}: {} is not a whole number (integer parameter)", number(*value))]
    NotInteger {
        /// The parameter.
        name: &'static str,
        /// The refused value.
        value: f64,
        /// Its type.
        kind: ParamType,
    },
}

/// Current values of every parameter in [`TABLE`].
#[derive(Debug, Clone, PartialEq)]
pub struct Params {
    values: Vec<f64>,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            values: TABLE.iter().map(|d| d.default).collect(),
        }
    }
}

impl Params {
    /// Value of a parameter by id.
    pub fn get(&self, id: Id) -> f64 {
        self.values[id as usize]
    }

    /// Index and definition of a parameter by name (exact, case-sensitive like MAVLink).
    pub fn lookup(name: &str) -> Option<(usize, &'static ParamDef)> {
        TABLE.iter().enumerate().find(|(_, d)| d.name == name)
    }

    /// Value of a parameter by name.
    pub fn get_by_name(&self, name: &str) -> Option<f64> {
        Self::lookup(name).map(|(i, _)| self.values[i])
    }

    /// Definition and value at an index, in table order.
    pub fn by_index(&self, index: usize) -> Option<(&'static ParamDef, f64)> {
        TABLE.get(index).map(|d| (d, self.values[index]))
    }

    /// Number of parameters.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Always false: the table is never empty (clippy's pair for `len`).
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// Set a parameter by name; refuses unknown names, non-finite and out-of-range values and
    /// then keeps the old value.
    pub fn set(&mut self, name: &str, value: f64) -> Result<(), ParamError> {
        let (index, def) =
            Self::lookup(name).ok_or_else(|| ParamError::Unknown(name.to_owned()))?;
        if !value.is_finite() {
            return Err(ParamError::NotFinite {
                name: def.name,
                value,
            });
        }
        if value < def.min || value > def.max {
            return Err(ParamError::OutOfRange {
                name: def.name,
                value,
                min: def.min,
                max: def.max,
                unit: def.unit,
            });
        }
        if def.kind.is_integer() && value.fract() != 0.0 {
            return Err(ParamError::NotInteger {
                name: def.name,
                value,
                kind: def.kind,
            });
        }
        self.values[index] = value;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_ids_name_each_role_of_their_own_axis() {
        for (ids, prefix) in [
            (AxisIds::ROLL, "ATC_RLL_"),
            (AxisIds::PITCH, "ATC_PIT_"),
            (AxisIds::YAW, "ATC_YAW_"),
        ] {
            let roles = [
                (ids.kp, "KP"),
                (ids.ki, "KI"),
                (ids.kd, "KD"),
                (ids.kd2, "KD2"),
                (ids.imax, "IMAX"),
                (ids.tmax, "TMAX"),
                (ids.spw, "SPW"),
                (ids.ff, "FF"),
            ];
            for (id, role) in roles {
                assert_eq!(TABLE[id as usize].name, format!("{prefix}{role}"));
            }
        }
    }

    #[test]
    fn names_are_unique_short_and_defaults_in_range() {
        for (i, d) in TABLE.iter().enumerate() {
            assert!(
                d.name.len() <= 16,
                "{} is longer than 16 characters",
                d.name
            );
            assert!(
                d.min <= d.default && d.default <= d.max,
                "{} default out of range",
                d.name
            );
            assert!(
                !d.kind.is_integer()
                    || (d.default.fract() == 0.0 && d.min.fract() == 0.0 && d.max.fract() == 0.0),
                "{} is an integer with a fractional default or bound",
                d.name
            );
            // Every bound is finite, so `set`'s range check also refuses ±inf and 1e30.
            assert!(
                d.min.is_finite() && d.max.is_finite() && d.min <= d.max,
                "{}",
                d.name
            );
            assert!(
                TABLE[..i].iter().all(|o| o.name != d.name),
                "{} twice",
                d.name
            );
        }
    }

    #[test]
    fn ids_index_the_table() {
        let p = Params::default();
        assert_eq!(TABLE[Id::GuidTimeout as usize].name, "GUID_TIMEOUT");
        assert_eq!(p.get(Id::LandSpeed), 50.0);
        assert_eq!(p.get_by_name("ATC_RLL_KP"), Some(p.get(Id::AtcRllKp)));
        assert_eq!(TABLE[Id::CompassDec as usize].name, "COMPASS_DEC");
    }

    #[test]
    fn refused_writes_keep_the_old_value() {
        let mut p = Params::default();
        let before = p.get(Id::AtcRllKp);
        assert!(matches!(
            p.set("ATC_RLL_KP", f64::NAN),
            Err(ParamError::NotFinite { .. })
        ));
        assert!(matches!(
            p.set("ATC_RLL_KP", -1.0),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(p.set("NO_SUCH", 1.0), Err(ParamError::Unknown(_))));
        assert_eq!(p.get(Id::AtcRllKp), before);
        let err = p.set("LAND_SPEED", 1000.0).unwrap_err().to_string();
        assert_eq!(err, "LAND_SPEED: 1000 is out of range 30 to 200 cm/s");
        let err = p.set("SYSID_THISMAV", 0.0).unwrap_err().to_string();
        assert_eq!(err, "SYSID_THISMAV: 0 is out of range 1 to 255");
        let err = p
            .set("ANGLE_MAX", f64::from(-5.1f32))
            .unwrap_err()
            .to_string();
        assert_eq!(err, "ANGLE_MAX: -5.1 is out of range 1000 to 8000 cdeg");
        p.set("LAND_SPEED", 80.0).unwrap();
        assert_eq!(p.get(Id::LandSpeed), 80.0);
    }

    #[test]
    fn integer_parameters_refuse_fractions() {
        // Seen: `SYSID_THISMAV 9.5` accepted (and the sysid then truncated to 9).
        let mut p = Params::default();
        let err = p.set("SYSID_THISMAV", 9.5).unwrap_err();
        assert!(matches!(err, ParamError::NotInteger { .. }), "{err}");
        assert_eq!(p.get(Id::SysidThismav), 1.0);
        p.set("SYSID_THISMAV", 9.0).unwrap();
        p.set("LAND_DET_TIME", 0.5).unwrap();
        assert!(p.set("ANGLE_MAX", 3000.5).is_err());
        for v in [f64::INFINITY, f64::NEG_INFINITY, 1e30, -1e30] {
            for d in TABLE {
                assert!(p.set(d.name, v).is_err(), "{} took {v}", d.name);
            }
        }
    }
}
