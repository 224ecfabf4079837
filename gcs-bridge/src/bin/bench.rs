//! `bench`: forwarding throughput, added latency, CPU per frame and memory of the real
//! `gcs-bridge` binary on loopback UDP, one source to three stations.
//!
//! A native load generator (sendmmsg, paced) sends SYSTEM_TIME frames carrying their send time
//! into the bridge's source endpoint; three stations (recvmmsg threads) registered on its ground
//! endpoint count what arrives and time it. The generator's own ceiling is measured first by
//! sending straight to one station, without the bridge.

use std::net::SocketAddr;
use std::os::fd::AsRawFd;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::Parser;
use gcs_bridge::endpoint::udp::{Outbox, RecvBatch, UdpDest, bind_std};
use gcs_bridge::routing::LinkId;

/// SYSTEM_TIME: time_unix_usec u64 (the send time, ns since the bench started), time_boot_ms
/// u32 (a counter). A known id, so the bridge checks its CRC like real telemetry.
const SYSTEM_TIME: u32 = 2;
const SYSTEM_TIME_CRC: u8 = 137;
/// Alternating direct/bridged windows of the latency run.
const LATENCY_WINDOWS: usize = 7;
/// Frames per sendmmsg from the generator.
const GEN_BATCH: usize = 64;

/// Benchmark gcs-bridge: throughput, added latency p50/p99, CPU per 10,000 frames, peak RSS.
#[derive(Parser, Debug)]
struct Args {
    /// The gcs-bridge binary (default: next to this one).
    #[arg(long)]
    bridge: Option<PathBuf>,
    /// Offered rates to try, frames/s from the source.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "50000,100000,150000,200000,250000,300000,400000"
    )]
    rates: Vec<u64>,
    /// Seconds per rate.
    #[arg(long, default_value_t = 2.0)]
    seconds: f64,
    /// Rate of the latency run, frames/s (light load, so queueing is the bridge's own).
    #[arg(long, default_value_t = 10000)]
    latency_rate: u64,
    /// Stations behind the bridge.
    #[arg(long, default_value_t = 3)]
    stations: usize,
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

/// Receives until `stop`; with `keepalive`, re-sends its registration datagram every second
/// so the bridge's UDP server does not expire it as a silent peer.
fn station_thread(
    sock: std::net::UdpSocket,
    st: Arc<Station>,
    t0: Instant,
    stop: Arc<AtomicBool>,
    keepalive: Option<(SocketAddr, [u8; 24])>,
) {
    let fd = sock.as_raw_fd();
    let mut batch = RecvBatch::default();
    let mut lat = Vec::new();
    let mut next_keepalive = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if let Some((to, hb)) = &keepalive
            && Instant::now() >= next_keepalive
        {
            let _ = sock.send_to(hb, to);
            next_keepalive += Duration::from_secs(1);
        }
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        if unsafe { libc::poll(&mut pfd, 1, 50) } <= 0 {
            continue;
        }
        if batch.recv(fd).is_err() {
            continue;
        }
        let now = t0.elapsed().as_nanos() as u64;
        let keep = st.keep_latency.load(Ordering::Relaxed);
        let mut frames = 0;
        for (d, _) in batch.datagrams() {
            // The bridge may pack several frames in a datagram: walk them by their lengths.
            let mut at = 0;
            while at + 12 <= d.len() && d[at] == 0xFD {
                let f = &d[at..(at + 12 + d[at + 1] as usize).min(d.len())];
                at += f.len();
                // Count the source's SYSTEM_TIME frames, not other stations' keepalives.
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
        if keep && lat.len() > 4096 {
            st.latencies_ns.lock().expect("lock").append(&mut lat);
        }
        if !keep && !lat.is_empty() {
            st.latencies_ns.lock().expect("lock").append(&mut lat);
        }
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
    };
    // One frame per datagram, as a vehicle sends them.
    let mut out = Outbox::new(0);
    let start = Instant::now();
    let total = (rate as f64 * secs) as u64;
    let mut sent = 0u64;
    let mut buf = [0u8; 24];
    let mut refused = 0u64;
    while sent < total && start.elapsed().as_secs_f64() < secs {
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

fn cpu_seconds(pid: u32) -> f64 {
    // utime and stime are fields 14 and 15 of /proc/PID/stat, in clock ticks.
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let after = stat.rsplit_once(')').map_or("", |(_, r)| r);
    let f: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = f.get(11).and_then(|v| v.parse().ok()).unwrap_or(0.0)
        + f.get(12).and_then(|v| v.parse().ok()).unwrap_or(0.0);
    // SAFETY: sysconf has no preconditions.
    ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64
}

fn status_kib(pid: u32, key: &str) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .unwrap_or_default()
        .lines()
        .find(|l| l.starts_with(key))
        .and_then(|l| l.split_whitespace().nth(1)?.parse().ok())
        .unwrap_or(0)
}

/// Median of the windows' p50s and of their p99s.
fn medians(windows: &[(f64, f64)]) -> (f64, f64) {
    let mid = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (
        mid(windows.iter().map(|w| w.0).collect()),
        mid(windows.iter().map(|w| w.1).collect()),
    )
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p) as usize] as f64 / 1000.0
}

struct Rig {
    t0: Instant,
    stop: Arc<AtomicBool>,
    stations: Vec<Arc<Station>>,
    threads: Vec<thread::JoinHandle<()>>,
    source: std::net::UdpSocket,
}

impl Rig {
    /// Stations bound on loopback; `register` sends each one's first datagram there (so a
    /// bridge's UDP server learns it as a peer).
    fn new(n: usize, register: Option<SocketAddr>) -> anyhow::Result<(Rig, Vec<SocketAddr>)> {
        let t0 = Instant::now();
        let stop = Arc::new(AtomicBool::new(false));
        let any: SocketAddr = "127.0.0.1:0".parse()?;
        let mut stations = Vec::new();
        let mut threads = Vec::new();
        let mut addrs = Vec::new();
        for i in 0..n {
            let sock = bind_std(any)?;
            addrs.push(sock.local_addr()?);
            let keepalive = register.map(|to| {
                let mut hb = [0u8; 24];
                frame(0, 0, &mut hb);
                // Each station its own system id, so the CRC is computed again.
                hb[5] = 250 + i as u8;
                let crc = mavlink::calculate_crc(&hb[1..22], SYSTEM_TIME_CRC);
                hb[22..].copy_from_slice(&crc.to_le_bytes());
                (to, hb)
            });
            let st = Arc::new(Station {
                frames: AtomicU64::new(0),
                keep_latency: AtomicBool::new(false),
                latencies_ns: Mutex::new(Vec::new()),
            });
            let (s2, stop2) = (st.clone(), stop.clone());
            threads.push(thread::spawn(move || {
                station_thread(sock, s2, t0, stop2, keepalive)
            }));
            stations.push(st);
        }
        let source = bind_std(any)?;
        Ok((
            Rig {
                t0,
                stop,
                stations,
                threads,
                source,
            },
            addrs,
        ))
    }

    fn counts(&self) -> Vec<u64> {
        self.stations
            .iter()
            .map(|s| s.frames.load(Ordering::Relaxed))
            .collect()
    }

    /// Runs one load step; returns (sent, received per station).
    fn step(&self, dest: SocketAddr, rate: u64, secs: f64, timed: bool) -> (u64, Vec<u64>) {
        for s in &self.stations {
            s.keep_latency.store(timed, Ordering::Relaxed);
            s.latencies_ns.lock().expect("lock").clear();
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
        (sent, got)
    }

    fn latencies(&self) -> Vec<u64> {
        thread::sleep(Duration::from_millis(100));
        let mut all: Vec<u64> = self
            .stations
            .iter()
            .flat_map(|s| std::mem::take(&mut *s.latencies_ns.lock().expect("lock")))
            .collect();
        all.sort_unstable();
        all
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

/// The bridge under test, with its stats socket; ended (and the socket removed) on drop.
struct BridgeProc(Child, PathBuf);

impl Drop for BridgeProc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
        let _ = std::fs::remove_file(&self.1);
    }
}

/// The bridge's own view of a step: frames it took in from the source, datagrams it handed to
/// the kernel for stations, and datagrams the kernel refused.
fn bridge_counts(socket: &std::path::Path) -> [u64; 3] {
    use std::io::Read;
    let mut text = String::new();
    if let Ok(mut s) = std::os::unix::net::UnixStream::connect(socket) {
        let _ = s.read_to_string(&mut text);
    }
    let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
    let ep = |name: &str, key: &str| {
        v["endpoints"]
            .as_array()
            .and_then(|a| a.iter().find(|e| e["name"] == name))
            .and_then(|e| key.split('.').try_fold(e, |e, k| e.get(k)))
            .and_then(|x| x.as_u64())
            .unwrap_or(0)
    };
    [
        ep("cli0", "rx_frames"),
        ep("cli1", "tx_frames"),
        ep("cli1", "drops.send_failed"),
    ]
}

/// Datagrams the kernel dropped machine-wide because a receive buffer was full.
fn udp_rcvbuf_errors() -> u64 {
    let snmp = std::fs::read_to_string("/proc/net/snmp").unwrap_or_default();
    let mut lines = snmp.lines().filter(|l| l.starts_with("Udp:"));
    let (Some(head), Some(vals)) = (lines.next(), lines.next()) else {
        return 0;
    };
    head.split_whitespace()
        .zip(vals.split_whitespace())
        .find(|(k, _)| *k == "RcvbufErrors")
        .and_then(|(_, v)| v.parse().ok())
        .unwrap_or(0)
}

fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::UdpSocket::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let bridge = match args.bridge {
        Some(p) => p,
        None => std::env::current_exe()?.with_file_name("gcs-bridge"),
    };
    if !bridge.exists() {
        bail!(
            "{} not found (build it: cargo build --release -p gcs-bridge)",
            bridge.display()
        );
    }

    // 1. The generator's ceiling: blasting at one station, no bridge.
    let (direct, direct_addrs) = Rig::new(1, None)?;
    let (sent, got) = direct.step(direct_addrs[0], u64::MAX / 4, 1.0, false);
    let ceiling = got[0] as f64;
    println!(
        "load generator ceiling: {ceiling:.0} frames/s received from {sent} sent in 1 s (one station, no bridge)"
    );

    // 2. The bridge, its stations.
    let (src_port, gcs_port) = (free_port()?, free_port()?);
    let stats_sock =
        std::env::temp_dir().join(format!("gcs-bridge-bench-{}.sock", std::process::id()));
    let child = Command::new(&bridge)
        .arg("--stats-socket")
        .arg(&stats_sock)
        .args(["-e", &format!("udpin:127.0.0.1:{src_port}")])
        .args(["-e", &format!("udpin:127.0.0.1:{gcs_port}")])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .spawn()
        .with_context(|| format!("starting {}", bridge.display()))?;
    let proc = BridgeProc(child, stats_sock.clone());
    let pid = proc.0.id();
    thread::sleep(Duration::from_millis(300));
    let idle_rss = status_kib(pid, "VmRSS:");
    let src: SocketAddr = format!("127.0.0.1:{src_port}").parse()?;
    let (rig, _) = Rig::new(
        args.stations,
        Some(format!("127.0.0.1:{gcs_port}").parse()?),
    )?;
    thread::sleep(Duration::from_millis(200));

    // 3. Latency at light load: direct and bridged windows alternate, so a burst of other
    // work on the machine hits both alike; the medians over windows are reported.
    let mut direct_w = Vec::new();
    let mut bridge_w = Vec::new();
    for _ in 0..LATENCY_WINDOWS {
        for (r, dest, out) in [
            (&direct, direct_addrs[0], &mut direct_w),
            (&rig, src, &mut bridge_w),
        ] {
            r.step(
                dest,
                args.latency_rate,
                args.seconds / LATENCY_WINDOWS as f64 * 2.0,
                true,
            );
            let l = r.latencies();
            out.push((percentile(&l, 0.5), percentile(&l, 0.99)));
        }
    }
    let (d50, d99) = medians(&direct_w);
    let (b50, b99) = medians(&bridge_w);
    let (p50, p99) = (b50 - d50, b99 - d99);
    println!(
        "latency at {} frames/s, median of {LATENCY_WINDOWS} alternating windows: direct p50 {d50:.1} us p99 {d99:.1} us, \
         through the bridge p50 {b50:.1} us p99 {b99:.1} us; added p50 {p50:.1} us, p99 {p99:.1} us",
        args.latency_rate
    );
    drop(direct);

    println!(
        "rate (offered)  sent      per-station received (min)   loss    CPU-s/10k in  CPU-s/10k out  \
         bridge in  bridge out  refused  kernel rcvbuf drops"
    );
    let mut best: Option<(u64, f64, f64)> = None;
    let mut generator_best = 0.0f64;
    let mut failed = false;
    for &rate in &args.rates {
        let cpu0 = cpu_seconds(pid);
        let (b0, k0) = (bridge_counts(&stats_sock), udp_rcvbuf_errors());
        let (sent, got) = rig.step(src, rate, args.seconds, false);
        let cpu = cpu_seconds(pid) - cpu0;
        let (b1, k1) = (bridge_counts(&stats_sock), udp_rcvbuf_errors());
        let min = *got.iter().min().unwrap_or(&0);
        let loss = 1.0 - min as f64 / sent.max(1) as f64;
        let per_in = cpu / (sent as f64 / 10_000.0);
        let per_out = cpu / (got.iter().sum::<u64>().max(1) as f64 / 10_000.0);
        let per_station = min as f64 / args.seconds;
        generator_best = generator_best.max(sent as f64 / args.seconds);
        println!(
            "{rate:>14}  {sent:>8}  {min:>10} ({per_station:>8.0}/s)        {:>5.2}%  {per_in:>10.4}    {per_out:>10.4}  {:>10} {:>10} {:>8} {:>8}",
            loss * 100.0,
            b1[0] - b0[0],
            b1[1] - b0[1],
            b1[2] - b0[2],
            k1 - k0
        );
        // Sustained: under 1% loss here and at every lower rate tried.
        if loss >= 0.01 {
            failed = true;
        } else if !failed && best.is_none_or(|(_, fps, _)| per_station > fps) {
            best = Some((rate, per_station, per_in));
        }
    }
    let peak_rss = status_kib(pid, "VmHWM:");
    match best {
        Some((rate, fps, cpu)) => println!(
            "RESULT: sustained {fps:.0} frames/s per station, <1% loss there and at every lower rate \
             (offered {rate}/s, {} stations), \
             added latency p50 {p50:.1} us / p99 {p99:.1} us, {cpu:.4} CPU-s per 10k frames in, \
             RSS idle {idle_rss} KiB, peak {peak_rss} KiB; generator ceiling {:.0} frames/s \
             (best of the no-bridge blast and the steps)",
            args.stations,
            ceiling.max(generator_best)
        ),
        None => println!("RESULT: no rate had under 1% loss; peak RSS {peak_rss} KiB"),
    }
    Ok(())
}
