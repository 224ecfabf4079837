//! `gcs-bridge`: the MAVLink router binary.

use std::path::PathBuf;

use anyhow::Context;
use clap::Parser;
use gcs_bridge::supervisor::{self, Sources};

/// A MAVLink router for companion computers and telemetry radios.
///
/// Forwards MAVLink 1 and 2 between endpoints by MAVLink's routing rules: broadcast to every
/// endpoint but the one it came from, addressed messages only where the target system lives.
/// Frames it does not know are forwarded intact, signed frames byte for byte. Serial devices
/// that vanish are reopened when they return; the process never exits on a lost link.
#[derive(Parser, Debug)]
#[command(
    version,
    after_help = "ENDPOINT URLS:
  udpin:IP:PORT      UDP server: ground stations send to it; each sender of MAVLink is a peer
                     (64 at most), forgotten after peer_timeout_s (10 s) of silence,
                     re-learned at once on a new port
  udpout:IP:PORT     UDP client: sends to IP:PORT from a socket connected to it, takes
                     replies from IP:PORT only
  tcpin:IP:PORT      TCP server, any number of clients
  tcpout:IP:PORT     TCP client, reconnects with backoff (0.25 s doubling to 5 s)
  serial:DEV:BAUD    serial device, e.g. serial:/dev/serial/by-id/usb-3DR_Radio-if00:57600;
                     its output is paced at BAUD/10 bytes/s with priority for HEARTBEAT and
                     COMMAND_* over streams (whole frames only)

EXAMPLES:
  gcs-bridge --endpoint serial:/dev/ttyUSB0:57600 --endpoint udpin:0.0.0.0:14550
  gcs-bridge --config /etc/gcs-bridge.toml --stats-socket /run/gcs-bridge.sock

SIGNALS:
  SIGHUP reloads the config file (a bad file is reported and the running config kept),
  SIGUSR1 logs a stats line per endpoint, SIGTERM/SIGINT end cleanly with logs flushed.
  Logging verbosity: RUST_LOG=debug. The config file format is in docs/gcs-bridge.md."
)]
struct Cli {
    /// TOML configuration file (endpoints, filters, signing, QoS, tlog).
    #[arg(short, long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// An endpoint URL (repeatable), added to the file's endpoints.
    #[arg(short, long = "endpoint", value_name = "URL")]
    endpoints: Vec<String>,
    /// Write a .tlog of all routed traffic into DIR.
    #[arg(long, value_name = "DIR")]
    tlog: Option<PathBuf>,
    /// Drop identical frames seen again within MS milliseconds (redundant links).
    #[arg(long, value_name = "MS")]
    dedup_ms: Option<u64>,
    /// Serve JSON counters to whoever connects to this Unix socket.
    #[arg(long, value_name = "PATH")]
    stats_socket: Option<PathBuf>,
    /// Log a counters line per endpoint every SECS seconds.
    #[arg(long, value_name = "SECS")]
    stats_interval: Option<f64>,
    /// Check the configuration and exit.
    #[arg(long)]
    check: bool,
}

fn main() -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let sources = Sources {
        file: cli.config,
        endpoints: cli.endpoints,
        tlog_dir: cli.tlog,
        dedup_ms: cli.dedup_ms,
        stats_socket: cli.stats_socket,
        stats_interval: cli.stats_interval,
    };
    let cfg = sources.load()?;
    if cfg.endpoints.is_empty() {
        anyhow::bail!("no endpoints: give --endpoint URL or --config FILE (see --help)");
    }
    if cli.check {
        println!("configuration ok: {} endpoints", cfg.endpoints.len());
        return Ok(());
    }
    // One runtime thread for the stream links, the supervisor and the signals; UDP is served
    // by a thread of its own outside tokio (`endpoint::udp`), the hub shared behind one lock.
    // A frame is forwarded by the thread that read it.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let local = tokio::task::LocalSet::new();
    // The supervisor runs as a task of its own: the future given to `block_on` is polled at
    // every wake-up of any task (every datagram, at light load), and the supervisor's select!
    // over signals, timers and the stats socket costs more than routing a frame.
    let supervisor = local.spawn_local(supervisor::run(sources, cfg));
    local
        .block_on(&rt, supervisor)
        .context("supervisor task")??;
    Ok(())
}
