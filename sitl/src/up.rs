//! `sitl up`: plant and autopilot together, ready for a ground station.
//!
//! For each vehicle the plant is served from a thread of this process (the same `serve` loop as
//! `sitl serve`) and the real `autopilot` binary runs as a child process on its physics link,
//! so what a GCS meets is exactly what a user of the two programs gets. Stopping (Ctrl-C,
//! SIGTERM) ends the children with SIGTERM so they flush their files, then the plants.

use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::Plant;
use crate::control::ControlPort;
use crate::serve::{LinkStats, Speed, serve_observed};
use crate::view::mavlink::TelemetryLink;
use crate::view::schema::{Session, Source};
use crate::view::server::{Content, ViewServer};
use crate::view::state::{PlantPublisher, VehicleFeed, vehicle_info};
use crate::view::{self, Web};

/// The ports of instance N (physics 9002 + 10·N, GCS 14550 + 10·N, API 14540 + N): the one
/// formula the autopilot's defaults use too.
pub use kestrel_mavlink::endpoint::InstancePorts;
/// Instances 0..MAX_INSTANCES keep their API ports below the GCS ports.
pub const MAX_INSTANCES: u16 = InstancePorts::MAX_INSTANCES;

/// Why the vehicles could not be brought up or kept up.
#[derive(Debug, thiserror::Error)]
pub enum UpError {
    /// The physics port is taken.
    #[error(
        "UDP port {port} (physics link of instance {instance}) is in use: another `sitl up` or \
         `sitl serve`? Pick a free one with --instance N (ports move by 10·N)"
    )]
    PortInUse {
        /// The port.
        port: u16,
        /// The instance that wanted it.
        instance: u16,
    },
    /// The autopilot binary is not where it should be.
    #[error(
        "autopilot binary not found at {0}: build the workspace first (`cargo build --release`)"
    )]
    NoAutopilot(PathBuf),
    /// An instance whose API port would collide with a GCS port.
    #[error("instance {0} is out of range: instances 0 to 9 have their own ports")]
    InstanceRange(u16),
    /// `--no-default-links` and no `--link`: nothing to reach the vehicle on.
    #[error(
        "vehicle {0} would have no MAVLink link: --no-default-links needs at least one --link URL"
    )]
    NoLinks(u16),
    /// A child died on its own.
    #[error("the autopilot of instance {instance} exited unexpectedly ({status})")]
    AutopilotExited {
        /// Which vehicle.
        instance: u16,
        /// How it ended.
        status: std::process::ExitStatus,
    },
    /// The page's address (`--web ADDR:PORT`) cannot be served.
    #[error(
        "cannot serve the 3-D view on {addr} (--web): {source}; pick another ADDR:PORT or `--web off`"
    )]
    Web {
        /// The address asked for.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// Sockets, threads, processes.
    #[error(transparent)]
    Io(#[from] std::io::Error),
}

/// One vehicle to bring up.
pub struct VehicleSpec {
    /// Instance number: sysid 1 + N, ports + 10·N.
    pub instance: u16,
    /// The plant it flies.
    pub plant: Plant,
    /// Extra MAVLink links for its autopilot, after the two defaults.
    pub links: Vec<String>,
    /// Whether the two default links (GCS and API ports) come first (`--no-default-links`:
    /// only `links`).
    pub default_links: bool,
    /// Its parameter file.
    pub params: Option<PathBuf>,
    /// The board file its autopilot flies over the device models (`--board B --hw-sim`).
    pub hw_sim: Option<PathBuf>,
    /// Its on-board log directory ([`log_dir_of`]).
    pub log_dir: PathBuf,
}

/// The on-board log directory of `instance` under `--log-dir DIR`: DIR itself for instance 0
/// (ArduPilot SITL's `logs/`), DIR/N for instance N, so two vehicles never share a file.
pub fn log_dir_of(dir: &Path, instance: u16) -> PathBuf {
    match instance {
        0 => dir.to_path_buf(),
        n => dir.join(n.to_string()),
    }
}

/// A vehicle that is up.
struct Running {
    instance: u16,
    child: Child,
    server: JoinHandle<std::io::Result<LinkStats>>,
}

/// The ports of `instance`, which [`run`] keeps below [`MAX_INSTANCES`].
fn ports(instance: u16) -> InstancePorts {
    InstancePorts::of(instance).unwrap_or(InstancePorts::BASE)
}

/// Where the autopilot binary sits: next to this executable (the workspace's target dir).
pub fn autopilot_binary() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    exe.with_file_name(format!("autopilot{}", std::env::consts::EXE_SUFFIX))
}

/// The default GCS link of `instance`: udpout to 14550 + 10·N.
pub fn gcs_link(instance: u16) -> String {
    format!("udpout:127.0.0.1:{}", ports(instance).gcs)
}

/// The default API link of `instance`: udpout to 14540 + N.
pub fn api_link(instance: u16) -> String {
    format!("udpout:127.0.0.1:{}", ports(instance).api)
}

/// Every MAVLink link the autopilot of `instance` gets, in its link order (link n is the one
/// the SRn_* stream-rate parameters set): the GCS and API defaults unless left out, then the
/// extra ones.
pub fn links_of(instance: u16, extra: &[String], default_links: bool) -> Vec<String> {
    let defaults = [gcs_link(instance), api_link(instance)];
    let defaults = if default_links { &defaults[..] } else { &[] };
    defaults.iter().chain(extra).cloned().collect()
}

/// One vehicle as the banner shows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Shown {
    /// Instance number.
    pub instance: u16,
    /// Airframe name.
    pub airframe: String,
    /// Its links, as passed to its autopilot ([`links_of`]).
    pub links: Vec<String>,
    /// The one of them that feeds the 3-D view, if any.
    pub view_link: Option<String>,
}

/// The block a user reads to connect: exactly the links each autopilot was given, and the
/// 3-D view's page when there is one.
pub fn banner(vehicles: &[Shown], speed: Speed, web: Option<SocketAddr>) -> String {
    let mut out = format!(
        "Kestrel SITL is up: {} vehicle{}, simulation speed {speed}\n",
        vehicles.len(),
        if vehicles.len() == 1 { "" } else { "s" }
    );
    if let Some(addr) = web {
        out.push_str(&format!(
            "\n  3-D view (every vehicle)    {}   (any browser; `--web off` to leave out)\n",
            view::url(addr)
        ));
    }
    for v in vehicles {
        let n = v.instance;
        let p = ports(n);
        out.push_str(&format!(
            "\n  vehicle {n}: sysid {}, airframe {}, plant on udp 127.0.0.1:{}\n",
            1 + u32::from(n),
            v.airframe,
            p.physics,
        ));
        for (k, link) in v.links.iter().enumerate() {
            let line = if *link == gcs_link(n) {
                format!(
                    "QGroundControl / MAVProxy   udp {}   (mavproxy.py --master udp:127.0.0.1:{})",
                    p.gcs, p.gcs
                )
            } else if v.view_link.as_ref() == Some(link) {
                format!("3-D view's telemetry        {link}   [SR{k}_*]")
            } else if *link == api_link(n) {
                format!(
                    "pymavlink / MAVSDK scripts  udp {}   (mavutil.mavlink_connection('udpin:0.0.0.0:{}'))",
                    p.api, p.api
                )
            } else {
                // Its index is the n of its SRn_* stream-rate parameters (the defaults are 0
                // and 1 when present, as docs/autopilot-mavlink.md says).
                format!("extra link                  {link}   [SR{k}_*]")
            };
            out.push_str(&format!("    {line}\n"));
        }
        out.push_str(&format!(
            "    plant control               udp {}   (sitl ctl --instance {n} hand level|rc ...|state)\n",
            p.plant_control
        ));
    }
    out.push_str("\n  On the ground, disarmed, ready to arm. Ctrl-C stops.\n");
    out
}

fn start(
    spec: VehicleSpec,
    autopilot: &Path,
    speed: Speed,
    stop: &Arc<AtomicBool>,
    feed: Option<Arc<VehicleFeed>>,
) -> Result<Running, UpError> {
    let n = spec.instance;
    let physics = InstancePorts::of(n)
        .ok_or(UpError::PortInUse {
            port: u16::MAX,
            instance: n,
        })?
        .physics;
    let addr = SocketAddr::from(([127, 0, 0, 1], physics));
    let socket = UdpSocket::bind(addr).map_err(|e| match e.kind() {
        std::io::ErrorKind::AddrInUse => UpError::PortInUse {
            port: physics,
            instance: n,
        },
        _ => UpError::Io(e),
    })?;
    let control = bind_control(n)?;
    let control = ControlPort::spawn(control, stop.clone())?;
    let stop_server = stop.clone();
    let mut plant = spec.plant;
    let mut publisher = feed.map(PlantPublisher::new);
    let server = std::thread::Builder::new()
        .name(format!("plant-{n}"))
        .spawn(move || {
            let served = serve_observed(
                &mut plant,
                &socket,
                speed,
                &stop_server,
                Some(&control.requests),
                |plant, pwm| {
                    if let Some(p) = &mut publisher {
                        p.offer(plant, pwm);
                    }
                },
            );
            control.join();
            served
        })?;
    let mut cmd = Command::new(autopilot);
    cmd.args(["--sim", &addr.to_string(), "--instance", &n.to_string()]);
    // The autopilot's own --link replaces its defaults (as ArduPilot SITL's --serialN replaces
    // that port), so every link this vehicle has is passed, the defaults first.
    for link in links_of(n, &spec.links, spec.default_links) {
        cmd.args(["--link", &link]);
    }
    if let Some(params) = &spec.params {
        cmd.arg("--params").arg(params);
    }
    if let Some(board) = &spec.hw_sim {
        cmd.arg("--board").arg(board).arg("--hw-sim");
    }
    cmd.arg("--log-dir").arg(&spec.log_dir);
    let child = cmd.spawn()?;
    Ok(Running {
        instance: n,
        child,
        server,
    })
}

/// The plant control port of instance `n` on loopback (only this machine's users hold the
/// frame).
pub fn bind_control(n: u16) -> Result<UdpSocket, UpError> {
    let port = ports(n).plant_control;
    UdpSocket::bind(SocketAddr::from(([127, 0, 0, 1], port))).map_err(|e| match e.kind() {
        std::io::ErrorKind::AddrInUse => UpError::PortInUse { port, instance: n },
        _ => UpError::Io(e),
    })
}

/// The 3-D view of a `sitl up`: its server and one telemetry reader per vehicle.
struct View {
    server: ViewServer,
    feeds: Vec<Arc<VehicleFeed>>,
    telemetry: Vec<TelemetryLink>,
}

impl View {
    /// Serves every vehicle's feed at `web`'s address; `None` when off, or when the default
    /// port is taken (a warning: the vehicles fly without a page).
    fn start(
        web: Web,
        vehicles: &[VehicleSpec],
        stop: &Arc<AtomicBool>,
    ) -> Result<Option<View>, UpError> {
        let first = vehicles.iter().map(|v| v.instance).min().unwrap_or(0);
        let Some(addr) = web.addr(first) else {
            return Ok(None);
        };
        let feeds: Vec<_> = vehicles
            .iter()
            .enumerate()
            .map(|(k, v)| VehicleFeed::new(vehicle_info(v.instance, k, v.plant.airframe())))
            .collect();
        let session = Session {
            schema: view::schema::SCHEMA_VERSION,
            source: Source::Live,
            title: format!("sitl up: {} vehicle(s)", vehicles.len()),
            vehicles: feeds.iter().map(|f| f.info.clone()).collect(),
        };
        let server = match view::server::spawn(
            addr,
            &session,
            Content::Live(feeds.clone()),
            stop.clone(),
        ) {
            Ok(s) => s,
            Err(source) if web == Web::Default => {
                tracing::warn!(
                    "no 3-D view: cannot serve {addr} ({source}); `--web ADDR:PORT` picks another"
                );
                return Ok(None);
            }
            Err(source) => return Err(UpError::Web { addr, source }),
        };
        let telemetry = feeds
            .iter()
            .zip(vehicles)
            .map(|(f, v)| {
                TelemetryLink::spawn(f.clone(), v.plant.options().home.point(), stop.clone())
            })
            .collect::<Result<_, _>>()?;
        Ok(Some(View {
            server,
            feeds,
            telemetry,
        }))
    }

    fn join(self) {
        self.server.join();
        for t in self.telemetry {
            t.join();
        }
    }
}

/// Brings every vehicle up and keeps them up until `stop` is set (or a child dies); the 3-D
/// view is served as `web` says.
pub fn run(
    mut vehicles: Vec<VehicleSpec>,
    speed: Speed,
    web: Web,
    stop: Arc<AtomicBool>,
) -> Result<(), UpError> {
    if let Some(v) = vehicles.iter().find(|v| v.instance >= MAX_INSTANCES) {
        return Err(UpError::InstanceRange(v.instance));
    }
    let autopilot = autopilot_binary();
    if !autopilot.exists() {
        return Err(UpError::NoAutopilot(autopilot));
    }
    if let Some(v) = vehicles
        .iter()
        .find(|v| !v.default_links && v.links.is_empty())
    {
        return Err(UpError::NoLinks(v.instance));
    }
    let view = View::start(web, &vehicles, &stop)?;
    let view_links: Vec<Option<String>> = (0..vehicles.len())
        .map(|k| view.as_ref().map(|v| v.telemetry[k].link.clone()))
        .collect();
    for (spec, link) in vehicles.iter_mut().zip(&view_links) {
        // Last, so the user's links keep their SRn_* numbers.
        spec.links.extend(link.clone());
    }
    let names: Vec<Shown> = vehicles
        .iter()
        .zip(view_links)
        .map(|(v, view_link)| Shown {
            instance: v.instance,
            airframe: v.plant.airframe().name.clone(),
            links: links_of(v.instance, &v.links, v.default_links),
            view_link,
        })
        .collect();
    let feeds: Vec<Option<Arc<VehicleFeed>>> = match &view {
        Some(v) => v.feeds.iter().cloned().map(Some).collect(),
        None => vec![None; vehicles.len()],
    };
    let web_addr = view.as_ref().map(|v| v.server.addr);
    let result = fly(
        vehicles,
        feeds,
        &autopilot,
        speed,
        &banner(&names, speed, web_addr),
        &stop,
    );
    stop.store(true, Ordering::Relaxed);
    if let Some(v) = view {
        v.join();
    }
    result
}

fn fly(
    vehicles: Vec<VehicleSpec>,
    feeds: Vec<Option<Arc<VehicleFeed>>>,
    autopilot: &Path,
    speed: Speed,
    banner: &str,
    stop: &Arc<AtomicBool>,
) -> Result<(), UpError> {
    let mut running = Vec::new();
    for (spec, feed) in vehicles.into_iter().zip(feeds) {
        match start(spec, autopilot, speed, stop, feed) {
            Ok(r) => running.push(r),
            Err(e) => {
                shut_down(&mut running, stop);
                return Err(e);
            }
        }
    }
    println!("{banner}");
    let mut result = Ok(());
    'watch: while !stop.load(Ordering::Relaxed) {
        for r in &mut running {
            if let Some(status) = r.child.try_wait()? {
                result = Err(UpError::AutopilotExited {
                    instance: r.instance,
                    status,
                });
                break 'watch;
            }
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    shut_down(&mut running, stop);
    result
}

/// SIGTERM to every autopilot (they flush their files), SIGKILL after 3 s, then the plants.
fn shut_down(running: &mut Vec<Running>, stop: &AtomicBool) {
    for r in running.iter() {
        // SAFETY: kill(2) with a pid we own and a valid signal number.
        unsafe {
            libc::kill(r.child.id() as libc::pid_t, libc::SIGTERM);
        }
    }
    let deadline = Instant::now() + Duration::from_secs(3);
    for r in running.iter_mut() {
        while r.child.try_wait().ok().flatten().is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        if r.child.try_wait().ok().flatten().is_none() {
            let _ = r.child.kill();
        }
        let _ = r.child.wait();
    }
    stop.store(true, Ordering::Relaxed);
    for r in running.drain(..) {
        match r.server.join() {
            Ok(Ok(stats)) => tracing::info!("plant {}: {stats}", r.instance),
            Ok(Err(e)) => tracing::warn!("plant {}: {e}", r.instance),
            Err(_) => tracing::warn!("plant {} thread panicked", r.instance),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_instance_logs_in_its_own_directory() {
        let dir = Path::new("logs");
        assert_eq!(log_dir_of(dir, 0), Path::new("logs"));
        assert_eq!(log_dir_of(dir, 3), Path::new("logs/3"));
        assert_ne!(log_dir_of(dir, 1), log_dir_of(dir, 2));
    }

    #[test]
    fn the_banner_and_the_links_use_the_instances_ports() {
        let b = banner(&[shown(2, &[], true)], Speed::Factor(1.0), None);
        assert!(b.contains("plant on udp 127.0.0.1:9022"), "{b}");
        assert!(b.contains("udp 14570 "), "{b}");
        assert!(b.contains("udpin:0.0.0.0:14542"), "{b}");
        assert_eq!(gcs_link(2), "udpout:127.0.0.1:14570");
        assert_eq!(api_link(1), "udpout:127.0.0.1:14541");
    }

    fn shown(instance: u16, extra: &[&str], defaults: bool) -> Shown {
        let extra: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        Shown {
            instance,
            airframe: "paper-quad".into(),
            links: links_of(instance, &extra, defaults),
            view_link: None,
        }
    }

    #[test]
    fn banner_says_where_to_connect() {
        let b = banner(
            &[shown(0, &[], true), shown(1, &[], true)],
            Speed::Factor(1.0),
            None,
        );
        assert!(b.contains("2 vehicles"));
        assert!(b.contains("sysid 2") && b.contains("udp 14560") && b.contains("udp 14541"));
        assert!(b.contains("mavproxy.py --master udp:127.0.0.1:14550"));
        assert!(b.contains("udpin:0.0.0.0:14540"));
        assert!(!b.contains("extra link"));
    }

    #[test]
    fn the_banner_gives_the_views_page_and_names_its_telemetry_link() {
        let view = "udpout:127.0.0.1:40000".to_string();
        let mut v = shown(0, &["udpout:127.0.0.1:40000"], true);
        v.view_link = Some(view);
        let page = "127.0.0.1:8080".parse().ok();
        let b = banner(&[v], Speed::Factor(1.0), page);
        assert!(
            b.contains("3-D view (every vehicle)    http://127.0.0.1:8080/"),
            "{b}"
        );
        assert!(
            b.contains("3-D view's telemetry        udpout:127.0.0.1:40000   [SR2_*]"),
            "{b}"
        );
        assert!(!b.contains("extra link"), "{b}");
        assert!(!banner(&[shown(0, &[], true)], Speed::Factor(1.0), None).contains("3-D view"));
    }

    #[test]
    fn extra_links_come_after_the_defaults_and_the_banner_lists_what_is_used() {
        // Seen: with --link the defaults were dropped but the banner still listed them.
        let extra = ["udpout:127.0.0.1:15000"];
        assert_eq!(
            links_of(9, &["udpout:127.0.0.1:15000".into()], true),
            [
                "udpout:127.0.0.1:14640",
                "udpout:127.0.0.1:14549",
                "udpout:127.0.0.1:15000"
            ]
        );
        let b = banner(&[shown(9, &extra, true)], Speed::Factor(1.0), None);
        assert!(b.contains("udp 14640") && b.contains("udp 14549"), "{b}");
        assert!(b.contains("extra link                  udpout:127.0.0.1:15000   [SR2_*]"));
        let only = banner(&[shown(9, &extra, false)], Speed::Factor(1.0), None);
        assert!(!only.contains("14640") && !only.contains("14549"), "{only}");
        assert!(
            only.contains("extra link                  udpout:127.0.0.1:15000   [SR0_*]"),
            "{only}"
        );
    }
}
