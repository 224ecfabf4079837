//! Command-line specs for `--wind` and `--fault`.
//!
//! - wind: `SPEED[@FROM_DEG][,turb=off|light|moderate|severe][,gust=AMP@T[+DUR]]...`,
//!   e.g. `8@270,turb=moderate,gust=4@10+2` (8 m/s from the west, moderate turbulence, a 4 m/s
//!   gust at 10 s lasting 2 s; a gust lasts 2 s unless given).
//! - fault: `motorN=SCALE@T[+DUR]` or `SENSOR=stuck|silent@T[+DUR]` with SENSOR one of gyro,
//!   accel, imu, mag, baro, gps; `gps=glitch:METRES@T[+DUR]` (the position jumps north);
//!   `gps=sats:N@T[+DUR]` (a degraded constellation); test-only `truth=offset@T[+DUR]` (the
//!   reply's truth keys wrong, the sensors right); e.g. `motor3=0.7@5`, `gyro=stuck@10+3`,
//!   `gps=glitch:50@20+5`.
//! - home: `LAT,LON,ALT[,HDG]` (degrees, degrees, metres AMSL, degrees from north), as
//!   ArduPilot's `--home`; e.g. `-35.363261,149.165230,584,353`.

use crate::environment::{Gust, Turbulence, WindConfig};
use crate::faults::Fault;
use crate::sensors::{Home, SensorFailure, SensorId};

/// A spec that could not be read, with what was expected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("`{spec}`: {reason}")]
pub struct SpecError {
    spec: String,
    reason: String,
}

fn err(spec: &str, reason: impl Into<String>) -> SpecError {
    SpecError {
        spec: spec.to_owned(),
        reason: reason.into(),
    }
}

fn number(spec: &str, what: &str, s: &str) -> Result<f64, SpecError> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|x| x.is_finite())
        .ok_or_else(|| err(spec, format!("{what} must be a number, found `{s}`")))
}

/// `T[+DUR]` → (start, optional duration).
fn window(spec: &str, s: &str) -> Result<(f64, Option<f64>), SpecError> {
    match s.split_once('+') {
        Some((t, d)) => Ok((
            number(spec, "start time", t)?,
            Some(number(spec, "duration", d)?),
        )),
        None => Ok((number(spec, "start time", s)?, None)),
    }
}

/// Parses a `--wind` spec.
pub fn parse_wind(spec: &str) -> Result<WindConfig, SpecError> {
    let mut parts = spec.split(',');
    let head = parts.next().unwrap_or_default();
    let (speed, from) = match head.split_once('@') {
        Some((s, d)) => (
            number(spec, "wind speed", s)?,
            number(spec, "direction", d)?,
        ),
        None => (number(spec, "wind speed", head)?, 0.0),
    };
    if speed < 0.0 {
        return Err(err(spec, "wind speed must not be negative"));
    }
    let mut wind = WindConfig {
        speed,
        from_deg: from,
        ..WindConfig::default()
    };
    for part in parts {
        let (key, value) = part
            .split_once('=')
            .ok_or_else(|| err(spec, format!("expected KEY=VALUE, found `{part}`")))?;
        match key.trim() {
            "turb" | "turbulence" => {
                wind.turbulence = match value.trim() {
                    "off" => Turbulence::Off,
                    "light" => Turbulence::Light,
                    "moderate" => Turbulence::Moderate,
                    "severe" => Turbulence::Severe,
                    other => {
                        return Err(err(
                            spec,
                            format!("turbulence is off, light, moderate or severe, not `{other}`"),
                        ));
                    }
                }
            }
            "gust" => {
                let (amp, when) = value
                    .split_once('@')
                    .ok_or_else(|| err(spec, "a gust is AMP@T[+DUR]"))?;
                let (at_s, duration) = window(spec, when)?;
                wind.gusts.push(Gust {
                    at_s,
                    duration_s: duration.unwrap_or(2.0),
                    amplitude: number(spec, "gust amplitude", amp)?,
                    from_deg: None,
                });
            }
            other => {
                return Err(err(
                    spec,
                    format!("unknown wind key `{other}` (turb, gust)"),
                ));
            }
        }
    }
    Ok(wind)
}

/// Parses a `--fault` spec.
pub fn parse_fault(spec: &str) -> Result<Fault, SpecError> {
    let (target, rest) = spec
        .split_once('=')
        .ok_or_else(|| err(spec, "a fault is TARGET=VALUE@T[+DUR]"))?;
    let (value, when) = rest
        .split_once('@')
        .ok_or_else(|| err(spec, "missing @T: when the fault starts, s"))?;
    let (at_s, duration) = window(spec, when)?;
    let until_s = duration.map(|d| at_s + d);
    let target = target.trim();
    if let Some(n) = target.strip_prefix("motor") {
        let channel = n
            .parse::<usize>()
            .map_err(|_| err(spec, format!("motor channel must be a number, found `{n}`")))?;
        return Ok(Fault::Motor {
            channel,
            scale: number(spec, "motor scale", value)?,
            at_s,
            until_s,
        });
    }
    if target == "truth" {
        return match value.trim() {
            "offset" => Ok(Fault::TruthOffset { at_s, until_s }),
            other => Err(err(
                spec,
                format!("truth faults are `offset`, not `{other}`"),
            )),
        };
    }
    if target == "gps"
        && let Some((what, n)) = value.trim().split_once(':')
    {
        return match what {
            "glitch" => Ok(Fault::GpsGlitch {
                metres: number(spec, "glitch distance, m", n)?,
                at_s,
                until_s,
            }),
            "sats" => Ok(Fault::GpsSats {
                satellites: n
                    .trim()
                    .parse::<u8>()
                    .ok()
                    .filter(|&n| n <= crate::faults::SATELLITES_MAX)
                    .ok_or_else(|| {
                        err(
                            spec,
                            format!("satellites must be a whole number 0 to 64, found `{n}`"),
                        )
                    })?,
                at_s,
                until_s,
            }),
            other => Err(err(
                spec,
                format!("a GPS fails stuck, silent, glitch:METRES or sats:N, not `{other}`"),
            )),
        };
    }
    let sensor = match target {
        "gps" => SensorId::Gps,
        "gyro" => SensorId::Gyro,
        "accel" => SensorId::Accel,
        "imu" => SensorId::Imu,
        "mag" => SensorId::Mag,
        "baro" => SensorId::Baro,
        other => {
            return Err(err(
                spec,
                format!(
                    "unknown fault target `{other}` (motorN, gyro, accel, imu, mag, baro, gps, truth)"
                ),
            ));
        }
    };
    let failure = match value.trim() {
        "stuck" => SensorFailure::Stuck,
        "silent" => SensorFailure::Silent,
        other if sensor == SensorId::Gps => {
            return Err(err(
                spec,
                format!("a GPS fails stuck, silent, glitch:METRES or sats:N, not `{other}`"),
            ));
        }
        other => {
            return Err(err(
                spec,
                format!("a sensor fails stuck or silent, not `{other}`"),
            ));
        }
    };
    Ok(Fault::Sensor {
        sensor,
        failure,
        at_s,
        until_s,
    })
}

/// A `--home` spec: where the plant's origin is, and the vehicle's heading there if given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomeSpec {
    /// The origin.
    pub home: Home,
    /// Initial heading, degrees from north (clockwise), when given.
    pub heading_deg: Option<f64>,
}

/// Parses a `--home LAT,LON,ALT[,HDG]` spec.
pub fn parse_home(spec: &str) -> Result<HomeSpec, SpecError> {
    let parts: Vec<&str> = spec.split(',').collect();
    if !(3..=4).contains(&parts.len()) {
        return Err(err(
            spec,
            format!(
                "home is LAT,LON,ALT[,HDG] (3 or 4 numbers), found {} fields",
                parts.len()
            ),
        ));
    }
    let latitude_deg = number(spec, "latitude", parts[0])?;
    let longitude_deg = number(spec, "longitude", parts[1])?;
    let altitude_m = number(spec, "altitude", parts[2])?;
    if latitude_deg.abs() > 89.0 {
        return Err(err(
            spec,
            format!("latitude {latitude_deg}° must lie within ±89° (no flights at the poles)"),
        ));
    }
    if longitude_deg.abs() > 180.0 {
        return Err(err(
            spec,
            format!("longitude {longitude_deg}° must lie within ±180°"),
        ));
    }
    if !(-500.0..=9000.0).contains(&altitude_m) {
        return Err(err(
            spec,
            format!("altitude {altitude_m} m must lie within -500..9000 m AMSL"),
        ));
    }
    let heading_deg = match parts.get(3) {
        Some(h) => {
            let h = number(spec, "heading", h)?;
            if !(-360.0..=360.0).contains(&h) {
                return Err(err(spec, format!("heading {h}° must lie within ±360°")));
            }
            Some(h)
        }
        None => None,
    };
    Ok(HomeSpec {
        home: Home {
            latitude_deg,
            longitude_deg,
            altitude_m,
        },
        heading_deg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wind_spec_reads_speed_direction_turbulence_and_gusts() {
        let w = parse_wind("8@270,turb=moderate,gust=4@10+3").unwrap();
        assert_eq!((w.speed, w.from_deg), (8.0, 270.0));
        assert_eq!(w.turbulence, Turbulence::Moderate);
        assert_eq!(w.gusts[0].at_s, 10.0);
        assert_eq!(w.gusts[0].duration_s, 3.0);
        assert_eq!(w.gusts[0].amplitude, 4.0);
        assert_eq!(parse_wind("5").unwrap().from_deg, 0.0);
        assert!(
            parse_wind("fast")
                .unwrap_err()
                .to_string()
                .contains("wind speed")
        );
        assert!(parse_wind("5,turb=wild").is_err());
        assert!(
            parse_wind("5,rain=1")
                .unwrap_err()
                .to_string()
                .contains("unknown wind key")
        );
    }

    #[test]
    fn fault_spec_reads_motors_and_sensors() {
        assert_eq!(
            parse_fault("motor3=0.7@5").unwrap(),
            Fault::Motor {
                channel: 3,
                scale: 0.7,
                at_s: 5.0,
                until_s: None
            }
        );
        assert_eq!(
            parse_fault("gyro=stuck@10+3").unwrap(),
            Fault::Sensor {
                sensor: SensorId::Gyro,
                failure: SensorFailure::Stuck,
                at_s: 10.0,
                until_s: Some(13.0)
            }
        );
        assert!(
            parse_fault("sonar=silent@1")
                .unwrap_err()
                .to_string()
                .contains("unknown fault target")
        );
        assert!(parse_fault("baro=wobbly@1").is_err());
        assert!(
            parse_fault("motor1=0.5")
                .unwrap_err()
                .to_string()
                .contains("missing @T")
        );
    }

    #[test]
    fn gps_and_truth_fault_specs() {
        assert_eq!(
            parse_fault("gps=silent@10+5").unwrap(),
            Fault::Sensor {
                sensor: SensorId::Gps,
                failure: SensorFailure::Silent,
                at_s: 10.0,
                until_s: Some(15.0)
            }
        );
        assert_eq!(
            parse_fault("gps=glitch:50@20+5").unwrap(),
            Fault::GpsGlitch {
                metres: 50.0,
                at_s: 20.0,
                until_s: Some(25.0)
            }
        );
        assert_eq!(
            parse_fault("gps=sats:5@12").unwrap(),
            Fault::GpsSats {
                satellites: 5,
                at_s: 12.0,
                until_s: None
            }
        );
        assert_eq!(
            parse_fault("truth=offset@0").unwrap(),
            Fault::TruthOffset {
                at_s: 0.0,
                until_s: None
            }
        );
        for (bad, says) in [
            ("gps=glitch:far@1", "glitch distance"),
            ("gps=sats:-1@1", "satellites must be a whole number"),
            ("gps=sats:300@1", "satellites must be a whole number"),
            ("gps=jam:3@1", "a GPS fails stuck, silent"),
            ("gps=wobbly@1", "a GPS fails stuck, silent"),
            ("truth=wrong@1", "truth faults are `offset`"),
        ] {
            let e = parse_fault(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn home_spec_reads_three_or_four_numbers_and_names_what_is_wrong() {
        let h = parse_home("-35.363261,149.165230,584,353").unwrap();
        assert_eq!(
            h.home,
            Home {
                latitude_deg: -35.363261,
                longitude_deg: 149.165230,
                altitude_m: 584.0
            }
        );
        assert_eq!(h.heading_deg, Some(353.0));
        assert_eq!(parse_home("51.5,-0.1,20").unwrap().heading_deg, None);
        for (bad, says) in [
            ("51.5,-0.1", "3 or 4 numbers"),
            ("1,2,3,4,5", "3 or 4 numbers"),
            ("north,-0.1,20", "latitude must be a number"),
            ("51.5,west,20", "longitude must be a number"),
            ("51.5,-0.1,high", "altitude must be a number"),
            ("51.5,-0.1,20,nose", "heading must be a number"),
            ("95,0,0", "latitude 95"),
            ("0,181,0", "longitude 181"),
            ("0,0,20000", "altitude 20000"),
            ("0,0,0,400", "heading 400"),
            ("nan,0,0", "latitude must be a number"),
        ] {
            let e = parse_home(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
            assert!(e.contains(bad), "names the spec: {e}");
        }
    }
}
