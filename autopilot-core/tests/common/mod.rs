//! What the services tests share: the GCS they speak as, the vehicle's step, a vehicle at rest
//! and the services on datagram links. Each test file uses what it needs.
#![allow(dead_code)]

use autopilot_core::mav::frame::Sender;
use autopilot_core::mav::link::{Carrier, LinkConfig};
use autopilot_core::mav::{Config, Services};
use autopilot_core::{Params, SensorInputs, Truth};
use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage};
use nalgebra::{UnitQuaternion, Vector3};

/// The ground station the tests speak as (QGC's and MAVProxy's ids).
pub const GCS: Sender = Sender {
    sysid: 255,
    compid: 190,
    seq: 0,
};

/// One step of the vehicle at 400 Hz, µs.
pub const STEP_US: u64 = 2500;

/// Sensors of a vehicle sitting level and still at sea level, with the truth beside them.
pub fn at_rest() -> SensorInputs {
    SensorInputs {
        gyro: Some(Vector3::zeros()),
        accel: Some(Vector3::new(0.0, 0.0, -9.81)),
        mag: Some(Vector3::new(0.2, 0.0, 0.4)),
        baro_pressure_pa: Some(101_325.0),
        baro_delay_s: 0.0,
        gps: None,
        truth: Some(Truth {
            attitude: UnitQuaternion::identity(),
            rates: Vector3::zeros(),
            position_ned: Vector3::zeros(),
            velocity_ned: Vector3::zeros(),
        }),
    }
}

/// An untrusted datagram link named `name`.
pub fn datagram(name: impl Into<String>) -> LinkConfig {
    LinkConfig {
        name: name.into(),
        carrier: Carrier::Datagram,
        trusted: false,
    }
}

/// The services of vehicle 1 with `params` on `links`, signing off.
pub fn services(params: Params, links: Vec<LinkConfig>) -> Services {
    Services::new(
        params,
        Config {
            sysid: 1,
            links,
            signing: None,
            signing_epoch_base: 0,
            log_received: false,
        },
    )
}

/// COMMAND_LONG `id` with params 1-7 to vehicle 1's autopilot.
pub fn command_long(id: MavCmd, p: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: p[0],
        param2: p[1],
        param3: p[2],
        param4: p[3],
        param5: p[4],
        param6: p[5],
        param7: p[6],
        command: id,
        target_system: 1,
        target_component: 1,
        confirmation: 0,
    })
}

/// The messages the vehicle sent in `frames` (each a datagram as the link carries it), in
/// order; frames the dialect cannot parse are skipped.
pub fn messages_in(frames: &[autopilot_core::mav::Outgoing]) -> Vec<MavMessage> {
    let mut framer = autopilot_core::mav::frame::Framer::default();
    let mut out = Vec::new();
    for o in frames {
        framer.push_datagram(&o.bytes);
        while let Some(f) = framer.next_frame() {
            if let Ok(m) = mavlink::Message::parse(f.version, f.msgid, &f.payload) {
                out.push(m);
            }
        }
    }
    out
}
