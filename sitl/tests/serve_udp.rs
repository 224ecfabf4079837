//! `sitl serve` spoken to over a real UDP socket, as an autopilot would (docs/sitl.md).

use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use physics_link::{PACKET_LEN_32, ServoPacket, StateReply};

struct Server {
    child: Child,
    port: u16,
}

impl Server {
    fn start(extra: &[&str]) -> Server {
        // Ask the OS for a free port, then hand it to the server.
        let port = UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let child = Command::new(env!("CARGO_BIN_EXE_sitl"))
            .args(["serve", "--port", &port.to_string(), "--speed", "max"])
            .args(extra)
            .stderr(Stdio::piped())
            .spawn()
            .expect("start sitl serve");
        Server { child, port }
    }

    /// SIGTERM, then the exit status and what it logged.
    fn stop(mut self) -> (std::process::ExitStatus, String) {
        let pid = self.child.id().to_string();
        Command::new("kill").args(["-TERM", &pid]).status().unwrap();
        let out = std::mem::replace(&mut self.child, Command::new("true").spawn().unwrap())
            .wait_with_output()
            .unwrap();
        (
            out.status,
            String::from_utf8_lossy(&out.stderr).into_owned(),
        )
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

struct Autopilot {
    socket: UdpSocket,
}

impl Autopilot {
    fn connect(server: &Server) -> Autopilot {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket.connect(("127.0.0.1", server.port)).unwrap();
        Autopilot { socket }
    }

    fn send_raw(&self, bytes: &[u8]) {
        self.socket.send(bytes).unwrap();
    }

    fn send(&self, count: u32, pwm: u16) {
        let mut buf = [0u8; PACKET_LEN_32];
        let n = ServoPacket::new(400, count, &[pwm; 4]).encode(&mut buf);
        self.send_raw(&buf[..n]);
    }

    fn recv(&self, wait: Duration) -> Option<Vec<u8>> {
        self.socket.set_read_timeout(Some(wait)).unwrap();
        let mut buf = [0u8; 4096];
        self.socket.recv(&mut buf).ok().map(|n| buf[..n].to_vec())
    }

    fn frame(&self, count: u32, pwm: u16) -> StateReply {
        self.send(count, pwm);
        let bytes = self.recv(Duration::from_secs(2)).expect("a reply");
        StateReply::decode(&bytes).expect("valid JSON state")
    }

    /// The first frame, retried until the server is up.
    fn first_frame(&self) -> StateReply {
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            self.send(1, 1000);
            if let Some(bytes) = self.recv(Duration::from_millis(100)) {
                return StateReply::decode(&bytes).unwrap();
            }
            assert!(Instant::now() < deadline, "sitl serve did not answer");
        }
    }
}

const DT: f64 = 1.0 / 400.0;

#[test]
fn lockstep_duplicates_restart_and_garbage_over_udp() {
    let server = Server::start(&["--no-noise"]);
    let ap = Autopilot::connect(&server);

    let first = ap.first_frame();
    assert!((first.timestamp - DT).abs() < 1e-12, "one frame stepped");
    assert_eq!(
        first.imu.accel_body,
        Some([0.0, 0.0, -9.81]),
        "at rest on the ground"
    );
    assert_eq!(first.quaternion, [1.0, 0.0, 0.0, 0.0]);
    assert!(
        first.motor.is_some() && first.battery.is_some(),
        "extras present"
    );

    // A repeated frame count is answered with the same state, not stepped.
    ap.send(1, 1000);
    let again = StateReply::decode(&ap.recv(Duration::from_secs(2)).unwrap()).unwrap();
    assert_eq!(again, first);

    // Climb: 400 frames at full throttle = 1 s of simulated time.
    let mut last = first.clone();
    for count in 2..=401 {
        last = ap.frame(count, 1900);
    }
    assert!(
        (last.timestamp - 1.0025).abs() < 1e-9,
        "t = {}",
        last.timestamp
    );
    assert!(last.position[2] < -0.1, "took off: {:?}", last.position);

    // Garbage of every kind: counted, ignored, no reply.
    let mut wrong_magic = [0u8; 40];
    wrong_magic[0] = 0x12;
    let mut out_of_range = [0u8; PACKET_LEN_32];
    let n = ServoPacket::new(400, 402, &[3000; 4]).encode(&mut out_of_range);
    for bad in [
        &[1u8, 2, 3][..],
        &[0u8; 200][..],
        &wrong_magic[..],
        &out_of_range[..n],
        b"not a servo packet at all, just text......",
    ] {
        ap.send_raw(bad);
        assert_eq!(
            ap.recv(Duration::from_millis(150)),
            None,
            "no reply to garbage"
        );
    }
    // The next good frame is served, one step on.
    let next = ap.frame(402, 1900);
    assert!((next.timestamp - last.timestamp - DT).abs() < 1e-9);

    // The autopilot restarts: its counter goes back, the vehicle resets.
    let reset = ap.frame(1, 1000);
    assert!((reset.timestamp - DT).abs() < 1e-12);
    assert_eq!(reset.position, [0.0, 0.0, 0.0]);

    let (status, log) = server.stop();
    assert!(status.success(), "clean exit on SIGTERM: {status:?}\n{log}");
    // The text datagram has a wrong magic too.
    for (n, kind) in [
        (1, "short"),
        (1, "oversize"),
        (2, "bad_magic"),
        (1, "pwm_out_of_range"),
    ] {
        assert!(
            log.contains(&format!("rejected {n} {kind}")),
            "{kind} counted:\n{log}"
        );
    }
    assert!(log.contains("1 resets"), "{log}");
    // Logged once per kind: the warning for a kind appears once.
    assert_eq!(log.matches("further `short` datagrams").count(), 1);
}

#[test]
fn a_strangers_servo_packets_are_refused_and_a_restarted_autopilot_takes_over() {
    // Seen: `<HHI` 18458, 400, 1 plus 16 × 1500 from any sender reset the plant in flight;
    // frame_count 2³² − 1 with motors at 0 did the same; frame_rate 1 stepped a whole second.
    let server = Server::start(&["--no-noise"]);
    let ap = Autopilot::connect(&server);
    ap.first_frame();
    let mut last = ap.frame(2, 1900);
    for count in 3..=200 {
        last = ap.frame(count, 1900);
    }
    assert!(last.position[2] < -0.01, "climbing: {:?}", last.position);

    let stranger = Autopilot::connect(&server);
    let mut raw = [0u8; PACKET_LEN_32];
    let n = ServoPacket::new(400, 1, &[1500; 16]).encode(&mut raw);
    stranger.send_raw(&raw[..n]);
    let n_max = ServoPacket::new(400, u32::MAX, &[0; 4]).encode(&mut raw);
    stranger.send_raw(&raw[..n_max]);
    stranger.send(201, 1500);
    assert_eq!(
        stranger.recv(Duration::from_millis(200)),
        None,
        "no reply to a stranger"
    );
    // From the peer itself: a frame_rate of 1 Hz and a jump to 2³² − 1 are refused too.
    let n1 = ServoPacket::new(1, 201, &[0; 4]).encode(&mut raw);
    ap.send_raw(&raw[..n1]);
    ServoPacket::new(400, u32::MAX, &[0; 4]).encode(&mut raw);
    ap.send_raw(&raw[..n_max]);
    assert_eq!(ap.recv(Duration::from_millis(200)), None);
    // The peer's next frame is one step on: not reset, not a second stepped.
    let next = ap.frame(201, 1900);
    assert!(
        (next.timestamp - last.timestamp - DT).abs() < 1e-9,
        "{} after {}",
        next.timestamp,
        last.timestamp
    );
    assert!(
        next.position[2] < -0.01,
        "still in the air: {:?}",
        next.position
    );

    // The autopilot restarts on a new port: silent for over a second, then a fresh count.
    std::thread::sleep(Duration::from_millis(1200));
    let restarted = Autopilot::connect(&server);
    let reset = restarted.frame(1, 1000);
    assert!(
        (reset.timestamp - DT).abs() < 1e-12,
        "reset: {}",
        reset.timestamp
    );
    assert_eq!(reset.position, [0.0, 0.0, 0.0]);
    // And the old address is now the stranger.
    ap.send(202, 1900);
    assert_eq!(ap.recv(Duration::from_millis(200)), None);
    assert!((restarted.frame(2, 1000).timestamp - 2.0 * DT).abs() < 1e-12);

    let (status, log) = server.stop();
    assert!(status.success(), "{log}");
    assert!(log.contains("rejected 4 foreign_peer"), "{log}");
    assert!(log.contains("rejected 1 frame_rate_out_of_range"), "{log}");
    assert!(log.contains("rejected 1 frame_count_jump"), "{log}");
    assert!(log.contains("1 resets"), "only the takeover reset: {log}");
}

#[test]
fn same_seed_same_replies_over_the_link() {
    let run = || {
        let server = Server::start(&["--seed", "7", "--wind", "8@270,turb=moderate"]);
        let ap = Autopilot::connect(&server);
        ap.first_frame();
        let replies: Vec<StateReply> = (2..200).map(|c| ap.frame(c, 1500)).collect();
        drop(server);
        replies
    };
    assert_eq!(run(), run());
}

#[test]
fn bad_airframe_fails_at_start_naming_file_and_key() {
    let dir = std::env::temp_dir().join(format!("kestrel-airframe-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("broken.toml");
    let text =
        sitl::airframe::DEFAULT_AIRFRAME_TOML.replacen("value = 0.26,", "value = \"fast\",", 1);
    std::fs::write(&path, text).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["serve", "--airframe", path.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.toml:"), "{err}");
    assert!(
        err.contains("key `motor.tau`: value must be a number"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn port_in_use_is_a_clear_error() {
    let taken = UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port().to_string();
    let out = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["serve", "--port", &port])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("UDP port {port} is in use")) && err.contains("--instance"),
        "{err}"
    );
}
