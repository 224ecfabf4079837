//! `sitl serve`: the plant behind ArduPilot's JSON SITL link on UDP (DESIGN §4).
//!
//! [`Lockstep`] is the sans-I/O decision for each datagram (step, resend, reset, reject);
//! [`serve`] is the shell around it: a blocking UDP socket, wall-clock pacing for `--speed`,
//! and a stop flag for SIGINT/SIGTERM.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::net::{SocketAddr, UdpSocket};
use std::str::FromStr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use physics_link::ServoPacket;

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

/// What to do with one datagram.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// A new frame: step the plant `1 / frame_rate` and reply.
    Step(ServoPacket),
    /// The counter went back: the autopilot restarted. Reset the plant, then step and reply.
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
    /// Autopilot restarts (counter went back).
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

/// Lockstep bookkeeping for one physics link.
#[derive(Debug, Default)]
pub struct Lockstep {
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

    /// Classifies one datagram and updates the counters.
    pub fn on_datagram(&mut self, bytes: &[u8]) -> Decision {
        let packet = match ServoPacket::decode(bytes) {
            Ok(p) => p,
            Err(e) => return self.reject(e.kind(), &e.to_string()),
        };
        if let Some(&bad) = packet.pwm[..self.motor_channels]
            .iter()
            .find(|&&p| p != 0 && !MOTOR_PWM_RANGE.contains(&p))
        {
            return self.reject(
                "pwm_out_of_range",
                &format!("motor PWM {bad} µs outside 500..=2500 (or 0 for off)"),
            );
        }
        let decision = match self.last_frame {
            Some(last) if packet.frame_count == last => {
                self.stats.duplicates += 1;
                return Decision::Resend;
            }
            Some(last) if packet.frame_count < last => {
                self.stats.resets += 1;
                Decision::Reset(packet)
            }
            Some(last) => {
                self.stats.skipped += u64::from(packet.frame_count - last - 1);
                Decision::Step(packet)
            }
            None => Decision::Step(packet),
        };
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

/// Serves `plant` on `socket` until `stop` is set; returns the link counters.
pub fn serve(
    plant: &mut Plant,
    socket: &UdpSocket,
    speed: Speed,
    stop: &AtomicBool,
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
    while !stop.load(Ordering::Relaxed) {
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
        let packet = match link.on_datagram(&buf[..n]) {
            Decision::Reject(_) => continue,
            Decision::Resend if have_reply => None,
            Decision::Resend => continue,
            Decision::Reset(p) => {
                tracing::info!(
                    "frame counter went back: autopilot restarted, resetting the vehicle"
                );
                plant.reset();
                pacer.restart();
                Some(p)
            }
            Decision::Step(p) => Some(p),
        };
        if let Some(p) = packet {
            let pwm: [f64; 16] = std::array::from_fn(|i| f64::from(p.pwm[i]));
            plant.step(&pwm, 1.0 / f64::from(p.frame_rate));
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

    #[test]
    fn lockstep_steps_new_frames_resends_duplicates_and_resets_on_restart() {
        let mut l = Lockstep::new(4);
        assert!(matches!(l.on_datagram(&frame(1, 1000)), Decision::Step(_)));
        assert!(matches!(l.on_datagram(&frame(2, 1000)), Decision::Step(_)));
        assert_eq!(l.on_datagram(&frame(2, 1000)), Decision::Resend);
        assert!(matches!(l.on_datagram(&frame(5, 1000)), Decision::Step(_)));
        assert!(matches!(l.on_datagram(&frame(0, 1000)), Decision::Reset(_)));
        let s = l.stats();
        assert_eq!((s.stepped, s.duplicates, s.resets, s.skipped), (4, 1, 1, 2));
    }

    #[test]
    fn bad_datagrams_are_counted_by_kind_and_do_not_advance_the_counter() {
        let mut l = Lockstep::new(4);
        assert!(matches!(l.on_datagram(&frame(1, 1000)), Decision::Step(_)));
        assert_eq!(l.on_datagram(&[1, 2, 3]), Decision::Reject("short"));
        assert_eq!(l.on_datagram(&[0; 100]), Decision::Reject("oversize"));
        assert_eq!(l.on_datagram(&[7; 40]), Decision::Reject("bad_magic"));
        assert_eq!(
            l.on_datagram(&frame(2, 3000)),
            Decision::Reject("pwm_out_of_range")
        );
        assert_eq!(
            l.on_datagram(&frame(2, 3000)),
            Decision::Reject("pwm_out_of_range")
        );
        assert!(
            matches!(l.on_datagram(&frame(2, 0)), Decision::Step(_)),
            "0 = off is fine"
        );
        let r = &l.stats().rejected;
        assert_eq!(r["short"], 1);
        assert_eq!(r["pwm_out_of_range"], 2);
        assert_eq!(l.stats().stepped, 2);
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
