//! The 3-D view's server (docs/view.md): what it serves, the WebSocket's schema and rate,
//! viewers that stall or misbehave, and replay files it refuses. The plant is served over its
//! real UDP lockstep and the viewers are real TCP/WebSocket clients.

mod common;

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use futures_util::{SinkExt, StreamExt};
use physics_link::{PACKET_LEN_32, ServoPacket};
use sitl::serve::{LinkStats, Speed, serve_observed};
use sitl::view::schema::{Session, Source};
use sitl::view::server::{self, Content, MAX_VIEWERS, ViewServer};
use sitl::view::state::{PlantPublisher, VehicleFeed, vehicle_info};
use sitl::{Airframe, Plant, PlantOptions};
use tokio_tungstenite::tungstenite::Message;

/// A plant served over UDP at --speed max, publishing into the view, and the view's server.
struct Rig {
    plant_addr: SocketAddr,
    server: ViewServer,
    stop: Arc<AtomicBool>,
    plant: JoinHandle<std::io::Result<LinkStats>>,
}

impl Rig {
    fn new(vehicles: u16) -> Rig {
        let stop = Arc::new(AtomicBool::new(false));
        let airframe = Airframe::default_quad();
        let feeds: Vec<_> = (0..vehicles)
            .map(|k| VehicleFeed::new(vehicle_info(k, k as usize, &airframe)))
            .collect();
        let session = Session {
            schema: sitl::view::schema::SCHEMA_VERSION,
            source: Source::Live,
            title: "test".into(),
            vehicles: feeds.iter().map(|f| f.info.clone()).collect(),
        };
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let plant_addr = socket.local_addr().unwrap();
        let mut publishers: Vec<_> = feeds.iter().cloned().map(PlantPublisher::new).collect();
        let stop_plant = stop.clone();
        let plant = std::thread::spawn(move || {
            let mut plant = Plant::new(&airframe, PlantOptions::default(), 0).unwrap();
            serve_observed(
                &mut plant,
                &socket,
                Speed::Max,
                &stop_plant,
                None,
                |p, pwm| {
                    // One plant stands for every vehicle: the feeds are what is tested.
                    for publisher in &mut publishers {
                        publisher.offer(p, pwm);
                    }
                },
            )
        });
        let server = server::spawn(
            "127.0.0.1:0".parse().unwrap(),
            &session,
            Content::Live(feeds),
            stop.clone(),
        )
        .unwrap();
        Rig {
            plant_addr,
            server,
            stop,
            plant,
        }
    }

    fn ws_url(&self) -> String {
        format!("ws://{}/ws", self.server.addr)
    }

    fn stop(self) {
        self.stop.store(true, Ordering::Relaxed);
        self.plant.join().unwrap().unwrap();
        self.server.join();
    }
}

/// An autopilot in lockstep with the plant: servo packets at 400 Hz, each after the last
/// one's reply, from one socket (the plant serves one peer).
struct Autopilot {
    socket: UdpSocket,
    plant: SocketAddr,
    next: u32,
}

impl Autopilot {
    fn new(plant: SocketAddr) -> Autopilot {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket
            .set_read_timeout(Some(Duration::from_secs(2)))
            .unwrap();
        Autopilot {
            socket,
            plant,
            next: 1,
        }
    }

    /// Flies `frames` frames; returns frames per wall second.
    fn fly(&mut self, frames: u32) -> f64 {
        let mut buf = [0u8; PACKET_LEN_32];
        let mut reply = [0u8; 4096];
        let start = Instant::now();
        for _ in 0..frames {
            let len = ServoPacket::new(400, self.next, &[1400; 4]).encode(&mut buf);
            self.next += 1;
            self.socket.send_to(&buf[..len], self.plant).unwrap();
            self.socket
                .recv(&mut reply)
                .expect("the plant answers every frame");
        }
        f64::from(frames) / start.elapsed().as_secs_f64()
    }
}

fn fly(plant: SocketAddr, frames: u32) -> f64 {
    Autopilot::new(plant).fly(frames)
}

/// Status line and headers of a GET.
fn get(addr: SocketAddr, path: &str) -> (String, String) {
    let mut s = TcpStream::connect(addr).unwrap();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).unwrap();
    let text = String::from_utf8_lossy(&out).into_owned();
    let (head, body) = text.split_once("\r\n\r\n").unwrap();
    (head.to_lowercase(), body.to_owned())
}

/// The tests run one at a time: one of them compares the lockstep's speed.
static ALONE: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// A 4 KiB receive buffer: a stalled reader's socket fills after a few frames.
fn small_receive_buffer(s: &TcpStream) {
    use std::os::fd::AsRawFd;
    let size: libc::c_int = 4096;
    // SAFETY: setsockopt on a socket we own, with a c_int option value of its size.
    let r = unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&size as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    assert_eq!(r, 0);
}

/// The address in the line a replay prints (`… http://ADDR/ …`).
fn served_at(line: &str) -> SocketAddr {
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no URL in {line:?}"));
    url.trim_start_matches("http://")
        .trim_end_matches('/')
        .parse()
        .unwrap()
}

fn rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmRSS:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn the_page_and_its_libraries_are_served_with_their_content_types() {
    let _alone = ALONE.lock();
    let rig = Rig::new(1);
    for (path, kind) in [
        ("/", "text/html"),
        ("/app.js", "text/javascript"),
        ("/style.css", "text/css"),
        ("/vendor/three.module.js", "text/javascript"),
        ("/vendor/three.core.js", "text/javascript"),
        ("/vendor/uPlot.iife.min.js", "text/javascript"),
        ("/vendor/uPlot.min.css", "text/css"),
        ("/session.json", "application/json"),
    ] {
        let (head, body) = get(rig.server.addr, path);
        assert!(head.starts_with("http/1.1 200"), "{path}: {head}");
        assert!(
            head.contains(&format!("content-type: {kind}")),
            "{path}: {head}"
        );
        assert!(!body.is_empty(), "{path}");
    }
    let (_, page) = get(rig.server.addr, "/");
    // Everything the page loads is one of ours: an import map, no outside URL.
    assert!(
        page.contains(r#""three": "/vendor/three.module.js""#),
        "{page}"
    );
    assert!(!page.contains("http://") && !page.contains("https://"));
    let (head, _) = get(rig.server.addr, "/nothing-here");
    assert!(head.starts_with("http/1.1 404"), "{head}");
    let (_, session) = get(rig.server.addr, "/session.json");
    let session: Session = serde_json::from_str(&session).unwrap();
    assert_eq!(session.source, Source::Live);
    assert_eq!(session.vehicles[0].rotors.len(), 4);
    rig.stop();
}

/// The frame fields docs/view.md documents, each of which every live frame carries.
const FRAME_KEYS: [&str; 13] = [
    "vehicle",
    "t_s",
    "truth",
    "estimate",
    "target_attitude_deg",
    "rotor_rad_s",
    "pwm_us",
    "mode",
    "armed",
    "wind_ned_m_s",
    "battery_v",
    "battery_pct",
    "plan_revision",
];

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_websocket_sends_the_documented_schema_30_to_60_times_a_second_per_vehicle() {
    let _alone = ALONE.lock();
    let rig = Rig::new(2);
    let addr = rig.plant_addr;
    let flying = std::thread::spawn(move || fly(addr, 8000));
    let (mut ws, _) = tokio_tungstenite::connect_async(rig.ws_url())
        .await
        .unwrap();
    // The first frame, then count over 2 s.
    let _ = ws.next().await;
    let start = Instant::now();
    let mut per_vehicle = [0u32; 2];
    let mut last = None;
    while start.elapsed() < Duration::from_secs(2) {
        let Some(Ok(Message::Text(text))) = ws.next().await else {
            panic!("the server closed the WebSocket")
        };
        let frame: serde_json::Value = serde_json::from_str(&text).unwrap();
        let keys: Vec<&str> = frame
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        for key in FRAME_KEYS {
            assert!(keys.contains(&key), "{key} missing from {text}");
        }
        assert_eq!(keys.len(), FRAME_KEYS.len(), "undocumented field in {text}");
        let truth = &frame["truth"];
        assert_eq!(truth["attitude_deg"].as_array().unwrap().len(), 3);
        assert_eq!(frame["rotor_rad_s"].as_array().unwrap().len(), 4);
        per_vehicle[frame["vehicle"].as_u64().unwrap() as usize] += 1;
        last = Some(frame);
    }
    let rates = per_vehicle.map(|n| f64::from(n) / 2.0);
    println!("WebSocket: {rates:?} frames/s per vehicle");
    for rate in rates {
        assert!((30.0..=60.0).contains(&rate), "{rates:?}");
    }
    let last = last.unwrap();
    assert!(
        last["t_s"].as_f64().unwrap() > 0.0,
        "the plant's time: {last}"
    );
    let docs =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/view.md")).unwrap();
    for key in FRAME_KEYS {
        assert!(
            docs.contains(&format!("`{key}`")),
            "docs/view.md lacks `{key}`"
        );
    }
    flying.join().unwrap();
    rig.stop();
}

#[test]
fn a_viewer_that_stops_reading_neither_grows_memory_nor_slows_the_lockstep() {
    let _alone = ALONE.lock();
    // Four vehicles' frames and a small receive buffer, so the socket buffers of a viewer that
    // reads nothing fill within seconds.
    let rig = Rig::new(4);
    const FRAMES: u32 = 4000;
    let mut autopilot = Autopilot::new(rig.plant_addr);
    let free = median((0..3).map(|_| autopilot.fly(FRAMES)).collect());
    // A viewer that opens the WebSocket and never reads a byte.
    let mut stalled = TcpStream::connect(rig.server.addr).unwrap();
    small_receive_buffer(&stalled);
    write!(
        stalled,
        "GET /ws HTTP/1.1\r\nHost: x\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    .unwrap();
    let rss_before = rss_kib();
    let mut with_stalled = Vec::new();
    let start = Instant::now();
    // Until the socket buffers have filled and the server has given the viewer up.
    let dropped = || rig.server.stats.dropped_stalled.load(Ordering::Relaxed);
    while dropped() == 0 && start.elapsed() < Duration::from_secs(40) {
        with_stalled.push(autopilot.fly(FRAMES));
    }
    let growth_kib = rss_kib().saturating_sub(rss_before);
    let runs = with_stalled.len();
    let stalled_rate = median(with_stalled);
    println!(
        "lockstep at --speed max: {free:.0} frames/s without a viewer (median of 3 runs), \
         {stalled_rate:.0} with a stalled one (median of {runs} runs, {:.1} s until the server \
         dropped it); RSS grew {growth_kib} KiB",
        start.elapsed().as_secs_f64()
    );
    assert!(
        stalled_rate > 0.5 * free,
        "{stalled_rate:.0} against {free:.0}"
    );
    assert!(growth_kib < 32 * 1024, "RSS grew {growth_kib} KiB");
    assert_eq!(
        dropped(),
        1,
        "the stalled viewer is dropped after {:?}",
        server::SEND_TIMEOUT
    );
    drop(stalled);
    rig.stop();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_messages_and_a_hundred_viewers_are_refused_while_the_plant_flies() {
    let _alone = ALONE.lock();
    let rig = Rig::new(1);
    let addr = rig.plant_addr;
    let flying = std::thread::spawn(move || fly(addr, 20_000));
    for bad in [
        Message::Text("{\"type\":\"arm\"}".into()),
        Message::Text("not json".into()),
        Message::Binary(vec![0xFF; 16].into()),
        Message::Text(format!("{{\"type\":\"ping\",\"pad\":\"{}\"}}", "x".repeat(4000)).into()),
    ] {
        let (mut ws, _) = tokio_tungstenite::connect_async(rig.ws_url())
            .await
            .unwrap();
        ws.send(bad.clone()).await.unwrap();
        let closed = tokio::time::timeout(Duration::from_secs(3), async {
            while let Some(m) = ws.next().await {
                match m {
                    Ok(Message::Close(_)) | Err(_) => return true,
                    Ok(_) => {}
                }
            }
            true
        })
        .await;
        assert_eq!(closed, Ok(true), "not closed after {bad:?}");
    }
    // A good ping keeps the viewer.
    let (mut ws, _) = tokio_tungstenite::connect_async(rig.ws_url())
        .await
        .unwrap();
    ws.send(Message::Text("{\"type\":\"ping\"}".into()))
        .await
        .unwrap();
    for _ in 0..10 {
        assert!(matches!(ws.next().await, Some(Ok(Message::Text(_)))));
    }
    drop(ws);
    tokio::time::sleep(Duration::from_millis(200)).await;
    // A hundred at once: MAX_VIEWERS get frames, the rest an HTTP 503.
    let mut open = Vec::new();
    let mut refused = 0;
    for _ in 0..100 {
        match tokio_tungstenite::connect_async(rig.ws_url()).await {
            Ok((ws, _)) => open.push(ws),
            Err(tokio_tungstenite::tungstenite::Error::Http(r)) => {
                assert_eq!(r.status(), 503);
                refused += 1;
            }
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!((open.len(), refused), (MAX_VIEWERS, 100 - MAX_VIEWERS));
    for ws in &mut open {
        assert!(matches!(ws.next().await, Some(Ok(Message::Text(_)))));
    }
    drop(open);
    let rate = flying.join().unwrap();
    assert!(rate > 100.0, "the plant kept stepping: {rate:.0} frames/s");
    let (head, _) = get(rig.server.addr, "/");
    assert!(head.starts_with("http/1.1 200"), "{head}");
    rig.stop();
}

#[test]
fn a_replay_of_a_file_that_is_not_a_run_is_refused_with_its_name_and_line() {
    let _alone = ALONE.lock();
    let dir = common::scratch("view-replay");
    let junk = dir.join("notes.txt");
    std::fs::write(&junk, "hello\n").unwrap();
    let out = common::sitl(&["view", common::s(&junk), "--web", "127.0.0.1:0"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("notes.txt: not a run the view reads"), "{err}");
    let csv = dir.join("run.csv");
    common::sitl_ok(&[
        "scenario",
        concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/bench.toml"),
        "--csv",
        common::s(&csv),
    ]);
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines = text.lines().count();
    let cut = dir.join("cut.csv");
    std::fs::write(&cut, &text[..text.len() - 40]).unwrap();
    let out = common::sitl(&["view", common::s(&cut), "--web", "127.0.0.1:0"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!("cut.csv:{lines}: ")) && err.contains("fields, the header has"),
        "{err}"
    );
    // The whole run is served: its frames, 50 a second.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["view", common::s(&csv), "--web", "127.0.0.1:0"])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    std::io::BufRead::read_line(
        &mut std::io::BufReader::new(child.stdout.take().unwrap()),
        &mut line,
    )
    .unwrap();
    let addr = served_at(&line);
    let (head, body) = get(addr, "/replay.json");
    assert!(head.contains("application/json"), "{head}");
    let frames: Vec<sitl::view::schema::Frame> = serde_json::from_str(&body).unwrap();
    let duration = frames.last().unwrap().t_s;
    let expected = (duration / 0.02).round() as usize + 1;
    assert!(
        frames.len().abs_diff(expected) <= 1,
        "{} frames over {duration} s",
        frames.len()
    );
    assert!(
        frames.iter().any(|f| f.truth.attitude_deg[0] > 9.0),
        "the 10° roll step"
    );
    child.kill().unwrap();
    child.wait().unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_web_address_that_is_not_one_is_refused() {
    let out = common::sitl(&["up", "--web", "localhost"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--web takes ADDR:PORT"), "{err}");
}

#[test]
fn scenario_view_serves_the_run_it_just_flew() {
    let _alone = ALONE.lock();
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args([
            "scenario",
            concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/bench.toml"),
            "--view",
            "--web",
            "127.0.0.1:0",
        ])
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    // The summary first, then the page.
    while !line.starts_with("3-D view of ") {
        line.clear();
        assert!(
            std::io::BufRead::read_line(&mut out, &mut line).unwrap() > 0,
            "no URL"
        );
    }
    let addr = served_at(&line);
    let (_, session) = get(addr, "/session.json");
    let session: Session = serde_json::from_str(&session).unwrap();
    assert_eq!(session.source, Source::Replay);
    let (_, body) = get(addr, "/replay.json");
    let frames: Vec<sitl::view::schema::Frame> = serde_json::from_str(&body).unwrap();
    assert!(
        frames.iter().any(|f| f.truth.attitude_deg[0] > 9.0),
        "the 10° roll step"
    );
    assert!(
        frames
            .iter()
            .all(|f| f.estimate.is_some() && f.target_attitude_deg.is_some())
    );
    child.kill().unwrap();
    child.wait().unwrap();
}
