//! What the services keep about navigation between steps, all from the receiver's samples
//! and the navigation filter (never the simulator's truth): the GPS's epochs and the clock it
//! sets, home, the take-off point, and ArduPilot's one-time announcements.

use super::Services;
use super::navtelem;
use crate::Micros;
use crate::nav::GeoPoint;
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;

/// DO_SET_HOME takes no point farther than this from the filter's origin, m (ArduPilot's
/// `far_from_EKF_origin`: the flat-earth offsets lose accuracy beyond it).
pub const HOME_MAX_FROM_ORIGIN_M: f64 = 50_000.0;

/// ArduPilot's announcements, each said once per boot.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Announced {
    gps_detected: bool,
    origin: bool,
    using_gps: bool,
}

impl Services {
    /// After each step: new GPS epochs (and the clock from the first fix), the origin, the
    /// filter taking the GPS, home at the first position.
    pub(super) fn track_navigation(&mut self, now: Micros) {
        if let Some(g) = self.sensors.gps {
            if !self.announced.gps_detected {
                self.announced.gps_detected = true;
                self.gps.seen = true;
                self.say(MavSeverity::MAV_SEVERITY_INFO, "GPS 1: detected u-blox");
            }
            let t = g.gps_time_ms();
            if self.gps_epoch != Some(t) {
                self.gps_epoch = Some(t);
                self.gps.epoch_at = now;
                self.clock_from_gps(now, &g);
            }
        }
        let nav = self.vehicle.nav();
        let origin = nav.origin();
        let flags = nav.solution().flags;
        let fused = nav.counts().gps_fused > 0;
        if !self.announced.using_gps && fused && flags.pos_horiz_abs {
            self.announced.using_gps = true;
            self.say(MavSeverity::MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS");
        }
        if !self.announced.origin && origin.is_some() {
            self.announced.origin = true;
            self.say(MavSeverity::MAV_SEVERITY_INFO, "EKF3 IMU0 origin set");
            self.broadcast_message(GPS_GLOBAL_ORIGIN_DATA::ID);
        }
        if self.home.is_none()
            && let (Some(here), Some(o)) = (self.current_location(), origin)
        {
            // Armed already (a take-off without a fix): home is where it took off, at the
            // height of the take-off point, not under the vehicle in the air.
            let home = match self.takeoff_down.filter(|_| self.vehicle.is_armed()) {
                Some(down) => GeoPoint {
                    altitude_m: o.altitude_m - down,
                    ..here
                },
                None => here,
            };
            self.set_home(home, false);
        }
    }

    /// The estimated position, when the filter trusts its absolute horizontal position.
    pub(super) fn current_location(&self) -> Option<GeoPoint> {
        let nav = self.vehicle.nav();
        nav.location()
            .filter(|_| nav.solution().flags.pos_horiz_abs)
    }

    /// Down (m, NED about the filter's datum) that relative altitudes and take-off targets
    /// are measured from: home's; before home, the take-off point's; else the datum's.
    pub(super) fn home_down(&self) -> f64 {
        match (self.home, self.vehicle.nav().origin()) {
            (Some(h), Some(o)) => h.ned_from(&o).z,
            _ => self.takeoff_down.unwrap_or(0.0),
        }
    }

    /// At arming: the take-off point, and home there unless a GCS set it (ArduCopter's
    /// `set_home_to_current_location` unless home is locked).
    pub(super) fn home_at_arming(&mut self) {
        self.takeoff_down = Some(self.vehicle.nav().solution().position_ned.z);
        if !self.home_locked
            && let Some(here) = self.current_location()
        {
            self.set_home(here, false);
        }
    }

    /// Set home; `lock` (DO_SET_HOME) keeps it through arming. HOME_POSITION and
    /// GPS_GLOBAL_ORIGIN go to every link, as ArduPilot sends them when home changes.
    pub(super) fn set_home(&mut self, home: GeoPoint, lock: bool) {
        self.home = Some(home);
        self.home_locked |= lock;
        self.home_to_vehicle();
        self.broadcast_message(HOME_POSITION_DATA::ID);
        self.broadcast_message(GPS_GLOBAL_ORIGIN_DATA::ID);
    }

    /// DO_SET_HOME's location (param1 0): a point given in degrees and m AMSL, checked.
    pub(super) fn home_from_point(&mut self, point: GeoPoint) -> MavResult {
        let sane = point.latitude_deg.is_finite()
            && point.longitude_deg.is_finite()
            && point.altitude_m.is_finite()
            && point.latitude_deg.abs() <= 90.0
            && point.longitude_deg.abs() <= 180.0
            && (-1_000.0..=10_000.0).contains(&point.altitude_m)
            // ArduPilot refuses 0,0: what an unset field or a zeroed command carries.
            && !(point.latitude_deg == 0.0 && point.longitude_deg == 0.0);
        if !sane {
            return MavResult::MAV_RESULT_DENIED;
        }
        let Some(o) = self.vehicle.nav().origin() else {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Home not set: no position estimate yet",
            );
            return MavResult::MAV_RESULT_FAILED;
        };
        if point.ned_from(&o).xy().norm() > HOME_MAX_FROM_ORIGIN_M {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                "Home not set: more than 50 km from the EKF origin",
            );
            return MavResult::MAV_RESULT_FAILED;
        }
        self.set_home(point, true);
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// The first live 3-D fix with a plausible date sets the Unix clock; a GCS's SYSTEM_TIME
    /// no longer does after it (ArduPilot's AP_RTC: the GPS is the better source). Once only,
    /// so the vehicle's Unix time never steps backwards on a receiver's bad epoch.
    fn clock_from_gps(&mut self, now: Micros, g: &crate::GpsSample) {
        if self.time_from_gps {
            return;
        }
        let Some(fix) = navtelem::live_fix(Some(g), self.gps, now) else {
            return;
        };
        let Some(epoch) = navtelem::gps_unix_us(fix) else {
            return;
        };
        // The epoch was measured `delay_s` before it arrived (now).
        let delay = if (0.0..=1.0).contains(&fix.delay_s) {
            (fix.delay_s * 1e6) as u64
        } else {
            0
        };
        if let Some(at_boot) = (epoch + delay).checked_sub(now.0) {
            self.unix_at_boot_us = Some(at_boot);
            self.time_from_gps = true;
        }
    }

    /// One message built now, to every link (nothing if it cannot be built yet).
    fn broadcast_message(&mut self, msgid: u32) {
        let mut msgs = Vec::new();
        self.snapshot(self.now).build_message(msgid, &mut msgs);
        for m in &msgs {
            self.broadcast(m);
        }
    }
}
