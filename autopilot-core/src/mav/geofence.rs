//! The geofence enforced and the rally points handed to RTL (docs/autopilot-core.md, Geofence
//! and rally): ArduCopter's fence_check every step, its pre-arm fence checks, FENCE_STATUS and
//! the SYS_STATUS geofence bits, MAV_CMD_DO_FENCE_ENABLE. The geometry and the breach logic are
//! [`crate::fence`]'s; this holds them against the position relative to home.

use super::Services;
use crate::fence::{self, Action, Fence, Judgement, Response, Zones};
use crate::mission::{Item, MissionType};
use crate::nav::GeoPoint;
use crate::params::Id;
use crate::{Micros, Mode};
use mavlink::dialects::ardupilotmega::*;

/// What the services keep of the fence between steps.
#[derive(Debug, Clone, Default)]
pub(super) struct State {
    fence: Fence,
    zones: Zones,
    /// The FENCE list and home the zones were built from.
    zones_from: Option<(Vec<Item>, Option<GeoPoint>)>,
    /// The RALLY list, home and origin the vehicle's rally points were made from.
    rally_from: Option<(Vec<Item>, Option<GeoPoint>, Option<GeoPoint>)>,
    /// Enabled now: FENCE_ENABLE, or MAV_CMD_DO_FENCE_ENABLE since it last changed (ArduPilot
    /// does not persist the command).
    enabled: bool,
    enable_param: Option<f64>,
    /// The mode at the last step (a change during a breach starts the manual recovery).
    mode: Option<Mode>,
    /// The mode the fence's own action chose (its change is not a pilot's recovery).
    action_mode: Option<Mode>,
}

/// What telemetry says of the fence.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Report {
    /// A fence exists (ArduPilot's sys_status_present).
    pub present: bool,
    /// It is enabled and acts (not report-only; sys_status_enabled).
    pub enabled: bool,
    /// A fence is breached now (sys_status_failed).
    pub breached: bool,
    /// FENCE_STATUS's fields, sent while the fence is enabled.
    pub status: Option<Status>,
}

/// FENCE_STATUS's fields (the message itself is not `Copy`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status {
    /// Vehicle time of the last breach's start, ms (0: none yet).
    pub breach_time: u32,
    /// Breaches since boot.
    pub breach_count: u16,
    /// 1 while breached.
    pub breach_status: u8,
    /// The last breach's kind.
    pub breach_type: FenceBreach,
}

impl Status {
    /// The message.
    pub fn message(&self) -> MavMessage {
        MavMessage::FENCE_STATUS(FENCE_STATUS_DATA {
            breach_time: self.breach_time,
            breach_count: self.breach_count,
            breach_status: self.breach_status,
            breach_type: self.breach_type,
            breach_mitigation: FenceMitigate::FENCE_MITIGATE_NONE,
        })
    }
}

impl Services {
    /// The fence and rally state at this step: rebuild what changed, judge the position,
    /// act on a new breach at once (the mode flown from the next step), announce.
    pub(super) fn geofence_step(&mut self, now: Micros) {
        let param = self.vehicle.params().get(Id::FenceEnable);
        if self.geofence.enable_param != Some(param) {
            self.geofence.enable_param = Some(param);
            self.geofence.enabled = param == 1.0;
        }
        self.sync_zones();
        self.sync_rally();
        let cfg = fence::Config::of(self.vehicle.params());
        let enabled = if self.geofence.enabled {
            cfg.present(&self.geofence.zones)
        } else {
            0
        };
        let mode = self.vehicle.mode();
        if self.geofence.mode.is_some_and(|m| m != mode) {
            let own = self.geofence.action_mode.take() == Some(mode);
            if self.geofence.fence.manual_recovery(now) && !own {
                self.say(MavSeverity::MAV_SEVERITY_INFO, "Manual recovery started");
            }
        }
        self.geofence.mode = Some(mode);
        let j = self.fence_judgement(&cfg, enabled);
        let before = self.geofence.fence.breaches();
        let new = self.geofence.fence.update(now, enabled, &j);
        // Judged while disarmed too (the pre-arm check reads it); acted on only armed.
        if !self.vehicle.is_armed() {
            return;
        }
        if new != 0 {
            self.fence_breached(&cfg, new, &j);
        } else if before != 0 && self.geofence.fence.breaches() == 0 && !self.vehicle.is_landed() {
            self.say(MavSeverity::MAV_SEVERITY_NOTICE, "Fence breach cleared");
        }
    }

    /// The position against the enabled fences: horizontal from the estimate's absolute
    /// position relative to home, height above home from the estimate.
    fn fence_judgement(&self, cfg: &fence::Config, enabled: u8) -> Judgement {
        let Some(home) = self.home.filter(|_| enabled != 0) else {
            return Judgement::default();
        };
        let horizontal = self
            .current_location()
            .map(|here| here.ned_from(&home).xy());
        let height = Some(self.home_down() - self.vehicle.nav().solution().position_ned.z);
        fence::judge(cfg, &self.geofence.zones, enabled, horizontal, height)
    }

    /// ArduCopter's response to a new breach: announced; on the ground, disarm; more than
    /// [`fence::GIVE_UP_DISTANCE_M`] out, LAND; else FENCE_ACTION.
    fn fence_breached(&mut self, cfg: &fence::Config, new: u8, j: &Judgement) {
        // ArduCopter's land_complete, and the motors at ground idle too: a land detector that
        // never saw a take-off (a vehicle armed in the air) must not stop spinning rotors.
        let landed = self.vehicle.is_landed()
            && self.vehicle.status().spool == crate::spool::SpoolState::GroundIdle;
        if !landed {
            self.say(
                MavSeverity::MAV_SEVERITY_NOTICE,
                &format!("{} breached", fence::names(new)),
            );
        }
        let mode = match fence::response(cfg, new, j, landed) {
            Response::Nothing => return,
            Response::Disarm => {
                self.vehicle.disarm();
                return;
            }
            Response::Land => self.land_now(),
            Response::RtlOrLand => self.rtl_or_land(),
            Response::Brake => {
                self.takeoff = None;
                match self.vehicle.try_set_mode(Mode::Brake) {
                    Ok(()) => Mode::Brake,
                    Err(_) => self.land_now(),
                }
            }
        };
        self.geofence.action_mode = Some(mode);
    }

    fn sync_zones(&mut self) {
        let items = self.mission.items(MissionType::Fence);
        let stale = self
            .geofence
            .zones_from
            .as_ref()
            .is_none_or(|(i, h)| i.as_slice() != items || *h != self.home);
        if stale {
            self.geofence.zones = match self.home {
                Some(home) => Zones::from_items(items, &home),
                None => Zones::default(),
            };
            self.geofence.zones_from = Some((items.to_vec(), self.home));
        }
    }

    /// The RALLY list to the vehicle as NED about the filter's origin (relative altitudes
    /// above home), whenever it, home or the origin changes.
    fn sync_rally(&mut self) {
        let items = self.mission.items(MissionType::Rally);
        let origin = self.vehicle.nav().origin();
        let key = (items, self.home, origin);
        let stale = self
            .geofence
            .rally_from
            .as_ref()
            .is_none_or(|(i, h, o)| (i.as_slice(), *h, *o) != key);
        if !stale {
            return;
        }
        let points = match (origin, self.home) {
            (Some(o), Some(home)) => items
                .iter()
                .map(|it| rally_point(it, &home).ned_from(&o))
                .collect(),
            _ => Vec::new(),
        };
        self.geofence.rally_from = Some((items.to_vec(), self.home, origin));
        self.vehicle.set_rally_points(points);
    }

    /// ArduCopter's fence pre-arm checks (AC_Fence::pre_arm_check), the reason after
    /// "PreArm: ", when the fence is enabled.
    pub(super) fn fence_prearm(&self) -> Option<String> {
        let cfg = fence::Config::of(self.vehicle.params());
        let present = cfg.present(&self.geofence.zones);
        if !self.geofence.enabled {
            return None;
        }
        if present == 0 {
            return Some("Fences enabled, but none selected".into());
        }
        let horizontal = present & (fence::CIRCLE | fence::POLYGON) != 0;
        if horizontal && (self.home.is_none() || self.current_location().is_none()) {
            return Some("Fence requires position".into());
        }
        if present & fence::POLYGON != 0 && self.geofence.zones.inclusion_circle_within(cfg.margin)
        {
            return Some("Polygon fence margin is greater than inclusion circle radius".into());
        }
        let breached = self.geofence.fence.breaches();
        (breached != 0).then(|| format!("Vehicle breaching {}", fence::names(breached)))
    }

    /// MAV_CMD_DO_FENCE_ENABLE: param1 1 enables, 0 disables (until FENCE_ENABLE changes, as
    /// ArduPilot's); 2 (the floor only) has no floor to act on here.
    pub(super) fn do_fence_enable(&mut self, p1: f32) -> MavResult {
        match p1 {
            0.0 | 1.0 => {
                self.geofence.enabled = p1 == 1.0;
                self.say(
                    MavSeverity::MAV_SEVERITY_INFO,
                    if p1 == 1.0 {
                        "Fence enabled"
                    } else {
                        "Fence disabled"
                    },
                );
                MavResult::MAV_RESULT_ACCEPTED
            }
            _ => MavResult::MAV_RESULT_DENIED,
        }
    }

    /// The fence as SYS_STATUS and FENCE_STATUS tell it.
    pub(super) fn fence_report(&self) -> Report {
        let cfg = fence::Config::of(self.vehicle.params());
        let present = cfg.present(&self.geofence.zones) != 0;
        let f = &self.geofence.fence;
        let breaches = if present { f.breaches() } else { 0 };
        let status = (self.geofence.enabled && present).then(|| Status {
            breach_time: f.breach_time().map_or(0, |t| (t.0 / 1000) as u32),
            breach_count: f.count(),
            breach_status: u8::from(breaches != 0),
            breach_type: if breaches & (fence::CIRCLE | fence::POLYGON) != 0 {
                FenceBreach::FENCE_BREACH_BOUNDARY
            } else if breaches & fence::ALT_MAX != 0 {
                FenceBreach::FENCE_BREACH_MAXALT
            } else {
                FenceBreach::FENCE_BREACH_NONE
            },
        });
        Report {
            present,
            enabled: present && self.geofence.enabled && cfg.action != Action::ReportOnly,
            breached: breaches != 0,
            status,
        }
    }
}

/// A rally item's point: relative altitudes are above home, others AMSL.
// The *_INT frames are deprecated in the XML; QGC and MAVProxy still send them.
#[allow(deprecated)]
fn rally_point(it: &Item, home: &GeoPoint) -> GeoPoint {
    let relative = [
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT as u8,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT as u8,
    ]
    .contains(&it.frame);
    let z = f64::from(it.z);
    GeoPoint {
        latitude_deg: f64::from(it.x) * 1e-7,
        longitude_deg: f64::from(it.y) * 1e-7,
        altitude_m: if relative { home.altitude_m + z } else { z },
    }
}
