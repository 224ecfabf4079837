//! What the vehicle would announce (STATUSTEXT) and the EKF failsafe, in the scenario runner.
//!
//! The in-process runner steps the vehicle core, not its MAVLink services, and the EKF
//! failsafe (FS_EKF_ACTION, FS_EKF_THRESH) and the GPS announcements are judged there, by the
//! pure [`EkfFailsafe`]. The runner drives that same state machine on the same inputs once per
//! control frame and acts on it as the services do (the mode change), so a scenario flies the
//! failsafe the vehicle would fly and records what it would have said. The geofence likewise:
//! [`FenceWatch`] judges the estimate against the fences with `autopilot_core::fence` after each
//! step and acts by its `response`, as the services' fence check does.

use autopilot_core::fence::{self, Fence, Response, Zones};
use autopilot_core::mav::failsafe::{EkfChange, EkfFailsafe, EkfInputs};
use autopilot_core::spool::SpoolState;
use autopilot_core::{Micros, Mode, Vehicle};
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
    /// A geofence breach was seen (and acted on per FENCE_ACTION).
    FenceBreach,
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
            needs_position: autopilot_core::vehicle::needs_position(vehicle.mode()),
            action: param(vehicle, "FS_EKF_ACTION") as u8,
            thresh: param(vehicle, "FS_EKF_THRESH"),
            ratios: nav.solution().test_ratios,
            flags: nav.solution().flags,
            gps_malformed: nav.counts().gps_malformed,
        };
        for change in self.failsafe.update(&inputs) {
            let kind = match change {
                EkfChange::Triggered { action, .. } => {
                    if let Some(m) = action.mode() {
                        vehicle.set_mode(m);
                    }
                    Kind::EkfFailsafe
                }
                EkfChange::GpsGlitch => Kind::GpsGlitch,
                _ => Kind::Other,
            };
            // The last text of a trigger is the failsafe's own ("EKF variance" comes first).
            let texts = change.texts();
            let last = texts.len() - 1;
            for (i, text) in texts.into_iter().enumerate() {
                self.say(t, if i == last { kind } else { Kind::Other }, text);
            }
        }
    }

    /// Records `text` as said at `t` (the runner's refusals of commands, in the services'
    /// words, too).
    pub fn say(&mut self, t: f64, kind: Kind, text: String) {
        tracing::debug!(t, %text, "announced");
        self.announcements.push(Announcement { t_s: t, text, kind });
    }
}

/// The geofence as the services fly it (`mav::geofence`), for the bare core: FENCE_ENABLE,
/// FENCE_TYPE's maximum altitude and circle about home, and the zones of the scenario's
/// mission file (a `.plan`'s geoFence), judged on the estimate after each step; a new breach
/// is announced and acted on by `fence::response` at once, so the next step flies the action.
#[derive(Debug, Default)]
pub struct FenceWatch {
    fence: Fence,
    zones: Zones,
    /// The mode at the last frame (a change during a breach starts the manual recovery).
    mode: Option<Mode>,
    /// The mode the fence's own action chose.
    own: Option<Mode>,
}

impl FenceWatch {
    /// A watch over `zones` (uploaded fences about home; none for the circle alone).
    pub fn new(zones: Zones) -> FenceWatch {
        FenceWatch {
            zones,
            ..FenceWatch::default()
        }
    }

    /// Judges the vehicle after its step at `now`; what it said, with its kind.
    pub fn update(&mut self, vehicle: &mut Vehicle, now: Micros) -> Vec<(Kind, String)> {
        let mut said = Vec::new();
        let cfg = fence::Config::of(vehicle.params());
        let enabled = if param(vehicle, "FENCE_ENABLE") == 1.0 {
            cfg.present(&self.zones)
        } else {
            0
        };
        let mode = vehicle.mode();
        if self.mode.is_some_and(|m| m != mode) {
            let own = self.own.take() == Some(mode);
            if self.fence.manual_recovery(now) && !own {
                said.push((Kind::Other, "Manual recovery started".to_string()));
            }
        }
        self.mode = Some(mode);
        let j = match (vehicle.home_ned(), enabled != 0) {
            (Some(home), true) => {
                let here = vehicle.nav().solution().position_ned;
                let horizontal = vehicle.position_ok().then(|| (here - home).xy());
                fence::judge(
                    &cfg,
                    &self.zones,
                    enabled,
                    horizontal,
                    Some(home.z - here.z),
                )
            }
            _ => fence::Judgement::default(),
        };
        let new = self.fence.update(now, enabled, &j);
        if !vehicle.is_armed() || new == 0 {
            return said;
        }
        let landed = vehicle.is_landed() && vehicle.status().spool == SpoolState::GroundIdle;
        if !landed {
            said.push((Kind::FenceBreach, format!("{} breached", fence::names(new))));
        }
        let next = match fence::response(&cfg, new, &j, landed) {
            Response::Nothing => return said,
            Response::Disarm => {
                vehicle.disarm();
                return said;
            }
            Response::Land => Mode::Land,
            Response::RtlOrLand => Mode::Rtl,
            Response::Brake => Mode::Brake,
        };
        if vehicle.try_set_mode(next).is_err() {
            vehicle.set_mode(Mode::Land);
        }
        self.own = Some(vehicle.mode());
        said
    }
}
