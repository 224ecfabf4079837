//! Failsafes judged on vehicle time: GCS heartbeat lost (FS_GCS_ENABLE, FS_GCS_TIMEOUT), the
//! attitude-target stream gone silent (GUID_TIMEOUT), and the plant gone silent (no sensor
//! samples), and the EKF failsafe (FS_EKF_ACTION, FS_EKF_THRESH) with the GPS announcements
//! that go with it, and the radio failsafe (FS_THR_ENABLE) on the board's RC receiver and the
//! GCS's pilot overrides. Pure
//! state: the services act on the changes and announce them.

use crate::Micros;
use crate::nav::{NavFlags, TestRatios};

/// The battery failsafe as ArduCopter announces and acts on it (AP_BattMonitor's
/// check_failsafes, then Copter::handle_battery_failsafe when the action is handled): the
/// monitor's "Battery 1 is low …" line, "Battery Failsafe", and the action to take. The
/// levels and thresholds are judged in [`super::battery`].
pub fn battery_event(
    monitor_text: String,
    handled: Option<super::battery::Action>,
) -> (Vec<String>, Option<super::battery::Action>) {
    use super::battery::Action;
    let mut texts = vec![monitor_text];
    let act = match handled {
        None => None,
        Some(a) => {
            texts.push("Battery Failsafe".to_string());
            Some(a).filter(|&a| a != Action::None)
        }
    };
    (texts, act)
}

/// How long the EKF must be bad before its failsafe, and good before it clears, s (ArduCopter's
/// ekf_check: ten 10 Hz checks).
pub const EKF_CHECK_S: f64 = 1.0;

/// Sensor samples older than this mean the plant (or the IMU) went silent, s.
pub const SENSOR_TIMEOUT_S: f64 = 0.25;

/// What the failsafes look at, once per poll.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inputs {
    /// Vehicle time.
    pub now: Micros,
    /// Armed.
    pub armed: bool,
    /// In GUIDED or GUIDED_NOGPS.
    pub guided: bool,
    /// FS_GCS_ENABLE is non-zero.
    pub gcs_enabled: bool,
    /// FS_GCS_TIMEOUT, s.
    pub gcs_timeout: f64,
    /// GUID_TIMEOUT, s.
    pub guid_timeout: f64,
    /// When the last attitude target arrived (None: none since the mode was entered).
    pub last_target: Option<Micros>,
    /// When the last sensor samples were stepped.
    pub last_step: Option<Micros>,
}

/// A failsafe starting or ending.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    /// No GCS heartbeat for FS_GCS_TIMEOUT while armed: LAND.
    GcsLost,
    /// A GCS heartbeat arrived again.
    GcsBack,
    /// No attitude target for GUID_TIMEOUT in GUIDED: the core holds level.
    TargetLost,
    /// Attitude targets arrive again (or the mode or arming changed).
    TargetBack,
    /// No sensor samples for [`SENSOR_TIMEOUT_S`].
    SensorsLost,
    /// Sensor samples arrive again.
    SensorsBack,
}

/// Which failsafes are active.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Failsafe {
    gcs_last: Option<Micros>,
    /// The GCS failsafe is active.
    pub gcs_lost: bool,
    /// The attitude-target failsafe is active.
    pub target_lost: bool,
    /// The plant is silent.
    pub sensors_lost: bool,
}

impl Failsafe {
    /// An authenticated GCS heartbeat arrived at `now`: with signing on, only a signed one
    /// (an unsigned HEARTBEAT is for link display and must never hold this failsafe off).
    pub fn gcs_heartbeat(&mut self, now: Micros) {
        self.gcs_last = Some(now);
    }

    /// When an authenticated GCS heartbeat last arrived (None: never).
    pub fn gcs_last_heard(&self) -> Option<Micros> {
        self.gcs_last
    }

    /// Any failsafe active.
    pub fn any(&self) -> bool {
        self.gcs_lost || self.target_lost || self.sensors_lost
    }

    /// Re-judge at `i.now`; returns the changes, in a fixed order.
    pub fn update(&mut self, i: &Inputs) -> Vec<Change> {
        let silent =
            |since: Option<Micros>, limit: f64| since.is_some_and(|t| i.now.secs_since(t) > limit);
        // Once triggered the GCS failsafe stays until a heartbeat returns, even after LAND
        // has disarmed the vehicle; it only triggers while armed, like ArduCopter.
        let gcs =
            i.gcs_enabled && silent(self.gcs_last, i.gcs_timeout) && (i.armed || self.gcs_lost);
        let target = i.armed && i.guided && silent(i.last_target, i.guid_timeout);
        let sensors = silent(i.last_step, SENSOR_TIMEOUT_S);
        let mut changes = Vec::new();
        for (was, now, on, off) in [
            (&mut self.gcs_lost, gcs, Change::GcsLost, Change::GcsBack),
            (
                &mut self.target_lost,
                target,
                Change::TargetLost,
                Change::TargetBack,
            ),
            (
                &mut self.sensors_lost,
                sensors,
                Change::SensorsLost,
                Change::SensorsBack,
            ),
        ] {
            if *was != now {
                *was = now;
                changes.push(if now { on } else { off });
            }
        }
        changes
    }
}

/// What the EKF failsafe looks at, once per poll.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfInputs {
    /// Vehicle time.
    pub now: Micros,
    /// Armed.
    pub armed: bool,
    /// The mode flies on a position (GUIDED).
    pub needs_position: bool,
    /// FS_EKF_ACTION: 1 LAND, 2 ALT_HOLD, 3 LAND even in modes without a position.
    pub action: u8,
    /// FS_EKF_THRESH (0: the variance check off).
    pub thresh: f64,
    /// The filter's test ratios.
    pub ratios: TestRatios,
    /// The filter's flags.
    pub flags: NavFlags,
    /// GPS epochs refused as malformed since boot.
    pub gps_malformed: u64,
}

// FS_EKF_ACTION's values (ArduCopter's, not the dialect's): 1 LAND, 2 ALT_HOLD, 3 LAND even
// in a mode that flies without a position.
const FS_EKF_ACTION_ALTHOLD: u8 = 2;
const FS_EKF_ACTION_LAND_EVEN_STABILIZE: u8 = 3;

/// What the EKF failsafe asks the vehicle to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EkfAction {
    /// Nothing (the mode flies without a position).
    None,
    /// Switch to LAND.
    Land,
    /// Switch to ALT_HOLD.
    AltHold,
}

impl EkfAction {
    /// The mode it switches to.
    pub fn mode(self) -> Option<crate::Mode> {
        match self {
            EkfAction::None => None,
            EkfAction::Land => Some(crate::Mode::Land),
            EkfAction::AltHold => Some(crate::Mode::AltHold),
        }
    }
}

/// An EKF failsafe or GPS announcement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EkfChange {
    /// Bad for [`EKF_CHECK_S`]: `variance` when the test ratios (not only the lost position)
    /// caused it.
    Triggered {
        /// Two test ratios over FS_EKF_THRESH (ArduCopter's "EKF variance").
        variance: bool,
        /// What to do.
        action: EkfAction,
    },
    /// Good again for [`EKF_CHECK_S`].
    Cleared,
    /// The filter started refusing the GPS as a glitch.
    GpsGlitch,
    /// The glitch is over.
    GpsGlitchCleared,
    /// The first malformed GPS epoch (announced once per boot).
    GpsBadData,
}

impl EkfChange {
    /// What the vehicle says of it, in ArduCopter's words and order (the MAVLink services and
    /// the scenario runner both announce these).
    pub fn texts(&self) -> Vec<String> {
        match self {
            EkfChange::Triggered { variance, action } => {
                let mut t = Vec::with_capacity(2);
                if *variance {
                    t.push("EKF variance".to_string());
                }
                t.push(match action.mode() {
                    Some(m) => format!("EKF Failsafe: changed to {} mode", m.name()),
                    None => "EKF Failsafe".to_string(),
                });
                t
            }
            EkfChange::Cleared => vec!["EKF Failsafe Cleared".to_string()],
            EkfChange::GpsGlitch => vec!["GPS Glitch".to_string()],
            EkfChange::GpsGlitchCleared => vec!["GPS Glitch cleared".to_string()],
            EkfChange::GpsBadData => vec!["GPS: bad data refused".to_string()],
        }
    }
}

/// ArduCopter's ekf_check as a state machine.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EkfFailsafe {
    bad_since: Option<Micros>,
    good_since: Option<Micros>,
    /// The EKF failsafe is active.
    pub active: bool,
    glitching: bool,
    bad_data_said: bool,
}

impl EkfFailsafe {
    /// Re-judge at `i.now`; returns the changes.
    pub fn update(&mut self, i: &EkfInputs) -> Vec<EkfChange> {
        let mut changes = Vec::new();
        if i.gps_malformed > 0 && !self.bad_data_said {
            self.bad_data_said = true;
            changes.push(EkfChange::GpsBadData);
        }
        if i.flags.gps_glitching != self.glitching {
            self.glitching = i.flags.gps_glitching;
            changes.push(if self.glitching {
                EkfChange::GpsGlitch
            } else {
                EkfChange::GpsGlitchCleared
            });
        }
        // ekf_over_threshold: two of compass, velocity, position over the threshold (velocity
        // at twice it counts two), or no absolute position where one is flown on.
        let over = |r: f64| i.thresh > 0.0 && r >= i.thresh;
        let count = usize::from(over(i.ratios.compass))
            + usize::from(over(i.ratios.pos_horiz))
            + if i.thresh > 0.0 && i.ratios.velocity >= 2.0 * i.thresh {
                2
            } else {
                usize::from(over(i.ratios.velocity))
            };
        let variance = count >= 2;
        let acts = i.needs_position || i.action == FS_EKF_ACTION_LAND_EVEN_STABILIZE;
        let lost = acts && (!i.flags.pos_horiz_abs || i.flags.const_pos_mode);
        let bad = i.armed && i.thresh > 0.0 && (variance || lost);
        if !i.armed {
            // Disarmed: ArduCopter resets the check (and its failsafe) quietly.
            self.bad_since = None;
            self.good_since = None;
            self.active = false;
            return changes;
        }
        if bad {
            self.good_since = None;
            let since = *self.bad_since.get_or_insert(i.now);
            if !self.active && i.now.secs_since(since) >= EKF_CHECK_S {
                self.active = true;
                let action = match (acts, i.action) {
                    (false, _) => EkfAction::None,
                    (true, FS_EKF_ACTION_ALTHOLD) => EkfAction::AltHold,
                    (true, _) => EkfAction::Land,
                };
                changes.push(EkfChange::Triggered { variance, action });
            }
        } else {
            self.bad_since = None;
            let since = *self.good_since.get_or_insert(i.now);
            if self.active && i.now.secs_since(since) >= EKF_CHECK_S {
                self.active = false;
                changes.push(EkfChange::Cleared);
            }
        }
        changes
    }
}

/// What the radio failsafe looks at, once per poll.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RadioInputs {
    /// FS_THR_ENABLE is non-zero.
    pub enabled: bool,
    /// Armed.
    pub armed: bool,
    /// The mode flies on the pilot's throttle (STABILIZE).
    pub manual_throttle: bool,
    /// The land detector says landed.
    pub landed: bool,
    /// Pilot input was taken since boot (ArduPilot's has_ever_seen_rc_input): a vehicle only
    /// ever flown by attitude targets has no radio to lose.
    pub seen: bool,
    /// A throttle is live: an override (RC_OVERRIDE_TIME) or the RC receiver's.
    pub throttle: bool,
    /// A board's RC receiver said it lost the transmitter, or went silent
    /// (`pilot::RECEIVER_TIMEOUT_S`): ArduCopter's FS_THR, in any mode.
    pub receiver_lost: bool,
}

/// What the radio failsafe asks of the vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RadioAction {
    /// Flying: FS_THR_ENABLE's action ([`radio_comes_home`]: RTL or LAND).
    Act,
    /// On the ground: disarm (ArduCopter's should_disarm_on_failsafe).
    Disarm,
}

/// The radio failsafe starting or ending.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RadioChange {
    /// The pilot's throttle went away in a manual-throttle mode.
    Lost(RadioAction),
    /// Throttle input is back (the mode stays what the failsafe made it).
    Back,
}

impl RadioChange {
    /// ArduCopter's words (announce_failsafe, failsafe_radio_off_event).
    pub fn text(self) -> &'static str {
        match self {
            RadioChange::Lost(RadioAction::Act) => "Radio Failsafe",
            RadioChange::Lost(RadioAction::Disarm) => "Radio Failsafe - Disarming",
            RadioChange::Back => "Radio Failsafe Cleared",
        }
    }
}

/// Whether FS_THR_ENABLE's action in flight comes home (RTL where it can be entered, else
/// LAND, as ArduCopter's FailsafeAction::RTL) rather than landing where it is. ArduCopter's
/// failsafe_radio_on_event: 1 RTL; 2 (continue the mission in AUTO, retired: ArduCopter maps it
/// to RTL, and AUTO's continue option is FS_OPTIONS, not read here) RTL; 4 SmartRTL or RTL and
/// 6 DO_LAND_START or RTL: RTL (neither SmartRTL nor a landing sequence is built); 3 LAND;
/// 5 SmartRTL or LAND and 7 BRAKE or LAND: LAND, as the GCS failsafe reads its 4 and 7.
pub fn radio_comes_home(fs_thr_enable: f64) -> bool {
    [1.0, 2.0, 4.0, 6.0].contains(&fs_thr_enable)
}

/// ArduCopter's radio failsafe: a board's RC receiver lost (in any mode, unless a GCS throttle
/// override stands in for it), or, where the only radio is the GCS's overrides, the throttle
/// released or expired while STABILIZE flies on it (ALT_HOLD holds the height instead).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RadioFailsafe {
    /// The radio failsafe is active.
    pub active: bool,
}

impl RadioFailsafe {
    /// Re-judge; returns the change, if any.
    pub fn update(&mut self, i: &RadioInputs) -> Option<RadioChange> {
        let lost = (i.seen || i.receiver_lost) && !i.throttle;
        if self.active && !lost {
            self.active = false;
            return Some(RadioChange::Back);
        }
        let acts = i.manual_throttle || i.receiver_lost;
        if !self.active && lost && i.enabled && i.armed && acts {
            self.active = true;
            return Some(RadioChange::Lost(if i.landed {
                RadioAction::Disarm
            } else {
                RadioAction::Act
            }));
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ekf_inputs(t: f64, good: bool) -> EkfInputs {
        EkfInputs {
            now: Micros((t * 1e6) as u64),
            armed: true,
            needs_position: true,
            action: 1,
            thresh: 0.8,
            ratios: TestRatios::default(),
            flags: NavFlags {
                pos_horiz_abs: good,
                const_pos_mode: !good,
                ..NavFlags::default()
            },
            gps_malformed: 0,
        }
    }

    #[test]
    fn a_lost_position_lands_after_one_second_and_clears_after_one_good_second() {
        let mut f = EkfFailsafe::default();
        assert_eq!(f.update(&ekf_inputs(0.0, true)), vec![]);
        assert_eq!(f.update(&ekf_inputs(1.0, false)), vec![]);
        assert_eq!(f.update(&ekf_inputs(1.9, false)), vec![]);
        assert_eq!(
            f.update(&ekf_inputs(2.0, false)),
            vec![EkfChange::Triggered {
                variance: false,
                action: EkfAction::Land
            }]
        );
        assert!(f.active);
        assert_eq!(f.update(&ekf_inputs(2.5, true)), vec![]);
        assert_eq!(f.update(&ekf_inputs(3.5, true)), vec![EkfChange::Cleared]);
    }

    #[test]
    fn without_a_position_mode_only_action_3_acts_and_2_holds_altitude() {
        let mut f = EkfFailsafe::default();
        let stabilize = |t| EkfInputs {
            needs_position: false,
            ..ekf_inputs(t, false)
        };
        f.update(&stabilize(0.0));
        assert_eq!(
            f.update(&stabilize(2.0)),
            vec![],
            "STABILIZE flies without a position"
        );
        let mut f = EkfFailsafe::default();
        let land_anyway = |t| EkfInputs {
            action: 3,
            ..stabilize(t)
        };
        f.update(&land_anyway(0.0));
        assert_eq!(
            f.update(&land_anyway(1.0)),
            vec![EkfChange::Triggered {
                variance: false,
                action: EkfAction::Land
            }]
        );
        let mut f = EkfFailsafe::default();
        let alt_hold = |t| EkfInputs {
            action: 2,
            ..ekf_inputs(t, false)
        };
        f.update(&alt_hold(0.0));
        assert_eq!(
            f.update(&alt_hold(1.0)),
            vec![EkfChange::Triggered {
                variance: false,
                action: EkfAction::AltHold
            }]
        );
    }

    #[test]
    fn two_ratios_over_the_threshold_are_an_ekf_variance_failsafe() {
        let mut f = EkfFailsafe::default();
        let one = |t| EkfInputs {
            ratios: TestRatios {
                pos_horiz: 5.0,
                ..TestRatios::default()
            },
            ..ekf_inputs(t, true)
        };
        f.update(&one(0.0));
        assert_eq!(
            f.update(&one(2.0)),
            vec![],
            "a GPS glitch alone is not a failsafe"
        );
        let two = |t| EkfInputs {
            ratios: TestRatios {
                pos_horiz: 5.0,
                compass: 0.9,
                ..TestRatios::default()
            },
            ..ekf_inputs(t, true)
        };
        f.update(&two(3.0));
        assert_eq!(
            f.update(&two(4.0)),
            vec![EkfChange::Triggered {
                variance: true,
                action: EkfAction::Land
            }]
        );
        // FS_EKF_THRESH 0 turns the check off.
        let mut f = EkfFailsafe::default();
        let off = |t| EkfInputs {
            thresh: 0.0,
            ..two(t)
        };
        f.update(&off(0.0));
        assert_eq!(f.update(&off(2.0)), vec![]);
    }

    #[test]
    fn glitches_are_announced_on_and_off_and_bad_data_once() {
        let mut f = EkfFailsafe::default();
        let glitch = |t, on, bad| EkfInputs {
            flags: NavFlags {
                gps_glitching: on,
                pos_horiz_abs: true,
                ..NavFlags::default()
            },
            gps_malformed: bad,
            ..ekf_inputs(t, true)
        };
        assert_eq!(
            f.update(&glitch(0.0, true, 1)),
            vec![EkfChange::GpsBadData, EkfChange::GpsGlitch]
        );
        assert_eq!(f.update(&glitch(0.1, true, 5)), vec![]);
        assert_eq!(
            f.update(&glitch(0.2, false, 9)),
            vec![EkfChange::GpsGlitchCleared]
        );
    }

    fn inputs(t: f64) -> Inputs {
        Inputs {
            now: Micros((t * 1e6) as u64),
            armed: true,
            guided: true,
            gcs_enabled: true,
            gcs_timeout: 5.0,
            guid_timeout: 3.0,
            last_target: Some(Micros(1_000_000)),
            last_step: Some(Micros((t * 1e6) as u64)),
        }
    }

    #[test]
    fn gcs_loss_fires_after_the_timeout_and_clears_on_a_heartbeat() {
        let mut f = Failsafe::default();
        // Not guided: only the GCS failsafe is in play.
        let inputs = |t| Inputs {
            guided: false,
            ..inputs(t)
        };
        f.gcs_heartbeat(Micros(1_000_000));
        assert_eq!(f.update(&inputs(5.9)), vec![]);
        assert_eq!(f.update(&inputs(6.01)), vec![Change::GcsLost]);
        // Disarmed by LAND: still lost until the GCS returns.
        assert_eq!(
            f.update(&Inputs {
                armed: false,
                ..inputs(7.0)
            }),
            vec![]
        );
        f.gcs_heartbeat(Micros(7_000_000));
        assert_eq!(f.update(&inputs(7.1)), vec![Change::GcsBack]);
    }

    #[test]
    fn target_timeout_follows_guid_timeout() {
        let mut f = Failsafe::default();
        assert_eq!(
            f.update(&Inputs {
                gcs_enabled: false,
                ..inputs(3.9)
            }),
            vec![]
        );
        assert_eq!(
            f.update(&Inputs {
                gcs_enabled: false,
                ..inputs(4.1)
            }),
            vec![Change::TargetLost]
        );
        let fresh = Inputs {
            gcs_enabled: false,
            last_target: Some(Micros(4_100_000)),
            ..inputs(4.2)
        };
        assert_eq!(f.update(&fresh), vec![Change::TargetBack]);
    }

    #[test]
    fn a_silent_plant_is_sensor_loss() {
        let mut f = Failsafe::default();
        let stale = Inputs {
            last_step: Some(Micros(0)),
            gcs_enabled: false,
            ..inputs(0.3)
        };
        assert_eq!(f.update(&stale), vec![Change::SensorsLost]);
        assert!(f.any());
    }

    #[test]
    fn fs_thr_enable_comes_home_for_1_2_4_6_and_lands_for_3_5_7() {
        let home: Vec<bool> = (1..=7).map(|v| radio_comes_home(f64::from(v))).collect();
        assert_eq!(home, [true, true, false, true, false, true, false]);
        assert!(!radio_comes_home(0.0));
    }

    #[test]
    fn radio_failsafe_lands_a_flying_stabilize_once_and_clears_when_the_throttle_returns() {
        let mut f = RadioFailsafe::default();
        let i = RadioInputs {
            enabled: true,
            armed: true,
            manual_throttle: true,
            landed: false,
            seen: true,
            throttle: true,
            receiver_lost: false,
        };
        assert_eq!(f.update(&i), None);
        let gone = RadioInputs {
            throttle: false,
            ..i
        };
        assert_eq!(f.update(&gone), Some(RadioChange::Lost(RadioAction::Act)));
        assert_eq!(f.update(&gone), None);
        assert_eq!(f.update(&i), Some(RadioChange::Back));
        // Never any pilot input, FS_THR_ENABLE 0, or not STABILIZE: nothing.
        for quiet in [
            RadioInputs {
                seen: false,
                ..gone
            },
            RadioInputs {
                enabled: false,
                ..gone
            },
            RadioInputs {
                manual_throttle: false,
                ..gone
            },
        ] {
            assert_eq!(RadioFailsafe::default().update(&quiet), None);
        }
        let landed = RadioInputs {
            landed: true,
            ..gone
        };
        assert_eq!(
            RadioFailsafe::default().update(&landed),
            Some(RadioChange::Lost(RadioAction::Disarm))
        );
    }
}
