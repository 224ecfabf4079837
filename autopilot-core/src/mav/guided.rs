//! GUIDED's position targets and the position commands (ArduCopter's GCS_MAVLINK_Copter):
//! SET_POSITION_TARGET_LOCAL_NED and SET_POSITION_TARGET_GLOBAL_INT (position, velocity,
//! acceleration, yaw and yaw rate as the dialect's POSITION_TARGET_TYPEMASK says),
//! MAV_CMD_DO_REPOSITION, MAV_CMD_CONDITION_YAW, MAV_CMD_DO_CHANGE_SPEED and
//! MAV_CMD_NAV_RETURN_TO_LAUNCH. The core flies and checks them (`Vehicle::set_position_target`);
//! here they are read, put in the filter's NED frame and refused aloud.

use super::Services;
use super::commands::Command;
use crate::nav::GeoPoint;
use crate::vehicle::{PositionError, PositionTarget};
use crate::{Micros, Mode};
use mavlink::dialects::ardupilotmega::*;
use nalgebra::Vector3;

/// A refused target is announced at most this often (a script streams them at 10-50 Hz), µs.
const SAY_REFUSED_EVERY_US: u64 = 1_000_000;

/// DO_REPOSITION param2 bit 0: switch to GUIDED first (MAV_DO_REPOSITION_FLAGS_CHANGE_MODE).
const REPOSITION_CHANGE_MODE: u32 = 1;

/// The parts of a POSITION_TARGET_TYPEMASK target that are used, in the sender's frame.
struct Parts {
    position: Option<Vector3<f64>>,
    velocity: Option<Vector3<f64>>,
    accel: Option<Vector3<f64>>,
    yaw: Option<f64>,
    yaw_rate: Option<f64>,
}

/// Read the typemask as ArduCopter does: a triple is used only when none of its three
/// components is ignored; FORCE_SET (force instead of acceleration) is not flown, so an
/// acceleration flagged with it is ignored.
fn parts(
    mask: PositionTargetTypemask,
    pos: [f32; 3],
    vel: [f32; 3],
    acc: [f32; 3],
    yaw: f32,
    yaw_rate: f32,
) -> Parts {
    use PositionTargetTypemask as M;
    let used = |bits: M| !mask.intersects(bits);
    let v3 = |v: [f32; 3]| Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2]));
    let pos_bits = M::POSITION_TARGET_TYPEMASK_X_IGNORE
        | M::POSITION_TARGET_TYPEMASK_Y_IGNORE
        | M::POSITION_TARGET_TYPEMASK_Z_IGNORE;
    let vel_bits = M::POSITION_TARGET_TYPEMASK_VX_IGNORE
        | M::POSITION_TARGET_TYPEMASK_VY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_VZ_IGNORE;
    let acc_bits = M::POSITION_TARGET_TYPEMASK_AX_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AY_IGNORE
        | M::POSITION_TARGET_TYPEMASK_AZ_IGNORE
        | M::POSITION_TARGET_TYPEMASK_FORCE_SET;
    Parts {
        position: used(pos_bits).then(|| v3(pos)),
        velocity: used(vel_bits).then(|| v3(vel)),
        accel: used(acc_bits).then(|| v3(acc)),
        yaw: used(M::POSITION_TARGET_TYPEMASK_YAW_IGNORE).then_some(f64::from(yaw)),
        yaw_rate: used(M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE).then_some(f64::from(yaw_rate)),
    }
}

/// `v` (forward, right, down) rotated by heading `yaw` into NED.
fn body_to_ned(v: Vector3<f64>, yaw: f64) -> Vector3<f64> {
    let (s, c) = yaw.sin_cos();
    Vector3::new(v.x * c - v.y * s, v.x * s + v.y * c, v.z)
}

impl Services {
    /// The vehicle's estimated position, m NED about the filter's origin.
    fn here_ned(&self) -> Vector3<f64> {
        self.vehicle.nav().solution().position_ned
    }

    fn heading_now(&self) -> f64 {
        self.vehicle.nav().solution().attitude.euler_angles().2
    }

    /// SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED (about the filter's origin),
    /// LOCAL_OFFSET_NED (about the vehicle), BODY_NED (velocity in the heading's frame),
    /// BODY_OFFSET_NED (both); other frames are refused.
    // BODY_NED and BODY_OFFSET_NED are deprecated for BODY_FRD, but ArduCopter reads them and
    // MAVProxy, DroneKit and QGC still send them.
    #[allow(deprecated)]
    pub(super) fn position_target_local(
        &mut self,
        now: Micros,
        m: &SET_POSITION_TARGET_LOCAL_NED_DATA,
    ) {
        let mut p = parts(
            m.type_mask,
            [m.x, m.y, m.z],
            [m.vx, m.vy, m.vz],
            [m.afx, m.afy, m.afz],
            m.yaw,
            m.yaw_rate,
        );
        let here = self.here_ned();
        let yaw = self.heading_now();
        match m.coordinate_frame {
            MavFrame::MAV_FRAME_LOCAL_NED => {}
            MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => p.position = p.position.map(|d| here + d),
            MavFrame::MAV_FRAME_BODY_NED => {
                p.velocity = p.velocity.map(|v| body_to_ned(v, yaw));
                p.accel = p.accel.map(|a| body_to_ned(a, yaw));
            }
            MavFrame::MAV_FRAME_BODY_OFFSET_NED => {
                p.position = p.position.map(|d| here + body_to_ned(d, yaw));
                p.velocity = p.velocity.map(|v| body_to_ned(v, yaw));
                p.accel = p.accel.map(|a| body_to_ned(a, yaw));
            }
            other => {
                self.refuse_target(now, &format!("frame {other:?} not supported"));
                return;
            }
        }
        self.fly_target(now, p);
    }

    /// SET_POSITION_TARGET_GLOBAL_INT: latitude/longitude degE7, altitude AMSL
    /// (MAV_FRAME_GLOBAL[_INT]) or above home (GLOBAL_RELATIVE_ALT[_INT]); velocity and
    /// acceleration NED. Terrain frames are refused (no terrain data).
    #[allow(deprecated)]
    pub(super) fn position_target_global(
        &mut self,
        now: Micros,
        m: &SET_POSITION_TARGET_GLOBAL_INT_DATA,
    ) {
        let mut p = parts(
            m.type_mask,
            [0.0, 0.0, m.alt],
            [m.vx, m.vy, m.vz],
            [m.afx, m.afy, m.afz],
            m.yaw,
            m.yaw_rate,
        );
        if let Some(pos) = p.position {
            let alt = pos.z;
            match self.global_to_ned(m.lat_int, m.lon_int, alt, m.coordinate_frame as u8) {
                Ok(ned) => p.position = Some(ned),
                Err(why) => {
                    self.refuse_target(now, why);
                    return;
                }
            }
        }
        self.fly_target(now, p);
    }

    /// A global point (degE7, altitude in `frame`) as m NED about the filter's origin.
    #[allow(deprecated)]
    fn global_to_ned(
        &self,
        lat: i32,
        lon: i32,
        alt: f64,
        frame: u8,
    ) -> Result<Vector3<f64>, &'static str> {
        let Some(origin) = self.vehicle.nav().origin() else {
            return Err("no position estimate yet");
        };
        let amsl = if [
            MavFrame::MAV_FRAME_GLOBAL as u8,
            MavFrame::MAV_FRAME_GLOBAL_INT as u8,
        ]
        .contains(&frame)
        {
            alt
        } else if [
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT as u8,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT as u8,
        ]
        .contains(&frame)
        {
            // Above home: home's altitude, or the take-off point's (origin + its down).
            origin.altitude_m - self.home_down() + alt
        } else {
            return Err("frame not supported (global or relative altitude only)");
        };
        let point = GeoPoint {
            latitude_deg: f64::from(lat) * 1e-7,
            longitude_deg: f64::from(lon) * 1e-7,
            altitude_m: amsl,
        };
        let sane = point.latitude_deg.abs() <= 90.0
            && point.longitude_deg.abs() <= 180.0
            && amsl.is_finite()
            && !(lat == 0 && lon == 0);
        if !sane {
            return Err("location not valid");
        }
        let ned = point.ned_from(&origin);
        // Farther than this is a typo or an attack, not a GUIDED hop (ArduCopter's fence
        // and leash would refuse it too).
        if ned.xy().norm() > 10_000.0 {
            return Err("target more than 10 km away");
        }
        Ok(ned)
    }

    fn fly_target(&mut self, now: Micros, p: Parts) {
        let target = PositionTarget {
            position: p.position,
            velocity: p.velocity,
            accel: p.accel,
            yaw: p.yaw,
            yaw_rate: p.yaw_rate,
        };
        match self.vehicle.set_position_target(now, target) {
            Ok(()) => {
                // A position target replaces any attitude target (its timeout no longer
                // applies) and any take-off in progress.
                self.takeoff = None;
                self.last_target = None;
            }
            Err(e) => self.refuse_target(now, &e.to_string()),
        }
    }

    /// A refused target, announced (rate-limited): never silently dropped.
    fn refuse_target(&mut self, now: Micros, why: &str) {
        let due = self
            .target_refused_at
            .is_none_or(|at| now.0 >= at.0 + SAY_REFUSED_EVERY_US);
        if due {
            self.target_refused_at = Some(now);
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Position target refused: {why}"),
            );
        }
    }

    /// A mode change a GCS asked for, with ArduCopter's refusal ("Mode change to LOITER
    /// failed: requires position"); true when the vehicle is in `mode` after it.
    pub(super) fn change_mode(&mut self, mode: Mode) -> bool {
        let refusal = if mode == self.vehicle.mode() {
            None
        } else if let Err(e) = self.vehicle.mode_allowed(mode) {
            Some(e.to_string())
        } else if mode == Mode::Auto {
            self.auto_refusal()
        } else {
            None
        };
        if let Some(e) = refusal {
            self.say(
                MavSeverity::MAV_SEVERITY_WARNING,
                &format!("Mode change to {} failed: {e}", mode.name()),
            );
            return false;
        }
        self.set_mode(mode);
        true
    }

    /// MAV_CMD_DO_REPOSITION (COMMAND_INT, global frames): fly to the point in GUIDED
    /// (param2 bit 0 switches to GUIDED first; else only in GUIDED); param1 a ground speed
    /// (> 0), param4 a heading (deg, NaN keeps it).
    pub(super) fn do_reposition(&mut self, now: Micros, c: &Command) -> MavResult {
        let Some((x, y, frame)) = c.int else {
            // COMMAND_LONG's float lat/lon lose metres: ArduCopter takes it as COMMAND_INT only.
            return MavResult::MAV_RESULT_UNSUPPORTED;
        };
        let p = c.params;
        let flags = if p[1].is_finite() && p[1] >= 0.0 {
            p[1] as u32
        } else {
            0
        };
        if self.vehicle.mode() != Mode::Guided {
            if flags & REPOSITION_CHANGE_MODE == 0 {
                self.say(MavSeverity::MAV_SEVERITY_WARNING, "Reposition needs GUIDED");
                return MavResult::MAV_RESULT_DENIED;
            }
            if !self.change_mode(Mode::Guided) {
                return MavResult::MAV_RESULT_FAILED;
            }
        }
        let ned = match self.global_to_ned(x, y, f64::from(p[6]), frame) {
            Ok(ned) => ned,
            Err(why) => {
                self.refuse_target(now, why);
                return MavResult::MAV_RESULT_DENIED;
            }
        };
        if p[0] > 0.0 && !self.vehicle.set_speed(f64::from(p[0])) {
            return MavResult::MAV_RESULT_DENIED;
        }
        let yaw = p[3].is_finite().then(|| f64::from(p[3]).to_radians());
        let target = PositionTarget {
            position: Some(ned),
            yaw,
            ..PositionTarget::default()
        };
        match self.vehicle.set_position_target(now, target) {
            Ok(()) => {
                self.takeoff = None;
                self.last_target = None;
                MavResult::MAV_RESULT_ACCEPTED
            }
            Err(e) => {
                self.refuse_target(now, &e.to_string());
                match e {
                    PositionError::NotFinite => MavResult::MAV_RESULT_DENIED,
                    _ => MavResult::MAV_RESULT_FAILED,
                }
            }
        }
    }

    /// MAV_CMD_CONDITION_YAW (armed, GUIDED): param1 angle (deg), param2 rate (deg/s, 0 PILOT_Y_RATE), param3
    /// direction (−1 counter-clockwise, 1 clockwise; for a relative turn), param4 1 relative.
    pub(super) fn condition_yaw(&mut self, c: &Command) -> MavResult {
        let p = c.params;
        // As ArduCopter: the heading of the modes that fly themselves (GUIDED, AUTO), not the
        // pilot's.
        if !self.vehicle.is_armed() || !matches!(self.vehicle.mode(), Mode::Guided | Mode::Auto) {
            return MavResult::MAV_RESULT_DENIED;
        }
        let (angle, rate) = (f64::from(p[0]), f64::from(p[1]));
        if !angle.is_finite() || !(0.0..=360.0).contains(&angle.abs()) {
            return MavResult::MAV_RESULT_DENIED;
        }
        let heading = if p[3] == 1.0 {
            let dir = if p[2] < 0.0 { -1.0 } else { 1.0 };
            self.heading_now() + dir * angle.to_radians()
        } else {
            angle.to_radians()
        };
        if self.vehicle.set_yaw_goal(heading, rate.to_radians()) {
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_DENIED
        }
    }

    /// MAV_CMD_DO_CHANGE_SPEED: param1 0 (airspeed, read as ground speed on a copter) or 1
    /// (ground speed), param2 m/s (−1: no change); climb and descent speeds are not built.
    pub(super) fn change_speed(&mut self, c: &Command) -> MavResult {
        let p = c.params;
        if !(p[0] == 0.0 || p[0] == 1.0) {
            return MavResult::MAV_RESULT_DENIED;
        }
        if p[1] == -1.0 {
            return MavResult::MAV_RESULT_ACCEPTED;
        }
        if self.vehicle.set_speed(f64::from(p[1])) {
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_DENIED
        }
    }

    /// MAV_CMD_NAV_RETURN_TO_LAUNCH: RTL, refused aloud without a position or home.
    pub(super) fn return_to_launch(&mut self) -> MavResult {
        if self.change_mode(Mode::Rtl) {
            MavResult::MAV_RESULT_ACCEPTED
        } else {
            MavResult::MAV_RESULT_FAILED
        }
    }

    /// Home, as the core's RTL target (m NED about the filter's origin).
    pub(super) fn home_to_vehicle(&mut self) {
        if let (Some(h), Some(o)) = (self.home, self.vehicle.nav().origin()) {
            self.vehicle.set_home_ned(h.ned_from(&o));
        }
    }
}
