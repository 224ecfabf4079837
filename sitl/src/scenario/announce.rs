//! What the vehicle would announce (STATUSTEXT) and the EKF failsafe, in the scenario runner.
//!
//! The in-process runner steps the vehicle core, not its MAVLink services, and the EKF
//! failsafe (FS_EKF_ACTION, FS_EKF_THRESH) and the GPS announcements are judged there, by the
//! pure [`EkfFailsafe`]. The runner drives that same state machine on the same inputs once per
//! control frame and acts on it as the services do (the mode change), so a scenario flies the
//! failsafe the vehicle would fly and records what it would have said.

use autopilot::mav::failsafe::{EkfAction, EkfChange, EkfFailsafe, EkfInputs};
use autopilot::{Micros, Mode, Vehicle};
use serde::Serialize;

/// One thing the vehicle said, at a time of the run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Announcement {
    /// Simulation time, s.
    pub t_s: f64,
    /// The STATUSTEXT, in the services' (ArduCopter's) wording.
    pub text: String,
    /// What it is about, for the figures.
    #[serde(skip)]
    pub kind: Kind,
}

/// The kinds of announcement the figures count.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// The filter started refusing the GPS as a glitch.
    GpsGlitch,
    /// The EKF failsafe triggered.
    EkfFailsafe,
    /// Anything else (cleared, bad data).
    Other,
}

/// The EKF failsafe as the services run it, with what it announced.
#[derive(Debug, Default)]
pub struct EkfWatch {
    failsafe: EkfFailsafe,
    /// Everything announced so far, in time order.
    pub announcements: Vec<Announcement>,
}

fn param(vehicle: &Vehicle, name: &str) -> f64 {
    vehicle
        .params()
        .get_by_name(name)
        .unwrap_or_else(|| panic!("the autopilot has no parameter {name}"))
}

impl EkfWatch {
    /// Judges the vehicle after its step at `now` (`t` s into the run) and acts on it.
    pub fn update(&mut self, vehicle: &mut Vehicle, now: Micros, t: f64) {
        let nav = vehicle.nav();
        if nav.origin().is_none() {
            // As ArduCopter's ekf_check: nothing is judged before the filter has an origin
            // (an airborne start in GUIDED would otherwise land during the GPS cold start).
            return;
        }
        let inputs = EkfInputs {
            now,
            armed: vehicle.is_armed(),
            needs_position: autopilot::vehicle::needs_position(vehicle.mode()),
            action: param(vehicle, "FS_EKF_ACTION") as u8,
            thresh: param(vehicle, "FS_EKF_THRESH"),
            ratios: nav.solution().test_ratios,
            flags: nav.solution().flags,
            gps_malformed: nav.counts().gps_malformed,
        };
        for change in self.failsafe.update(&inputs) {
            // The services' texts (autopilot/src/mav/mod.rs, judge_ekf), ArduCopter's wording.
            let (kind, text) = match change {
                EkfChange::Triggered { variance, action } => {
                    if variance {
                        self.say(t, Kind::Other, "EKF variance".into());
                    }
                    let mode = match action {
                        EkfAction::None => None,
                        EkfAction::Land => Some(Mode::Land),
                        EkfAction::AltHold => Some(Mode::AltHold),
                    };
                    let text = match mode {
                        Some(m) => {
                            vehicle.set_mode(m);
                            format!("EKF Failsafe: changed to {} mode", m.name())
                        }
                        None => "EKF Failsafe".into(),
                    };
                    (Kind::EkfFailsafe, text)
                }
                EkfChange::Cleared => (Kind::Other, "EKF Failsafe Cleared".into()),
                EkfChange::GpsGlitch => (Kind::GpsGlitch, "GPS Glitch".into()),
                EkfChange::GpsGlitchCleared => (Kind::Other, "GPS Glitch cleared".into()),
                EkfChange::GpsBadData => (Kind::Other, "GPS: bad data refused".into()),
            };
            self.say(t, kind, text);
        }
    }

    fn say(&mut self, t: f64, kind: Kind, text: String) {
        tracing::debug!(t, %text, "announced");
        self.announcements.push(Announcement { t_s: t, text, kind });
    }
}
