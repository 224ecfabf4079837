//! The plant's control port (`sitl::control`): a hand holding the frame in the accelerometer
//! calibration's positions and turning it for the compass, the transmitter's setting, and
//! `sitl ctl` against a running `sitl serve`.

use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use physics_link::{PACKET_LEN_32, ServoPacket};
use sitl::control::{Control, Hand, Pose, RcTx, parse};
use sitl::{Airframe, Plant, PlantOptions};

const DT: f64 = 1.0 / 400.0;

fn plant() -> Plant {
    let options = PlantOptions {
        sensor_noise: false,
        ..PlantOptions::default()
    };
    Plant::new(&Airframe::default_quad(), options, 1).unwrap()
}

fn run(p: &mut Plant, secs: f64, pwm: f64) {
    for _ in 0..(secs / DT).round() as usize {
        p.step(&[pwm; 4], DT);
    }
}

#[test]
fn held_in_each_position_the_accelerometer_reads_gravity_on_that_axis() {
    let g = 9.81;
    for (pose, up) in [
        (Pose::Level, [0.0, 0.0, -g]),
        (Pose::Left, [0.0, g, 0.0]),
        (Pose::Right, [0.0, -g, 0.0]),
        (Pose::NoseDown, [-g, 0.0, 0.0]),
        (Pose::NoseUp, [g, 0.0, 0.0]),
        (Pose::Back, [0.0, 0.0, g]),
    ] {
        let mut p = plant();
        assert_eq!(p.control(Control::Hold(Hand::Pose(pose))), "ok");
        run(&mut p, 0.5, 1000.0);
        let a = p.sensors().accel.unwrap();
        for k in 0..3 {
            assert!((a[k] - up[k]).abs() < 1e-6, "{pose:?}: accel {a:?}");
        }
        assert!(p.held());
    }
}

#[test]
fn a_spinning_hand_turns_the_frame_at_its_rate_and_letting_go_drops_it_level() {
    let mut p = plant();
    p.control(Control::Hold(Hand::Spin([0.0, 0.0, 90.0])));
    run(&mut p, 1.0, 1000.0);
    let (_, _, yaw) = p.state().unit_attitude().euler_angles();
    assert!(
        (yaw.to_degrees() - 90.0).abs() < 0.5,
        "yaw {}",
        yaw.to_degrees()
    );
    let gyro = p.sensors().gyro.unwrap();
    assert!((gyro[2] - 90f64.to_radians()).abs() < 1e-6, "gyro {gyro:?}");
    // Upside down, then let go: it lands on its legs, level, heading kept.
    p.control(Control::Hold(Hand::Pose(Pose::Back)));
    p.control(Control::Release);
    run(&mut p, 0.5, 1000.0);
    let (roll, pitch, yaw) = p.state().unit_attitude().euler_angles();
    assert!(p.on_ground() && !p.held());
    assert!(roll.abs() < 1e-9 && pitch.abs() < 1e-9, "{roll} {pitch}");
    assert!((yaw.to_degrees() - 90.0).abs() < 0.5);
}

#[test]
fn the_transmitter_setting_outlives_an_autopilot_restart() {
    let mut p = plant();
    let Ok(Control::Rc(tx)) = parse("rc 1500 1500 1000 1500 1900") else {
        panic!()
    };
    p.control(Control::Rc(tx));
    p.control(Control::Hold(Hand::Pose(Pose::Left)));
    p.reset();
    assert_eq!(p.rc(), tx, "the pilot still holds the sticks");
    assert!(!p.held(), "the frame is back on the ground");
    p.control(Control::Rc(RcTx::Silent));
    assert_eq!(p.rc(), RcTx::Silent);
}

#[test]
fn the_reply_carries_the_transmitter_only_once_it_is_switched_on() {
    use physics_link::{Rc, RcLink};
    let mut p = plant();
    assert_eq!(
        p.reply().rc,
        None,
        "no transmitter: a vehicle flown from a GCS alone"
    );
    p.control(Control::Rc(RcTx::default()));
    let rc = p.reply().rc.expect("switched on");
    assert_eq!(rc.link, RcLink::Up);
    assert_eq!(&rc.channels[..5], &[1500, 1500, 1000, 1500, 1500]);
    assert_eq!(rc.channels.len(), 16);
    for (tx, link) in [
        (RcTx::Failsafe, RcLink::Failsafe),
        (RcTx::Silent, RcLink::Silent),
    ] {
        p.control(Control::Rc(tx));
        assert_eq!(
            p.reply().rc,
            Some(Rc {
                link,
                channels: vec![]
            })
        );
    }
    p.reset();
    assert_eq!(
        p.reply().rc.map(|r| r.link),
        Some(RcLink::Silent),
        "kept over a restart"
    );
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn ctl(port: u16, words: &str) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["ctl", "--port", &port.to_string()])
        .args(words.split_whitespace())
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

struct Served(Child);

impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn sitl_ctl_holds_a_served_plant_and_reads_its_state() {
    // The physics port and the one after it (the control port) free.
    let port = loop {
        let p = free_port();
        if p < u16::MAX && UdpSocket::bind(("127.0.0.1", p + 1)).is_ok() {
            break p;
        }
    };
    let _server = Served(
        Command::new(env!("CARGO_BIN_EXE_sitl"))
            .args([
                "serve",
                "--port",
                &port.to_string(),
                "--speed",
                "max",
                "--no-noise",
            ])
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    let control = port + 1;
    while !ctl(control, "state").0 {
        assert!(Instant::now() < deadline, "no control port");
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(ctl(control, "hand left"), (true, "ok\n".into()));
    // An autopilot steps it: the frame stays on its left side, whatever the motors do.
    let ap = UdpSocket::bind("127.0.0.1:0").unwrap();
    ap.connect(("127.0.0.1", port)).unwrap();
    ap.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let mut buf = [0u8; 4096];
    for count in 1..=200u32 {
        let mut pkt = [0u8; PACKET_LEN_32];
        let n = ServoPacket::new(400, count, &[1600; 4]).encode(&mut pkt);
        ap.send(&pkt[..n]).unwrap();
        ap.recv(&mut buf).unwrap();
    }
    let (ok, state) = ctl(control, "state");
    assert!(ok, "{state}");
    let v: serde_json::Value = serde_json::from_str(&state).unwrap();
    assert_eq!(v["held"], true, "{state}");
    assert!(
        (v["attitude_deg"][0].as_f64().unwrap() + 90.0).abs() < 1e-6,
        "{state}"
    );
    assert!(v["motor_rpm"][0].as_f64().unwrap() > 1000.0, "{state}");
    let (ok, err) = ctl(control, "hand sideways");
    assert!(!ok && err.contains("unknown position `sideways`"), "{err}");
}
