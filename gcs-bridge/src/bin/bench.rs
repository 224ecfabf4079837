//! `bench`: the real `gcs-bridge` binary side by side with mavlink-router (`mavlink-routerd`)
//! on loopback UDP, one source to three stations, same harness, same traffic, in one run.
//!
//! Each target (gcs-bridge, mavlink-router, optionally a baseline gcs-bridge build) is started
//! with a UDP server for the source and one UDP client endpoint per station (mavlink-router's
//! UDP server talks to one peer only, so the stations are client endpoints for both). A native
//! load generator sends SYSTEM_TIME frames carrying their send time; the stations (recvmmsg
//! threads) count what arrives and time it. Per run and target:
//! - added latency at a telemetry radio's low rates (p50 / p99 / p99.9 of through-the-target
//!   minus the direct path, generator straight to a station, in windows that alternate between
//!   the direct path and the targets so a burst of other work hits all alike; the median over
//!   windows of each window's difference, and the pooled difference in the JSON);
//! - CPU per 10,000 frames at those rates (all the target's threads, from
//!   `/proc/PID/task/*/schedstat`, in ns: clock ticks are too coarse for 50 frames/s);
//! - throughput: frames per second each station gets while the generator blasts, and CPU per
//!   10,000 frames forwarded then.
//!
//! Prints one table (medians of the runs, every run in brackets) and the same figures as JSON.

use std::net::SocketAddr;
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use gcs_bridge::endpoint::udp::{Outbox, RecvBatch, UdpDest, bind_std};
use gcs_bridge::routing::LinkId;
use serde_json::{Value, json};

/// SYSTEM_TIME: time_unix_usec u64 (the send time, ns since the bench started), time_boot_ms
/// u32 (a counter). A known id, so both routers check its CRC like real telemetry.
const SYSTEM_TIME: u32 = 2;
const SYSTEM_TIME_CRC: u8 = 137;
/// Frames per sendmmsg from the generator when blasting.
const GEN_BATCH: usize = 64;
/// At or below this rate the generator sends each frame alone at its time (a radio's
/// telemetry), sleeping in between instead of polling the clock.
const PACED_MAX: u64 = 20_000;
/// mavlink-router's config: no TCP listener (the bench needs none) and nothing read from
/// /etc, so the run does not depend on the machine's configuration.
const ROUTER_CONF: &str = "[General]\nTcpServerPort=0\n";

/// Benchmark gcs-bridge against mavlink-router: added latency and CPU per frame at low rates,
/// throughput and CPU per frame at the maximum rate.
#[derive(Parser, Debug)]
struct Args {
    /// The gcs-bridge binary (default: next to this one).
    #[arg(long)]
    bridge: Option<PathBuf>,
    /// The mavlink-routerd binary (default: ../shared/tools/mavlink-routerd relative to the
    /// repository). When it is absent the bench says so and measures the bridge alone.
    #[arg(long)]
    router: Option<PathBuf>,
    /// Another gcs-bridge build measured in the same runs (before/after a change).
    #[arg(long)]
    baseline: Option<PathBuf>,
    /// Runs; each starts every target afresh.
    #[arg(long, default_value_t = 3)]
    runs: usize,
    /// Low rates, frames/s from the source (a telemetry radio's).
    #[arg(long, value_delimiter = ',', default_value = "50,500")]
    low_rates: Vec<u64>,
    /// Seconds of traffic per low rate, per target and run.
    #[arg(long, default_value_t = 8.0)]
    low_seconds: f64,
    /// Alternating windows the low-rate seconds are cut into.
    #[arg(long, default_value_t = 4)]
    windows: usize,
    /// Seconds of the maximum-rate blast per target and run.
    #[arg(long, default_value_t = 2.0)]
    max_seconds: f64,
    /// Stations behind each target.
    #[arg(long, default_value_t = 3)]
    stations: usize,
    /// Also write the JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
}

fn frame(seq: u32, sent_ns: u64, out: &mut [u8; 24]) {
    out[..10].copy_from_slice(&[0xFD, 12, 0, 0, seq as u8, 1, 1, SYSTEM_TIME as u8, 0, 0]);
    out[10..18].copy_from_slice(&sent_ns.to_le_bytes());
    out[18..22].copy_from_slice(&seq.to_le_bytes());
    let crc = mavlink::calculate_crc(&out[1..22], SYSTEM_TIME_CRC);
    out[22..].copy_from_slice(&crc.to_le_bytes());
}

/// A receiving station: counts frames and, when asked, keeps their latencies.
struct Station {
    frames: AtomicU64,
    keep_latency: AtomicBool,
    latencies_ns: Mutex<Vec<u64>>,
}

/// Receives until `stop`.
fn station_thread(sock: std::net::UdpSocket, st: Arc<Station>, t0: Instant, stop: Arc<AtomicBool>) {
    let fd = sock.as_raw_fd();
    let mut batch = RecvBatch::default();
    let mut lat = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        let keep = st.keep_latency.load(Ordering::Relaxed);
        // Samples are handed over once a timed step is over (or in bulk), never per frame.
        if !lat.is_empty() && (!keep || lat.len() > 4096) {
            st.latencies_ns.lock().expect("lock").append(&mut lat);
        }
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        if unsafe { libc::poll(&mut pfd, 1, 20) } <= 0 {
            continue;
        }
        if batch.recv(fd).is_err() {
            continue;
        }
        let now = t0.elapsed().as_nanos() as u64;
        let mut frames = 0;
        for (d, _) in batch.datagrams() {
            // A router may pack several frames in a datagram: walk them by their lengths.
            let mut at = 0;
            while at + 12 <= d.len() && d[at] == 0xFD {
                let f = &d[at..(at + 12 + d[at + 1] as usize).min(d.len())];
                at += f.len();
                if f.len() == 24 && f[5] == 1 && f[7] == SYSTEM_TIME as u8 {
                    frames += 1;
                    if keep {
                        let sent = u64::from_le_bytes(f[10..18].try_into().expect("8 bytes"));
                        lat.push(now.saturating_sub(sent));
                    }
                }
            }
        }
        st.frames.fetch_add(frames, Ordering::Relaxed);
    }
    st.latencies_ns.lock().expect("lock").append(&mut lat);
}

/// Sends `rate` frames/s (or as fast as it can) for `secs` to `dest`; returns how many went.
fn generate(
    sock: &std::net::UdpSocket,
    dest: SocketAddr,
    rate: u64,
    secs: f64,
    t0: Instant,
) -> u64 {
    let dest = UdpDest {
        fd: sock.as_raw_fd(),
        addr: dest,
        connected: false,
    };
    // One frame per datagram, as a vehicle sends them.
    let mut out = Outbox::new(0);
    let start = Instant::now();
    let total = (rate as f64 * secs) as u64;
    let mut sent = 0u64;
    let mut buf = [0u8; 24];
    let mut refused = 0u64;
    while sent < total && start.elapsed().as_secs_f64() < secs {
        if rate <= PACED_MAX {
            // Each frame alone at its time; the send time is stamped just before the send.
            let due = start + Duration::from_secs_f64(sent as f64 / rate as f64);
            if let Some(wait) = due.checked_duration_since(Instant::now()) {
                thread::sleep(wait);
            }
            frame(sent as u32, t0.elapsed().as_nanos() as u64, &mut buf);
            out.push(LinkId(0), dest, &buf, (1, 1));
            out.flush(|_, _| refused += 1);
            sent += 1;
            continue;
        }
        let due = ((start.elapsed().as_secs_f64() * rate as f64) as u64).min(total);
        if due <= sent {
            thread::sleep(Duration::from_micros(20));
            continue;
        }
        let n = (due - sent).min(GEN_BATCH as u64);
        let now = t0.elapsed().as_nanos() as u64;
        for i in 0..n {
            frame((sent + i) as u32, now, &mut buf);
            out.push(LinkId(0), dest, &buf, (1, 1));
        }
        out.flush(|_, _| refused += 1);
        sent += n;
    }
    sent - refused
}

/// CPU time of all of a process's threads so far, in seconds (user and system, ns-exact).
fn cpu_seconds(pid: u32) -> f64 {
    let Ok(tasks) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return 0.0;
    };
    let ns: u64 = tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum();
    ns as f64 / 1e9
}

fn status_kib(pid: u32, key: &str) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find(|l| l.starts_with(key))
        .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        .unwrap_or(0)
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize] as f64 / 1000.0
}

/// p50, p99, p99.9 in µs.
fn percentiles(mut v: Vec<u64>) -> [f64; 3] {
    v.sort_unstable();
    [
        percentile(&v, 0.5),
        percentile(&v, 0.99),
        percentile(&v, 0.999),
    ]
}

fn median(mut v: Vec<f64>) -> f64 {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Stations and a source socket; the stations' threads end on drop.
struct Rig {
    t0: Instant,
    stop: Arc<AtomicBool>,
    stations: Vec<Arc<Station>>,
    threads: Vec<thread::JoinHandle<()>>,
    source: std::net::UdpSocket,
    addrs: Vec<SocketAddr>,
}

impl Rig {
    fn new(n: usize, t0: Instant) -> anyhow::Result<Rig> {
        let stop = Arc::new(AtomicBool::new(false));
        let any: SocketAddr = "127.0.0.1:0".parse()?;
        let mut stations = Vec::new();
        let mut threads = Vec::new();
        let mut addrs = Vec::new();
        for _ in 0..n {
            let sock = bind_std(any)?;
            addrs.push(sock.local_addr()?);
            let st = Arc::new(Station {
                frames: AtomicU64::new(0),
                keep_latency: AtomicBool::new(false),
                latencies_ns: Mutex::new(Vec::new()),
            });
            let (s2, stop2) = (st.clone(), stop.clone());
            threads.push(thread::spawn(move || station_thread(sock, s2, t0, stop2)));
            stations.push(st);
        }
        Ok(Rig {
            t0,
            stop,
            stations,
            threads,
            source: bind_std(any)?,
            addrs,
        })
    }

    fn counts(&self) -> Vec<u64> {
        self.stations
            .iter()
            .map(|s| s.frames.load(Ordering::Relaxed))
            .collect()
    }

    /// Runs one load step; returns (sent, received per station, latencies if `timed`).
    fn step(
        &self,
        dest: SocketAddr,
        rate: u64,
        secs: f64,
        timed: bool,
    ) -> (u64, Vec<u64>, Vec<u64>) {
        for s in &self.stations {
            s.latencies_ns.lock().expect("lock").clear();
            s.keep_latency.store(timed, Ordering::Relaxed);
        }
        let before = self.counts();
        let sent = generate(&self.source, dest, rate, secs, self.t0);
        // Let the tail drain: wait until the counts stand still, so no step's backlog is
        // counted in the next one.
        let mut last = self.counts();
        let drain_end = Instant::now() + Duration::from_secs(3);
        while Instant::now() < drain_end {
            thread::sleep(Duration::from_millis(100));
            let now = self.counts();
            if now == last {
                break;
            }
            last = now;
        }
        let got = self
            .counts()
            .iter()
            .zip(&before)
            .map(|(a, b)| a - b)
            .collect();
        for s in &self.stations {
            s.keep_latency.store(false, Ordering::Relaxed);
        }
        // The stations hand their samples over on their next turn (at most 20 ms).
        thread::sleep(Duration::from_millis(60));
        let lat = self
            .stations
            .iter()
            .flat_map(|s| std::mem::take(&mut *s.latencies_ns.lock().expect("lock")))
            .collect();
        (sent, got, lat)
    }
}

impl Drop for Rig {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Kind {
    Bridge,
    Router,
}

/// A program to measure.
struct Target {
    label: String,
    kind: Kind,
    path: PathBuf,
}

/// A target's process; killed on drop.
struct Proc(Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// Starts `t` with a UDP server on `src` and a UDP client endpoint per station.
fn start(
    t: &Target,
    src: SocketAddr,
    stations: &[SocketAddr],
    conf: &Path,
) -> anyhow::Result<Proc> {
    let mut cmd = Command::new(&t.path);
    match t.kind {
        Kind::Bridge => {
            cmd.args(["-e", &format!("udpin:{src}")]);
            for s in stations {
                cmd.args(["-e", &format!("udpout:{s}")]);
            }
            cmd.env("RUST_LOG", "warn");
        }
        Kind::Router => {
            cmd.arg("-c").arg(conf).args(["-t", "0"]);
            for s in stations {
                cmd.args(["-e", &s.to_string()]);
            }
            cmd.arg(src.to_string());
        }
    }
    let child = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .with_context(|| format!("starting {}", t.path.display()))?;
    Ok(Proc(child))
}

/// What one target did at one low rate in one run.
#[derive(Clone, Default)]
struct Low {
    /// All its latencies, ns.
    lat: Vec<u64>,
    cpu: f64,
    sent: u64,
    /// Per window: its p50, p99, p99.9 minus the direct path's in the same window, µs.
    added: Vec<[f64; 3]>,
}

/// One target in one run: its process, its source address and what was measured.
struct Live {
    proc: Proc,
    src: SocketAddr,
    idle_rss: u64,
    /// Per low rate.
    low: Vec<Low>,
}

impl Live {
    fn pid(&self) -> u32 {
        self.proc.0.id()
    }
}

/// Where `../shared/tools/mavlink-routerd` is for this repository: beside the repository that
/// holds this binary (REPO/target/release/bench), else beside the one it was built from.
fn default_router() -> PathBuf {
    let rel = Path::new("../shared/tools/mavlink-routerd");
    let from_exe = std::env::current_exe()
        .ok()
        .and_then(|e| e.ancestors().nth(3).map(|repo| repo.join(rel)));
    let from_source = Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join(rel);
    let candidates: Vec<PathBuf> = from_exe.into_iter().chain([from_source]).collect();
    candidates
        .iter()
        .find(|p| p.exists())
        .unwrap_or(&candidates[0])
        .clone()
}

/// A table row: its name, the digits shown, and where its figure is in a target's JSON.
type Row = (String, usize, Box<dyn Fn(&Value) -> f64>);

fn fmt_runs(v: &[f64], digits: usize) -> String {
    let runs: Vec<String> = v.iter().map(|x| format!("{x:.digits$}")).collect();
    format!("{:.digits$} [{}]", median(v.to_vec()), runs.join(", "))
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.runs == 0 || args.windows == 0 || args.stations == 0 {
        bail!("--runs, --windows and --stations must be at least 1");
    }
    let bridge = match &args.bridge {
        Some(p) => p.clone(),
        None => std::env::current_exe()?.with_file_name("gcs-bridge"),
    };
    if !bridge.exists() {
        bail!(
            "{} not found (build it: cargo build --release -p gcs-bridge)",
            bridge.display()
        );
    }
    let mut targets = vec![Target {
        label: "gcs-bridge".into(),
        kind: Kind::Bridge,
        path: bridge,
    }];
    if let Some(b) = &args.baseline {
        if !b.exists() {
            bail!("--baseline {}: not found", b.display());
        }
        targets.push(Target {
            label: "gcs-bridge (baseline)".into(),
            kind: Kind::Bridge,
            path: b.clone(),
        });
    }
    let router = args.router.clone().unwrap_or_else(default_router);
    if router.exists() {
        let router = router.canonicalize().unwrap_or(router);
        println!("mavlink-router: {}", router.display());
        targets.push(Target {
            label: "mavlink-router".into(),
            kind: Kind::Router,
            path: router,
        });
    } else {
        println!(
            "mavlink-router: not found at {} (--router PATH): measuring gcs-bridge alone",
            router.display()
        );
    }
    let conf = std::env::temp_dir().join(format!("gcs-bridge-bench-{}.conf", std::process::id()));
    std::fs::write(&conf, ROUTER_CONF)?;
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    println!(
        "{} runs, {} stations, low rates {:?} frames/s ({} s each in {} alternating windows), max-rate blast {} s; load average {}",
        args.runs,
        args.stations,
        args.low_rates,
        args.low_seconds,
        args.windows,
        args.max_seconds,
        load.split_whitespace()
            .take(3)
            .collect::<Vec<_>>()
            .join(" ")
    );

    let t0 = Instant::now();
    let mut runs_json = Vec::new();
    for run in 0..args.runs {
        // One set of stations for every target and the direct path: which CPU a station's
        // thread wakes on sticks from wake to wake (an idle previous CPU is preferred), and a
        // station woken on another CPU costs its sender an IPI and waits for that CPU to wake
        // up, tens of µs on this VM. Stations of their own gave each target its own luck.
        let rig = Rig::new(args.stations, t0)?;
        let mut live = Vec::new();
        for t in &targets {
            let src: SocketAddr = format!("127.0.0.1:{}", free_port()?).parse()?;
            let proc = start(t, src, &rig.addrs, &conf)?;
            live.push(Live {
                proc,
                src,
                idle_rss: 0,
                low: Vec::new(),
            });
        }
        thread::sleep(Duration::from_millis(400));
        // Every target forwards before anything is timed.
        for (t, l) in targets.iter().zip(&mut live) {
            let (_, got, _) = rig.step(l.src, 200, 0.2, false);
            if got.contains(&0) {
                bail!("{}: no frames reached its stations ({got:?})", t.label);
            }
            l.idle_rss = status_kib(l.pid(), "VmRSS:");
        }
        // Low rates: windows alternate between the direct path and the targets, in an order
        // that turns each window.
        let mut direct_low = Vec::new();
        for &rate in &args.low_rates {
            let secs = args.low_seconds / args.windows as f64;
            let mut d = Vec::new();
            let mut acc: Vec<Low> = vec![Low::default(); live.len()];
            for w in 0..args.windows {
                let n = live.len() + 1;
                let mut direct_w = [f64::NAN; 3];
                let mut through_w = vec![[f64::NAN; 3]; live.len()];
                for k in 0..n {
                    let i = (k + w + run) % n;
                    if i == live.len() {
                        let (_, _, lat) = rig.step(rig.addrs[0], rate, secs, true);
                        direct_w = percentiles(lat.clone());
                        d.extend(lat);
                    } else {
                        let l = &live[i];
                        let cpu0 = cpu_seconds(l.pid());
                        let (sent, _, lat) = rig.step(l.src, rate, secs, true);
                        acc[i].cpu += cpu_seconds(l.pid()) - cpu0;
                        acc[i].sent += sent;
                        through_w[i] = percentiles(lat.clone());
                        acc[i].lat.extend(lat);
                    }
                }
                // A stall of the machine hits one window, not the figure: the added latency is
                // taken window by window against the direct path of the same window.
                for (a, t) in acc.iter_mut().zip(&through_w) {
                    a.added.push([0, 1, 2].map(|p| t[p] - direct_w[p]));
                }
            }
            direct_low.push(percentiles(d));
            for (l, a) in live.iter_mut().zip(acc) {
                l.low.push(a);
            }
        }
        // Maximum rate: the generator blasts at each target in turn.
        let mut results = Vec::new();
        for (t, l) in targets.iter().zip(&live) {
            let cpu0 = cpu_seconds(l.pid());
            let (sent, got, _) = rig.step(l.src, u64::MAX / 4, args.max_seconds, false);
            let cpu = cpu_seconds(l.pid()) - cpu0;
            let min = *got.iter().min().unwrap_or(&0);
            let mean = got.iter().sum::<u64>() as f64 / got.len() as f64;
            let low: Vec<Value> = args
                .low_rates
                .iter()
                .zip(&l.low)
                .zip(&direct_low)
                .map(|((&rate, low), dir)| {
                    let Low {
                        lat,
                        cpu,
                        sent,
                        added,
                    } = low;
                    let through = percentiles(lat.clone());
                    let by_window = |p: usize| median(added.iter().map(|a| a[p]).collect());
                    json!({
                        "rate": rate,
                        "samples": lat.len(),
                        "through_us": {"p50": through[0], "p99": through[1], "p999": through[2]},
                        "direct_us": {"p50": dir[0], "p99": dir[1], "p999": dir[2]},
                        "added_us": {"p50": by_window(0), "p99": by_window(1), "p999": by_window(2)},
                        "added_pooled_us": {"p50": through[0] - dir[0], "p99": through[1] - dir[1], "p999": through[2] - dir[2]},
                        "cpu_s_per_10k": cpu / (*sent as f64 / 10_000.0),
                    })
                })
                .collect();
            results.push(json!({
                "target": t.label,
                "path": t.path.display().to_string(),
                "low": low,
                "max": {
                    "sent": sent,
                    "per_station_fps": min as f64 / args.max_seconds,
                    "loss": 1.0 - min as f64 / sent.max(1) as f64,
                    "cpu_s_per_10k": cpu / (mean.max(1.0) / 10_000.0),
                },
                "rss_kib": {"idle": l.idle_rss, "peak": status_kib(l.pid(), "VmHWM:")},
            }));
        }
        println!("run {}: done", run + 1);
        runs_json.push(json!({"run": run + 1, "targets": results}));
        drop(live);
        drop(rig);
    }
    let _ = std::fs::remove_file(&conf);

    // The table: median of the runs, every run in brackets.
    let get = |target: usize, path: &dyn Fn(&Value) -> f64| -> Vec<f64> {
        runs_json
            .iter()
            .map(|r| path(&r["targets"][target]))
            .collect()
    };
    let mut rows: Vec<Row> = vec![(
        "throughput per station, frames/s".into(),
        0,
        Box::new(|t: &Value| t["max"]["per_station_fps"].as_f64().unwrap_or(f64::NAN)),
    )];
    rows.push((
        "CPU-s per 10k frames at max rate".into(),
        3,
        Box::new(|t: &Value| t["max"]["cpu_s_per_10k"].as_f64().unwrap_or(f64::NAN)),
    ));
    for (i, rate) in args.low_rates.iter().enumerate() {
        for p in ["p50", "p99", "p999"] {
            rows.push((
                format!("added latency {p} at {rate}/s, us"),
                1,
                Box::new(move |t: &Value| t["low"][i]["added_us"][p].as_f64().unwrap_or(f64::NAN)),
            ));
        }
        rows.push((
            format!("CPU-s per 10k frames at {rate}/s"),
            3,
            Box::new(move |t: &Value| t["low"][i]["cpu_s_per_10k"].as_f64().unwrap_or(f64::NAN)),
        ));
    }
    let width = 36;
    print!("\n{:<width$}", "figure (median [runs])");
    for t in &targets {
        print!(" | {:<34}", t.label);
    }
    println!();
    let mut medians = serde_json::Map::new();
    for (name, digits, f) in &rows {
        print!("{name:<width$}");
        for (i, _) in targets.iter().enumerate() {
            print!(" | {:<34}", fmt_runs(&get(i, f.as_ref()), *digits));
        }
        println!();
    }
    for (i, t) in targets.iter().enumerate() {
        let m: serde_json::Map<String, Value> = rows
            .iter()
            .map(|(name, _, f)| (name.clone(), json!(median(get(i, f.as_ref())))))
            .collect();
        medians.insert(t.label.clone(), Value::Object(m));
    }
    let out = json!({
        "stations": args.stations,
        "low_seconds": args.low_seconds,
        "max_seconds": args.max_seconds,
        "load_average": load.trim(),
        "median": medians,
        "runs": runs_json,
    });
    let text = serde_json::to_string_pretty(&out)?;
    println!("\nJSON:\n{text}");
    if let Some(p) = &args.json {
        std::fs::write(p, text + "\n").with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}
