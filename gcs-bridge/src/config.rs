//! Configuration: a TOML file and/or `--endpoint URL` arguments. A URL is parsed by the
//! autopilot's `--link` grammar ([`kestrel_mavlink::endpoint`]: `udpin:IP:PORT`,
//! `udpout:HOST:PORT`, `tcpin:IP:PORT`, `tcpout:HOST:PORT`, `serial:DEVICE:BAUD`), without its
//! `?trusted` flag. Errors name the file's line and the reason.

use std::path::{Path, PathBuf};
use std::time::Duration;

use mavlink::MessageData;
#[allow(deprecated)] // RADIO (166): superseded, still sent by older SiK firmware.
use mavlink::dialects::ardupilotmega::{RADIO_DATA, RADIO_STATUS_DATA};
use serde::Deserialize;
use toml::Spanned;

use crate::filter::Filter;
use crate::signing::Key;
use crate::tlog::TlogConfig;

/// RADIO_STATUS and RADIO: what a SiK radio injects unsigned into the stream.
#[allow(deprecated)]
const RADIO_IDS: [u32; 2] = [RADIO_STATUS_DATA::ID, RADIO_DATA::ID];
const MIB: u64 = 1 << 20;

/// Where an endpoint's traffic goes: the link grammar's endpoint (its URL parses with
/// `str::parse`, refusing `?trusted`).
pub use kestrel_mavlink::endpoint::Endpoint as EndpointUrl;
/// A URL that could not be parsed.
pub use kestrel_mavlink::endpoint::EndpointError as UrlError;

/// An endpoint's signing policy.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SigningPolicy {
    /// The key signatures are checked with.
    pub key: Key,
    /// Message ids let in unsigned.
    pub accept_unsigned: Vec<u32>,
}

/// One endpoint, fully resolved.
#[derive(Clone, Debug, PartialEq)]
pub struct EndpointConfig {
    /// Name in stats and logs.
    pub name: String,
    /// Where it is.
    pub url: EndpointUrl,
    /// Routing group (parallel links to one place).
    pub group: Option<String>,
    /// Byte budget per second on the way out; serial ports default to baud / 10.
    pub rate: Option<f64>,
    /// Bytes its outgoing queue may hold.
    pub queue_bytes: usize,
    /// Signatures required on inbound traffic.
    pub signing: Option<SigningPolicy>,
    /// Filters in and out.
    pub filter: Filter,
}

/// The whole configuration.
#[derive(Clone, Debug, PartialEq)]
pub struct Config {
    /// Endpoints in order.
    pub endpoints: Vec<EndpointConfig>,
    /// De-dup window.
    pub dedup: Option<Duration>,
    /// A UDP server forgets a peer silent this long.
    pub peer_timeout: Duration,
    /// Log a stats line per endpoint this often.
    pub stats_interval: Option<Duration>,
    /// Serve JSON stats on this Unix socket.
    pub stats_socket: Option<PathBuf>,
    /// Telemetry logging.
    pub tlog: Option<TlogConfig>,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            endpoints: Vec::new(),
            dedup: None,
            peer_timeout: Duration::from_secs(10),
            stats_interval: None,
            stats_socket: None,
            tlog: None,
        }
    }
}

/// A configuration that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Something in the file is wrong; `line` is 1-based.
    #[error("{path}:{line}: {reason}")]
    At {
        /// The file.
        path: String,
        /// The line.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A command-line endpoint is wrong.
    #[error(transparent)]
    Url(#[from] UrlError),
    /// A command-line option's value is out of range.
    #[error("--{option}: {reason}")]
    Option {
        /// The option.
        option: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// Two endpoints share a name.
    #[error("two endpoints are named {0:?}")]
    DuplicateName(String),
}

/// Ranges of the numbers a config may hold (each checked finite and in range, the line named).
pub mod limits {
    use std::ops::RangeInclusive;

    /// `dedup_ms`: 0 (off) to a minute.
    pub const DEDUP_MS: RangeInclusive<u64> = 0..=60_000;
    /// `peer_timeout_s`.
    pub const PEER_TIMEOUT_S: RangeInclusive<f64> = 0.1..=86_400.0;
    /// `stats_interval_s` (0 = off).
    pub const STATS_INTERVAL_S: RangeInclusive<f64> = 0.1..=86_400.0;
    /// `[tlog] rotate_mib`: up to 1 TiB.
    pub const ROTATE_MIB: RangeInclusive<u64> = 1..=1 << 20;
    /// `[tlog] min_free_mib`: up to 1 PiB.
    pub const MIN_FREE_MIB: RangeInclusive<u64> = 0..=1 << 30;
    /// `rate` in bytes/s (0 = unlimited): up to 1 GB/s.
    pub const RATE: RangeInclusive<f64> = 0.0..=1e9;
    /// `queue_bytes`: one longest frame to 64 MiB.
    pub const QUEUE_BYTES: RangeInclusive<usize> = crate::framing::MAX_FRAME_LEN..=64 << 20;
    /// Message ids are 24 bits.
    pub const MSG_ID: RangeInclusive<u32> = 0..=0xFF_FFFF;
}

/// `value` as a duration in seconds if finite and in `range`, or 0 given `zero_is_off`.
pub fn seconds(
    value: f64,
    range: &std::ops::RangeInclusive<f64>,
    zero_is_off: bool,
) -> Result<Option<Duration>, String> {
    if zero_is_off && value == 0.0 {
        return Ok(None);
    }
    if !value.is_finite() || !range.contains(&value) {
        let off = if zero_is_off { "0 (off) or " } else { "" };
        return Err(format!(
            "{value} is not a duration: give {off}{} to {} seconds",
            range.start(),
            range.end()
        ));
    }
    Ok(Some(Duration::from_secs_f64(value)))
}

fn in_range<T: PartialOrd + std::fmt::Display>(
    what: &str,
    value: T,
    range: &std::ops::RangeInclusive<T>,
) -> Result<T, String> {
    if range.contains(&value) {
        Ok(value)
    } else {
        Err(format!(
            "{what} = {value} is out of range ({} to {})",
            range.start(),
            range.end()
        ))
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawConfig {
    dedup_ms: Option<Spanned<u64>>,
    peer_timeout_s: Option<Spanned<f64>>,
    stats_interval_s: Option<Spanned<f64>>,
    stats_socket: Option<PathBuf>,
    tlog: Option<RawTlog>,
    #[serde(default)]
    endpoint: Vec<RawEndpoint>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTlog {
    dir: Spanned<PathBuf>,
    rotate_mib: Option<Spanned<u64>>,
    #[serde(default)]
    while_armed: bool,
    min_free_mib: Option<Spanned<u64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEndpoint {
    name: Option<String>,
    url: Spanned<String>,
    group: Option<String>,
    rate: Option<Spanned<f64>>,
    queue_bytes: Option<Spanned<usize>>,
    signing: Option<Spanned<RawSigning>>,
    #[serde(default)]
    filter: Filter,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSigning {
    key_file: PathBuf,
    accept_unsigned: Option<Spanned<Vec<u32>>>,
}

fn line_of(text: &str, offset: usize) -> usize {
    text[..offset.min(text.len())].matches('\n').count() + 1
}

/// The file being parsed: names it and its line in errors, anchors its relative paths.
struct Source<'a> {
    text: &'a str,
    name: String,
    base: &'a Path,
}

impl Source<'_> {
    fn at(&self, offset: usize, reason: String) -> ConfigError {
        ConfigError::At {
            path: self.name.clone(),
            line: line_of(self.text, offset),
            reason,
        }
    }

    fn seconds(
        &self,
        v: &Spanned<f64>,
        range: &std::ops::RangeInclusive<f64>,
        zero_is_off: bool,
    ) -> Result<Option<Duration>, ConfigError> {
        seconds(*v.get_ref(), range, zero_is_off).map_err(|e| self.at(v.span().start, e))
    }

    fn int<T: PartialOrd + std::fmt::Display + Copy>(
        &self,
        what: &str,
        v: &Spanned<T>,
        range: &std::ops::RangeInclusive<T>,
    ) -> Result<T, ConfigError> {
        in_range(what, *v.get_ref(), range).map_err(|e| self.at(v.span().start, e))
    }

    fn tlog(&self, t: RawTlog) -> Result<TlogConfig, ConfigError> {
        let dir = self.base.join(t.dir.get_ref());
        if dir.exists() && !dir.is_dir() {
            return Err(self.at(
                t.dir.span().start,
                format!("tlog dir {} is not a directory", dir.display()),
            ));
        }
        let rotate = match &t.rotate_mib {
            Some(v) => self.int("rotate_mib", v, &limits::ROTATE_MIB)?,
            None => 64,
        };
        let min_free = match &t.min_free_mib {
            Some(v) => self.int("min_free_mib", v, &limits::MIN_FREE_MIB)?,
            None => 100,
        };
        Ok(TlogConfig {
            dir,
            rotate_bytes: rotate * MIB,
            while_armed: t.while_armed,
            min_free_bytes: min_free * MIB,
        })
    }

    /// The `i`th `[[endpoint]]`.
    fn endpoint(&self, i: usize, ep: RawEndpoint) -> Result<EndpointConfig, ConfigError> {
        let url: EndpointUrl = ep
            .url
            .get_ref()
            .parse()
            .map_err(|e: UrlError| self.at(ep.url.span().start, e.to_string()))?;
        let signing = ep.signing.map(|s| self.signing(s)).transpose()?;
        let rate = ep.rate.as_ref().map(|r| self.rate(r)).transpose()?;
        let endpoint =
            EndpointConfig::new(ep.name.unwrap_or_else(|| format!("endpoint{i}")), url, rate);
        let queue_bytes = match &ep.queue_bytes {
            Some(q) => self.int("queue_bytes", q, &limits::QUEUE_BYTES)?,
            None => endpoint.queue_bytes,
        };
        Ok(EndpointConfig {
            group: ep.group,
            queue_bytes,
            signing,
            filter: ep.filter,
            ..endpoint
        })
    }

    fn signing(&self, s: Spanned<RawSigning>) -> Result<SigningPolicy, ConfigError> {
        let offset = s.span().start;
        let s = s.into_inner();
        let key = Key::from_file(&self.base.join(&s.key_file))
            .map_err(|e| self.at(offset, e.to_string()))?;
        let accept_unsigned = match s.accept_unsigned {
            Some(ids) => {
                for &id in ids.get_ref() {
                    in_range("message id", id, &limits::MSG_ID)
                        .map_err(|e| self.at(ids.span().start, e))?;
                }
                ids.into_inner()
            }
            None => RADIO_IDS.to_vec(),
        };
        Ok(SigningPolicy {
            key,
            accept_unsigned,
        })
    }

    /// An endpoint's `rate`, bytes per second (0 unlimited).
    fn rate(&self, r: &Spanned<f64>) -> Result<f64, ConfigError> {
        let v = *r.get_ref();
        if !v.is_finite() || !limits::RATE.contains(&v) {
            return Err(self.at(
                r.span().start,
                format!(
                    "rate = {v}: give bytes per second, 0 (unlimited) to {}",
                    limits::RATE.end()
                ),
            ));
        }
        Ok(v)
    }
}

impl Config {
    /// Reads and checks a config file; relative paths in it are taken from its directory.
    pub fn load(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Config::parse(&text, path)
    }

    /// Parses config text; `path` names it in errors and anchors relative paths.
    pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
        let src = Source {
            text,
            name: path.display().to_string(),
            base: path.parent().unwrap_or(Path::new(".")),
        };
        let raw: RawConfig = toml::from_str(text)
            .map_err(|e| src.at(e.span().map_or(0, |s| s.start), e.message().to_string()))?;
        // Every number is checked where it is read: a value out of range names its line.
        let dedup = match &raw.dedup_ms {
            Some(ms) => Some(src.int("dedup_ms", ms, &limits::DEDUP_MS)?)
                .filter(|&ms| ms > 0)
                .map(Duration::from_millis),
            None => None,
        };
        let peer_timeout = match &raw.peer_timeout_s {
            Some(v) => src
                .seconds(v, &limits::PEER_TIMEOUT_S, false)?
                .expect("not off"),
            None => Duration::from_secs(10),
        };
        let stats_interval = match &raw.stats_interval_s {
            Some(v) => src.seconds(v, &limits::STATS_INTERVAL_S, true)?,
            None => None,
        };
        let tlog = raw.tlog.map(|t| src.tlog(t)).transpose()?;
        let mut cfg = Config {
            dedup,
            peer_timeout,
            stats_interval,
            stats_socket: raw.stats_socket.map(|p| src.base.join(p)),
            tlog,
            endpoints: Vec::new(),
        };
        for (i, ep) in raw.endpoint.into_iter().enumerate() {
            let url_at = ep.url.span().start;
            cfg.push(src.endpoint(i, ep)?)
                .map_err(|e| src.at(url_at, e.to_string()))?;
        }
        Ok(cfg)
    }

    /// Adds an endpoint, refusing a name already taken.
    pub fn push(&mut self, ep: EndpointConfig) -> Result<(), ConfigError> {
        if self.endpoints.iter().any(|e| e.name == ep.name) {
            return Err(ConfigError::DuplicateName(ep.name));
        }
        self.endpoints.push(ep);
        Ok(())
    }
}

impl EndpointConfig {
    /// An endpoint with default policy: serial ports get a budget of baud / 10 bytes per second
    /// (8N1 framing) and a queue of one second of it; `rate` overrides, 0 meaning unlimited.
    pub fn new(name: String, url: EndpointUrl, rate: Option<f64>) -> Self {
        let rate = match (rate, &url) {
            (Some(r), _) => Some(r).filter(|&r| r > 0.0),
            (None, EndpointUrl::Serial { baud, .. }) => Some(f64::from(*baud) / 10.0),
            (None, _) => None,
        };
        // One second of budget bounds a radio's queueing delay; fast links get 256 KiB.
        let queue_bytes = rate.map_or(256 * 1024, |r| (r as usize).max(2048));
        EndpointConfig {
            name,
            url,
            group: None,
            rate,
            queue_bytes,
            signing: None,
            filter: Filter::default(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_parse_in_the_link_syntax() {
        use kestrel_mavlink::endpoint::Address;
        assert_eq!(
            "udpin:0.0.0.0:14550".parse(),
            Ok(EndpointUrl::UdpIn("0.0.0.0:14550".parse().unwrap()))
        );
        assert_eq!(
            "tcpout:127.0.0.1:5760".parse(),
            Ok(EndpointUrl::TcpOut(Address::Ip(
                "127.0.0.1:5760".parse().unwrap()
            )))
        );
        // The forms the bridge once refused and the autopilot took: one grammar now.
        assert_eq!(
            "tcpout:gcs.local:5760".parse(),
            Ok(EndpointUrl::TcpOut(Address::Name {
                host: "gcs.local".into(),
                port: 5760
            }))
        );
        assert_eq!(
            "serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0:57600".parse(),
            Ok(EndpointUrl::Serial {
                device: "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0".into(),
                baud: 57600
            })
        );
        assert!("udp:1.2.3.4:5".parse::<EndpointUrl>().is_err());
        assert!("serial:/dev/ttyUSB0".parse::<EndpointUrl>().is_err());
        assert!("serial:/dev/ttyUSB0:0".parse::<EndpointUrl>().is_err());
        assert!("udpin:localhost".parse::<EndpointUrl>().is_err());
        assert!(
            "udpin:0.0.0.0:14550?trusted"
                .parse::<EndpointUrl>()
                .is_err()
        );
    }

    #[test]
    fn a_full_file_parses_with_defaults_filled_in() {
        let text = r#"
dedup_ms = 100
stats_interval_s = 5
[tlog]
dir = "logs"
while_armed = true

[[endpoint]]
name = "radio"
url = "serial:/dev/ttyUSB0:57600"
group = "vehicle"
[endpoint.filter.out]
msg_id = { block = [30] }

[[endpoint]]
name = "gcs"
url = "udpin:0.0.0.0:14550"
"#;
        let cfg = Config::parse(text, Path::new("/etc/bridge.toml")).unwrap();
        assert_eq!(cfg.dedup, Some(Duration::from_millis(100)));
        let tlog = cfg.tlog.unwrap();
        assert_eq!(tlog.dir, Path::new("/etc/logs"));
        assert!(tlog.while_armed);
        let radio = &cfg.endpoints[0];
        assert_eq!(radio.rate, Some(5760.0));
        assert_eq!(radio.group.as_deref(), Some("vehicle"));
        assert_eq!(radio.filter.outbound.msg_id.block, vec![30]);
        assert_eq!(cfg.endpoints[1].rate, None);
    }

    fn error_of(text: &str) -> String {
        Config::parse(text, Path::new("b.toml"))
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn errors_name_the_line_and_the_reason() {
        let e = error_of("dedup_ms = 1\n\n[[endpoint]]\nurl = \"udp:1.2.3.4:5\"\n");
        assert!(e.starts_with("b.toml:4: bad endpoint"), "{e}");
        assert!(e.contains("unknown scheme"), "{e}");
        let e = error_of("[[endpoint]]\nurl = \"udpin:0.0.0.0:1\"\nbaud = 3\n");
        assert!(e.starts_with("b.toml:3:") && e.contains("baud"), "{e}");
        let e = error_of(
            "[[endpoint]]\nurl = \"udpin:0.0.0.0:1\"\n[endpoint.signing]\nkey_file = \"/nonexistent/key\"\n",
        );
        assert!(
            e.starts_with("b.toml:") && e.contains("cannot read key file"),
            "{e}"
        );
        let e = error_of(
            "[[endpoint]]\nname=\"a\"\nurl = \"udpin:0.0.0.0:1\"\n[[endpoint]]\nname=\"a\"\nurl = \"udpin:0.0.0.0:2\"\n",
        );
        assert!(e.contains("two endpoints are named \"a\""), "{e}");
    }

    /// The values of the sweep that panicked at start and killed a running bridge on SIGHUP,
    /// and the ones that were accepted though meaningless: each refused, its line named.
    #[test]
    fn out_of_range_values_are_refused_with_their_line() {
        let ep = "[[endpoint]]\nurl = \"udpin:0.0.0.0:1\"\n";
        for (text, line, says) in [
            ("peer_timeout_s = inf\n", 1, "not a duration"),
            ("\npeer_timeout_s = 1e30\n", 2, "not a duration"),
            ("peer_timeout_s = nan\n", 1, "not a duration"),
            ("peer_timeout_s = -1\n", 1, "not a duration"),
            ("peer_timeout_s = 0\n", 1, "not a duration"),
            ("stats_interval_s = inf\n", 1, "not a duration"),
            ("stats_interval_s = -inf\n", 1, "not a duration"),
            ("stats_interval_s = 1e30\n", 1, "not a duration"),
            ("dedup_ms = 18446744073709551615\n", 1, "out of range"),
            (
                "[tlog]\ndir = \"x\"\nrotate_mib = 18446744073709551615\n",
                3,
                "out of range",
            ),
            (
                "[tlog]\ndir = \"x\"\nmin_free_mib = 18446744073709551615\n",
                3,
                "out of range",
            ),
        ] {
            let e = error_of(&format!("{text}{ep}"));
            assert!(e.starts_with(&format!("b.toml:{line}:")), "{text}: {e}");
            assert!(e.contains(says), "{text}: {e}");
        }
        for (field, says) in [
            ("rate = inf", "bytes per second"),
            ("rate = nan", "bytes per second"),
            ("rate = -1.0", "bytes per second"),
            ("queue_bytes = 0", "out of range"),
            ("rate = \"fast\"", "invalid type"),
        ] {
            let e = error_of(&format!("{ep}{field}\n"));
            assert!(e.starts_with("b.toml:3:"), "{field}: {e}");
            assert!(e.contains(says), "{field}: {e}");
        }
        let e = error_of(&format!(
            "{ep}[endpoint.filter.in]\nmsg_id = {{ block = [0] }}\nsrc_sys = {{ allow = [1], block = [2] }}\n"
        ));
        assert!(e.starts_with("b.toml:5:") && e.contains("not both"), "{e}");
        // A tlog directory that is a file.
        let file =
            std::env::temp_dir().join(format!("gcs-bridge-tlog-file-{}", std::process::id()));
        std::fs::write(&file, b"").unwrap();
        let e = error_of(&format!(
            "[tlog]\ndir = {:?}\n{ep}",
            file.display().to_string()
        ));
        std::fs::remove_file(&file).unwrap();
        assert!(
            e.starts_with("b.toml:2:") && e.contains("not a directory"),
            "{e}"
        );
    }

    #[test]
    fn values_in_range_are_taken() {
        let cfg = Config::parse(
            "peer_timeout_s = 0.5\nstats_interval_s = 0\ndedup_ms = 0\n[[endpoint]]\nurl = \"udpin:0.0.0.0:1\"\nrate = 0\nqueue_bytes = 280\n",
            Path::new("b.toml"),
        )
        .unwrap();
        assert_eq!(cfg.peer_timeout, Duration::from_millis(500));
        assert_eq!(cfg.stats_interval, None);
        assert_eq!(cfg.endpoints[0].rate, None);
        assert_eq!(cfg.endpoints[0].queue_bytes, 280);
    }
}
