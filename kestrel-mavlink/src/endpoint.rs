//! The link URL grammar of both programs (`autopilot --link`, `gcs-bridge --endpoint` and the
//! bridge's `url =` keys), and the per-instance default ports.
//!
//! `SCHEME:ADDRESS[?trusted]`:
//!
//! - `udpin:IP:PORT`, `tcpin:IP:PORT`: a server bound to an IP literal (IPv6 in brackets,
//!   `[::1]:14550`); a name is refused, since what a name binds to is the resolver's guess.
//! - `udpout:HOST:PORT`, `tcpout:HOST:PORT`: a client; HOST is an IP literal or a DNS name, as
//!   MAVProxy's `--out udpout:host:port` takes it. A name is resolved when the link starts
//!   (udpout: once, its socket is connected to that address) or at every connect (tcpout).
//! - `serial:DEVICE:BAUD`: the baud is after the last colon (`/dev/serial/by-path` names hold
//!   colons) and must be one the serial link can set ([`SERIAL_BAUDS`]).
//! - Port 0 is refused everywhere (no peer can reach an ephemeral port it is not told of), and
//!   so is baud 0.
//! - `?trusted` (the autopilot's only flag) lets the link set the signing key; a program that
//!   has no use for it refuses it ([`Endpoint::from_str`]).

use std::fmt;
use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use std::str::FromStr;

/// Bauds the serial link sets (the termios speeds Linux names), slowest first.
pub const SERIAL_BAUDS: [u32; 21] = [
    1200, 2400, 4800, 9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600,
    1000000, 1152000, 1500000, 2000000, 2500000, 3000000, 3500000, 4000000,
];

/// Whether `baud` is one the serial link can set.
pub fn serial_baud_supported(baud: u32) -> bool {
    SERIAL_BAUDS.contains(&baud)
}

/// Where a client link sends: an IP literal, or a DNS name resolved when the link starts.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Address {
    /// `IP:PORT` (`[IPv6]:PORT`).
    Ip(SocketAddr),
    /// `NAME:PORT`.
    Name {
        /// The host name, checked to be a DNS name.
        host: String,
        /// The port, not 0.
        port: u16,
    },
}

impl fmt::Display for Address {
    /// `IP:PORT` or `NAME:PORT`: what `ToSocketAddrs` and tokio's `lookup_host` take.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Address::Ip(a) => write!(f, "{a}"),
            Address::Name { host, port } => write!(f, "{host}:{port}"),
        }
    }
}

impl Address {
    /// The address to use now (blocking for a name: the resolver's first answer).
    pub fn resolve(&self) -> std::io::Result<SocketAddr> {
        match self {
            Address::Ip(a) => Ok(*a),
            Address::Name { host, port } => {
                std::net::ToSocketAddrs::to_socket_addrs(&(host.as_str(), *port))?
                    .next()
                    .ok_or_else(|| {
                        std::io::Error::new(
                            std::io::ErrorKind::NotFound,
                            format!("{host} resolves to no address"),
                        )
                    })
            }
        }
    }
}

/// Where a link's traffic goes.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Endpoint {
    /// `udpin:IP:PORT`: a UDP server; peers are learned from the datagrams they send.
    UdpIn(SocketAddr),
    /// `udpout:HOST:PORT`: a UDP client of one address.
    UdpOut(Address),
    /// `tcpin:IP:PORT`: a TCP server for several clients.
    TcpIn(SocketAddr),
    /// `tcpout:HOST:PORT`: a TCP client that reconnects.
    TcpOut(Address),
    /// `serial:DEVICE:BAUD`: a serial device, reopened when it comes back.
    Serial {
        /// Device path.
        device: PathBuf,
        /// Baud rate, one of [`SERIAL_BAUDS`].
        baud: u32,
    },
}

/// A link URL: where, and whether the link is trusted with the signing key.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct Link {
    /// Where.
    pub endpoint: Endpoint,
    /// `?trusted`: SETUP_SIGNING is accepted on it (the key travels in clear: local links
    /// only).
    pub trusted: bool,
}

/// A URL that could not be parsed: the URL and the reason, one text for both programs.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "bad endpoint {url:?}: {reason} (expected udpin:IP:PORT, udpout:HOST:PORT, tcpin:IP:PORT, \
     tcpout:HOST:PORT or serial:DEVICE:BAUD)"
)]
pub struct EndpointError {
    url: String,
    reason: String,
}

impl EndpointError {
    /// Why it was refused.
    pub fn reason(&self) -> &str {
        &self.reason
    }
}

const TRUSTED: &str = "?trusted";

fn ip_port(rest: &str) -> Result<SocketAddr, String> {
    let a: SocketAddr = rest.parse().map_err(|_| {
        if rest.contains('[') || rest.matches(':').count() == 1 {
            format!("{rest:?} is not IP:PORT")
        } else {
            format!("{rest:?} is not IP:PORT (an IPv6 address goes in brackets: [::1]:14550)")
        }
    })?;
    if a.port() == 0 {
        return Err("port 0 is not a port a peer can reach".into());
    }
    Ok(a)
}

/// A DNS name as RFC 1123 has them: labels of letters, digits and inner hyphens, the last
/// not all digits (the resolver reads `1.2.3` as the address 1.2.0.3).
fn is_host_name(host: &str) -> bool {
    host.len() <= 253
        && !host
            .rsplit('.')
            .next()
            .is_some_and(|tld| tld.bytes().all(|b| b.is_ascii_digit()))
        && host.split('.').all(|label| {
            !label.is_empty()
                && label.len() <= 63
                && label
                    .bytes()
                    .all(|b| b.is_ascii_alphanumeric() || b == b'-')
                && !label.starts_with('-')
                && !label.ends_with('-')
        })
}

fn host_port(rest: &str) -> Result<Address, String> {
    if let Ok(a) = rest.parse::<SocketAddr>() {
        return if a.port() == 0 {
            Err("port 0 is not a port a peer can reach".into())
        } else {
            Ok(Address::Ip(a))
        };
    }
    let (host, port) = rest
        .rsplit_once(':')
        .ok_or_else(|| format!("{rest:?} is not HOST:PORT"))?;
    if host.contains(':') || host.starts_with('[') {
        return Err(format!(
            "{rest:?} is not HOST:PORT (an IPv6 address goes in brackets: [::1]:14550)"
        ));
    }
    if host.parse::<IpAddr>().is_ok() || !is_host_name(host) {
        return Err(format!("{host:?} is neither an IP address nor a host name"));
    }
    let port: u16 = port
        .parse()
        .map_err(|_| format!("port {port:?} is not a number from 1 to 65535"))?;
    if port == 0 {
        return Err("port 0 is not a port a peer can reach".into());
    }
    Ok(Address::Name {
        host: host.to_owned(),
        port,
    })
}

fn serial(rest: &str) -> Result<Endpoint, String> {
    let (device, baud) = rest
        .rsplit_once(':')
        .ok_or_else(|| "no baud rate (serial:DEVICE:BAUD)".to_string())?;
    if device.is_empty() {
        return Err("empty device".into());
    }
    let baud: u32 = baud
        .parse()
        .map_err(|_| format!("baud rate {baud:?} is not a number"))?;
    if !serial_baud_supported(baud) {
        let list: Vec<String> = SERIAL_BAUDS.iter().map(u32::to_string).collect();
        return Err(format!(
            "baud {baud} is not one the serial link can set ({})",
            list.join(", ")
        ));
    }
    Ok(Endpoint::Serial {
        device: device.into(),
        baud,
    })
}

impl FromStr for Link {
    type Err = EndpointError;

    fn from_str(url: &str) -> Result<Link, EndpointError> {
        let err = |reason: String| EndpointError {
            url: url.to_owned(),
            reason,
        };
        let (body, trusted) = match url.strip_suffix(TRUSTED) {
            Some(b) => (b, true),
            None => (url, false),
        };
        if body.contains('?') {
            return Err(err("unknown flag (the only one is ?trusted)".into()));
        }
        let (scheme, rest) = body
            .split_once(':')
            .ok_or_else(|| err("no scheme".into()))?;
        let endpoint = match scheme {
            "udpin" => Endpoint::UdpIn(ip_port(rest).map_err(err)?),
            "udpout" => Endpoint::UdpOut(host_port(rest).map_err(err)?),
            "tcpin" => Endpoint::TcpIn(ip_port(rest).map_err(err)?),
            "tcpout" => Endpoint::TcpOut(host_port(rest).map_err(err)?),
            "serial" => serial(rest).map_err(err)?,
            other => return Err(err(format!("unknown scheme {other:?}"))),
        };
        Ok(Link { endpoint, trusted })
    }
}

impl FromStr for Endpoint {
    type Err = EndpointError;

    /// A URL without flags: for a program (the bridge) that takes no SETUP_SIGNING.
    fn from_str(url: &str) -> Result<Endpoint, EndpointError> {
        let link: Link = url.parse()?;
        if link.trusted {
            return Err(EndpointError {
                url: url.to_owned(),
                reason: "?trusted is the autopilot's flag (it sets who may send SETUP_SIGNING); \
                         the bridge takes no flags"
                    .into(),
            });
        }
        Ok(link.endpoint)
    }
}

/// The ports a vehicle of instance N uses by default, as `sitl up`, `sitl serve` and the
/// autopilot's defaults compute them: physics 9002 + 10·N, GCS 14550 + 10·N, API 14540 + N
/// (as PX4: adding 10·N would land on instance N−1's GCS port), the plant's control port
/// 9003 + 10·N.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InstancePorts {
    /// The plant's physics link (ArduPilot JSON SITL), UDP.
    pub physics: u16,
    /// Ground stations (QGroundControl, MAVProxy), UDP.
    pub gcs: u16,
    /// Scripts (pymavlink, MAVSDK), UDP.
    pub api: u16,
    /// The plant's control port (`sitl ctl`: a hand on the frame, the transmitter), UDP on
    /// loopback.
    pub plant_control: u16,
}

impl InstancePorts {
    /// Instance 0's ports.
    pub const BASE: InstancePorts = InstancePorts {
        physics: 9002,
        gcs: 14550,
        api: 14540,
        plant_control: 9003,
    };

    /// Instances below this keep their API ports clear of every GCS port.
    pub const MAX_INSTANCES: u16 = 10;

    /// The ports of `instance`; None when one would pass 65535.
    pub fn of(instance: u16) -> Option<InstancePorts> {
        let b = InstancePorts::BASE;
        let ten = instance.checked_mul(10)?;
        Some(InstancePorts {
            physics: b.physics.checked_add(ten)?,
            gcs: b.gcs.checked_add(ten)?,
            api: b.api.checked_add(instance)?,
            plant_control: b.plant_control.checked_add(ten)?,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn link(url: &str) -> Link {
        url.parse().unwrap_or_else(|e| panic!("{url}: {e}"))
    }

    fn reason(url: &str) -> String {
        url.parse::<Link>().unwrap_err().reason().to_owned()
    }

    #[test]
    fn every_scheme_parses() {
        let ip = |s: &str| s.parse::<SocketAddr>().unwrap();
        assert_eq!(
            link("udpin:0.0.0.0:14550").endpoint,
            Endpoint::UdpIn(ip("0.0.0.0:14550"))
        );
        assert_eq!(
            link("udpout:127.0.0.1:14550").endpoint,
            Endpoint::UdpOut(Address::Ip(ip("127.0.0.1:14550")))
        );
        assert_eq!(
            link("tcpin:[::1]:5760").endpoint,
            Endpoint::TcpIn(ip("[::1]:5760"))
        );
        assert_eq!(
            link("tcpout:gcs.local:5760").endpoint,
            Endpoint::TcpOut(Address::Name {
                host: "gcs.local".into(),
                port: 5760
            })
        );
        assert_eq!(
            link("udpout:[fe80::1]:14550").endpoint,
            Endpoint::UdpOut(Address::Ip(ip("[fe80::1]:14550")))
        );
        assert_eq!(
            link("serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0:57600").endpoint,
            Endpoint::Serial {
                device: "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0".into(),
                baud: 57600
            }
        );
        let t = link("udpin:127.0.0.1:14550?trusted");
        assert!(t.trusted);
        assert!(!link("udpin:127.0.0.1:14550").trusted);
    }

    /// The forms the two old parsers disagreed on, decided once.
    #[test]
    fn what_is_refused_is_refused_with_its_reason() {
        assert!(reason("udp:1.2.3.4:5").contains("unknown scheme \"udp\""));
        assert!(reason("udpin").contains("no scheme"));
        assert!(reason("serial:/dev/ttyUSB0").contains("no baud"));
        assert!(reason("serial:/dev/ttyUSB0:0").contains("baud 0 is not one"));
        assert!(reason("serial:/dev/ttyUSB0:57601").contains("baud 57601 is not one"));
        assert!(reason("serial:/dev/ttyUSB0:fast").contains("not a number"));
        assert!(reason("serial::57600").contains("empty device"));
        // A server binds an IP, never a name.
        assert!(reason("udpin:localhost:14550").contains("not IP:PORT"));
        assert!(reason("tcpin:localhost:5760").contains("not IP:PORT"));
        for url in [
            "udpin:0.0.0.0:0",
            "udpout:127.0.0.1:0",
            "tcpout:gcs.local:0",
        ] {
            assert!(reason(url).contains("port 0"), "{url}");
        }
        assert!(reason("udpout:::1:14550").contains("brackets"));
        assert!(reason("udpin:::1:14550").contains("brackets"));
        assert!(reason("tcpout:bad_host!:5760").contains("neither an IP"));
        assert!(reason("tcpout:1.2.3:5760").contains("neither an IP"));
        assert!(reason("tcpout:a..b:5760").contains("neither an IP"));
        assert!(reason("tcpout:gcs:99999").contains("not a number from 1"));
        assert!(reason("udpin:0.0.0.0:14550?trust").contains("unknown flag"));
        // The error text names the URL and the forms.
        let e = "tcpout:x:0".parse::<Link>().unwrap_err().to_string();
        assert!(e.starts_with("bad endpoint \"tcpout:x:0\": port 0"), "{e}");
        assert!(e.contains("serial:DEVICE:BAUD"), "{e}");
    }

    #[test]
    fn a_program_without_flags_refuses_trusted() {
        let e = "udpin:0.0.0.0:14550?trusted"
            .parse::<Endpoint>()
            .unwrap_err();
        assert!(e.reason().contains("takes no flags"), "{e}");
        assert!("udpin:0.0.0.0:14550".parse::<Endpoint>().is_ok());
    }

    #[test]
    fn names_resolve_and_display_as_given() {
        let a = Address::Name {
            host: "localhost".into(),
            port: 14550,
        };
        assert_eq!(a.to_string(), "localhost:14550");
        assert!(a.resolve().unwrap().ip().is_loopback());
        let ip = Address::Ip("[::1]:5760".parse().unwrap());
        assert_eq!(ip.to_string(), "[::1]:5760");
        assert_eq!(ip.resolve().unwrap(), "[::1]:5760".parse().unwrap());
    }

    #[test]
    fn ports_follow_the_instance() {
        let p = |n| InstancePorts::of(n).unwrap();
        assert_eq!(p(0), InstancePorts::BASE);
        assert_eq!(
            p(2),
            InstancePorts {
                physics: 9022,
                gcs: 14570,
                api: 14542,
                plant_control: 9023,
            }
        );
        assert_eq!(p(1).api, 14541, "not 14550, instance 0's GCS port");
        assert_eq!(InstancePorts::of(7000), None);
        // Below MAX_INSTANCES no API port is any instance's GCS port.
        for n in 0..InstancePorts::MAX_INSTANCES {
            for m in 0..InstancePorts::MAX_INSTANCES {
                assert_ne!(p(n).api, p(m).gcs);
            }
        }
    }
}
