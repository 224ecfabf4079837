//! The figures of one run by name: what the metrics JSON carries and what `[expect]` bounds.
//!
//! Every figure has one path, the same in the JSON and in a scenario's `[expect]` table:
//! `axes.roll.rise_s`, `tilt.level_s`, `altitude.max_deviation_m`,
//! `estimator.attitude_error_rms_deg`, `estimator.horizontal_error_p95_m`, `mixer.saturation_s`,
//! `vehicle.mode_at_end`, `position.hold_error_rms_m`. A figure that does not apply to
//! the run (no step on that axis, no estimator in the loop) is absent; one that applies but was
//! never reached (a response that never settled) is `null`.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

/// Declares a metric-name enum whose serde names are the JSON keys, with a `name()` for paths.
macro_rules! metric_names {
    ($(#[$meta:meta])* $name:ident { $($(#[$vmeta:meta])* $variant:ident = $key:literal,)* }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
        pub enum $name {
            $($(#[$vmeta])* #[serde(rename = $key)] $variant,)*
        }

        impl $name {
            /// The figure's key, as in the JSON.
            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $key,)*
                }
            }
        }
    };
}

metric_names! {
    /// An attitude axis.
    Axis {
        /// Roll, about body x (forward).
        Roll = "roll",
        /// Pitch, about body y (right).
        Pitch = "pitch",
        /// Yaw, about body z (down).
        Yaw = "yaw",
    }
}

metric_names! {
    /// A per-axis figure (see [`super::metrics`] for the definitions).
    AxisMetric {
        /// 10-90 % rise time of the axis's first step, s.
        RiseS = "rise_s",
        /// Overshoot of the first step, % of the step.
        OvershootPct = "overshoot_pct",
        /// 2 % settling time of the first step, s.
        SettlingS = "settling_s",
        /// Mean error over the last 20 % of the step window, degrees.
        SteadyErrorDeg = "steady_error_deg",
        /// Largest deviation after the first disturbance or fault, degrees.
        PeakDeviationDeg = "peak_deviation_deg",
        /// Time after the first disturbance or fault to be back inside ±0.2° for good, s.
        RecoveryS = "recovery_s",
        /// Mean error over the last 20 % of the disturbance window, degrees.
        ResidualDeg = "residual_deg",
        /// RMS of the tracking error over the whole run, degrees.
        RmsErrorDeg = "rms_error_deg",
        /// Largest tracking error over the whole run, degrees.
        MaxErrorDeg = "max_error_deg",
    }
}

metric_names! {
    /// A figure of roll and pitch together: how the airframe comes back to its targets.
    TiltMetric {
        /// Time from the start after which roll and pitch both stay within 2° of their targets, s.
        LevelS = "level_s",
    }
}

metric_names! {
    /// An altitude figure, against the altitude target (the start altitude unless scheduled).
    AltitudeMetric {
        /// Largest |altitude − target|, m.
        MaxDeviationM = "max_deviation_m",
        /// RMS of altitude − target, m.
        RmsDeviationM = "rms_deviation_m",
    }
}

metric_names! {
    /// A navigation-filter figure: the vehicle's estimate against the plant's truth, sampled
    /// once per control frame (see `docs/scenarios.md` for the frames compared). Attitude and
    /// height are measured over the whole run; horizontal position only in frames in which the
    /// filter says it has one (`pos_horiz_rel` or `pos_horiz_abs`), velocity (3-D) only in
    /// frames in which it says it has horizontal velocity; those are absent when it never did.
    EstimatorMetric {
        /// Run time from which the error figures below are measured (the scenario's
        /// `estimator_from_s`, 0 for the whole run), s.
        FromS = "from_s",
        /// RMS attitude error over the whole run, alignment included, degrees.
        AttitudeErrorRunRmsDeg = "attitude_error_run_rms_deg",
        /// Largest attitude error over the whole run, alignment included, degrees.
        AttitudeErrorRunMaxDeg = "attitude_error_run_max_deg",
        /// RMS of the angle of the rotation from the true attitude to the estimate, degrees.
        AttitudeErrorRmsDeg = "attitude_error_rms_deg",
        /// Largest attitude error, degrees.
        AttitudeErrorMaxDeg = "attitude_error_max_deg",
        /// 95th percentile of the attitude error, degrees.
        AttitudeErrorP95Deg = "attitude_error_p95_deg",
        /// RMS of the horizontal distance from the true position to the estimate, m.
        HorizontalErrorRmsM = "horizontal_error_rms_m",
        /// Largest horizontal position error, m.
        HorizontalErrorMaxM = "horizontal_error_max_m",
        /// 95th percentile of the horizontal position error, m.
        HorizontalErrorP95M = "horizontal_error_p95_m",
        /// RMS of estimated minus true height, m.
        VerticalErrorRmsM = "vertical_error_rms_m",
        /// Largest |height error|, m.
        VerticalErrorMaxM = "vertical_error_max_m",
        /// 95th percentile of |height error|, m.
        VerticalErrorP95M = "vertical_error_p95_m",
        /// RMS of the 3-D velocity error, m/s.
        VelocityErrorRmsMS = "velocity_error_rms_m_s",
        /// Largest 3-D velocity error, m/s.
        VelocityErrorMaxMS = "velocity_error_max_m_s",
        /// 95th percentile of the 3-D velocity error, m/s.
        VelocityErrorP95MS = "velocity_error_p95_m_s",
        /// Time the filter said it had a horizontal position, s.
        HorizontalValidS = "horizontal_valid_s",
        /// GPS epochs the filter's gates refused during the run (`NavCounts::gps_rejected`).
        GpsRejected = "gps_rejected",
        /// Time the filter flagged the GPS as glitching (`flags.gps_glitching`), s.
        GpsGlitchingS = "gps_glitching_s",
    }
}

metric_names! {
    /// What the vehicle did as a whole: its mode and arming at the end of the run.
    VehicleMetric {
        /// ArduCopter's number of the mode at the end (0 STABILIZE, 2 ALT_HOLD, 4 GUIDED,
        /// 9 LAND, 20 GUIDED_NOGPS): a failsafe's mode change shows here.
        ModeAtEnd = "mode_at_end",
        /// 1 if the vehicle was still armed at the end, 0 if it had disarmed (landed).
        ArmedAtEnd = "armed_at_end",
        /// Time of the first mode change the vehicle made on its own (a failsafe; not one a
        /// `[[command]]` asked for), s; absent when it never changed mode.
        ModeChangeS = "mode_change_s",
        /// Time the EKF failsafe (FS_EKF_ACTION) triggered, s; absent when it never did.
        EkfFailsafeS = "ekf_failsafe_s",
        /// Time of the first geofence breach the vehicle saw (its estimate past a fence,
        /// FENCE_ENABLE 1), s; absent when there was none.
        FenceBreachS = "fence_breach_s",
        /// From that breach to the first frame flown in another mode (FENCE_ACTION's), s: one
        /// control frame when the action is taken in the step that saw the breach.
        FenceActionDelayS = "fence_action_delay_s",
        /// How many times the vehicle announced "GPS Glitch".
        GpsGlitchAnnouncements = "gps_glitch_announcements",
        /// Commands (`[[command]]`: mode changes, position targets) the vehicle refused.
        CommandsRefused = "commands_refused",
    }
}

metric_names! {
    /// A position figure: the plant's true horizontal position against what the vehicle was
    /// flying to (`docs/scenarios.md`, Position). Measured from `position_from_s`; absent when
    /// the run gives nothing to measure (no held point, no landing, no mission).
    PositionMetric {
        /// Run time from which the figures below are measured (the scenario's
        /// `position_from_s`, 0 for the whole run), s.
        FromS = "from_s",
        /// RMS horizontal distance from the truth to the held point (the position
        /// controller's target while it stands still), m.
        HoldErrorRmsM = "hold_error_rms_m",
        /// Largest horizontal distance from the truth to the held point, m.
        HoldErrorMaxM = "hold_error_max_m",
        /// Time the vehicle held a still point (the frames the two above cover), s.
        HoldS = "hold_s",
        /// Time the vehicle disarmed after landing, s.
        LandedS = "landed_s",
        /// Horizontal distance of the landing point (the truth when it disarmed) from the
        /// plant's home, m.
        LandingFromHomeM = "landing_from_home_m",
        /// Horizontal distance of the landing point from the point the vehicle was landing on
        /// (its last position target), m.
        LandingFromTargetM = "landing_from_target_m",
        /// RMS cross-track error of the truth over every mission leg, m.
        XtrackRmsM = "xtrack_rms_m",
        /// Largest cross-track error of the truth over the mission legs, m.
        XtrackMaxM = "xtrack_max_m",
        /// Waypoints in the mission.
        Waypoints = "waypoints",
        /// Waypoints the truth came within the acceptance radius of while flying to them.
        WaypointsReached = "waypoints_reached",
        /// Waypoints not reached within their acceptance radius (`waypoints` − reached).
        WaypointsMissed = "waypoints_missed",
        /// The worst closest approach to a waypoint while flying to it, m.
        ReachDistanceMaxM = "reach_distance_max_m",
        /// Time AUTO flew the legs (each from when its waypoint became the current item until
        /// another did), s; null while a leg was still being flown at the end of the run.
        MissionS = "mission_s",
        /// The legs flown from rest to rest at WPNAV_SPEED, WPNAV_ACCEL and PSC_JERK_XY
        /// (`evaluate::leg_time`), s.
        MissionPredictedS = "mission_predicted_s",
        /// `mission_s / mission_predicted_s`.
        MissionTimeRatio = "mission_time_ratio",
    }
}

metric_names! {
    /// A mixer figure.
    MixerMetric {
        /// Total time the mixer reported saturation (control frames × frame period), s.
        SaturationS = "saturation_s",
    }
}

/// One group of figures: `None` is a figure that applies but was never reached.
pub type Group<M> = BTreeMap<M, Option<f64>>;

/// All figures of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct Figures {
    /// Per-axis figures.
    pub axes: BTreeMap<Axis, Group<AxisMetric>>,
    /// Roll and pitch together.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub tilt: Group<TiltMetric>,
    /// Altitude holding.
    pub altitude: Group<AltitudeMetric>,
    /// The navigation filter against the truth.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub estimator: Group<EstimatorMetric>,
    /// The mixer.
    pub mixer: Group<MixerMetric>,
    /// The vehicle as a whole (mode, arming).
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub vehicle: Group<VehicleMetric>,
    /// Horizontal position: the held point, the landing point, the mission.
    #[serde(skip_serializing_if = "BTreeMap::is_empty")]
    pub position: Group<PositionMetric>,
    /// The mission's legs, one per waypoint, in order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub legs: Vec<Leg>,
}

/// One leg of a mission: from the previous waypoint (or where the vehicle was when it set off
/// for the first) to a waypoint, measured on the truth while AUTO flew to it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Leg {
    /// The waypoint's mission item.
    pub item: u16,
    /// Where the leg starts, north and east of the plant's home, m.
    pub from_ne_m: [f64; 2],
    /// The waypoint, north and east of the plant's home, m.
    pub to_ne_m: [f64; 2],
    /// Length, m.
    pub length_m: f64,
    /// How long AUTO flew it, s; null when it was still flying it at the end.
    pub time_s: Option<f64>,
    /// RMS distance of the truth from the leg's line, m.
    pub xtrack_rms_m: f64,
    /// Largest distance from the line, m.
    pub xtrack_max_m: f64,
    /// The truth's closest approach to the waypoint while flying to it, m.
    pub closest_m: f64,
    /// The waypoint's acceptance radius (its param2, else WPNAV_RADIUS), m.
    pub radius_m: f64,
    /// Whether the closest approach was within the radius.
    pub reached: bool,
}

/// The path of one figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Key {
    /// `axes.<axis>.<metric>`.
    Axis(Axis, AxisMetric),
    /// `tilt.<metric>`.
    Tilt(TiltMetric),
    /// `altitude.<metric>`.
    Altitude(AltitudeMetric),
    /// `estimator.<metric>`.
    Estimator(EstimatorMetric),
    /// `mixer.<metric>`.
    Mixer(MixerMetric),
    /// `vehicle.<metric>`.
    Vehicle(VehicleMetric),
    /// `position.<metric>`.
    Position(PositionMetric),
}

impl fmt::Display for Key {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Key::Axis(a, m) => write!(f, "axes.{}.{}", a.name(), m.name()),
            Key::Tilt(m) => write!(f, "tilt.{}", m.name()),
            Key::Altitude(m) => write!(f, "altitude.{}", m.name()),
            Key::Estimator(m) => write!(f, "estimator.{}", m.name()),
            Key::Mixer(m) => write!(f, "mixer.{}", m.name()),
            Key::Vehicle(m) => write!(f, "vehicle.{}", m.name()),
            Key::Position(m) => write!(f, "position.{}", m.name()),
        }
    }
}

/// Whether a figure is there: absent (does not apply), unreached, or a value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Lookup {
    /// The figure does not apply to this run.
    Absent,
    /// The figure applies but was never reached (e.g. a response that never settled).
    Unreached,
    /// The figure's value.
    Value(f64),
}

impl Figures {
    /// The figure at `key`.
    pub fn get(&self, key: Key) -> Lookup {
        let found = match key {
            Key::Axis(a, m) => self.axes.get(&a).and_then(|g| g.get(&m)),
            Key::Tilt(m) => self.tilt.get(&m),
            Key::Altitude(m) => self.altitude.get(&m),
            Key::Estimator(m) => self.estimator.get(&m),
            Key::Mixer(m) => self.mixer.get(&m),
            Key::Vehicle(m) => self.vehicle.get(&m),
            Key::Position(m) => self.position.get(&m),
        };
        match found {
            None => Lookup::Absent,
            Some(None) => Lookup::Unreached,
            Some(Some(v)) => Lookup::Value(*v),
        }
    }
}
