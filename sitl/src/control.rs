//! The plant's control port: what a person at the vehicle does that is not flying it — holding
//! the frame in the six positions of an accelerometer calibration or turning it for the compass
//! (`hand`), and the pilot's transmitter (`rc`). One text line per UDP datagram on
//! 127.0.0.1:9003 + 10·N, answered with `ok`, `error: …` or, for `state`, one JSON line;
//! `sitl ctl` sends them (docs/sitl.md).
//!
//! [`parse`] is the grammar (every word checked, errors say what was expected); [`Control`] is
//! what [`crate::Plant::control`] applies at the next frame boundary; [`ControlPort`] is the
//! shell: a thread that reads the socket and hands each command to the serve loop over a
//! channel, so the loop pays no system call for it.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

/// RC channels the simulated transmitter sends (SBUS's 16).
pub const RC_CHANNELS: usize = 16;

/// What a transmitter may be told to send per channel, µs (0: not sent). Wider than any
/// receiver's range, so the autopilot's own range check can be tried.
pub const RC_US_RANGE: std::ops::RangeInclusive<u16> = 0..=3000;

/// The sticks a pilot holds before arming: centred, throttle low (channel 3 at 1000 µs).
pub const RC_DEFAULT: [u16; RC_CHANNELS] = {
    let mut ch = [1500u16; RC_CHANNELS];
    ch[2] = 1000;
    ch
};

/// One of the six positions of ArduPilot's accelerometer calibration (ACCELCAL_VEHICLE_POS
/// 1..=6), the heading kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pose {
    /// Level, upright.
    Level,
    /// On its left side (rolled −90°).
    Left,
    /// On its right side (rolled +90°).
    Right,
    /// Nose pointing at the ground (pitched −90°).
    NoseDown,
    /// Nose pointing at the sky (pitched +90°).
    NoseUp,
    /// Upside down (rolled 180°).
    Back,
}

impl Pose {
    /// The grammar's words, in ACCELCAL_VEHICLE_POS order.
    pub const WORDS: [(&'static str, Pose); 6] = [
        ("level", Pose::Level),
        ("left", Pose::Left),
        ("right", Pose::Right),
        ("nose-down", Pose::NoseDown),
        ("nose-up", Pose::NoseUp),
        ("back", Pose::Back),
    ];

    /// Roll and pitch of the pose, degrees.
    pub fn roll_pitch_deg(self) -> (f64, f64) {
        match self {
            Pose::Level => (0.0, 0.0),
            Pose::Left => (-90.0, 0.0),
            Pose::Right => (90.0, 0.0),
            Pose::NoseDown => (0.0, -90.0),
            Pose::NoseUp => (0.0, 90.0),
            Pose::Back => (180.0, 0.0),
        }
    }
}

/// How the hand holds the frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Hand {
    /// Still, in one of the calibration positions (heading kept).
    Pose(Pose),
    /// Still, at roll, pitch, yaw, degrees.
    Attitude([f64; 3]),
    /// Turning at these body rates, deg/s, from wherever it is.
    Spin([f64; 3]),
}

/// What the simulated transmitter and receiver send.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RcTx {
    /// Frames with these channels, µs (0: not sent).
    Channels([u16; RC_CHANNELS]),
    /// The receiver's own failsafe (SBUS's flag; CRSF goes silent).
    Failsafe,
    /// No frames at all (a receiver unplugged).
    Silent,
}

impl Default for RcTx {
    fn default() -> Self {
        RcTx::Channels(RC_DEFAULT)
    }
}

/// One command of the control port.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Control {
    /// Take hold of the frame (motors keep spinning as commanded; the body goes where held).
    Hold(Hand),
    /// Let go: the frame falls on its legs and comes to rest level.
    Release,
    /// The transmitter's next frames.
    Rc(RcTx),
    /// Report the plant's state (a JSON line).
    State,
}

/// The control port's grammar, for errors and `sitl ctl --help`.
pub const GRAMMAR: &str = "hand level|left|right|nose-down|nose-up|back, \
hand attitude ROLL PITCH YAW (deg), hand spin P Q R (deg/s), hand off, \
rc US [US ...] (1-16 channels, µs, 0 not sent), rc failsafe, rc silent, rc default, state";

/// One command line. Errors say what was expected.
pub fn parse(line: &str) -> Result<Control, String> {
    let words: Vec<&str> = line.split_whitespace().collect();
    let numbers = |args: &[&str], n: usize, what: &str| -> Result<[f64; 3], String> {
        let v: Vec<f64> = args
            .iter()
            .map(|a| a.parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(|| format!("{what}: numbers expected, found `{}`", args.join(" ")))?;
        if v.len() != n {
            return Err(format!("{what}: {n} numbers expected, found {}", v.len()));
        }
        Ok([v[0], v[1], v[2]])
    };
    match words.as_slice() {
        ["hand", "off"] => Ok(Control::Release),
        ["hand", "attitude", rest @ ..] => {
            let a = numbers(rest, 3, "hand attitude ROLL PITCH YAW")?;
            if a.iter().any(|x| x.abs() > 360.0) {
                return Err("hand attitude: angles within ±360°".into());
            }
            Ok(Control::Hold(Hand::Attitude(a)))
        }
        ["hand", "spin", rest @ ..] => {
            let r = numbers(rest, 3, "hand spin P Q R")?;
            if r.iter().any(|x| x.abs() > 720.0) {
                return Err("hand spin: rates within ±720 °/s (a hand, not a motor)".into());
            }
            Ok(Control::Hold(Hand::Spin(r)))
        }
        ["hand", pose] => Pose::WORDS
            .iter()
            .find(|(w, _)| w == pose)
            .map(|&(_, p)| Control::Hold(Hand::Pose(p)))
            .ok_or_else(|| format!("hand: unknown position `{pose}` (expected {GRAMMAR})")),
        ["rc", "failsafe"] => Ok(Control::Rc(RcTx::Failsafe)),
        ["rc", "silent"] => Ok(Control::Rc(RcTx::Silent)),
        ["rc", "default"] => Ok(Control::Rc(RcTx::default())),
        ["rc", values @ ..] if !values.is_empty() && values.len() <= RC_CHANNELS => {
            let mut ch = [0u16; RC_CHANNELS];
            for (c, v) in ch.iter_mut().zip(values) {
                *c = v
                    .parse::<u16>()
                    .ok()
                    .filter(|us| RC_US_RANGE.contains(us))
                    .ok_or_else(|| format!("rc: `{v}` is not a pulse of 0..=3000 µs"))?;
            }
            Ok(Control::Rc(RcTx::Channels(ch)))
        }
        ["state"] => Ok(Control::State),
        _ => Err(format!("unknown command `{line}` (expected {GRAMMAR})")),
    }
}

/// A command from the port and where its answer goes.
pub struct Request {
    /// The command.
    pub control: Control,
    /// The serve loop's answer (`ok`, `error: …`, a JSON line).
    pub reply: mpsc::SyncSender<String>,
}

/// The longest a command line may be, bytes (a datagram past it is refused).
const MAX_LINE: usize = 512;

/// How long the port waits for the serve loop's answer (it answers at its next frame, or
/// within its 100 ms idle wake-up without an autopilot).
const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

/// The control port's reader thread.
pub struct ControlPort {
    /// Commands for the serve loop, one per datagram that parsed.
    pub requests: mpsc::Receiver<Request>,
    thread: std::thread::JoinHandle<()>,
}

impl ControlPort {
    /// Reads `socket` (bound to loopback) until `stop` is set; each command that parses is
    /// handed over `requests`, each that does not is answered with its error at once.
    pub fn spawn(socket: UdpSocket, stop: std::sync::Arc<AtomicBool>) -> std::io::Result<Self> {
        socket.set_read_timeout(Some(Duration::from_millis(100)))?;
        // Bounded: a flood waits in the socket's buffer (and is dropped there), not in memory.
        let (tx, requests) = mpsc::sync_channel(16);
        let thread = std::thread::Builder::new()
            .name("plant-control".into())
            .spawn(move || read_loop(&socket, &tx, &stop))?;
        Ok(ControlPort { requests, thread })
    }

    /// Waits for the reader thread (after `stop` was set).
    pub fn join(self) {
        let _ = self.thread.join();
    }
}

fn read_loop(socket: &UdpSocket, tx: &mpsc::SyncSender<Request>, stop: &AtomicBool) {
    let mut buf = [0u8; MAX_LINE + 1];
    while !stop.load(Ordering::Relaxed) {
        let (n, from) = match socket.recv_from(&mut buf) {
            Ok(x) => x,
            Err(_) => continue,
        };
        let answer = match std::str::from_utf8(&buf[..n]) {
            _ if n > MAX_LINE => format!("error: a command is at most {MAX_LINE} bytes"),
            Ok(line) => match parse(line.trim()) {
                Ok(control) => ask(tx, control),
                Err(e) => format!("error: {e}"),
            },
            Err(_) => "error: a command is UTF-8 text".into(),
        };
        answer_to(socket, &answer, from);
    }
}

fn ask(tx: &mpsc::SyncSender<Request>, control: Control) -> String {
    let (reply, answer) = mpsc::sync_channel(1);
    if tx.send(Request { control, reply }).is_err() {
        return "error: the plant stopped".into();
    }
    answer
        .recv_timeout(ANSWER_TIMEOUT)
        .unwrap_or_else(|_| "error: the plant did not answer".into())
}

fn answer_to(socket: &UdpSocket, answer: &str, to: SocketAddr) {
    // A sender that went away is not the plant's problem.
    let _ = socket.send_to(answer.as_bytes(), to);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_word_of_the_grammar_parses() {
        assert_eq!(
            parse("hand nose-down"),
            Ok(Control::Hold(Hand::Pose(Pose::NoseDown)))
        );
        assert_eq!(
            parse("hand attitude 10 -5 90"),
            Ok(Control::Hold(Hand::Attitude([10.0, -5.0, 90.0])))
        );
        assert_eq!(
            parse(" hand spin 0 0 45 "),
            Ok(Control::Hold(Hand::Spin([0.0, 0.0, 45.0])))
        );
        assert_eq!(parse("hand off"), Ok(Control::Release));
        let Ok(Control::Rc(RcTx::Channels(ch))) = parse("rc 1500 1500 1100 1900 1165") else {
            panic!()
        };
        assert_eq!(ch[..6], [1500, 1500, 1100, 1900, 1165, 0]);
        assert_eq!(parse("rc failsafe"), Ok(Control::Rc(RcTx::Failsafe)));
        assert_eq!(parse("rc silent"), Ok(Control::Rc(RcTx::Silent)));
        assert_eq!(parse("rc default"), Ok(Control::Rc(RcTx::default())));
        assert_eq!(parse("state"), Ok(Control::State));
    }

    #[test]
    fn bad_lines_say_what_was_expected() {
        for (line, says) in [
            ("hand sideways", "unknown position `sideways`"),
            ("hand attitude 1 2", "3 numbers expected, found 2"),
            ("hand attitude 1 2 NaN", "numbers expected"),
            ("hand attitude 1 2 400", "within ±360°"),
            ("hand spin 0 0 5000", "within ±720"),
            ("rc 1500 70000", "`70000` is not a pulse"),
            ("rc 3001", "`3001` is not a pulse"),
            ("rc", "unknown command"),
            ("fly", "unknown command `fly`"),
        ] {
            let e = parse(line).unwrap_err();
            assert!(e.contains(says), "{line}: {e}");
        }
        let seventeen = vec!["1500"; 17].join(" ");
        assert!(parse(&format!("rc {seventeen}")).is_err());
    }
}
