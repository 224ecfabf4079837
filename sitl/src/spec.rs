//! Command-line specs for `--wind` and `--fault`.
//!
//! - wind: `SPEED[@FROM_DEG][,turb=off|light|moderate|severe][,gust=AMP@T[+DUR]]...`,
//!   e.g. `8@270,turb=moderate,gust=4@10+2` (8 m/s from the west, moderate turbulence, a 4 m/s
//!   gust at 10 s lasting 2 s; a gust lasts 2 s unless given).
//! - fault: `motorN=SCALE@T[+DUR]` or `SENSOR=stuck|silent@T[+DUR]` with SENSOR one of gyro,
//!   accel, imu, mag, baro; e.g. `motor3=0.7@5`, `gyro=stuck@10+3`.

use crate::environment::{Gust, Turbulence, WindConfig};
use crate::faults::Fault;
use crate::sensors::{SensorFailure, SensorId};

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
    let sensor = match target {
        "gyro" => SensorId::Gyro,
        "accel" => SensorId::Accel,
        "imu" => SensorId::Imu,
        "mag" => SensorId::Mag,
        "baro" => SensorId::Baro,
        other => {
            return Err(err(
                spec,
                format!("unknown fault target `{other}` (motorN, gyro, accel, imu, mag, baro)"),
            ));
        }
    };
    let failure = match value.trim() {
        "stuck" => SensorFailure::Stuck,
        "silent" => SensorFailure::Silent,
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
            parse_fault("gps=silent@1")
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
}
