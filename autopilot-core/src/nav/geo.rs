//! Geodetic positions and the local NED frame around an origin (flat earth, as ArduPilot's
//! `Location` offsets: exact to centimetres within a few kilometres).

use nalgebra::Vector3;

/// ArduPilot's earth radius for location offsets, m (`RADIUS_OF_EARTH`).
pub const EARTH_RADIUS_M: f64 = 6_378_100.0;

/// A point on the WGS-84 ellipsoid by latitude, longitude (degrees) and altitude AMSL (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GeoPoint {
    /// Latitude, degrees, north positive.
    pub latitude_deg: f64,
    /// Longitude, degrees, east positive.
    pub longitude_deg: f64,
    /// Altitude above mean sea level, m.
    pub altitude_m: f64,
}

impl GeoPoint {
    /// ArduPilot's SITL home (CMAC, Canberra), ArduPilot's default `--home`.
    pub const CMAC: GeoPoint = GeoPoint {
        latitude_deg: -35.363_261,
        longitude_deg: 149.165_230,
        altitude_m: 584.0,
    };

    /// The NED offset (m) of `self` from `origin`.
    pub fn ned_from(&self, origin: &GeoPoint) -> Vector3<f64> {
        let north = (self.latitude_deg - origin.latitude_deg).to_radians() * EARTH_RADIUS_M;
        let east = wrap_180(self.longitude_deg - origin.longitude_deg).to_radians()
            * EARTH_RADIUS_M
            * origin.latitude_deg.to_radians().cos();
        Vector3::new(north, east, origin.altitude_m - self.altitude_m)
    }

    /// The point at NED offset `ned` (m) from `self`.
    pub fn offset(&self, ned: &Vector3<f64>) -> GeoPoint {
        GeoPoint {
            latitude_deg: self.latitude_deg + (ned.x / EARTH_RADIUS_M).to_degrees(),
            longitude_deg: wrap_180(
                self.longitude_deg
                    + (ned.y / (EARTH_RADIUS_M * self.latitude_deg.to_radians().cos()))
                        .to_degrees(),
            ),
            altitude_m: self.altitude_m - ned.z,
        }
    }

    /// Latitude and longitude in degE7 and altitude in mm, as MAVLink sends them.
    pub fn to_mavlink(&self) -> (i32, i32, i32) {
        (
            (self.latitude_deg * 1e7).round() as i32,
            (self.longitude_deg * 1e7).round() as i32,
            (self.altitude_m * 1e3).round() as i32,
        )
    }
}

/// Wrap degrees to (−180, 180].
fn wrap_180(d: f64) -> f64 {
    let w = (d + 180.0).rem_euclid(360.0) - 180.0;
    if w <= -180.0 { w + 360.0 } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_and_ned_from_are_inverse() {
        let o = GeoPoint::CMAC;
        let d = Vector3::new(1234.5, -678.9, -42.0);
        let p = o.offset(&d);
        assert!((p.ned_from(&o) - d).norm() < 1e-6);
        assert!((p.altitude_m - 626.0).abs() < 1e-9);
    }

    #[test]
    fn one_degree_of_latitude_is_111_km() {
        let o = GeoPoint::CMAC;
        let p = GeoPoint {
            latitude_deg: o.latitude_deg + 1.0,
            ..o
        };
        assert!((p.ned_from(&o).x - 111_318.8).abs() < 1.0);
    }
}
