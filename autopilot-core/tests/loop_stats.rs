//! The flight loop's timing statistics on scripted boards whose clocks we write: a steady
//! 400 Hz board, one that stalls 10 ms every second, one whose sample times jitter. What a
//! user sees: SYS_STATUS.load, the window's figures as NAMED_VALUE_FLOATs, and the window in
//! the delivery the flight log is written from.

use autopilot_core::board::{Board, Reading, Sample};
use autopilot_core::flight_loop::{Delivery, FlightLoop, Ground, Inbound};
use autopilot_core::loop_stats::{LoopWindow, WINDOW_US};
use autopilot_core::mav::telemetry::LOOP_VALUES;
use autopilot_core::{Micros, MotorOutputs, Params};
use mavlink::dialects::ardupilotmega::*;
use std::collections::BTreeMap;

mod common;
use common::*;

/// Boot offset of the scripted clocks, µs.
const BOOT: u64 = 1_000_000;

/// A board whose k-th sample comes at `times[k]` on its clock (sample time = clock, as a
/// data-ready IMU's), each step taking `busy_us` of its clock.
struct Clocked {
    times: Vec<u64>,
    next: usize,
    busy_us: u64,
    /// Reads of the clock since the last sample: the first is the step's start.
    reads: u32,
}

impl Board for Clocked {
    type Error = std::io::Error;

    fn monotonic(&mut self) -> Micros {
        let t = self.times[self.next.saturating_sub(1)];
        self.reads += 1;
        Micros(if self.reads > 1 { t + self.busy_us } else { t })
    }

    fn read(&mut self) -> std::io::Result<Reading> {
        let Some(&t) = self.times.get(self.next) else {
            return Ok(Reading::Silent);
        };
        self.next += 1;
        self.reads = 0;
        Ok(Reading::Sample(Sample {
            time: Micros(t),
            sensors: at_rest(),
            power: None,
            pilot: None,
        }))
    }

    fn write_motors(&mut self, _: &MotorOutputs) -> std::io::Result<()> {
        Ok(())
    }

    fn motors_off(&mut self) -> std::io::Result<()> {
        Ok(())
    }

    fn source(&self) -> String {
        "the script".into()
    }
}

/// Keeps every delivery; stops after the last scripted sample.
struct Gcs {
    deliveries: Vec<Delivery>,
    steps: usize,
}

impl Ground for Gcs {
    fn receive(&mut self) -> Option<Inbound> {
        None
    }

    fn deliver(&mut self, d: Delivery) {
        self.deliveries.push(d);
    }

    fn stop_requested(&self) -> bool {
        self.deliveries.len() >= self.steps
    }
}

struct Flown {
    deliveries: Vec<Delivery>,
    messages: Vec<MavMessage>,
}

impl Flown {
    /// The figures of each window as the GCS got them, by name.
    fn values(&self) -> Vec<BTreeMap<String, f32>> {
        let mut windows: Vec<BTreeMap<String, f32>> = Vec::new();
        for m in &self.messages {
            if let MavMessage::NAMED_VALUE_FLOAT(v) = m {
                let name = v.name.to_str().unwrap().trim_end_matches('\0').to_owned();
                if name == LOOP_VALUES[0] {
                    windows.push(BTreeMap::new());
                }
                windows.last_mut().unwrap().insert(name, v.value);
            }
        }
        windows
    }

    fn loads(&self) -> Vec<u16> {
        self.messages
            .iter()
            .filter_map(|m| match m {
                MavMessage::SYS_STATUS(s) => Some(s.load),
                _ => None,
            })
            .collect()
    }

    /// The windows handed to the shell for its log.
    fn logged(&self) -> Vec<LoopWindow> {
        self.deliveries
            .iter()
            .filter_map(|d| d.loop_window)
            .collect()
    }
}

fn fly(times: Vec<u64>, busy_us: u64) -> Flown {
    let steps = times.len();
    let mut board = Clocked {
        times,
        next: 0,
        busy_us,
        reads: 0,
    };
    let mut gcs = Gcs {
        deliveries: Vec::new(),
        steps,
    };
    let mut flight = FlightLoop::new(services(Params::default(), vec![datagram("gcs")]), 400);
    flight.run(&mut board, &mut gcs).expect("stopped");
    assert_eq!(flight.loop_stats().last_window().copied(), {
        let logged: Vec<_> = gcs
            .deliveries
            .iter()
            .filter_map(|d| d.loop_window)
            .collect();
        logged.last().copied()
    });
    let messages = gcs
        .deliveries
        .iter()
        .flat_map(|d| messages_in(&d.frames))
        .collect();
    Flown {
        deliveries: gcs.deliveries,
        messages,
    }
}

/// (loops, mean, min and max period, overruns, jitter p50, p99, max) of a window.
fn figures(w: &LoopWindow) -> (u32, f64, u64, u64, u32, u64, u64, u64) {
    (
        w.loops,
        w.mean_period_us,
        w.min_period_us,
        w.max_period_us,
        w.overruns,
        w.jitter_p50_us,
        w.jitter_p99_us,
        w.jitter_max_us,
    )
}

/// Sample times from a list of periods.
fn clock(periods: impl IntoIterator<Item = u64>) -> Vec<u64> {
    let mut t = BOOT;
    let mut out = vec![t];
    for p in periods {
        t += p;
        out.push(t);
    }
    out
}

#[test]
fn a_steady_board_reports_its_rate_no_jitter_and_its_busy_share_as_load() {
    // 10.5 s at 400 Hz, each step busy 250 µs of its 2.5 ms: 10 % load.
    let f = fly(clock(std::iter::repeat_n(2500, 4200)), 250);
    let logged = f.logged();
    assert_eq!(logged.len(), 1, "one 10 s window in 10.5 s");
    let w = logged[0];
    assert_eq!((w.start, w.end), (Micros(BOOT), Micros(BOOT + WINDOW_US)));
    assert_eq!(figures(&w), (4000, 2500.0, 2500, 2500, 0, 0, 0, 0));
    assert!((w.load - 0.1).abs() < 1e-12, "{}", w.load);
    assert_eq!(w.rate_hz(), 400.0);
    // The GCS: SYS_STATUS.load in permille once the loop runs, and the window's figures.
    let loads = f.loads();
    assert!(loads.len() >= 20, "{loads:?}");
    assert_eq!(*loads.last().unwrap(), 100);
    let values = f.values();
    assert_eq!(values.len(), 1);
    let v = &values[0];
    assert_eq!(v.len(), LOOP_VALUES.len());
    for (name, want) in [
        ("PM_NLoop", 4000.0),
        ("PM_NLon", 0.0),
        ("PM_MaxT", 2500.0),
        ("PM_MeanT", 2500.0),
        ("PM_J50", 0.0),
        ("PM_J99", 0.0),
        ("PM_JMax", 0.0),
        ("PM_Load", 100.0),
    ] {
        assert_eq!(v[name], want, "{name}");
    }
}

#[test]
fn a_10_ms_stall_every_second_is_an_overrun_the_max_sees_and_the_p99_does_not() {
    // Every 400th period is 10 ms late: 1.01 s per 400 samples. The window closes at the
    // first sample 10 s after the first: 9 cycles (9.09 s) and 364 steady periods, 3964 in
    // all, 9 of them stalls (0.23 %, under the 1 % the p99 leaves out).
    let periods = (1..=4400u64).map(|k| if k % 400 == 0 { 12_500 } else { 2500 });
    let f = fly(clock(periods), 0);
    let w = f.logged()[0];
    assert_eq!(w.end, Micros(BOOT + WINDOW_US));
    let mean = WINDOW_US as f64 / 3964.0;
    assert_eq!(figures(&w), (3964, mean, 2500, 12_500, 9, 0, 0, 10_000));
    let v = &f.values()[0];
    assert_eq!(v["PM_NLon"], 9.0);
    assert_eq!(v["PM_MaxT"], 12_500.0);
    assert_eq!(v["PM_JMax"], 10_000.0);
    // No busy time on this board's clock: the load says so.
    assert_eq!(*f.loads().last().unwrap(), 0);
}

#[test]
fn stalls_more_often_than_one_in_a_hundred_move_the_p99() {
    // A 10 ms stall every 50th period: 2 % of them, so the p99 is the stall.
    let periods = (1..=4400u64).map(|k| if k % 50 == 0 { 12_500 } else { 2500 });
    let w = fly(clock(periods), 0).logged()[0];
    assert_eq!(w.jitter_p99_us, 10_000);
    assert_eq!(w.jitter_p50_us, 0);
    assert!(w.overruns >= 70, "{}", w.overruns);
}

#[test]
fn a_jittering_clock_gives_its_jitter_percentiles() {
    // Every odd sample is late by (k/2 mod 100) µs and the even ones are on the grid: the
    // periods are 2500 ± d with each d in 0..=99 forty times in the 4000 of the window.
    // Nearest rank: the p50 is the 2000th smallest (49), the p99 the 3960th (98).
    let times: Vec<u64> = (0..4200u64)
        .map(|k| BOOT + k * 2500 + if k % 2 == 1 { (k / 2) % 100 } else { 0 })
        .collect();
    let f = fly(times, 0);
    let w = f.logged()[0];
    assert_eq!(figures(&w), (4000, 2500.0, 2401, 2599, 0, 49, 98, 99));
    let v = &f.values()[0];
    assert_eq!((v["PM_J50"], v["PM_J99"], v["PM_JMax"]), (49.0, 98.0, 99.0));
}
