//! The 3-D view (docs/view.md): a page any browser opens, served by the simulator itself, that
//! draws every vehicle of `sitl up` live or a recorded run (`sitl view FILE`).
//!
//! - [`state`]: the latest state of each vehicle, written by the plant thread and by the
//!   vehicle's telemetry ([`mavlink`]), read by the viewers; never a queue.
//! - [`server`]: HTTP and the WebSocket (axum), on its own thread.
//! - [`plan`]: the vehicle's mission and fence, downloaded over its link.
//! - [`schema`]: the messages; [`replay`]: recorded runs as frames; [`assets`]: the page.

pub mod assets;
pub mod mavlink;
pub mod plan;
pub mod replay;
pub mod schema;
pub mod server;
pub mod state;

use std::fmt;
use std::net::SocketAddr;
use std::str::FromStr;

/// First port of the view: instance N serves on 8080 + N.
pub const BASE_PORT: u16 = 8080;

/// Where the view is served (`--web ADDR:PORT`), or not at all (`--web off`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Web {
    /// No page.
    Off,
    /// The default for an instance: 127.0.0.1:8080+N; a taken port is a warning.
    Default,
    /// This address; a taken port is an error.
    At(SocketAddr),
}

impl Web {
    /// The address to serve on for first instance `instance`, if any.
    pub fn addr(self, instance: u16) -> Option<SocketAddr> {
        match self {
            Web::Off => None,
            Web::Default => Some(SocketAddr::from((
                [127, 0, 0, 1],
                BASE_PORT.saturating_add(instance),
            ))),
            Web::At(a) => Some(a),
        }
    }
}

impl FromStr for Web {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("off") {
            return Ok(Web::Off);
        }
        if s == "default" {
            return Ok(Web::Default);
        }
        s.parse().map(Web::At).map_err(|_| {
            format!(
                "--web takes ADDR:PORT (e.g. 127.0.0.1:8080, 0.0.0.0:8080) or `off`, found `{s}`"
            )
        })
    }
}

impl fmt::Display for Web {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Web::Off => write!(f, "off"),
            Web::Default => write!(f, "default"),
            Web::At(a) => write!(f, "{a}"),
        }
    }
}

/// The URL a browser opens for a server at `addr` (an unspecified address as loopback).
pub fn url(addr: SocketAddr) -> String {
    let mut addr = addr;
    if addr.ip().is_unspecified() {
        addr.set_ip(std::net::Ipv4Addr::LOCALHOST.into());
    }
    format!("http://{addr}/")
}

/// Serves a recorded run (`sitl view FILE`, `sitl scenario --view`) at `addr` until SIGINT or
/// SIGTERM: the page plays `frames` of the one vehicle `vehicle` describes. Prints the URL;
/// `open` also hands it to the desktop's browser (`xdg-open`) when there is one.
pub fn serve_replay(
    addr: SocketAddr,
    title: &str,
    vehicle: schema::VehicleInfo,
    frames: &[schema::Frame],
    open: bool,
) -> std::io::Result<()> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, stop.clone())?;
    }
    let session = schema::Session {
        schema: schema::SCHEMA_VERSION,
        source: schema::Source::Replay,
        title: title.to_owned(),
        vehicles: vec![vehicle],
    };
    let json = serde_json::to_string(frames).map_err(std::io::Error::other)?;
    let server = server::spawn(addr, &session, server::Content::Replay(json), stop)?;
    let url = url(server.addr);
    let duration = frames.last().map_or(0.0, |f| f.t_s);
    println!(
        "3-D view of {title} ({duration:.1} s, {} frames): {url}   Ctrl-C stops.",
        frames.len()
    );
    if open {
        open_browser(&url);
    }
    server.join();
    Ok(())
}

/// Hands `url` to the desktop's browser (`xdg-open`) on a thread of its own; a missing or
/// failing `xdg-open` (a machine with no desktop) is a warning naming the URL.
fn open_browser(url: &str) {
    let url = url.to_owned();
    let opener = move || match std::process::Command::new("xdg-open").arg(&url).status() {
        Ok(s) if s.success() => {}
        Ok(s) => tracing::warn!("could not open a browser (xdg-open: {s}): open {url} yourself"),
        Err(e) => tracing::warn!("could not open a browser (xdg-open: {e}): open {url} yourself"),
    };
    if let Err(e) = std::thread::Builder::new()
        .name("xdg-open".into())
        .spawn(opener)
    {
        tracing::warn!("could not open a browser ({e})");
    }
}
