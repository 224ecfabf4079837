//! `sitl serve`: the plant behind ArduPilot's JSON SITL link on UDP (docs/design.md §4).
//!
//! [`Lockstep`] is the sans-I/O decision for each datagram (step, resend, reset, reject);
//! [`serve`] is the shell around it: a blocking UDP socket, wall-clock pacing for `--speed`,
//! and a stop flag for SIGINT/SIGTERM.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::net::{SocketAddr, UdpSocket};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use physics_link::ServoPacket;

use crate::control::Request;
use crate::plant::Plant;

/// How fast simulated time may run against the wall clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// No pacing: as fast as the autopilot sends frames.
    Max,
    /// Simulated seconds per wall second (1 = real time).
    Factor(f64),
}

impl FromStr for Speed {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("max") {
            return Ok(Speed::Max);
        }
        match s.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => Ok(Speed::Factor(f)),
            _ => Err(format!(
                "speed must be a positive number (1 = real time) or `max`, found `{s}`"
            )),
        }
    }
}

impl fmt::Display for Speed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Speed::Max => write!(f, "max"),
            Speed::Factor(x) => write!(f, "{x}x"),
        }
    }
}

/// PWM a motor channel may carry: 0 (output off) or the servo range ArduPilot can emit.
const MOTOR_PWM_RANGE: std::ops::RangeInclusive<u16> = 500..=2500;

/// Frame rates a control loop plausibly runs at, Hz. Seen: frame_rate 1 stepped a whole second
/// with the motors off.
pub const FRAME_RATE_RANGE: std::ops::RangeInclusive<u16> = 50..=10_000;

/// Largest forward jump of `frame_count` from the peer: a few seconds of frames an autopilot
/// may skip, not 2³² − 1 (seen: that, then the real counter "went back" and reset the vehicle).
pub const MAX_FRAME_JUMP: u32 = 10_000;

/// The frame counts an autopilot starts from (ArduPilot and Kestrel count from 0 or 1). Only
/// these reset the plant, and only from its peer or from a new sender taking over.
pub const FRESH_FRAME_MAX: u32 = 1;

/// How long the peer must be silent before another sender may take the plant over (with a
/// fresh frame count): a restarted autopilot comes back on a new ephemeral port.
pub const TAKEOVER_SILENCE: Duration = Duration::from_secs(1);

/// What to do with one datagram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// A new frame: step the plant `1 / frame_rate` and reply.
    Step(ServoPacket),
    /// The peer's counter went back to a fresh start (it restarted), or a new sender took over
    /// after the peer's silence: reset the plant, then step and reply.
    Reset(ServoPacket),
    /// The same frame again (a resend or duplicate): reply with the last state, do not step.
    Resend,
    /// Not a usable frame: count it and stay silent.
    Reject(&'static str),
}

/// Link counters, for the exit report and tests.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkStats {
    /// Frames that stepped the plant.
    pub stepped: u64,
    /// Repeated frame counts answered without stepping.
    pub duplicates: u64,
    /// Autopilot restarts (counter went back, or a takeover after silence).
    pub resets: u64,
    /// Frame counts skipped by the autopilot (a jump of n counts n − 1).
    pub skipped: u64,
    /// Rejected datagrams by kind.
    pub rejected: BTreeMap<&'static str, u64>,
}

impl fmt::Display for LinkStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "stepped {} frames, {} duplicates, {} resets, {} skipped counts",
            self.stepped, self.duplicates, self.resets, self.skipped
        )?;
        for (kind, n) in &self.rejected {
            write!(f, ", rejected {n} {kind}")?;
        }
        Ok(())
    }
}

/// Lockstep bookkeeping for one physics link: sans I/O, stepped with each datagram, its sender
/// and the (monotonic) time it arrived.
#[derive(Debug, Default)]
pub struct Lockstep {
    /// The autopilot this plant serves: the first sender of a valid servo packet.
    peer: Option<SocketAddr>,
    /// When the peer was last heard with a valid packet.
    peer_heard: Duration,
    last_frame: Option<u32>,
    motor_channels: usize,
    stats: LinkStats,
    warned: BTreeSet<&'static str>,
}

impl Lockstep {
    /// A link for a vehicle whose motors sit on the first `motor_channels` channels.
    pub fn new(motor_channels: usize) -> Self {
        Lockstep {
            motor_channels,
            ..Default::default()
        }
    }

    /// The autopilot being served, once one has spoken.
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    /// Classifies one datagram from `from`, arrived at `now` (any monotonic clock), and updates
    /// the counters.
    pub fn on_datagram(&mut self, bytes: &[u8], from: SocketAddr, now: Duration) -> Decision {
        let packet = match ServoPacket::decode(bytes) {
            Ok(p) => p,
            Err(e) => return self.reject(e.kind(), &e.to_string()),
        };
        if !FRAME_RATE_RANGE.contains(&packet.frame_rate) {
            return self.reject(
                "frame_rate_out_of_range",
                &format!("frame_rate {} Hz outside 50..=10000", packet.frame_rate),
            );
        }
        if let Some(&bad) = packet.pwm[..self.motor_channels]
            .iter()
            .find(|&&p| p != 0 && !MOTOR_PWM_RANGE.contains(&p))
        {
            return self.reject(
                "pwm_out_of_range",
                &format!("motor PWM {bad} µs outside 500..=2500 (or 0 for off)"),
            );
        }
        let fresh = packet.frame_count <= FRESH_FRAME_MAX;
        match self.peer {
            Some(peer) if peer != from => {
                let silent = now.saturating_sub(self.peer_heard) >= TAKEOVER_SILENCE;
                if !(silent && fresh) {
                    return self.reject(
                        "foreign_peer",
                        &format!(
                            "servo packet from {from}, serving {peer}; another sender takes over \
                             only after {} s of silence, starting at frame_count 1",
                            TAKEOVER_SILENCE.as_secs_f64()
                        ),
                    );
                }
                tracing::info!("{from} takes over from {peer} (silent, fresh frame count)");
                self.peer = Some(from);
                self.peer_heard = now;
                self.last_frame = Some(packet.frame_count);
                self.stats.resets += 1;
                self.stats.stepped += 1;
                return Decision::Reset(packet);
            }
            Some(_) => {}
            None => {
                tracing::info!("serving the autopilot at {from}");
                self.peer = Some(from);
            }
        }
        let decision = match self.last_frame {
            Some(last) if packet.frame_count == last => {
                self.peer_heard = now;
                self.stats.duplicates += 1;
                return Decision::Resend;
            }
            Some(last) if packet.frame_count < last => {
                if !fresh {
                    return self.reject(
                        "frame_count_back",
                        &format!(
                            "frame_count {} after {last}: only a fresh start (0 or 1) resets",
                            packet.frame_count
                        ),
                    );
                }
                self.stats.resets += 1;
                Decision::Reset(packet)
            }
            Some(last) if packet.frame_count - last > MAX_FRAME_JUMP => {
                return self.reject(
                    "frame_count_jump",
                    &format!(
                        "frame_count {} after {last}: more than {MAX_FRAME_JUMP} frames ahead",
                        packet.frame_count
                    ),
                );
            }
            Some(last) => {
                self.stats.skipped += u64::from(packet.frame_count - last - 1);
                Decision::Step(packet)
            }
            None => Decision::Step(packet),
        };
        self.peer_heard = now;
        self.last_frame = Some(packet.frame_count);
        self.stats.stepped += 1;
        decision
    }

    fn reject(&mut self, kind: &'static str, detail: &str) -> Decision {
        *self.stats.rejected.entry(kind).or_default() += 1;
        if self.warned.insert(kind) {
            tracing::warn!(
                "ignoring datagram ({detail}); further `{kind}` datagrams are counted silently"
            );
        }
        Decision::Reject(kind)
    }

    /// Counters so far.
    pub fn stats(&self) -> &LinkStats {
        &self.stats
    }
}

/// Paces simulated time against the wall clock.
struct Pacer {
    speed: Speed,
    epoch: Instant,
}

impl Pacer {
    /// Waits until the wall clock has caught up with simulated time `sim`. A lag of more than
    /// 100 ms (the autopilot paused) re-anchors instead of bursting to catch up.
    fn wait(&mut self, sim: f64) {
        let Speed::Factor(f) = self.speed else {
            return;
        };
        let target = self.epoch + Duration::from_secs_f64(sim / f);
        let now = Instant::now();
        if let Some(ahead) = target.checked_duration_since(now) {
            std::thread::sleep(ahead);
        } else if now.duration_since(target) > Duration::from_millis(100) {
            self.epoch = now - Duration::from_secs_f64(sim / f);
        }
    }

    fn restart(&mut self) {
        self.epoch = Instant::now();
    }
}

/// Serves `plant` on `socket` until `stop` is set; returns the link counters. Commands of the
/// control port (`control`, when there is one) apply between frames.
pub fn serve(
    plant: &mut Plant,
    socket: &UdpSocket,
    speed: Speed,
    stop: &AtomicBool,
    control: Option<&mpsc::Receiver<Request>>,
) -> std::io::Result<LinkStats> {
    serve_observed(plant, socket, speed, stop, control, |_, _| {})
}

/// [`serve`], calling `after_step` with the plant and the frame's PWM (µs) after each step:
/// the 3-D view's feed. It runs on the plant's thread, so it must not wait.
pub fn serve_observed(
    plant: &mut Plant,
    socket: &UdpSocket,
    speed: Speed,
    stop: &AtomicBool,
    control: Option<&mpsc::Receiver<Request>>,
    mut after_step: impl FnMut(&Plant, &[f64]),
) -> std::io::Result<LinkStats> {
    // Wake up regularly to notice `stop`.
    socket.set_read_timeout(Some(Duration::from_millis(100)))?;
    let mut link = Lockstep::new(plant.airframe().motors.len());
    let mut pacer = Pacer {
        speed,
        epoch: Instant::now(),
    };
    // Far larger than a servo packet, so an oversize datagram is seen (and logged) at its size.
    let mut buf = [0u8; 4096];
    let mut reply = Vec::with_capacity(1024);
    let mut have_reply = false;
    let epoch = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if let Some(requests) = control {
            for r in requests.try_iter() {
                let _ = r.reply.try_send(plant.control(r.control));
            }
        }
        let (n, from) = match physics_link::socket::recv_from(
            socket,
            &mut buf,
            physics_link::socket::POLL_WINDOW,
        ) {
            Ok(x) => x,
            Err(e) if is_timeout(&e) || e.kind() == std::io::ErrorKind::Interrupted => continue,
            // e.g. ICMP port unreachable from a peer that went away: not our problem.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
            Err(e) => return Err(e),
        };
        let packet = match link.on_datagram(&buf[..n], from, epoch.elapsed()) {
            Decision::Reject(_) => continue,
            Decision::Resend if have_reply => None,
            Decision::Resend => continue,
            Decision::Reset(p) => {
                tracing::info!("fresh frame count: autopilot restarted, resetting the vehicle");
                plant.reset();
                pacer.restart();
                Some(p)
            }
            Decision::Step(p) => Some(p),
        };
        if let Some(p) = packet {
            let pwm: [f64; 16] = std::array::from_fn(|i| f64::from(p.pwm[i]));
            plant.step(&pwm, 1.0 / f64::from(p.frame_rate));
            after_step(plant, &pwm);
            reply.clear();
            plant.reply().encode_into(&mut reply);
            have_reply = true;
            pacer.wait(plant.time());
        }
        send_reply(socket, &reply, from)?;
    }
    Ok(link.stats().clone())
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(
        e.kind(),
        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
    )
}

fn send_reply(socket: &UdpSocket, reply: &[u8], to: SocketAddr) -> std::io::Result<()> {
    match socket.send_to(reply, to) {
        Ok(_) => Ok(()),
        // A peer that vanished must not stop the plant.
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => Ok(()),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use physics_link::PACKET_LEN_32;

    fn frame(count: u32, pwm: u16) -> Vec<u8> {
        let p = ServoPacket::new(400, count, &[pwm; 4]);
        let mut buf = [0u8; PACKET_LEN_32];
        let n = p.encode(&mut buf);
        buf[..n].to_vec()
    }

    fn packet(rate: u16, count: u32, pwm: u16) -> Vec<u8> {
        let p = ServoPacket::new(rate, count, &[pwm; 4]);
        let mut buf = [0u8; PACKET_LEN_32];
        let n = p.encode(&mut buf);
        buf[..n].to_vec()
    }

    const AP: &str = "127.0.0.1:40000";
    const STRANGER: &str = "127.0.0.1:40001";

    fn addr(a: &str) -> SocketAddr {
        a.parse().unwrap()
    }

    fn ms(n: u64) -> Duration {
        Duration::from_millis(n)
    }

    /// A link serving `AP`, fed frames 1..=n at 2.5 ms steps; returns it and the time.
    fn serving(n: u32) -> (Lockstep, Duration) {
        let mut l = Lockstep::new(4);
        let mut t = Duration::ZERO;
        for c in 1..=n {
            assert!(matches!(
                l.on_datagram(&frame(c, 1500), addr(AP), t),
                Decision::Step(_)
            ));
            t += Duration::from_micros(2500);
        }
        (l, t)
    }

    #[test]
    fn lockstep_steps_new_frames_resends_duplicates_and_resets_on_restart() {
        let mut l = Lockstep::new(4);
        let ap = addr(AP);
        let t = Duration::ZERO;
        assert!(matches!(
            l.on_datagram(&frame(1, 1000), ap, t),
            Decision::Step(_)
        ));
        assert!(matches!(
            l.on_datagram(&frame(2, 1000), ap, t),
            Decision::Step(_)
        ));
        assert_eq!(l.on_datagram(&frame(2, 1000), ap, t), Decision::Resend);
        assert!(matches!(
            l.on_datagram(&frame(5, 1000), ap, t),
            Decision::Step(_)
        ));
        assert!(matches!(
            l.on_datagram(&frame(1, 1000), ap, t),
            Decision::Reset(_)
        ));
        assert!(matches!(
            l.on_datagram(&frame(2, 1000), ap, t),
            Decision::Step(_)
        ));
        assert!(matches!(
            l.on_datagram(&frame(0, 1000), ap, t),
            Decision::Reset(_)
        ));
        let s = l.stats();
        assert_eq!((s.stepped, s.duplicates, s.resets, s.skipped), (6, 1, 2, 2));
    }

    #[test]
    fn bad_datagrams_are_counted_by_kind_and_do_not_advance_the_counter() {
        let mut l = Lockstep::new(4);
        let (ap, t) = (addr(AP), Duration::ZERO);
        assert!(matches!(
            l.on_datagram(&frame(1, 1000), ap, t),
            Decision::Step(_)
        ));
        assert_eq!(l.on_datagram(&[1, 2, 3], ap, t), Decision::Reject("short"));
        assert_eq!(
            l.on_datagram(&[0; 100], ap, t),
            Decision::Reject("oversize")
        );
        assert_eq!(
            l.on_datagram(&[7; 40], ap, t),
            Decision::Reject("bad_magic")
        );
        assert_eq!(
            l.on_datagram(&frame(2, 3000), ap, t),
            Decision::Reject("pwm_out_of_range")
        );
        assert_eq!(
            l.on_datagram(&frame(2, 3000), ap, t),
            Decision::Reject("pwm_out_of_range")
        );
        assert!(
            matches!(l.on_datagram(&frame(2, 0), ap, t), Decision::Step(_)),
            "0 = off is fine"
        );
        let r = &l.stats().rejected;
        assert_eq!(r["short"], 1);
        assert_eq!(r["pwm_out_of_range"], 2);
        assert_eq!(l.stats().stepped, 2);
    }

    #[test]
    fn seen_servo_packet_from_a_stranger_does_not_reset_the_plant_in_flight() {
        // Seen: `<HHI` 18458, 400, 1 plus 16 × 1500 from any sender put the flying vehicle
        // back on the ground; frame_count 2³² − 1 with motors at 0 did the same.
        let (mut l, t) = serving(4000);
        let stranger = addr(STRANGER);
        for p in [
            packet(400, 1, 1500),
            packet(400, u32::MAX, 0),
            packet(400, 4001, 1500),
            packet(400, 4000, 1500),
        ] {
            assert_eq!(
                l.on_datagram(&p, stranger, t),
                Decision::Reject("foreign_peer")
            );
        }
        assert!(matches!(
            l.on_datagram(&frame(4001, 1500), addr(AP), t),
            Decision::Step(_)
        ));
        let s = l.stats();
        assert_eq!((s.resets, s.rejected["foreign_peer"]), (0, 4));
        assert_eq!(l.peer(), Some(addr(AP)));
    }

    #[test]
    fn a_restarted_autopilot_on_a_new_port_takes_over_after_silence_starting_fresh() {
        let (mut l, t) = serving(400);
        let restarted = addr(STRANGER);
        // Not fresh, or not yet silent long enough: refused.
        let later = t + TAKEOVER_SILENCE;
        assert_eq!(
            l.on_datagram(&frame(7, 1000), restarted, later),
            Decision::Reject("foreign_peer")
        );
        assert_eq!(
            l.on_datagram(&frame(1, 1000), restarted, t + ms(500)),
            Decision::Reject("foreign_peer")
        );
        assert!(matches!(
            l.on_datagram(&frame(1, 1000), restarted, later),
            Decision::Reset(_)
        ));
        assert_eq!(l.peer(), Some(restarted));
        // The old one is now the stranger.
        assert_eq!(
            l.on_datagram(&frame(401, 1500), addr(AP), later),
            Decision::Reject("foreign_peer")
        );
        assert!(matches!(
            l.on_datagram(&frame(2, 1000), restarted, later),
            Decision::Step(_)
        ));
    }

    #[test]
    fn seen_frame_count_jump_and_going_back_do_not_reset_the_plant() {
        // Seen: frame_count 2³² − 1, then the real counter "went back" and reset the vehicle.
        let (mut l, t) = serving(100);
        let ap = addr(AP);
        assert_eq!(
            l.on_datagram(&packet(400, u32::MAX, 0), ap, t),
            Decision::Reject("frame_count_jump")
        );
        assert!(matches!(
            l.on_datagram(&frame(101, 1500), ap, t),
            Decision::Step(_)
        ));
        assert_eq!(
            l.on_datagram(&frame(50, 1500), ap, t),
            Decision::Reject("frame_count_back")
        );
        assert!(matches!(
            l.on_datagram(&frame(101 + MAX_FRAME_JUMP, 1500), ap, t),
            Decision::Step(_)
        ));
        assert_eq!(l.stats().resets, 0);
    }

    #[test]
    fn seen_frame_rate_1_is_refused_not_stepped_a_whole_second() {
        let (mut l, t) = serving(10);
        let ap = addr(AP);
        for rate in [1, 49, 10_001, u16::MAX] {
            assert_eq!(
                l.on_datagram(&packet(rate, 11, 0), ap, t),
                Decision::Reject("frame_rate_out_of_range"),
                "{rate} Hz"
            );
        }
        for rate in [50, 400, 10_000] {
            assert!(matches!(
                l.on_datagram(&packet(rate, 11 + u32::from(rate), 1500), ap, t),
                Decision::Step(_)
            ));
        }
    }

    #[test]
    fn speed_parses_like_the_cli_says() {
        assert_eq!("max".parse::<Speed>(), Ok(Speed::Max));
        assert_eq!("1".parse::<Speed>(), Ok(Speed::Factor(1.0)));
        assert_eq!("2.5".parse::<Speed>(), Ok(Speed::Factor(2.5)));
        assert!("0".parse::<Speed>().is_err());
        assert!("fast".parse::<Speed>().is_err());
    }
}
