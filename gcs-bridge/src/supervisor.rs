//! The process around the endpoints: loads the configuration (file plus command line), starts
//! and stops endpoint tasks, reloads on SIGHUP, serves stats, and ends cleanly on SIGTERM or
//! Ctrl-C with the logs flushed.

use std::collections::HashMap;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use tokio::signal::unix::{SignalKind, signal};
use tokio::task::JoinHandle;

use crate::config::{Config, ConfigError, EndpointConfig, limits, seconds};
use crate::endpoint::{self, Shared, Shell};
use crate::hub::{EndpointId, Hub, Policy, QueueSettings};
use crate::signing::Verifier;
use crate::tlog::{Tlog, TlogConfig};

/// How often the tlog is pushed to disk, so a power cut loses at most this much.
const LOG_FLUSH: Duration = Duration::from_secs(1);

/// Where the configuration comes from: a file (re-read on SIGHUP) and command-line additions.
#[derive(Clone, Debug, Default)]
pub struct Sources {
    /// The TOML file.
    pub file: Option<PathBuf>,
    /// `--endpoint` URLs, added after the file's endpoints as `cli0`, `cli1`, ...
    pub endpoints: Vec<String>,
    /// `--tlog DIR` (overrides the file's `[tlog] dir`).
    pub tlog_dir: Option<PathBuf>,
    /// `--dedup-ms`.
    pub dedup_ms: Option<u64>,
    /// `--stats-socket`.
    pub stats_socket: Option<PathBuf>,
    /// `--stats-interval` in seconds.
    pub stats_interval: Option<f64>,
}

/// A failure that stops the bridge.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The configuration is unusable.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A signal handler or the stats socket could not be set up.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

impl Sources {
    /// Reads the file and applies the command line on top.
    pub fn load(&self) -> Result<Config, ConfigError> {
        let mut cfg = match &self.file {
            Some(path) => Config::load(path)?,
            None => Config::default(),
        };
        for (i, url) in self.endpoints.iter().enumerate() {
            cfg.push(EndpointConfig::new(format!("cli{i}"), url.parse()?, None))?;
        }
        if let Some(dir) = &self.tlog_dir {
            let base = cfg.tlog.take().unwrap_or(TlogConfig {
                dir: dir.clone(),
                rotate_bytes: 64 << 20,
                while_armed: false,
                min_free_bytes: 100 << 20,
            });
            cfg.tlog = Some(TlogConfig {
                dir: dir.clone(),
                ..base
            });
        }
        if let Some(ms) = self.dedup_ms {
            if !limits::DEDUP_MS.contains(&ms) {
                return Err(ConfigError::Option {
                    option: "dedup-ms",
                    reason: format!("{ms} is out of range (0 to {})", limits::DEDUP_MS.end()),
                });
            }
            cfg.dedup = Some(Duration::from_millis(ms)).filter(|d| !d.is_zero());
        }
        if let Some(path) = &self.stats_socket {
            cfg.stats_socket = Some(path.clone());
        }
        if let Some(s) = self.stats_interval {
            cfg.stats_interval = seconds(s, &limits::STATS_INTERVAL_S, true).map_err(|reason| {
                ConfigError::Option {
                    option: "stats-interval",
                    reason,
                }
            })?;
        }
        Ok(cfg)
    }
}

struct Running {
    cfg: EndpointConfig,
    id: EndpointId,
    task: JoinHandle<()>,
}

struct Supervisor {
    shared: Shared,
    cfg: Config,
    running: Vec<Running>,
    groups: HashMap<String, u32>,
}

impl Supervisor {
    fn policy(&mut self, ep: &EndpointConfig) -> (Policy, QueueSettings) {
        let next = self.groups.len() as u32;
        let group = ep
            .group
            .as_ref()
            .map(|g| *self.groups.entry(g.clone()).or_insert(next));
        let policy = Policy {
            group,
            filter: ep.filter.clone(),
            verifier: ep
                .signing
                .as_ref()
                .map(|s| Verifier::new(s.key.clone(), s.accept_unsigned.clone())),
        };
        let queue = QueueSettings {
            capacity: ep.queue_bytes,
            rate: ep.rate,
        };
        (policy, queue)
    }

    fn start(&mut self, ep: EndpointConfig) {
        let (policy, queue) = self.policy(&ep);
        let id = endpoint::lock(&self.shared)
            .hub
            .add_endpoint(&ep.name, policy, queue);
        let task = endpoint::spawn(
            &self.shared,
            id,
            ep.name.clone(),
            ep.url.clone(),
            self.cfg.peer_timeout,
        );
        self.running.push(Running { cfg: ep, id, task });
    }

    fn stop(&mut self, r: Running) {
        r.task.abort();
        endpoint::forget_endpoint(&self.shared, r.id);
        tracing::info!("{}: stopped", r.cfg.name);
    }

    /// Brings the running endpoints in line with `cfg`: same name and URL keeps the endpoint
    /// (and its links and learned routes) with the new policy; anything else restarts.
    fn apply(&mut self, cfg: Config) {
        let old = std::mem::replace(&mut self.cfg, cfg);
        {
            let mut sh = endpoint::lock(&self.shared);
            if old.dedup != self.cfg.dedup {
                sh.hub.set_dedup(self.cfg.dedup);
            }
            if old.tlog != self.cfg.tlog {
                sh.hub.set_tlog(self.cfg.tlog.clone().map(Tlog::new));
            }
        }
        let mut keep = Vec::new();
        for r in std::mem::take(&mut self.running) {
            match self.cfg.endpoints.iter().find(|e| e.name == r.cfg.name) {
                Some(new) if new.url == r.cfg.url => keep.push(r),
                _ => self.stop(r),
            }
        }
        for ep in self.cfg.endpoints.clone() {
            match keep.iter().position(|r| r.cfg.name == ep.name) {
                Some(i) => {
                    let mut r = keep.swap_remove(i);
                    let (policy, queue) = self.policy(&ep);
                    endpoint::lock(&self.shared).hub.set_policy(
                        r.id,
                        policy,
                        queue,
                        Instant::now(),
                    );
                    r.cfg = ep;
                    self.running.push(r);
                }
                None => self.start(ep),
            }
        }
    }

    fn log_stats(&self) {
        let report = report(&self.shared);
        for e in &report.endpoints {
            tracing::info!("{}", e.stats.line(&e.name, e.links));
        }
        if let Some(t) = report.tlog {
            tracing::info!(
                "tlog: frames={} bytes={} files={} skipped_low_space={} errors={}",
                t.frames,
                t.bytes,
                t.files,
                t.skipped_low_space,
                t.errors
            );
        }
    }
}

fn stats_listener(path: &Option<PathBuf>) -> std::io::Result<Option<tokio::net::UnixListener>> {
    let Some(path) = path else {
        return Ok(None);
    };
    // A socket file left by a killed predecessor would make bind fail.
    let _ = std::fs::remove_file(path);
    tokio::net::UnixListener::bind(path).map(Some)
}

async fn tick(interval: &mut Option<tokio::time::Interval>) {
    match interval {
        Some(i) => {
            i.tick().await;
        }
        None => std::future::pending().await,
    }
}

/// The counters, the per-source tables aged to now first (frames age them as they come; a
/// quiet bridge is aged here).
fn report(shared: &endpoint::Shared) -> crate::hub::Report {
    let mut sh = endpoint::lock(shared);
    sh.hub.age_sources(std::time::Instant::now());
    sh.hub.report()
}

/// The tlog's flush tick, only with a tlog: without one the supervisor's thread sleeps until a
/// signal or the stats socket wakes it (at a radio's rates, every wake-up of a second thread
/// is a few percent of the bridge's CPU).
fn flush_interval(cfg: &Config) -> Option<tokio::time::Interval> {
    cfg.tlog.as_ref().map(|_| tokio::time::interval(LOG_FLUSH))
}

fn stats_interval(cfg: &Config) -> Option<tokio::time::Interval> {
    cfg.stats_interval.map(|d| {
        let mut i = tokio::time::interval_at(tokio::time::Instant::now() + d, d);
        i.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        i
    })
}

/// Runs the bridge until SIGTERM or SIGINT. Must be called inside a `LocalSet`.
pub async fn run(sources: Sources, cfg: Config) -> Result<(), RunError> {
    let mut sigterm = signal(SignalKind::terminate())?;
    let mut sigint = signal(SignalKind::interrupt())?;
    let mut sighup = signal(SignalKind::hangup())?;
    let mut sigusr1 = signal(SignalKind::user_defined1())?;
    let hub = Hub::new(cfg.dedup, cfg.tlog.clone().map(Tlog::new));
    let mut sup = Supervisor {
        shared: Shell::new(hub)?,
        cfg: Config {
            endpoints: Vec::new(),
            ..cfg.clone()
        },
        running: Vec::new(),
        groups: HashMap::new(),
    };
    sup.apply(cfg);
    let mut listener = stats_listener(&sup.cfg.stats_socket)?;
    let mut stats_tick = stats_interval(&sup.cfg);
    let mut flush_tick = flush_interval(&sup.cfg);
    loop {
        tokio::select! {
            _ = sigterm.recv() => break,
            _ = sigint.recv() => break,
            _ = sighup.recv() => match sources.load() {
                Ok(cfg) => {
                    tracing::info!("SIGHUP: configuration reloaded");
                    let socket_changed = cfg.stats_socket != sup.cfg.stats_socket;
                    sup.apply(cfg);
                    stats_tick = stats_interval(&sup.cfg);
                    flush_tick = flush_interval(&sup.cfg);
                    if socket_changed {
                        // A stats socket that cannot be made is reported; routing goes on.
                        match stats_listener(&sup.cfg.stats_socket) {
                            Ok(l) => listener = l,
                            Err(e) => tracing::error!("SIGHUP: stats socket: {e}"),
                        }
                    }
                }
                // A typo (or `inf` in a duration) in a reload must not take down a running
                // bridge: nothing of the new file is applied.
                Err(e) => tracing::error!("SIGHUP: keeping the running configuration: {e}"),
            },
            _ = sigusr1.recv() => sup.log_stats(),
            _ = tick(&mut stats_tick) => sup.log_stats(),
            _ = tick(&mut flush_tick) => endpoint::lock(&sup.shared).hub.flush_logs(),
            conn = async { listener.as_ref().expect("guarded").accept().await }, if listener.is_some() => {
                if let Ok((mut stream, _)) = conn {
                    let report = report(&sup.shared);
                    let mut json = serde_json::to_vec(&report).unwrap_or_default();
                    json.push(b'\n');
                    tokio::task::spawn_local(async move {
                        use tokio::io::AsyncWriteExt;
                        let _ = stream.write_all(&json).await;
                    });
                }
            }
        }
    }
    tracing::info!("shutting down");
    for r in std::mem::take(&mut sup.running) {
        r.task.abort();
    }
    endpoint::close_udp(&sup.shared);
    endpoint::lock(&sup.shared).hub.close_logs();
    if let Some(path) = &sup.cfg.stats_socket {
        let _ = std::fs::remove_file(path);
    }
    sup.log_stats();
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_reload_with_inf_in_a_duration_is_an_error_not_a_panic() {
        // Seen: `peer_timeout_s = inf` on SIGHUP killed the running bridge.
        let dir = std::env::temp_dir().join(format!("gcs-bridge-sup-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("b.toml");
        let sources = Sources {
            file: Some(file.clone()),
            ..Default::default()
        };
        for text in ["peer_timeout_s = inf\n", "stats_interval_s = inf\n"] {
            std::fs::write(&file, text).unwrap();
            let e = sources.load().unwrap_err().to_string();
            assert!(e.contains("b.toml:1:") && e.contains("inf"), "{e}");
        }
        let cli = Sources {
            stats_interval: Some(f64::INFINITY),
            ..Default::default()
        };
        let e = cli.load().unwrap_err().to_string();
        assert!(e.starts_with("--stats-interval: inf"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
