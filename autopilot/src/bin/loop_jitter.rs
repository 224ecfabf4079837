//! The pacer's jitter on this machine: a loop paced by `Pacer` at `--rate` for
//! `--seconds`, optionally SCHED_FIFO (`--rt PRIO`) and with `--work-us` of busy work per
//! step, measured by the core's own loop statistics. A benchmark, not a test: the figures
//! depend on the machine and its load (docs/PERFORMANCE.md).
//!
//! `cargo run --release -p autopilot --bin loop_jitter -- --rate 400 --seconds 10`

#[path = "../rt.rs"]
mod rt;

use autopilot_core::Micros;
use autopilot_core::loop_stats::LoopStats;
use clap::Parser;
use kestrel_linux_board::pacer::{Pacer, monotonic_ns};

#[derive(Parser)]
#[command(about = "Jitter of the absolute-deadline pacer (p50/p99/max of |period - nominal|)")]
struct Cli {
    /// Loop rate, Hz.
    #[arg(long, default_value_t = 400)]
    rate: u32,
    /// Length of the run, s.
    #[arg(long, default_value_t = 10.0)]
    seconds: f64,
    /// SCHED_FIFO for the loop at this priority (alone: the autopilot's, 12) and mlockall;
    /// refusals are printed, not fatal.
    #[arg(long, value_name = "PRIO")]
    rt: Option<Option<i32>>,
    /// Busy work per step, µs (a spin on the clock, as a control step would take).
    #[arg(long, default_value_t = 0)]
    work_us: u64,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    anyhow::ensure!(
        (1..=10_000).contains(&cli.rate),
        "--rate must be 1..=10000 Hz"
    );
    anyhow::ensure!(
        cli.seconds.is_finite() && cli.seconds > 0.0 && cli.seconds <= 3600.0,
        "--seconds must be in (0, 3600]"
    );
    let rt_priority = cli.rt.map(|p| p.unwrap_or(rt::MAIN_PRIORITY));
    if let Some(prio) = rt_priority {
        for w in rt::enable_realtime(prio) {
            eprintln!("warning: {w}");
        }
    }
    let period_us = 1_000_000 / u64::from(cli.rate);
    let window_us = (cli.seconds * 1e6) as u64;
    let mut stats = LoopStats::new(period_us, window_us);
    let mut pacer = Pacer::new(period_us);
    let t0 = monotonic_ns();
    let us = |ns: u64| Micros(ns.saturating_sub(t0) / 1000);
    let mut worst_wake_ns = 0;
    let w = loop {
        let tick = pacer.wait();
        worst_wake_ns = worst_wake_ns.max(tick.late_ns);
        let start = monotonic_ns();
        while monotonic_ns() < start + cli.work_us * 1000 {
            std::hint::spin_loop();
        }
        if let Some(w) = stats.record(us(start), us(start), us(monotonic_ns())) {
            break w;
        }
    };
    println!(
        "rate {} Hz for {:.1} s{}: {} periods, mean {:.1} µs ({:.2} Hz), min {} max {} µs",
        cli.rate,
        cli.seconds,
        rt_priority.map_or(String::new(), |p| format!(", SCHED_FIFO {p} asked")),
        w.loops,
        w.mean_period_us,
        w.rate_hz(),
        w.min_period_us,
        w.max_period_us,
    );
    println!(
        "jitter |period - {period_us} µs|: p50 {} µs, p99 {} µs, max {} µs; overruns (>1.5 periods) {}; \
         pacer: {} deadlines passed, {} resyncs, worst wake-up {} µs late; load {:.1} %",
        w.jitter_p50_us,
        w.jitter_p99_us,
        w.jitter_max_us,
        w.overruns,
        pacer.overruns(),
        pacer.resyncs(),
        worst_wake_ns / 1000,
        w.load * 100.0,
    );
    Ok(())
}
