//! The vehicle's own telemetry for the view: a MAVLink link that `sitl up` gives each
//! autopilot (`--link udpout:127.0.0.1:PORT`, PORT bound here), read on a thread of its own.
//! HEARTBEAT gives the mode and armed state, ATTITUDE and LOCAL_POSITION_NED the estimate,
//! ATTITUDE_TARGET the target (asked for with SET_MESSAGE_INTERVAL, which it is not sent
//! without); the mission and fence are downloaded as a ground station does ([`super::plan`]).

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use autopilot_core::Mode;
use autopilot_core::mav::frame::{Framer, Payload, Sender, encode};
#[allow(deprecated)] // REQUEST_DATA_STREAM: deprecated in the XML, ArduPilot's group switch.
use mavlink::dialects::ardupilotmega::{
    ATTITUDE_DATA, ATTITUDE_TARGET_DATA, AttitudeTargetTypemask, COMMAND_LONG_DATA,
    LOCAL_POSITION_NED_DATA, MISSION_CURRENT_DATA, MavCmd, MavDataStream, MavMessage, MavModeFlag,
    REQUEST_DATA_STREAM_DATA,
};
use mavlink::{Message, MessageData};
use nalgebra::{Quaternion, UnitQuaternion};

use autopilot_core::nav::GeoPoint;

use super::plan::PlanReader;
use super::state::{Telemetry, VehicleFeed};

/// The view's MAVLink identity: a ground-station system id, the onboard-computer-free
/// component id of a mission planner.
const SENDER: (u8, u8) = (255, 190);
/// The rates wanted, Hz of wall time: the autopilot's intervals are in vehicle time, so they
/// are asked for divided by the simulation's speed (at `--speed max` 50 Hz of vehicle time
/// would be thousands a second, the autopilot's CPU taken from the lockstep).
const STREAMS: [(u32, f64); 4] = [
    (ATTITUDE_DATA::ID, 30.0),
    (ATTITUDE_TARGET_DATA::ID, 30.0),
    (LOCAL_POSITION_NED_DATA::ID, 10.0),
    // Its plan ids tell when to download the mission or the fence again.
    (MISSION_CURRENT_DATA::ID, 1.0),
];
/// How often the rates are asked for again: for the speed seen since, and because an
/// autopilot that restarted forgot them.
const REQUEST_EVERY: Duration = Duration::from_secs(2);

/// How long the vehicle's link may be silent before another sender is taken for it (an
/// autopilot restarted by `PREFLIGHT_REBOOT_SHUTDOWN` comes back from a new port).
const PEER_SILENCE: Duration = Duration::from_secs(3);

/// The one sender the reader listens to: the first heard, until it has been silent for
/// [`PEER_SILENCE`]. Anyone on the machine can send to the loopback port; a stranger's
/// HEARTBEAT must not change the mode or attitude the page shows.
#[derive(Default)]
struct PeerLock {
    peer: Option<(SocketAddr, Instant)>,
    refused: u64,
}

impl PeerLock {
    /// Whether a datagram from `from` at `now` is the vehicle's (and so read).
    fn admit(&mut self, from: SocketAddr, now: Instant) -> bool {
        match self.peer {
            Some((p, heard))
                if p != from && now.saturating_duration_since(heard) < PEER_SILENCE =>
            {
                self.refused += 1;
                if self.refused.is_power_of_two() {
                    tracing::warn!(
                        "3-D view: {} datagram(s) from {from} ignored (not the vehicle)",
                        self.refused
                    );
                }
                false
            }
            _ => {
                self.peer = Some((from, now));
                true
            }
        }
    }
}

/// When the rates were last asked for, of whom, and the vehicle's clock then.
struct Asked {
    peer: SocketAddr,
    at: Instant,
    boot_ms: u32,
}

/// A telemetry reader for one vehicle.
pub struct TelemetryLink {
    /// The URL to give the autopilot (`--link`).
    pub link: String,
    thread: JoinHandle<()>,
}

impl TelemetryLink {
    /// Binds a loopback port and reads it into `feed` until `stop`; the plan's places are
    /// made NED about `home` (the plant's).
    pub fn spawn(
        feed: Arc<VehicleFeed>,
        home: GeoPoint,
        stop: Arc<AtomicBool>,
    ) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(SocketAddr::from(([127, 0, 0, 1], 0)))?;
        socket.set_read_timeout(Some(Duration::from_millis(100)))?;
        let link = format!("udpout:{}", socket.local_addr()?);
        let name = format!("view-mav-{}", feed.info.vehicle);
        let thread = std::thread::Builder::new()
            .name(name)
            .spawn(move || read(&socket, &feed, &home, &stop))?;
        Ok(TelemetryLink { link, thread })
    }

    /// Waits for the reader to end (after `stop`).
    pub fn join(self) {
        let _ = self.thread.join();
    }
}

fn read(socket: &UdpSocket, feed: &VehicleFeed, home: &GeoPoint, stop: &AtomicBool) {
    let mut buf = [0u8; 2048];
    let mut framer = Framer::default();
    let mut asked: Option<Asked> = None;
    let mut boot_ms = 0u32;
    let mut seq = 0u8;
    let mut lock = PeerLock::default();
    let mut plan = PlanReader::new(SENDER);
    let mut plan_shown = plan.revision();
    while !stop.load(Ordering::Relaxed) {
        let Ok((n, from)) = socket.recv_from(&mut buf) else {
            // Quiet: a download's request may be due again.
            if let Some((peer, _)) = lock.peer {
                for m in plan.poll(Instant::now()) {
                    send(socket, peer, &m, &mut seq);
                }
            }
            continue;
        };
        let previous = lock.peer.map(|(p, _)| p);
        if !lock.admit(from, Instant::now()) {
            continue;
        }
        if previous != Some(from) {
            // Another autopilot (or the same one restarted on a new port): its plan anew.
            plan.reset();
        }
        framer.push_datagram(&buf[..n]);
        while let Some(frame) = framer.next_frame() {
            let Ok(msg) = MavMessage::parse(frame.version, frame.msgid, &frame.payload) else {
                continue;
            };
            if let MavMessage::ATTITUDE(a) = &msg {
                boot_ms = a.time_boot_ms;
            }
            if let MavMessage::HEARTBEAT(_) = msg {
                let due = asked
                    .as_ref()
                    .is_none_or(|a| a.peer != from || a.at.elapsed() > REQUEST_EVERY);
                if due {
                    let speed = asked
                        .as_ref()
                        .filter(|a| a.peer == from)
                        .map_or(1.0, |a| speed_since(a, boot_ms));
                    request_streams(socket, from, frame.sysid, speed, &mut seq);
                    asked = Some(Asked {
                        peer: from,
                        at: Instant::now(),
                        boot_ms,
                    });
                }
            }
            feed.update_telemetry(|t| apply(t, &msg));
            for m in plan.handle((frame.sysid, frame.compid), &msg, Instant::now()) {
                send(socket, from, &m, &mut seq);
            }
        }
        if plan.revision() != plan_shown {
            plan_shown = plan.revision();
            feed.publish_plan(plan.plan(home));
        }
    }
}

/// What one message changes in the telemetry.
pub fn apply(t: &mut Telemetry, msg: &MavMessage) {
    match msg {
        MavMessage::HEARTBEAT(h) => {
            t.mode = Some(Mode::try_from(h.custom_mode).map_or_else(
                |_| format!("mode {}", h.custom_mode),
                |m| m.name().to_owned(),
            ));
            t.armed = h
                .base_mode
                .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
        }
        MavMessage::ATTITUDE(a) => {
            t.attitude_deg = Some([a.roll, a.pitch, a.yaw].map(|r| f64::from(r).to_degrees()));
        }
        MavMessage::LOCAL_POSITION_NED(p) => {
            t.position_ned_m = Some([p.x, p.y, p.z].map(f64::from));
        }
        MavMessage::ATTITUDE_TARGET(a)
            if !a
                .type_mask
                .contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) =>
        {
            let [w, x, y, z] = a.q.map(f64::from);
            let (roll, pitch, yaw) =
                UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).euler_angles();
            t.target_attitude_deg = Some([roll, pitch, yaw].map(f64::to_degrees));
        }
        _ => {}
    }
}

/// Vehicle seconds per wall second since `asked` (at least 1: never faster than wanted).
fn speed_since(asked: &Asked, boot_ms: u32) -> f64 {
    let vehicle_s = f64::from(boot_ms.saturating_sub(asked.boot_ms)) / 1e3;
    (vehicle_s / asked.at.elapsed().as_secs_f64()).max(1.0)
}

/// Asks for [`STREAMS`] at their wall rates when the vehicle runs `speed` times real time,
/// and for nothing else: this link's stream groups are stopped (REQUEST_DATA_STREAM applies
/// to the link it arrives on), as what they carry would cost the autopilot for nothing.
fn request_streams(socket: &UdpSocket, to: SocketAddr, sysid: u8, speed: f64, seq: &mut u8) {
    #[allow(deprecated)]
    let stop_groups = MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
        target_system: sysid,
        target_component: 1,
        req_stream_id: MavDataStream::MAV_DATA_STREAM_ALL,
        req_message_rate: 0,
        start_stop: 0,
    });
    send(socket, to, &stop_groups, seq);
    for (id, hz) in STREAMS {
        let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: sysid,
            target_component: 1,
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            param1: id as f32,
            param2: (1e6 * speed / hz) as f32,
            ..Default::default()
        });
        send(socket, to, &msg, seq);
    }
}

fn send(socket: &UdpSocket, to: SocketAddr, msg: &MavMessage, seq: &mut u8) {
    let from = Sender {
        sysid: SENDER.0,
        compid: SENDER.1,
        seq: *seq,
    };
    *seq = seq.wrapping_add(1);
    let _ = socket.send_to(&encode(&Payload::from(msg), from, None), to);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_first_sender_is_read_until_it_falls_silent() {
        let vehicle: SocketAddr = "127.0.0.1:40000".parse().unwrap();
        let stranger: SocketAddr = "127.0.0.1:40001".parse().unwrap();
        let t0 = Instant::now();
        let mut lock = PeerLock::default();
        assert!(lock.admit(vehicle, t0));
        assert!(!lock.admit(stranger, t0 + Duration::from_millis(10)));
        assert!(lock.admit(vehicle, t0 + Duration::from_secs(2)));
        assert!(
            !lock.admit(stranger, t0 + Duration::from_secs(4)),
            "heard 2 s before"
        );
        // A restarted autopilot on a new port is taken once the old one is silent.
        assert!(lock.admit(stranger, t0 + Duration::from_secs(6)));
        assert!(!lock.admit(vehicle, t0 + Duration::from_secs(7)));
        assert_eq!(lock.refused, 3);
    }
}
