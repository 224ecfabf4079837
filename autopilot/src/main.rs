//! `autopilot`: Kestrel's vehicle process. The shell around the sans-I/O core
//! ([`autopilot_core::mav::Services`]): the physics link to `sitl serve`, the MAVLink links, the
//! parameter and signing files, the flight log, and signals. The control loop runs on its own
//! thread in lockstep with the plant and never waits on a GCS link: links are tokio tasks that
//! talk to it through bounded channels.

use anyhow::{Context, Result, anyhow};
use autopilot_core::Params;
use autopilot_core::flight_loop::{self, Delivery, FlightLoop, Ground};
use autopilot_core::mav::link::{self, Carrier, LinkConfig, PeerTable};
use autopilot_core::mav::params::PersistQueue;
use autopilot_core::mav::signing::SigningKey;
use autopilot_core::mav::{self, Services};
use clap::Parser;
use kestrel_mavlink::endpoint::{Endpoint, InstancePorts, Link};
use kestrel_mavlink::file::{SECRET_MODE, remove_stale_temps, write_atomic};
use kestrel_mavlink::key;
use kestrel_mavlink::serial::Reopener;
use std::io::Write;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::mpsc;

mod hw_sim;
mod log_dir;
mod log_store;
mod log_writer;
mod physics;
mod rt;
use autopilot_core::board::Board as CoreBoard;
use hw_sim::HwSim;
use kestrel_linux_board::{Board as LinuxBoard, BoardConfig, Paced};
use physics::PhysicsLink;

/// Kestrel's autopilot: flies the paper's attitude controller on a `sitl serve` plant and
/// speaks MAVLink 2 (v1 accepted) as an ArduCopter-like quadrotor (sysid 1+N, compid 1).
///
/// Link URLs: udpin:IP:PORT (serve every peer that writes to us), udpout:HOST:PORT,
/// tcpin:IP:PORT (up to 16 clients), tcpout:HOST:PORT (reconnects),
/// serial:DEVICE:BAUD (reopens the device when it comes back). Append `?trusted` to accept
/// SETUP_SIGNING on that link (use it for local links only: the key travels in clear).
#[derive(Debug, Parser)]
#[command(version, about, long_about)]
struct Cli {
    /// The plant's physics link (ArduPilot JSON SITL, docs/design.md §4) [default: 127.0.0.1:9002+10N].
    #[arg(long, value_name = "HOST:PORT")]
    sim: Option<String>,
    /// A MAVLink link; repeat for more. Given links replace the defaults; link n (in the order
    /// given) streams at its SRn_* rates [default: udpout:127.0.0.1:14550+10N and
    /// udpout:127.0.0.1:14540+N].
    #[arg(long = "link", value_name = "URL")]
    links: Vec<String>,
    /// Instance number N: sysid 1+N, ports +10N.
    #[arg(long, default_value_t = 0)]
    instance: u8,
    /// Parameter file (`NAME value` lines): read at start, rewritten atomically on every change.
    /// The mission, fence and rally lists are kept beside it in FILE.mission.
    #[arg(long, value_name = "FILE")]
    params: Option<PathBuf>,
    /// Signing key file (hex key and timestamp) [default: the parameter file + `.signing`].
    #[arg(long, value_name = "FILE")]
    signing: Option<PathBuf>,
    /// Flight log of every MAVLink frame in and out (.tlog: 8-byte big-endian µs + frame).
    #[arg(long, value_name = "FILE")]
    tlog: Option<PathBuf>,
    /// The on-board log directory (DataFlash `.bin` files, `LASTLOG.TXT`), created if absent.
    #[arg(long, value_name = "DIR", default_value = "logs")]
    log_dir: PathBuf,
    /// Control loop rate, Hz (the servo packet's frame_rate; the plant steps 1/rate). The plant
    /// refuses rates outside 50-10000 Hz, so they are refused here too.
    #[arg(long, default_value_t = 400, value_parser = clap::value_parser!(u16).range(50..=10000))]
    rate: u16,
    /// Wait this long for a state reply before sending the same frame again, ms.
    #[arg(long, default_value_t = 50)]
    sim_timeout_ms: u64,
    /// Fly the Linux board this board file describes (docs/boards.md) instead of the plant:
    /// its I2C sensors, PWM outputs and UARTs, paced by its IMU.
    #[arg(long, value_name = "BOARD.toml")]
    board: Option<PathBuf>,
    /// With --board: the board's drivers over register-level models of its chips, fed by
    /// the plant on --sim (hardware-level SITL).
    #[arg(long, requires = "board")]
    hw_sim: bool,
}

fn carrier(ep: &Endpoint) -> Carrier {
    match ep {
        Endpoint::UdpIn(_) | Endpoint::UdpOut(_) => Carrier::Datagram,
        Endpoint::TcpIn(_) | Endpoint::TcpOut(_) => Carrier::Stream,
        Endpoint::Serial { baud, .. } => Carrier::Serial(*baud),
    }
}

/// The signing file's mode: the key is a secret.
const SIGNING_FILE_MODE: u32 = SECRET_MODE;

fn read_signing(path: &Path) -> Result<Option<SigningKey>> {
    use std::os::unix::fs::PermissionsExt;
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("reading {}", path.display())),
    };
    // What the writer leaves when signing is switched off: no key, not a broken file.
    if text.trim().is_empty() {
        return Ok(None);
    }
    // A key file others can read (written by an older version, or copied) is tightened.
    if let Ok(meta) = std::fs::metadata(path)
        && meta.permissions().mode() & 0o077 != 0
    {
        tracing::warn!(
            "{}: mode {:o} lets others read the signing key; setting {SIGNING_FILE_MODE:o}",
            path.display(),
            meta.permissions().mode() & 0o777
        );
        std::fs::set_permissions(path, std::fs::Permissions::from_mode(SIGNING_FILE_MODE))
            .with_context(|| format!("setting the mode of {}", path.display()))?;
    }
    let (key, timestamp) =
        key::parse_state(&text).with_context(|| format!("{}", path.display()))?;
    Ok(Some(SigningKey { key, timestamp }))
}

/// 10 µs units since 2015-01-01 (the signing epoch) now.
fn signing_epoch_now() -> u64 {
    const EPOCH_2015: u64 = 1_420_070_400;
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64 / 10)
        .saturating_sub(EPOCH_2015 * 100_000)
}

fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

/// What the control thread shares with the writer thread: a bounded [`PersistQueue`] (the
/// latest parameter text and signing state, the flight log capped) behind a mutex, and a
/// condition variable the writer waits on. The writer takes everything waiting at once, so a
/// PARAM_SET flood costs one file write at a time, never a queue of them.
struct Persist {
    state: std::sync::Mutex<(PersistQueue, bool)>,
    ready: std::sync::Condvar,
}

/// The control thread's end of [`Persist`]; dropping it lets the writer finish.
struct PersistTx(Arc<Persist>);

impl PersistTx {
    fn put(&self, f: impl FnOnce(&mut PersistQueue)) {
        let mut g = self.0.state.lock().unwrap_or_else(|e| e.into_inner());
        f(&mut g.0);
        self.0.ready.notify_one();
    }
}

impl Drop for PersistTx {
    fn drop(&mut self) {
        self.0.state.lock().unwrap_or_else(|e| e.into_inner()).1 = true;
        self.0.ready.notify_one();
    }
}

/// The writer thread: parameter and signing files (atomic; the signing file 0600) and the
/// flight log. Returns when the control thread's [`PersistTx`] is gone and everything pending
/// is written, with the log flushed.
fn writer(
    persist: Arc<Persist>,
    params: Option<PathBuf>,
    signing: Option<PathBuf>,
    tlog: Option<PathBuf>,
) -> Result<()> {
    let mission = mission_path(params.as_deref());
    // After a reboot the flight log goes on in the same file (the restarted process must not
    // truncate what the first one logged).
    let rebooted = std::env::var_os(REBOOTED_ENV).is_some();
    let mut log = match &tlog {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::OpenOptions::new()
                .write(true)
                .create(true)
                .append(rebooted)
                .truncate(!rebooted)
                .open(p)
                .with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let mut last_flush = Instant::now();
    loop {
        let (batch, closed) = {
            let mut g = persist.state.lock().unwrap_or_else(|e| e.into_inner());
            while g.0.is_empty() && !g.1 {
                g = persist.ready.wait(g).unwrap_or_else(|e| e.into_inner());
            }
            (g.0.take(), g.1)
        };
        if let (Some(p), Some(text)) = (&params, batch.params)
            && let Err(e) = write_atomic(p, text.as_bytes(), None)
        {
            tracing::error!("writing {}: {e}", p.display());
        }
        if let (Some(p), Some(text)) = (&mission, batch.mission)
            && let Err(e) = write_atomic(p, text.as_bytes(), None)
        {
            tracing::error!("writing {}: {e}", p.display());
        }
        if let (Some(p), Some(state)) = (&signing, batch.signing) {
            let text = state.map_or(String::new(), |s| key::format_state(&s.key, s.timestamp));
            if let Err(e) = write_atomic(p, text.as_bytes(), Some(SIGNING_FILE_MODE)) {
                tracing::error!("writing {}: {e}", p.display());
            }
        }
        if let Some(w) = &mut log {
            let ok = batch.log.iter().try_for_each(|(t, frame)| {
                w.write_all(&t.to_be_bytes())?;
                w.write_all(frame)
            });
            if let Err(e) = ok {
                tracing::error!("flight log: {e}");
                log = None;
            } else if last_flush.elapsed() > Duration::from_secs(1) {
                let _ = w.flush();
                last_flush = Instant::now();
            }
        }
        if closed {
            break;
        }
    }
    let g = persist.state.lock().unwrap_or_else(|e| e.into_inner());
    if g.0.log_dropped > 0 || g.0.params_coalesced > 0 {
        tracing::info!(
            "writer: {} flight-log frames dropped (disk too slow), {} parameter writes coalesced",
            g.0.log_dropped,
            g.0.params_coalesced
        );
    }
    if let Some(mut w) = log {
        w.flush().context("flushing the flight log")?;
    }
    Ok(())
}

/// A datagram or stream chunk from a link: (link, peer, bytes); empty bytes = peer closed.
type Inbound = (usize, u64, Vec<u8>);

/// The shell's side of the flight loop: the links' channels, the writer's queue, the stop flag.
struct Links {
    inbound: mpsc::Receiver<Inbound>,
    outbound: Vec<mpsc::Sender<Vec<u8>>>,
    persist: PersistTx,
    /// The on-board log's queue (`log_writer`).
    log: log_writer::LogTx,
    logging: bool,
    stop: Arc<AtomicBool>,
    /// A reboot was accepted: the process starts again once everything is stopped.
    reboot: Arc<AtomicBool>,
    dropped_out: u64,
}

impl Ground for Links {
    fn receive(&mut self) -> Option<flight_loop::Inbound> {
        if let Some(why) = self.log.take_notice() {
            return Some(flight_loop::Inbound::LogStopped(why));
        }
        let (link, peer, bytes) = self.inbound.try_recv().ok()?;
        Some(if bytes.is_empty() {
            flight_loop::Inbound::Closed { link, peer }
        } else {
            flight_loop::Inbound::Bytes { link, peer, bytes }
        })
    }

    fn deliver(&mut self, d: Delivery) {
        if let Some(w) = &d.loop_window {
            // The text log's PM (ArduPilot logs one every 10 s); the GCS has them as
            // NAMED_VALUE_FLOATs, the tlog with the other frames.
            tracing::info!("loop: {w}");
        }
        let t = unix_us();
        let mut log = if self.logging { d.received } else { Vec::new() };
        for o in d.frames {
            if self.logging {
                log.push(o.bytes.clone());
            }
            if self.outbound[o.link].try_send(o.bytes).is_err() {
                // A slow or absent link must not stall the loop: count and drop.
                self.dropped_out += 1;
            }
        }
        if d.reboot {
            self.reboot.store(true, Ordering::Relaxed);
        }
        self.log.put(d.now.0, d.log);
        if log.is_empty() && d.params.is_none() && d.signing.is_none() && d.mission.is_none() {
            return;
        }
        self.persist.put(|q| {
            for f in log {
                q.put_log(t, f);
            }
            if let Some(text) = d.params {
                q.put_params(text);
            }
            if let Some(s) = d.signing {
                q.put_signing(s);
            }
            if let Some(text) = d.mission {
                q.put_mission(text);
            }
        });
    }

    fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// The vehicle's hardware, as `--board` and `--hw-sim` chose it.
enum Hardware {
    Physics(Box<PhysicsLink>),
    HwSim(Box<HwSim>),
    Linux(Box<Paced<linux_embedded_hal::I2cdev, kestrel_linux_board::board::TtyUart>>),
}

/// The control thread: the flight loop on the board until stopped, then the exit line.
fn control(services: Services, hardware: Hardware, rate: u16, mut links: Links) -> Result<()> {
    fn fly<B: CoreBoard>(
        services: Services,
        board: &mut B,
        rate: u16,
        links: &mut Links,
    ) -> Result<(), B::Error> {
        FlightLoop::new(services, rate).run(board, links)
    }
    let (ended, what, summary) = match hardware {
        Hardware::Physics(mut b) => {
            let r = fly(services, &mut *b, rate, &mut links).map_err(anyhow::Error::from);
            (r, "physics link", b.summary())
        }
        Hardware::HwSim(mut b) => {
            let r = fly(services, &mut *b, rate, &mut links).map_err(anyhow::Error::from);
            (r, "hardware-level SITL", b.summary())
        }
        Hardware::Linux(mut b) => {
            // On a board, as AP_HAL_Linux does: SCHED_FIFO and locked memory for the control
            // thread, each refusal a warning (the loop flies on, with more jitter).
            for w in rt::enable_realtime(rt::MAIN_PRIORITY) {
                tracing::warn!("{w}");
            }
            let r = fly(services, &mut *b, rate, &mut links).map_err(anyhow::Error::from);
            let s = format!("{} loop periods overrun", b.overruns());
            (r, "board", s)
        }
    };
    tracing::info!(
        "stopped; {} outgoing frames dropped by full link queues, {summary}",
        links.dropped_out,
    );
    ended.context(what)
}

/// Opens what the command line names: the board file's devices (a missing one ends the start
/// here, with the board file's one-line error, before any output is written), or the plant.
fn hardware(cli: &Cli, sim_addr: SocketAddr) -> Result<Hardware> {
    let physics = || -> Result<PhysicsLink> {
        let sim = physics_client(sim_addr, cli.sim_timeout_ms)?;
        Ok(PhysicsLink::new(sim, sim_addr, cli.rate)?)
    };
    Ok(match (&cli.board, cli.hw_sim) {
        (None, _) => Hardware::Physics(Box::new(physics()?)),
        (Some(file), true) => {
            let config = BoardConfig::load(file)?;
            Hardware::HwSim(Box::new(HwSim::new(config, physics()?)?))
        }
        (Some(file), false) => {
            let board = LinuxBoard::open_linux(file).map_err(|e| anyhow!("{e}"))?;
            Hardware::Linux(Box::new(Paced::new(board, cli.rate)))
        }
    })
}

/// Which side of UDP a link is: a server on its address, or a client of one target.
#[derive(Debug, Clone, Copy)]
enum Udp {
    In(SocketAddr),
    Out(SocketAddr),
}

async fn udp_link(
    ep: Udp,
    link: usize,
    tx: mpsc::Sender<Inbound>,
    mut rx: mpsc::Receiver<Vec<u8>>,
) -> Result<()> {
    let (sock, fixed) = match ep {
        Udp::In(a) => (tokio::net::UdpSocket::bind(a).await?, None),
        Udp::Out(a) => {
            let bind: SocketAddr = if a.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" }.parse()?;
            let sock = tokio::net::UdpSocket::bind(bind).await?;
            // Connected: the kernel delivers only the target's datagrams, so a stranger who
            // finds our port cannot command the vehicle through it.
            sock.connect(a).await?;
            (sock, Some(a))
        }
    };
    // udpin answers the peers that spoke MAVLink in the last 30 s (16 at most, the one heard
    // from longest ago makes room); udpout its one target.
    let mut peers = PeerTable::new(link::UDP_PEERS_MAX, link::UDP_PEER_TIMEOUT);
    let mut buf = vec![0u8; 65536];
    loop {
        tokio::select! {
            r = sock.recv_from(&mut buf) => {
                match r {
                    Ok((n, from)) => {
                        if fixed.is_none() {
                            peers.heard(from, Instant::now(), link::holds_frame(&buf[..n]));
                        }
                        if tx.send((link, 0, buf[..n].to_vec())).await.is_err() {
                            return Ok(());
                        }
                    }
                    // ICMP errors of udpout while nobody listens: keep going.
                    Err(e) => tracing::trace!("udp link {link}: {e}"),
                }
            }
            frame = rx.recv() => {
                let Some(frame) = frame else { return Ok(()) };
                match fixed {
                    Some(_) => { let _ = sock.send(&frame).await; }
                    None => {
                        for p in peers.current(Instant::now()) {
                            let _ = sock.send_to(&frame, p).await;
                        }
                    }
                }
            }
        }
    }
}

/// Carry one byte stream until it fails: chunks in, frames out. Returns when it closes.
async fn pump<S>(
    stream: S,
    link: usize,
    peer: u64,
    tx: &mpsc::Sender<Inbound>,
    rx: &mut mpsc::Receiver<Vec<u8>>,
) where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite,
{
    let (mut r, mut w) = tokio::io::split(stream);
    let mut buf = vec![0u8; 4096];
    loop {
        tokio::select! {
            n = r.read(&mut buf) => match n {
                Ok(0) | Err(_) => break,
                Ok(n) => if tx.send((link, peer, buf[..n].to_vec())).await.is_err() { break },
            },
            frame = rx.recv() => match frame {
                Some(f) => if w.write_all(&f).await.is_err() { break },
                None => break,
            },
        }
    }
    let _ = tx.send((link, peer, Vec::new())).await;
}

/// Keep a byte-stream link up: open it, carry it until it fails, wait `retry`, open again.
/// Frames for a link that is down are dropped, not replayed after it comes back.
async fn reconnecting<S, F, Fut>(
    name: String,
    retry: Duration,
    link: usize,
    tx: mpsc::Sender<Inbound>,
    mut rx: mpsc::Receiver<Vec<u8>>,
    mut open: F,
) -> Result<()>
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite,
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = std::io::Result<S>>,
{
    loop {
        match open().await {
            Ok(s) => {
                tracing::info!("{name} up");
                pump(s, link, 0, &tx, &mut rx).await;
                tracing::warn!("{name} down; retrying every {retry:?}");
            }
            Err(e) => tracing::debug!("{name}: {e}"),
        }
        tokio::time::sleep(retry).await;
        while rx.try_recv().is_ok() {}
        if tx.is_closed() {
            return Ok(());
        }
    }
}

/// How often a serial device that went away is looked for again.
const SERIAL_RETRY: Duration = Duration::from_millis(500);

/// Keep a serial link up: open the device when it is there, carry it until it fails, open it
/// again. As for [`reconnecting`], frames for the link while it is down are dropped.
async fn serial_link(
    name: String,
    device: PathBuf,
    baud: u32,
    link: usize,
    tx: mpsc::Sender<Inbound>,
    mut rx: mpsc::Receiver<Vec<u8>>,
) -> Result<()> {
    let mut dev = Reopener::new(&name, &device, baud, SERIAL_RETRY);
    loop {
        let port = dev
            .open(|| {
                while rx.try_recv().is_ok() {}
                !tx.is_closed()
            })
            .await;
        let Some(port) = port else { return Ok(()) };
        pump(port, link, 0, &tx, &mut rx).await;
        tracing::warn!("{name} down; reopening every {SERIAL_RETRY:?}");
        tokio::time::sleep(SERIAL_RETRY).await;
        while rx.try_recv().is_ok() {}
        if tx.is_closed() {
            return Ok(());
        }
    }
}

/// Clients a tcpin link serves at once; more are refused until one leaves.
const TCP_CLIENTS_MAX: usize = 16;

async fn tcp_in_link(
    addr: SocketAddr,
    link: usize,
    tx: mpsc::Sender<Inbound>,
    mut rx: mpsc::Receiver<Vec<u8>>,
) -> Result<()> {
    let listener = tokio::net::TcpListener::bind(addr).await?;
    let mut clients: Vec<mpsc::Sender<Vec<u8>>> = Vec::new();
    let mut next_peer: u64 = 1;
    let mut refused: u64 = 0;
    loop {
        tokio::select! {
            c = listener.accept() => {
                let Ok((s, from)) = c else { continue };
                clients.retain(|c| !c.is_closed());
                if clients.len() >= TCP_CLIENTS_MAX {
                    // Bounded: each client holds a task, a queue and a framer.
                    refused += 1;
                    if refused.is_power_of_two() {
                        tracing::warn!(
                            "tcpin:{addr}: {TCP_CLIENTS_MAX} clients already; {from} refused ({refused} so far)"
                        );
                    }
                    drop(s);
                    continue;
                }
                let _ = s.set_nodelay(true);
                tracing::info!("tcpin:{addr}: client {from}");
                let (ctx, mut crx) = mpsc::channel(1024);
                clients.push(ctx);
                let tx = tx.clone();
                let peer = next_peer;
                next_peer += 1;
                tokio::spawn(async move { pump(s, link, peer, &tx, &mut crx).await });
            }
            frame = rx.recv() => {
                let Some(f) = frame else { return Ok(()) };
                // A client that cannot keep up loses frames; a closed one is forgotten.
                clients.retain(|c| !matches!(c.try_send(f.clone()), Err(mpsc::error::TrySendError::Closed(_))));
            }
        }
    }
}

/// One clear line and exit status 1 for bad input or a failure, whatever RUST_BACKTRACE says.
fn main() {
    match run() {
        Ok(Ended::Stopped) => {}
        Ok(Ended::Reboot) => {
            let e = restart();
            eprintln!("autopilot: {e:#}");
            std::process::exit(1);
        }
        Err(e) => {
            eprintln!("autopilot: {e:#}");
            std::process::exit(1);
        }
    }
}

/// Set in the environment of an autopilot that restarted itself (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN).
const REBOOTED_ENV: &str = "KESTREL_REBOOTED";

/// How long a reboot waits for the link tasks to send what is queued (the ACK) before the
/// runtime stops, as ArduPilot's 200 ms before its reboot.
const REBOOT_DRAIN: Duration = Duration::from_millis(200);

/// How the process ended.
enum Ended {
    /// SIGINT, SIGTERM, or the board's end: exit.
    Stopped,
    /// A reboot was accepted: start again.
    Reboot,
}

/// The reboot: the same program with the same arguments in this process (execv keeps the PID,
/// so a supervisor's child handle, `sitl up`'s, stays valid). Everything was stopped first: the
/// control thread (motors off), the writer (files written), the links' runtime; std and tokio
/// open every descriptor close-on-exec, so no socket survives into the new image. Returns only
/// if the exec failed.
fn restart() -> anyhow::Error {
    use std::os::unix::process::CommandExt;
    let mut args = std::env::args_os();
    let arg0 = args.next().unwrap_or_else(|| "autopilot".into());
    tracing::info!("rebooting: starting again with the same arguments");
    // /proc/self/exe is this very binary even if the file was replaced or removed since.
    let err = std::process::Command::new("/proc/self/exe")
        .arg0(arg0)
        .args(args)
        .env(REBOOTED_ENV, "1")
        .exec();
    anyhow!(err).context("restarting the autopilot (exec of /proc/self/exe)")
}

fn run() -> Result<Ended> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let ports = InstancePorts::of(u16::from(cli.instance))
        .ok_or_else(|| anyhow!("--instance {}: no ports for it", cli.instance))?;
    let sim_addr = physics_address(&cli, ports)?;
    let links = links_of(&cli, ports)?;
    let params = load_params(&cli)?;
    let signing_path = signing_path(&cli);
    let stored_key = load_signing(signing_path.as_deref())?;
    let sysid = params.get(autopilot_core::params::Id::SysidThismav) as u8;
    let mut services = services(params, &links, stored_key, cli.tlog.is_some());
    let log_dir = Arc::new(
        log_dir::LogDir::open(&cli.log_dir)
            .with_context(|| format!("--log-dir {}", cli.log_dir.display()))?,
    );
    services.set_log_store(Arc::new(log_store::DirStore(log_dir.clone())));
    load_mission(
        &mut services,
        mission_path(cli.params.as_deref()).as_deref(),
    )?;
    let hardware = hardware(&cli, sim_addr)?;
    let (log, log_thread) = log_writer::start(log_dir.clone())?;

    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let (inbound, outbound) = start_links(&runtime, &links)?;
    let (persist, writer_thread) = start_writer(&cli, signing_path);
    let stop = Arc::new(AtomicBool::new(false));
    let reboot = Arc::new(AtomicBool::new(false));
    stop_on_panic(stop.clone());
    let links_end = Links {
        inbound,
        outbound,
        persist,
        log,
        logging: cli.tlog.is_some(),
        stop: stop.clone(),
        reboot: reboot.clone(),
        dropped_out: 0,
    };
    let rate = cli.rate;
    let names: Vec<&str> = links.iter().map(|(url, _)| url.as_str()).collect();
    let on = match (&cli.board, cli.hw_sim) {
        (None, _) => format!("physics link {sim_addr}"),
        (Some(b), true) => format!("{} over device models, plant {sim_addr}", b.display()),
        (Some(b), false) => format!("board {}", b.display()),
    };
    tracing::info!("sysid {sysid}, {on}, links: {}", names.join(", "));
    let (ended_tx, ended) = tokio::sync::oneshot::channel();
    let control_thread = std::thread::Builder::new()
        .name("control".into())
        .spawn(move || {
            let r = control(services, hardware, rate, links_end);
            let _ = ended_tx.send(());
            r
        })?;

    wait_for_stop(&runtime, ended)?;
    tracing::info!("stopping");
    stop.store(true, Ordering::Relaxed);
    control_thread
        .join()
        .map_err(|_| anyhow!("control thread panicked"))??;
    writer_thread
        .join()
        .map_err(|_| anyhow!("writer thread panicked"))??;
    // The control thread's end of the log queue is gone with it: what was queued is written
    // and the file closed before the process ends or starts again.
    log_thread
        .join()
        .map_err(|_| anyhow!("log writer thread panicked"))?;
    let mut rebooting = reboot.load(Ordering::Relaxed);
    if rebooting {
        // The links still run: the reboot's ACK and last texts go out. A SIGINT or SIGTERM
        // meanwhile (a supervisor stopping us) is an exit, not a restart.
        let signalled = runtime.block_on(async {
            use tokio::signal::unix::{SignalKind, signal};
            let mut term = signal(SignalKind::terminate())?;
            Ok::<_, anyhow::Error>(tokio::select! {
                _ = tokio::signal::ctrl_c() => true,
                _ = term.recv() => true,
                _ = tokio::time::sleep(REBOOT_DRAIN) => false,
            })
        })?;
        rebooting = !signalled;
    }
    runtime.shutdown_timeout(Duration::from_millis(200));
    Ok(if rebooting {
        Ended::Reboot
    } else {
        Ended::Stopped
    })
}

/// A panic on any thread stops the flight loop, which switches the motors off as it ends
/// (the control thread's own panic is caught by the loop's guard as it unwinds). The default
/// hook still prints the panic.
fn stop_on_panic(stop: Arc<AtomicBool>) {
    let previous = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        stop.store(true, Ordering::Relaxed);
        previous(info);
    }));
}

/// The plant's address: `--sim` (a name is resolved once) or 127.0.0.1 on the instance's
/// physics port.
fn physics_address(cli: &Cli, ports: InstancePorts) -> Result<SocketAddr> {
    let sim = cli
        .sim
        .clone()
        .unwrap_or_else(|| format!("127.0.0.1:{}", ports.physics));
    std::net::ToSocketAddrs::to_socket_addrs(&sim)
        .with_context(|| format!("--sim {sim:?}"))?
        .next()
        .ok_or_else(|| anyhow!("--sim {sim:?} resolves to nothing"))
}

/// Every `--link` as given and parsed, or the instance's two defaults (GCS and API ports).
fn links_of(cli: &Cli, ports: InstancePorts) -> Result<Vec<(String, Link)>> {
    let urls = if cli.links.is_empty() {
        vec![
            format!("udpout:127.0.0.1:{}", ports.gcs),
            format!("udpout:127.0.0.1:{}", ports.api),
        ]
    } else {
        cli.links.clone()
    };
    urls.into_iter()
        .map(|url| {
            let link = url.parse::<Link>()?;
            Ok((url, link))
        })
        .collect()
}

/// The parameters: the defaults, SYSID_THISMAV from `--instance`, then the parameter file
/// (after removing the temporary files a killed writer left next to it).
fn load_params(cli: &Cli) -> Result<Params> {
    let mut params = Params::default();
    // SYSID_THISMAV follows --instance unless the parameter file says otherwise.
    params
        .set("SYSID_THISMAV", f64::from(1 + cli.instance))
        .map_err(|e| anyhow!("--instance {}: {e}", cli.instance))?;
    let Some(p) = &cli.params else {
        return Ok(params);
    };
    remove_stale_temps(p);
    match std::fs::read(p) {
        Ok(bytes) => {
            let problems = mav::params::apply_file(&mut params, &bytes);
            // A file may hold anything: name the first problems, count the rest.
            const SHOWN: usize = 50;
            for e in problems.iter().take(SHOWN) {
                let what = if e.skipped { "skipped" } else { "warning" };
                tracing::warn!("{}:{}: {}; {what}", p.display(), e.line, e.reason);
            }
            if problems.len() > SHOWN {
                tracing::warn!(
                    "{}: {} more problems not shown",
                    p.display(),
                    problems.len() - SHOWN
                );
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            tracing::info!("{} does not exist yet; starting from defaults", p.display());
        }
        Err(e) => return Err(e).with_context(|| format!("reading {}", p.display())),
    }
    Ok(params)
}

/// `--signing`, or the parameter file + `.signing`.
fn signing_path(cli: &Cli) -> Option<PathBuf> {
    cli.signing.clone().or_else(|| {
        cli.params.as_ref().map(|p| {
            let mut s = p.as_os_str().to_owned();
            s.push(".signing");
            PathBuf::from(s)
        })
    })
}

/// The mission store file: the parameter file + `.mission`.
fn mission_path(params: Option<&Path>) -> Option<PathBuf> {
    params.map(|p| {
        let mut s = p.as_os_str().to_owned();
        s.push(".mission");
        PathBuf::from(s)
    })
}

/// The stored mission, fence and rally lists; a corrupt file is reported (file and line)
/// and the vehicle starts with none, as a missing one.
fn load_mission(services: &mut Services, path: Option<&Path>) -> Result<()> {
    let Some(p) = path else { return Ok(()) };
    remove_stale_temps(p);
    match std::fs::read(p) {
        Ok(bytes) => {
            if let Err(e) = services.load_mission(&bytes) {
                tracing::warn!(
                    "{}:{}: {}; starting with no mission",
                    p.display(),
                    e.line,
                    e.reason
                );
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e).with_context(|| format!("reading {}", p.display())),
    }
}

/// The stored signing key, if there is a signing file and it holds one.
fn load_signing(path: Option<&Path>) -> Result<Option<SigningKey>> {
    let Some(p) = path else { return Ok(None) };
    remove_stale_temps(p);
    read_signing(p)
}

/// The core, configured with one link per URL (in order: link n streams at SRn_*).
fn services(
    params: Params,
    links: &[(String, Link)],
    signing: Option<SigningKey>,
    log_received: bool,
) -> Services {
    let sysid = params.get(autopilot_core::params::Id::SysidThismav) as u8;
    let config = mav::Config {
        sysid,
        links: links
            .iter()
            .map(|(url, link)| LinkConfig {
                name: url.clone(),
                carrier: carrier(&link.endpoint),
                trusted: link.trusted,
            })
            .collect(),
        signing,
        signing_epoch_base: signing_epoch_now(),
        log_received,
    };
    Services::new(params, config)
}

/// The physics link's socket: private to the plant (loopback when the plant is local), and
/// connected, so the kernel drops every datagram that is not from the plant's address.
fn physics_client(sim_addr: SocketAddr, timeout_ms: u64) -> Result<UdpSocket> {
    let bind: SocketAddr = match sim_addr.ip() {
        ip if ip.is_loopback() => SocketAddr::new(ip, 0),
        std::net::IpAddr::V4(_) => "0.0.0.0:0".parse()?,
        std::net::IpAddr::V6(_) => "[::]:0".parse()?,
    };
    let sock = UdpSocket::bind(bind).context("binding the physics link socket")?;
    sock.connect(sim_addr)
        .with_context(|| format!("connecting the physics link socket to {sim_addr}"))?;
    sock.set_read_timeout(Some(Duration::from_millis(timeout_ms.max(1))))?;
    Ok(sock)
}

/// A link's task, boxed: the links are of different kinds.
type LinkTask = std::pin::Pin<Box<dyn std::future::Future<Output = Result<()>> + Send>>;

/// The control loop's ends of the links' channels: one inbound for all, one outbound per link.
type LinkEnds = (mpsc::Receiver<Inbound>, Vec<mpsc::Sender<Vec<u8>>>);

/// Starts one task per link on `runtime`: the control loop's end of their channels (one
/// inbound for all, one outbound per link, in link order).
fn start_links(runtime: &tokio::runtime::Runtime, links: &[(String, Link)]) -> Result<LinkEnds> {
    let (in_tx, in_rx) = mpsc::channel::<Inbound>(4096);
    let mut outbound = Vec::new();
    for (i, (name, link)) in links.iter().enumerate() {
        let (tx, rx) = mpsc::channel::<Vec<u8>>(1024);
        outbound.push(tx);
        let task = link_task(name, &link.endpoint, i, in_tx.clone(), rx)?;
        let name = name.clone();
        runtime.spawn(async move {
            if let Err(e) = task.await {
                tracing::error!("link {name}: {e:#}");
            }
        });
    }
    Ok((in_rx, outbound))
}

/// Link `i`'s task. What can only fail at start fails here, fatally (a udpin port in use, a
/// udpout name that resolves to nothing); later failures are the task's, logged.
fn link_task(
    name: &str,
    ep: &Endpoint,
    i: usize,
    in_tx: mpsc::Sender<Inbound>,
    rx: mpsc::Receiver<Vec<u8>>,
) -> Result<LinkTask> {
    Ok(match ep.clone() {
        Endpoint::UdpIn(a) => {
            let s = std::net::UdpSocket::bind(a)
                .with_context(|| format!("link {name}: binding {a}"))?;
            drop(s);
            Box::pin(udp_link(Udp::In(a), i, in_tx, rx))
        }
        Endpoint::UdpOut(a) => {
            let to = a
                .resolve()
                .with_context(|| format!("link {name}: resolving {a}"))?;
            Box::pin(udp_link(Udp::Out(to), i, in_tx, rx))
        }
        Endpoint::TcpIn(a) => Box::pin(tcp_in_link(a, i, in_tx, rx)),
        // A name is resolved again at every connect: a ground station that moved is found.
        Endpoint::TcpOut(a) => Box::pin(reconnecting(
            name.to_owned(),
            Duration::from_secs(1),
            i,
            in_tx,
            rx,
            move || {
                let a = a.to_string();
                async move {
                    let s = tokio::net::TcpStream::connect(a).await?;
                    s.set_nodelay(true)?;
                    Ok(s)
                }
            },
        )),
        Endpoint::Serial { device, baud } => {
            Box::pin(serial_link(name.to_owned(), device, baud, i, in_tx, rx))
        }
    })
}

/// The writer thread and the control loop's end of its queue.
fn start_writer(
    cli: &Cli,
    signing: Option<PathBuf>,
) -> (PersistTx, std::thread::JoinHandle<Result<()>>) {
    let persist = Arc::new(Persist {
        state: std::sync::Mutex::new((PersistQueue::default(), false)),
        ready: std::sync::Condvar::new(),
    });
    let thread = {
        let (p, t) = (cli.params.clone(), cli.tlog.clone());
        let persist = persist.clone();
        std::thread::spawn(move || writer(persist, p, signing, t))
    };
    (PersistTx(persist), thread)
}

/// Returns on SIGINT or SIGTERM, or when the control thread ended by itself (its board
/// failed: the motors are off and the process exits with the error).
fn wait_for_stop(
    runtime: &tokio::runtime::Runtime,
    ended: tokio::sync::oneshot::Receiver<()>,
) -> Result<()> {
    runtime.block_on(async {
        use tokio::signal::unix::{SignalKind, signal};
        let mut term = signal(SignalKind::terminate())?;
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
            _ = ended => {}
        }
        Ok::<_, anyhow::Error>(())
    })
}

#[cfg(test)]
mod setup_tests {
    use super::*;

    fn cli(args: &[&str]) -> Cli {
        Cli::try_parse_from(std::iter::once("autopilot").chain(args.iter().copied())).unwrap()
    }

    #[test]
    fn the_default_links_and_plant_follow_the_instance() {
        let c = cli(&["--instance", "3"]);
        let ports = InstancePorts::of(3).unwrap();
        let urls: Vec<String> = links_of(&c, ports)
            .unwrap()
            .into_iter()
            .map(|(u, _)| u)
            .collect();
        assert_eq!(urls, ["udpout:127.0.0.1:14580", "udpout:127.0.0.1:14543"]);
        assert_eq!(
            physics_address(&c, ports).unwrap(),
            "127.0.0.1:9032".parse().unwrap()
        );
        // Given links replace the defaults; a bad one is refused with the grammar's reason.
        let given = cli(&["--link", "tcpout:localhost:5760?trusted"]);
        let links = links_of(&given, ports).unwrap();
        assert_eq!(links.len(), 1);
        assert!(links[0].1.trusted);
        let e = links_of(&cli(&["--link", "serial:/dev/ttyUSB0:0"]), ports).unwrap_err();
        assert!(e.to_string().contains("baud 0"), "{e}");
    }

    #[test]
    fn the_signing_file_reads_back_what_the_writer_wrote() {
        let dir = std::env::temp_dir().join(format!("autopilot-signing-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("v.params.signing");
        let k = SigningKey {
            key: [0x5a; 32],
            timestamp: 42,
        };
        write_atomic(
            &path,
            key::format_state(&k.key, k.timestamp).as_bytes(),
            None,
        )
        .unwrap();
        // No Debug on a key (it would print the secret): compared, not shown.
        assert!(read_signing(&path).unwrap() == Some(k));
        // Others could read it (no mode given): tightened on reading.
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, SIGNING_FILE_MODE);
        // Signing switched off leaves an empty file: a vehicle without a key, not an error.
        write_atomic(&path, b"", Some(SIGNING_FILE_MODE)).unwrap();
        assert!(read_signing(&path).unwrap().is_none());
        std::fs::write(&path, "abc 1\n").unwrap();
        let e = format!("{:#}", read_signing(&path).unwrap_err());
        assert!(e.contains("the key must be 64 hex digits"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
