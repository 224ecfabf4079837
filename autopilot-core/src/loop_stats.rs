//! How regularly the flight loop ran: per window of vehicle time, the loop periods on the
//! board's monotonic clock (mean, min, max), the overruns, the jitter (p50, p99, max of
//! |period − nominal|) and the busy share, which is SYS_STATUS.load.
//!
//! ArduPilot's reference: `AP_Scheduler::update_logging` runs every 10 s, writes the PM log
//! message (NLon, NLoop, MaxT, Load) and resets the figures; its `load_average` is the share
//! of each loop period not spent waiting for the IMU. Here "busy" is the loop's work between
//! the board's reading coming back and the frames going out; the rest of the period is the
//! board's wait. Sans-I/O: every time is handed in from [`crate::board::Board::monotonic`].

use crate::Micros;

/// A window of vehicle time, µs: ArduPilot's PM is written every 10 s.
pub const WINDOW_US: u64 = 10_000_000;

/// A period longer than this many nominal periods is an overrun (a step that came late).
pub const OVERRUN_PERIODS: f64 = 1.5;

/// Periods kept per window for the jitter percentiles; past it only the max is tracked (a
/// board whose sample times run away must not grow the loop's memory without bound).
const KEEP_PERIODS: usize = 1 << 16;

/// Loops over which SYS_STATUS.load is averaged before the sums are halved (so the figure
/// follows the last second or so at 400 Hz, as ArduPilot's halving `spare_ticks` does).
const LOAD_TICKS: u32 = 512;

/// The loop's figures over one window: what the flight log and the GCS are given.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LoopWindow {
    /// Vehicle time of the window's first step.
    pub start: Micros,
    /// Vehicle time of the step that closed it.
    pub end: Micros,
    /// The loop's nominal period, µs (1 / SCHED_LOOP_RATE).
    pub nominal_period_us: u64,
    /// Periods measured (step to step on the board's clock); ArduPilot's NLoop.
    pub loops: u32,
    /// Mean period, µs.
    pub mean_period_us: f64,
    /// Shortest period, µs.
    pub min_period_us: u64,
    /// Longest period, µs; ArduPilot's MaxT.
    pub max_period_us: u64,
    /// Periods longer than [`OVERRUN_PERIODS`] nominal ones; ArduPilot's NLon (its
    /// threshold is 1.2 periods of loop time).
    pub overruns: u32,
    /// Median of |period − nominal|, µs.
    pub jitter_p50_us: u64,
    /// 99th percentile (nearest rank) of |period − nominal|, µs.
    pub jitter_p99_us: u64,
    /// Largest |period − nominal|, µs.
    pub jitter_max_us: u64,
    /// Share of the window's time the loop was busy, 0..=1; ArduPilot's Load / 1000.
    pub load: f64,
}

impl LoopWindow {
    /// The loop rate the mean period makes, Hz (0 with no period).
    pub fn rate_hz(&self) -> f64 {
        if self.mean_period_us > 0.0 {
            1e6 / self.mean_period_us
        } else {
            0.0
        }
    }
}

/// One line of the window's figures, the text log's counterpart of ArduPilot's PM message:
/// `10.0 s: 4000 loops at 400.0 Hz, period mean 2500.0 min 2390 max 2620 µs, 0 overruns,
/// jitter p50 4 p99 38 max 120 µs, load 12.5 %`.
impl std::fmt::Display for LoopWindow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:.1} s: {} loops at {:.1} Hz, period mean {:.1} min {} max {} µs, {} overruns, \
             jitter p50 {} p99 {} max {} µs, load {:.1} %",
            self.end.0.saturating_sub(self.start.0) as f64 * 1e-6,
            self.loops,
            self.rate_hz(),
            self.mean_period_us,
            self.min_period_us,
            self.max_period_us,
            self.overruns,
            self.jitter_p50_us,
            self.jitter_p99_us,
            self.jitter_max_us,
            self.load * 100.0,
        )
    }
}

/// The statistics of one window being gathered.
#[derive(Debug, Clone, Default)]
struct Gathering {
    start: Micros,
    loops: u32,
    period_sum: u64,
    busy_sum: u64,
    min: u64,
    max: u64,
    overruns: u32,
    deviations: Vec<u32>,
    deviation_max: u64,
}

/// The loop's statistics, fed once per step by [`crate::flight_loop::FlightLoop`].
#[derive(Debug, Clone)]
pub struct LoopStats {
    nominal_us: u64,
    window_us: u64,
    /// (board time at the last step's start, that step's busy time, µs).
    last: Option<(Micros, u64)>,
    window: Option<Gathering>,
    load_busy: u64,
    load_period: u64,
    load_ticks: u32,
    finished: Option<LoopWindow>,
    windows: u64,
}

impl LoopStats {
    /// Statistics of a loop of `nominal_period_us`, over windows of `window_us` of vehicle
    /// time.
    pub fn new(nominal_period_us: u64, window_us: u64) -> LoopStats {
        LoopStats {
            nominal_us: nominal_period_us.max(1),
            window_us: window_us.max(1),
            last: None,
            window: None,
            load_busy: 0,
            load_period: 0,
            load_ticks: 0,
            finished: None,
            windows: 0,
        }
    }

    /// One step at vehicle time `now` that started at board time `start` (its reading came
    /// back) and ended at `end` (its frames went out). Returns the window it closed, if any.
    pub fn record(&mut self, now: Micros, start: Micros, end: Micros) -> Option<LoopWindow> {
        let busy = end.0.saturating_sub(start.0);
        let window = self.window.get_or_insert_with(|| Gathering {
            start: now,
            min: u64::MAX,
            ..Gathering::default()
        });
        if let Some((last_start, last_busy)) = self.last {
            let period = start.0.saturating_sub(last_start.0);
            window.loops += 1;
            window.period_sum += period;
            // The busy share of a period is the work of the step that began it.
            window.busy_sum += last_busy.min(period);
            window.min = window.min.min(period);
            window.max = window.max.max(period);
            if period as f64 > OVERRUN_PERIODS * self.nominal_us as f64 {
                window.overruns += 1;
            }
            let deviation = period.abs_diff(self.nominal_us);
            window.deviation_max = window.deviation_max.max(deviation);
            if window.deviations.len() < KEEP_PERIODS {
                window
                    .deviations
                    .push(deviation.min(u64::from(u32::MAX)) as u32);
            }
            self.load_busy += last_busy.min(period);
            self.load_period += period;
            self.load_ticks += 1;
            if self.load_ticks >= LOAD_TICKS {
                self.load_busy /= 2;
                self.load_period /= 2;
                self.load_ticks /= 2;
            }
        }
        self.last = Some((start, busy));
        if now.0.saturating_sub(window.start.0) < self.window_us {
            return None;
        }
        let mut done = self.window.take().expect("gathering");
        let w = LoopWindow {
            start: done.start,
            end: now,
            nominal_period_us: self.nominal_us,
            loops: done.loops,
            mean_period_us: if done.loops > 0 {
                done.period_sum as f64 / f64::from(done.loops)
            } else {
                0.0
            },
            min_period_us: if done.loops > 0 { done.min } else { 0 },
            max_period_us: done.max,
            overruns: done.overruns,
            jitter_p50_us: nearest_rank(&mut done.deviations, 0.50),
            jitter_p99_us: nearest_rank(&mut done.deviations, 0.99),
            jitter_max_us: done.deviation_max,
            load: if done.period_sum > 0 {
                done.busy_sum as f64 / done.period_sum as f64
            } else {
                0.0
            },
        };
        // The next window starts at this step and keeps the allocation.
        done.deviations.clear();
        self.window = Some(Gathering {
            start: now,
            min: u64::MAX,
            deviations: done.deviations,
            ..Gathering::default()
        });
        self.finished = Some(w);
        self.windows += 1;
        Some(w)
    }

    /// The loop's busy share over about the last [`LOAD_TICKS`] periods, permille (0..=1000,
    /// SYS_STATUS.load's unit), rounded up: a loop that did any work does not read as the 0 of
    /// one that is not measured (a 400 Hz step on the physics link is ~5 µs, 2 permille).
    pub fn load_permille(&self) -> u16 {
        if self.load_period == 0 {
            return 0;
        }
        ((self.load_busy * 1000).div_ceil(self.load_period).min(1000)) as u16
    }

    /// The last window closed, for the flight log and the exit line (None before the first
    /// [`WINDOW_US`] of vehicle time).
    pub fn last_window(&self) -> Option<&LoopWindow> {
        self.finished.as_ref()
    }

    /// Windows closed since the loop started.
    pub fn windows(&self) -> u64 {
        self.windows
    }

    /// The nominal period, µs.
    pub fn nominal_period_us(&self) -> u64 {
        self.nominal_us
    }
}

/// The `q` quantile by nearest rank (the smallest value with at least `q` of them at or
/// below it); 0 for no values. Reorders `values`.
fn nearest_rank(values: &mut [u32], q: f64) -> u64 {
    if values.is_empty() {
        return 0;
    }
    let rank = ((q * values.len() as f64).ceil() as usize).clamp(1, values.len());
    let (_, v, _) = values.select_nth_unstable(rank - 1);
    u64::from(*v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_is_the_textbook_one() {
        let mut v: Vec<u32> = (1..=100).rev().collect();
        assert_eq!(nearest_rank(&mut v, 0.50), 50);
        assert_eq!(nearest_rank(&mut v, 0.99), 99);
        assert_eq!(nearest_rank(&mut v, 1.0), 100);
        assert_eq!(nearest_rank(&mut [], 0.5), 0);
        assert_eq!(nearest_rank(&mut [7], 0.99), 7);
    }

    #[test]
    fn the_load_is_the_busy_share_of_the_periods() {
        let mut s = LoopStats::new(2500, WINDOW_US);
        for k in 0..100u64 {
            let t = Micros(k * 2500);
            // 500 µs of work in every 2.5 ms: 20 %.
            s.record(t, t, Micros(t.0 + 500));
        }
        assert_eq!(s.load_permille(), 200);
        // 1 µs in 2.5 ms is 0.4 permille: reported as 1, not as no load.
        let mut s = LoopStats::new(2500, WINDOW_US);
        for k in 0..100u64 {
            let t = Micros(k * 2500);
            s.record(t, t, Micros(t.0 + 1));
        }
        assert_eq!(s.load_permille(), 1);
    }

    #[test]
    fn a_window_closes_on_vehicle_time_and_the_next_starts_at_its_last_step() {
        let mut s = LoopStats::new(2500, 1_000_000);
        let mut closed = Vec::new();
        for k in 0..=800u64 {
            let t = Micros(k * 2500);
            closed.extend(s.record(t, t, t));
        }
        assert_eq!(closed.len(), 2);
        assert_eq!(
            (closed[0].start, closed[0].end),
            (Micros(0), Micros(1_000_000))
        );
        assert_eq!(closed[0].loops, 400);
        assert_eq!(
            (closed[1].start, closed[1].end),
            (Micros(1_000_000), Micros(2_000_000))
        );
        assert_eq!(closed[1].loops, 400);
        assert_eq!(s.last_window(), closed.last());
        assert_eq!(s.windows(), 2);
    }

    #[test]
    fn a_window_reads_as_one_line_of_its_figures() {
        let w = LoopWindow {
            start: Micros(1_000_000),
            end: Micros(11_000_000),
            nominal_period_us: 2500,
            loops: 4000,
            mean_period_us: 2500.0,
            min_period_us: 2390,
            max_period_us: 2620,
            overruns: 0,
            jitter_p50_us: 4,
            jitter_p99_us: 38,
            jitter_max_us: 120,
            load: 0.125,
        };
        assert_eq!(
            w.to_string(),
            "10.0 s: 4000 loops at 400.0 Hz, period mean 2500.0 min 2390 max 2620 µs, \
             0 overruns, jitter p50 4 p99 38 max 120 µs, load 12.5 %"
        );
    }
}
