//! The physics link as a [`Board`]: the vehicle's hardware is a `sitl serve` plant behind
//! ArduPilot's JSON SITL protocol, in lockstep. A connected UDP socket (the kernel drops
//! anyone else's datagrams), each reply checked once by [`ReplyChecker`], the same frame
//! resent on silence, bad data warned once per kind in the log and complained of to the GCS
//! (the loop rate-limits that), and the counts for the exit line.

use autopilot_core::board::{Board, Reading, Sample};
use autopilot_core::{Micros, MotorOutputs, plant_inputs};
use physics_link::{Fault, PACKET_LEN_32, ReplyChecker, ServoPacket, StateReply, Verdict};
use std::collections::BTreeSet;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

/// The plant as the vehicle's hardware.
pub struct PhysicsLink {
    sim: UdpSocket,
    sim_addr: SocketAddr,
    rate: u16,
    checker: ReplyChecker,
    timeout: Duration,
    /// The frame the next read sends: a new one after each write, the same one after silence.
    frame_count: u32,
    pwm: [u16; 4],
    buf: Vec<u8>,
    packet: [u8; PACKET_LEN_32],
    silent: bool,
    undecodable: u64,
    warned: BTreeSet<Fault>,
    complaint: Option<String>,
    origin: Instant,
    /// The last sample's `rc` key (None: the plant has no transmitter on), for a board that
    /// puts the transmitter on its own receiver's wire (hardware-level SITL).
    rc: Option<physics_link::Rc>,
}

impl PhysicsLink {
    /// The link on `sim`, a socket connected to the plant at `sim_addr` with its read timeout
    /// set (the wait before a resend), at `rate` Hz.
    pub fn new(sim: UdpSocket, sim_addr: SocketAddr, rate: u16) -> std::io::Result<PhysicsLink> {
        let timeout = sim.read_timeout()?.unwrap_or(Duration::from_millis(50));
        Ok(PhysicsLink {
            sim,
            sim_addr,
            rate,
            checker: ReplyChecker::new(rate),
            timeout,
            frame_count: 1,
            pwm: [0; 4],
            buf: vec![0u8; 65536],
            packet: [0u8; PACKET_LEN_32],
            silent: false,
            undecodable: 0,
            warned: BTreeSet::new(),
            complaint: None,
            origin: Instant::now(),
            rc: None,
        })
    }

    /// The plant's transmitter as of the last sample (None: none switched on).
    pub fn rc(&self) -> Option<&physics_link::Rc> {
        self.rc.as_ref()
    }

    /// For the exit line: "N undecodable and M stale state replies, bad plant data: ...".
    pub fn summary(&self) -> String {
        let bad: Vec<String> = self
            .checker
            .counts()
            .map(|(f, n)| format!("{n} {}", f.kind()))
            .collect();
        format!(
            "{} undecodable and {} stale state replies, bad plant data: {}",
            self.undecodable,
            self.checker.stale(),
            if bad.is_empty() {
                "none".to_owned()
            } else {
                bad.join(", ")
            }
        )
    }

    /// Bad fields or a bad sample: warned once per kind, complained of to the GCS.
    fn note(&mut self, faults: &[Fault]) {
        let Some(&first) = faults.first() else {
            return;
        };
        for f in faults {
            if self.warned.insert(*f) {
                tracing::warn!(
                    "plant sent a bad `{}` (not used); further ones are counted",
                    f.kind()
                );
            }
        }
        let what = if first.drops_sample() {
            "sample dropped"
        } else {
            "field dropped"
        };
        self.complaint = Some(format!("Bad plant data: {}, {what}", first.kind()));
    }
}

impl Board for PhysicsLink {
    type Error = std::io::Error;

    fn monotonic(&mut self) -> Micros {
        Micros(self.origin.elapsed().as_micros() as u64)
    }

    /// Sends the frame (new after a write, the same after silence: the plant answers a repeat
    /// with its last state) and waits for the plant's answer.
    fn read(&mut self) -> std::io::Result<Reading> {
        let n = ServoPacket::new(self.rate, self.frame_count, &self.pwm).encode(&mut self.packet);
        if let Err(e) = self.sim.send(&self.packet[..n]) {
            tracing::debug!("physics link send: {e}");
        }
        let awaited = await_reply(
            &self.sim,
            self.sim_addr,
            &mut self.buf,
            &mut self.checker,
            self.timeout,
            self.silent,
            &mut self.undecodable,
        );
        Ok(match awaited {
            Awaited::Sample(r, faults) => {
                if std::mem::take(&mut self.silent) {
                    tracing::info!("physics link back");
                }
                self.note(&faults);
                let (sensors, power) = plant_inputs::from_reply(&r);
                let pilot = plant_inputs::rc_input(&r);
                self.rc = r.rc;
                Reading::Sample(Sample {
                    time: Micros((r.timestamp * 1e6).round().max(0.0) as u64),
                    sensors,
                    power,
                    pilot,
                })
            }
            Awaited::Lost(faults) => {
                // The plant stepped for this frame but its state is not usable.
                self.silent = false;
                self.note(&faults);
                Reading::Lost
            }
            Awaited::Silent => {
                if !self.silent {
                    self.silent = true;
                    tracing::warn!("physics link silent; resending frame {}", self.frame_count);
                }
                Reading::Silent
            }
        })
    }

    fn write_motors(&mut self, out: &MotorOutputs) -> std::io::Result<()> {
        // Sent with the next read: the lockstep frame carries them.
        self.pwm = out.pwm_us.map(|p| p.round().clamp(0.0, 65535.0) as u16);
        self.frame_count = self.frame_count.wrapping_add(1).max(1);
        Ok(())
    }

    /// Nothing goes on the wire: the plant steps only on a frame, so with no further frame it
    /// holds still; a zero frame would step it once more after the vehicle is gone. A read
    /// after this would send no pulse.
    fn motors_off(&mut self) -> std::io::Result<()> {
        self.pwm = [0; 4];
        Ok(())
    }

    fn source(&self) -> String {
        self.sim_addr.to_string()
    }

    fn take_complaint(&mut self) -> Option<String> {
        self.complaint.take()
    }
}

/// What one wait for the plant's answer to a frame gave.
// One at a time, moved straight out: boxing the sample would only add an allocation per frame.
#[allow(clippy::large_enum_variant)]
enum Awaited {
    /// A valid, fresh reply (bad optional fields dropped: listed).
    Sample(StateReply, Vec<Fault>),
    /// The plant's answer to this frame, but not usable: a lost sample.
    Lost(Vec<Fault>),
    /// No fresh reply within the timeout: resend the frame.
    Silent,
}

/// Waits up to `timeout` for the plant's answer to the frame just sent. Anything that is not a
/// valid, fresh reply (undecodable, a stale duplicate answer to a resent frame, a time behind
/// the last sample) is counted and skipped, and the wait goes on for the rest of the timeout:
/// only silence makes the loop resend. The socket is connected to the plant, so the kernel
/// already dropped datagrams from anyone else.
fn await_reply(
    sim: &UdpSocket,
    plant: SocketAddr,
    buf: &mut [u8],
    checker: &mut ReplyChecker,
    timeout: Duration,
    after_silence: bool,
    undecodable: &mut u64,
) -> Awaited {
    let deadline = Instant::now() + timeout;
    let mut shortened = false;
    let awaited = loop {
        let got = match physics_link::socket::recv_from(sim, buf, physics_link::socket::POLL_WINDOW)
        {
            Ok((len, from)) if from == plant => match StateReply::decode(&buf[..len]) {
                Ok(r) => match checker.check(r, after_silence) {
                    Verdict::Sample(r, f) => Some(Awaited::Sample(r, f)),
                    // An old answer, not the one to this frame: wait on.
                    Verdict::Stale => None,
                    Verdict::Dropped(f) if f[0] == Fault::TimeBack => None,
                    Verdict::Dropped(f) => Some(Awaited::Lost(f)),
                },
                Err(e) => {
                    *undecodable += 1;
                    tracing::debug!("undecodable state reply ({undecodable} so far): {e}");
                    None
                }
            },
            // Not possible on a connected socket; kept so that it stays harmless.
            Ok(_) => None,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) =>
            {
                Some(Awaited::Silent)
            }
            Err(e) => {
                // ICMP port unreachable while the plant is down: wait as for a timeout.
                tracing::debug!("physics link: {e}");
                std::thread::sleep(Duration::from_millis(20));
                Some(Awaited::Silent)
            }
        };
        if let Some(a) = got {
            break a;
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break Awaited::Silent;
        }
        let _ = sim.set_read_timeout(Some(left));
        shortened = true;
    };
    if shortened {
        let _ = sim.set_read_timeout(Some(timeout));
    }
    awaited
}

#[cfg(test)]
mod tests {
    use super::*;

    fn reply(t: f64) -> Vec<u8> {
        let mut out = Vec::new();
        StateReply {
            timestamp: t,
            imu: physics_link::Imu {
                gyro: Some([0.0; 3]),
                accel_body: Some([0.0, 0.0, -9.81]),
            },
            position: [0.0; 3],
            velocity: [0.0; 3],
            quaternion: [1.0, 0.0, 0.0, 0.0],
            velocity_wind: None,
            airspeed: None,
            battery: None,
            motor: None,
            mag: None,
            baro: None,
            gps: None,
            rc: None,
        }
        .encode_into(&mut out);
        out
    }

    /// (client connected to the plant as the shell connects it, with its read timeout; plant).
    fn sockets(timeout_ms: u64) -> (UdpSocket, UdpSocket) {
        let plant = UdpSocket::bind("127.0.0.1:0").unwrap();
        let client = UdpSocket::bind("127.0.0.1:0").unwrap();
        client.connect(plant.local_addr().unwrap()).unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(timeout_ms)))
            .unwrap();
        (client, plant)
    }

    /// (client, plant, checker that took a sample at 1 s).
    fn link() -> (UdpSocket, UdpSocket, ReplyChecker) {
        let (client, plant) = sockets(300);
        let mut checker = ReplyChecker::new(400);
        assert!(matches!(
            checker.check(StateReply::decode(&reply(1.0)).unwrap(), false),
            Verdict::Sample(..)
        ));
        (client, plant, checker)
    }

    fn wait(
        client: &UdpSocket,
        plant: &UdpSocket,
        checker: &mut ReplyChecker,
    ) -> (Awaited, Duration) {
        let mut buf = vec![0u8; 65536];
        let mut undecodable = 0;
        let t0 = Instant::now();
        let a = await_reply(
            client,
            plant.local_addr().unwrap(),
            &mut buf,
            checker,
            Duration::from_millis(300),
            false,
            &mut undecodable,
        );
        (a, t0.elapsed())
    }

    #[test]
    fn junk_stale_and_strangers_do_not_end_the_wait_the_fresh_reply_does() {
        // Seen: each foreign datagram made the loop resend and stay a frame behind for good.
        let (client, plant, mut checker) = link();
        let to = client.local_addr().unwrap();
        let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
        stranger.send_to(&reply(1.0025), to).unwrap();
        stranger.send_to(b"junk", to).unwrap();
        plant.send_to(b"not json", to).unwrap();
        plant.send_to(&reply(1.0), to).unwrap(); // the duplicate answer to a resent frame
        plant.send_to(&reply(0.5), to).unwrap(); // older still
        plant.send_to(&reply(1.0025), to).unwrap();
        let (a, _) = wait(&client, &plant, &mut checker);
        assert!(matches!(a, Awaited::Sample(ref r, _) if r.timestamp == 1.0025));
        assert_eq!(checker.stale(), 1);
    }

    #[test]
    fn only_silence_for_the_whole_timeout_means_resend() {
        let (client, plant, mut checker) = link();
        let to = client.local_addr().unwrap();
        plant.send_to(b"junk", to).unwrap();
        let (a, waited) = wait(&client, &plant, &mut checker);
        assert!(matches!(a, Awaited::Silent));
        assert!(waited >= Duration::from_millis(290), "waited {waited:?}");
        assert_eq!(
            client.read_timeout().unwrap(),
            Some(Duration::from_millis(300))
        );
    }

    #[test]
    fn seen_bad_replies_from_the_plant_are_lost_samples_not_truth() {
        let (client, plant, mut checker) = link();
        let to = client.local_addr().unwrap();
        let mut zero_q = StateReply::decode(&reply(1.0025)).unwrap();
        zero_q.quaternion = [0.0; 4];
        let mut bytes = Vec::new();
        zero_q.encode_into(&mut bytes);
        plant.send_to(&bytes, to).unwrap();
        let (a, _) = wait(&client, &plant, &mut checker);
        assert!(matches!(a, Awaited::Lost(ref f) if f == &[Fault::Quaternion]));
        plant.send_to(&reply(1e300), to).unwrap();
        let (a, _) = wait(&client, &plant, &mut checker);
        assert!(matches!(a, Awaited::Lost(ref f) if f == &[Fault::Timestamp]));
        plant.send_to(&reply(1.0075), to).unwrap();
        let (a, _) = wait(&client, &plant, &mut checker);
        assert!(matches!(a, Awaited::Sample(ref r, _) if r.timestamp == 1.0075));
    }

    #[test]
    fn the_plants_transmitter_is_the_samples_receiver_frame_or_its_loss() {
        let (client, plant) = sockets(300);
        let mut board = PhysicsLink::new(client, plant.local_addr().unwrap(), 400).unwrap();
        let mut frame = [0u8; PACKET_LEN_32];
        let mut t = 1.0;
        let mut read = |rc: Option<physics_link::Rc>| {
            let mut r = StateReply::decode(&reply(t)).unwrap();
            r.rc = rc;
            let mut out = Vec::new();
            r.encode_into(&mut out);
            t += 0.0025;
            let to = board.sim.local_addr().unwrap();
            let plant = plant.try_clone().unwrap();
            let answer = std::thread::spawn(move || {
                let (_, from) = plant.recv_from(&mut frame).unwrap();
                assert_eq!(from, to);
                plant.send_to(&out, to).unwrap();
            });
            let got = board.read().unwrap();
            answer.join().unwrap();
            board
                .write_motors(&MotorOutputs {
                    pwm_us: [1000.0; 4],
                })
                .unwrap();
            let Reading::Sample(s) = got else {
                panic!("a sample: {got:?}")
            };
            (s.pilot, board.rc().cloned())
        };
        let up = physics_link::Rc {
            link: physics_link::RcLink::Up,
            channels: vec![1100, 1900, 1000, 1500],
        };
        let (pilot, rc) = read(Some(up.clone()));
        let Some(autopilot_core::board::RcInput::Channels(us)) = pilot else {
            panic!("{pilot:?}")
        };
        assert_eq!(&us[..5], &[1100, 1900, 1000, 1500, 0]);
        assert_eq!(rc, Some(up));
        let failsafe = physics_link::Rc {
            link: physics_link::RcLink::Failsafe,
            channels: vec![],
        };
        assert_eq!(
            read(Some(failsafe)).0,
            Some(autopilot_core::board::RcInput::Lost)
        );
        let silent = physics_link::Rc {
            link: physics_link::RcLink::Silent,
            channels: vec![],
        };
        assert_eq!(read(Some(silent)).0, None);
        assert_eq!(read(None), (None, None), "no transmitter switched on");
    }

    #[test]
    fn the_board_resends_the_same_frame_on_silence_and_the_next_one_after_a_write() {
        let (client, plant) = sockets(30);
        let mut board = PhysicsLink::new(client, plant.local_addr().unwrap(), 400).unwrap();
        let mut frame = [0u8; PACKET_LEN_32];
        let mut got = |plant: &UdpSocket| {
            let (n, _) = plant.recv_from(&mut frame).unwrap();
            let p = ServoPacket::decode(&frame[..n]).unwrap();
            (p.frame_count, [p.pwm[0], p.pwm[1], p.pwm[2], p.pwm[3]])
        };
        // Nobody answers: silent, and the same frame goes again.
        assert_eq!(board.read().unwrap(), Reading::Silent);
        assert_eq!(got(&plant), (1, [0; 4]));
        assert_eq!(board.read().unwrap(), Reading::Silent);
        assert_eq!(got(&plant), (1, [0; 4]));
        // The plant answers the resend at 1 s: a sample at the plant's time, in µs.
        plant
            .send_to(&reply(1.0), board.sim.local_addr().unwrap())
            .unwrap();
        let Reading::Sample(s) = board.read().unwrap() else {
            panic!("a sample")
        };
        assert_eq!(got(&plant), (1, [0; 4]));
        assert_eq!(s.time, Micros(1_000_000));
        assert_eq!(s.pilot, None);
        assert_eq!(board.rc(), None);
        // A write makes the next frame, carrying the outputs, rounded.
        board
            .write_motors(&MotorOutputs {
                pwm_us: [1071.4, 1071.6, 1000.0, 2000.0],
            })
            .unwrap();
        assert_eq!(board.read().unwrap(), Reading::Silent);
        assert_eq!(got(&plant), (2, [1071, 1072, 1000, 2000]));
        assert_eq!(board.source(), plant.local_addr().unwrap().to_string());
        assert!(
            board.summary().contains("0 undecodable and 0 stale"),
            "{}",
            board.summary()
        );
    }
}
