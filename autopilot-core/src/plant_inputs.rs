//! The one mapper from the plant's data (a physics-link [`StateReply`]) to the core's
//! [`SensorInputs`]: the autopilot's shell flies on it, and the scenario runner maps its plant's
//! reply through it, so both fly the same inputs.
//!
//! Under `EST_TRUTH` the controller's rates are [`Truth::rates`]: the reply's gyro, the only rate
//! the JSON SITL link carries (ArduPilot's simulator AHRS, `AHRS_EKF_TYPE` 10, likewise takes its
//! rates from the gyro and only attitude and position from the simulator).

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use physics_link::StateReply;

use crate::mav::pilot::{CHANNELS, RcInput};
use crate::mav::telemetry::Power;
use crate::sensors::{GpsFixType, GpsSample, SensorInputs, Truth};

/// The reply's GPS block (range-checked by the `ReplyChecker`) as the core's sample.
pub fn gps_sample(g: &physics_link::Gps) -> GpsSample {
    GpsSample {
        fix: match g.fix_type {
            0 | 1 => GpsFixType::NoFix,
            2 => GpsFixType::Fix2d,
            _ => GpsFixType::Fix3d,
        },
        latitude_deg: g.lat,
        longitude_deg: g.lon,
        altitude_msl_m: g.alt,
        velocity_ned: Vector3::from(g.vel_ned),
        satellites: g.sats,
        hdop: g.hdop,
        vdop: g.vdop,
        horizontal_accuracy_m: g.h_acc,
        vertical_accuracy_m: g.v_acc,
        speed_accuracy_mps: g.s_acc,
        week: g.week,
        time_of_week_ms: g.tow_ms,
        delay_s: g.delay,
    }
}

/// The core's inputs and the battery from a reply that passed the `ReplyChecker`: every field
/// finite and in range, the quaternion of unit norm (normalised again here, which cannot
/// divide by zero). The truth always goes along; the core flies on it only with `EST_TRUTH`.
pub fn from_reply(r: &StateReply) -> (SensorInputs, Option<Power>) {
    let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]);
    let q = r.quaternion;
    let attitude = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    let gyro = r.imu.gyro.map(v);
    let sensors = SensorInputs {
        gyro,
        accel: r.imu.accel_body.map(v),
        mag: r.mag.map(v),
        baro_pressure_pa: r.baro.map(|b| b.pressure),
        baro_delay_s: 0.0,
        gps: r.gps.as_ref().map(gps_sample),
        truth: Some(Truth {
            attitude,
            rates: gyro.unwrap_or_else(Vector3::zeros),
            position_ned: v(r.position),
            velocity_ned: v(r.velocity),
        }),
    };
    let power = r.battery.map(|b| Power {
        voltage: b.voltage,
        current: b.current,
    });
    (sensors, power)
}

/// The reply's RC receiver as a board's receiver hands it on: a frame of channels (µs, 0 not
/// sent; past [`CHANNELS`] dropped), the receiver's own failsafe as the pilot lost, or nothing
/// this step (no `rc` key: no transmitter switched on; or a silent receiver, which the core
/// times out as a lost one).
pub fn rc_input(r: &StateReply) -> Option<RcInput> {
    let rc = r.rc.as_ref()?;
    match rc.link {
        physics_link::RcLink::Up => {
            let mut us = [0u16; CHANNELS];
            for (slot, &v) in us.iter_mut().zip(&rc.channels) {
                *slot = v;
            }
            Some(RcInput::Channels(us))
        }
        physics_link::RcLink::Failsafe => Some(RcInput::Lost),
        physics_link::RcLink::Silent => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_replys_gps_becomes_the_cores_sample_and_no_gps_is_none() {
        let text = r#"{"timestamp":4.0,"imu":{"gyro":[0,0,0],"accel_body":[0,0,-9.81]},"position":[0,0,0],"velocity":[0,0,0],"quaternion":[1,0,0,0],"gps":{"fix_type":3,"lat":-35.363261,"lon":149.16523,"alt":584.5,"vel_ned":[0.5,-0.25,0.125],"sats":14,"hdop":0.8,"vdop":1.3,"h_acc":0.58,"v_acc":1.12,"s_acc":0.08,"week":2295,"tow_ms":86421000,"delay":0.12}}"#;
        let r = StateReply::decode(text.as_bytes()).unwrap();
        let g = from_reply(&r).0.gps.expect("a fix");
        assert_eq!(g.fix, GpsFixType::Fix3d);
        assert_eq!((g.latitude_deg, g.longitude_deg), (-35.363261, 149.16523));
        assert_eq!(g.altitude_msl_m, 584.5);
        assert_eq!(g.velocity_ned, Vector3::new(0.5, -0.25, 0.125));
        assert_eq!(
            (g.satellites, g.week, g.time_of_week_ms),
            (14, 2295, 86_421_000)
        );
        assert_eq!((g.hdop, g.vdop), (0.8, 1.3));
        assert_eq!(
            (
                g.horizontal_accuracy_m,
                g.vertical_accuracy_m,
                g.speed_accuracy_mps
            ),
            (0.58, 1.12, 0.08)
        );
        assert_eq!(g.delay_s, 0.12);
        let two_d = physics_link::Gps {
            fix_type: 2,
            ..r.gps.unwrap()
        };
        assert_eq!(gps_sample(&two_d).fix, GpsFixType::Fix2d);
        let none = StateReply { gps: None, ..r };
        assert_eq!(from_reply(&none).0.gps, None);
    }

    #[test]
    fn the_replys_receiver_is_a_frame_the_pilot_lost_or_nothing() {
        let base = r#"{"timestamp":1,"imu":{},"position":[0,0,0],"velocity":[0,0,0],"quaternion":[1,0,0,0]"#;
        let rc =
            |key: &str| rc_input(&StateReply::decode(format!("{base}{key}}}").as_bytes()).unwrap());
        assert_eq!(rc(""), None, "no transmitter");
        let Some(RcInput::Channels(us)) = rc(r#","rc":{"link":"up","channels":[1100,1200,1300]}"#)
        else {
            panic!("a frame")
        };
        assert_eq!(&us[..4], &[1100, 1200, 1300, 0]);
        assert_eq!(rc(r#","rc":{"link":"failsafe"}"#), Some(RcInput::Lost));
        assert_eq!(rc(r#","rc":{"link":"silent"}"#), None);
    }

    #[test]
    fn truth_rates_are_the_replys_gyro_and_the_rest_is_carried_over() {
        let text = r#"{"timestamp":4.0,"imu":{"gyro":[0.1,-0.2,0.3],"accel_body":[0,0,-9.81]},"position":[1,2,-3],"velocity":[0.5,0,-0.25],"quaternion":[0.7071067811865476,0,0,0.7071067811865476],"mag":[0.2,0,0.4],"baro":{"pressure":101000.0,"temperature":20.0},"battery":{"voltage":16.2,"current":12.5}}"#;
        let r = StateReply::decode(text.as_bytes()).unwrap();
        let (s, power) = from_reply(&r);
        let truth = s.truth.expect("truth goes along");
        assert_eq!(truth.rates, Vector3::new(0.1, -0.2, 0.3));
        assert_eq!(s.gyro, Some(truth.rates));
        assert_eq!(truth.position_ned, Vector3::new(1.0, 2.0, -3.0));
        assert_eq!(truth.velocity_ned, Vector3::new(0.5, 0.0, -0.25));
        assert!((truth.attitude.euler_angles().2.to_degrees() - 90.0).abs() < 1e-9);
        assert_eq!(s.mag, Some(Vector3::new(0.2, 0.0, 0.4)));
        assert_eq!(s.baro_pressure_pa, Some(101_000.0));
        assert_eq!(
            power,
            Some(Power {
                voltage: 16.2,
                current: 12.5
            })
        );
        // A failed gyro: no rate sample, and the truth's rates are zero, not invented.
        let mut silent = r.clone();
        silent.imu.gyro = None;
        let (s, _) = from_reply(&silent);
        assert_eq!(s.gyro, None);
        assert_eq!(s.truth.unwrap().rates, Vector3::zeros());
    }
}
