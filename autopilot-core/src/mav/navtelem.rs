//! The navigation messages: what ground stations read about the GPS receiver and the
//! navigation filter's estimate (GPS_RAW_INT, EKF_STATUS_REPORT, GPS_GLOBAL_ORIGIN), the GPS's
//! Unix time, and the GPS's health for SYS_STATUS. Built from the receiver's samples and
//! [`NavFilter`] only: never from the simulator's truth.

use crate::nav::{GeoPoint, NavFilter, NavSolution};
use crate::sensors::{GpsFixType as Fix, GpsSample, Micros};
use mavlink::dialects::ardupilotmega::*;

/// The GPS epoch (1980-01-06 00:00 UTC) in Unix seconds.
const GPS_EPOCH_UNIX_S: u64 = 315_964_800;
/// GPS time runs ahead of UTC by the leap seconds since 1980 (18 since 2017-01-01).
const LEAP_SECONDS: u64 = 18;
const WEEK_MS: u64 = 604_800_000;
/// Earliest Unix time a GPS may set (2024-01-01): a receiver that has not decoded the
/// almanac, or reports week 0 after a rollover, gives a date long past (ArduPilot's
/// AP_RTC refuses such dates the same way).
const OLDEST_UNIX_S: u64 = 1_704_067_200;
/// An epoch older than this (vehicle time since it arrived) means the receiver went quiet.
pub const GPS_STALE_US: u64 = 1_000_000;

/// What the services know about the receiver beyond its last sample.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct GpsView {
    /// A receiver has reported since boot (SYS_STATUS present; GPS_RAW_INT NO_FIX, not NO_GPS).
    pub seen: bool,
    /// Vehicle time at which the current epoch arrived.
    pub epoch_at: Micros,
}

/// Unix time (µs) of a GPS epoch from its week and time of week, if it is a plausible date.
pub fn gps_unix_us(g: &GpsSample) -> Option<u64> {
    if u64::from(g.time_of_week_ms) >= WEEK_MS {
        return None;
    }
    let unix_ms = (GPS_EPOCH_UNIX_S - LEAP_SECONDS) * 1000 + g.gps_time_ms();
    (unix_ms >= OLDEST_UNIX_S * 1000).then_some(unix_ms * 1000)
}

/// The receiver's sample, if it is a live 3-D fix with satellites (what the clock and the
/// SYS_STATUS health may trust).
pub fn live_fix(gps: Option<&GpsSample>, view: GpsView, now: Micros) -> Option<&GpsSample> {
    gps.filter(|g| {
        g.fix >= Fix::Fix3d
            && g.satellites > 0
            && g.latitude_deg.is_finite()
            && g.longitude_deg.is_finite()
            && now.0.saturating_sub(view.epoch_at.0) <= GPS_STALE_US
    })
}

/// `v × scale` rounded into a u16 field, or `invalid` when not finite or negative.
fn u16_of(v: f64, scale: f64, invalid: u16) -> u16 {
    let x = (v * scale).round();
    if x.is_finite() && x >= 0.0 {
        x.min(f64::from(u16::MAX - 1)) as u16
    } else {
        invalid
    }
}

/// `v × scale` rounded into a u32 field (0 when unknown: the extensions have no invalid value).
fn u32_of(v: f64, scale: f64) -> u32 {
    let x = (v * scale).round();
    if x.is_finite() && x >= 0.0 {
        x.min(f64::from(u32::MAX)) as u32
    } else {
        0
    }
}

/// GPS_RAW_INT: the receiver's own numbers. NO_GPS while no receiver has ever reported,
/// NO_FIX when it has and gives no fix now (lost, silent or stale).
pub fn gps_raw_int(gps: Option<&GpsSample>, view: GpsView, now: Micros) -> MavMessage {
    let g = gps.filter(|_| now.0.saturating_sub(view.epoch_at.0) <= GPS_STALE_US);
    let Some(g) = g else {
        return MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            time_usec: now.0,
            fix_type: if view.seen {
                GpsFixType::GPS_FIX_TYPE_NO_FIX
            } else {
                GpsFixType::GPS_FIX_TYPE_NO_GPS
            },
            eph: u16::MAX,
            epv: u16::MAX,
            vel: u16::MAX,
            cog: u16::MAX,
            satellites_visible: 0,
            ..Default::default()
        });
    };
    let fix_type = match g.fix {
        Fix::NoFix => GpsFixType::GPS_FIX_TYPE_NO_FIX,
        Fix::Fix2d => GpsFixType::GPS_FIX_TYPE_2D_FIX,
        Fix::Fix3d => GpsFixType::GPS_FIX_TYPE_3D_FIX,
    };
    let v = g.velocity_ned;
    let speed = v.xy().norm();
    // Course over ground is undefined when standing still: ArduPilot sends the last one;
    // below 0.1 m/s its direction is noise, so "unknown".
    let cog = if speed.is_finite() && speed > 0.1 {
        u16_of(
            v.y.atan2(v.x).to_degrees().rem_euclid(360.0),
            100.0,
            u16::MAX,
        )
        .min(35_999)
    } else {
        u16::MAX
    };
    let point = GeoPoint {
        latitude_deg: g.latitude_deg,
        longitude_deg: g.longitude_deg,
        altitude_m: g.altitude_msl_m,
    };
    // Rust's float-to-int casts saturate and read NaN as 0: a hostile sample cannot wrap.
    let (lat, lon, alt) = point.to_mavlink();
    MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
        time_usec: gps_unix_us(g).unwrap_or(now.0),
        fix_type,
        lat,
        lon,
        alt,
        eph: u16_of(g.hdop, 100.0, u16::MAX),
        epv: u16_of(g.vdop, 100.0, u16::MAX),
        vel: u16_of(speed, 100.0, u16::MAX),
        cog,
        satellites_visible: g.satellites,
        alt_ellipsoid: 0,
        h_acc: u32_of(g.horizontal_accuracy_m, 1000.0),
        v_acc: u32_of(g.vertical_accuracy_m, 1000.0),
        vel_acc: u32_of(g.speed_accuracy_mps, 1000.0),
        hdg_acc: 0,
        yaw: 0,
    })
}

/// EKF_STATUS_REPORT: ArduPilot's flags and the innovation test ratios (below 0.5 good, 0.5
/// to 0.8 warning, from 0.8 bad, as MAVProxy and Mission Planner colour them).
pub fn ekf_status_report(s: &NavSolution) -> MavMessage {
    let r = s.test_ratios;
    let f = |x: f64| if x.is_finite() { x as f32 } else { f32::MAX };
    MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
        flags: EkfStatusFlags::from_bits_retain(s.flags.bits()),
        velocity_variance: f(r.velocity),
        pos_horiz_variance: f(r.pos_horiz),
        pos_vert_variance: f(r.pos_vert),
        compass_variance: f(r.compass),
        terrain_alt_variance: 0.0,
        airspeed_variance: 0.0,
    })
}

/// GPS_GLOBAL_ORIGIN: the local frame's origin, once the filter has one.
pub fn gps_global_origin(nav: &NavFilter, now: Micros) -> Option<MavMessage> {
    nav.origin().map(|o| {
        let (latitude, longitude, altitude) = o.to_mavlink();
        MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
            latitude,
            longitude,
            altitude,
            time_usec: now.0,
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn sample() -> GpsSample {
        GpsSample {
            fix: Fix::Fix3d,
            latitude_deg: -35.363_261,
            longitude_deg: 149.165_23,
            altitude_msl_m: 584.0,
            velocity_ned: Vector3::new(0.0, 1.0, 0.0),
            satellites: 12,
            hdop: 0.8,
            vdop: 1.3,
            horizontal_accuracy_m: 0.9,
            vertical_accuracy_m: 1.6,
            speed_accuracy_mps: 0.12,
            week: 2399,
            time_of_week_ms: 345_618_000,
            delay_s: 0.12,
        }
    }

    #[test]
    fn gps_time_is_unix_time_less_the_leap_seconds() {
        // GPS week 2399 + 345 618 s = 2026-01-01 00:00:18 GPS = 2026-01-01 00:00:00 UTC.
        assert_eq!(gps_unix_us(&sample()), Some(1_767_225_600_000_000));
        let old = GpsSample {
            week: 0,
            ..sample()
        };
        assert_eq!(gps_unix_us(&old), None);
    }

    #[test]
    fn nan_and_negative_fields_read_as_unknown() {
        let g = GpsSample {
            hdop: f64::NAN,
            vdop: -1.0,
            latitude_deg: f64::NAN,
            ..sample()
        };
        let view = GpsView {
            seen: true,
            epoch_at: Micros(0),
        };
        let MavMessage::GPS_RAW_INT(m) = gps_raw_int(Some(&g), view, Micros(0)) else {
            unreachable!()
        };
        assert_eq!((m.eph, m.epv, m.lat), (u16::MAX, u16::MAX, 0));
        assert_eq!(m.cog, 9000, "moving east");
    }
}
