//! The battery monitor, as ArduPilot's analog AP_BattMonitor: voltage and current read at 10 Hz
//! as the mean of the samples since the last read, mAh and Wh consumed by integrating the
//! current, remaining % from `BATT_CAPACITY`, and the low / critical failsafe levels
//! (`BATT_LOW_VOLT` held for `BATT_LOW_TIMER`, `BATT_LOW_MAH`, and the same for critical).
//! Pure state on vehicle time: the services announce the levels and act on them.

use super::telemetry::Power;
use crate::Micros;
use crate::params::{Id, Params};

/// How often the monitor publishes a reading, µs (ArduPilot reads its monitors at 10 Hz).
pub const READ_US: u64 = 100_000;

/// Gaps between samples longer than this are not integrated, µs (ArduPilot's
/// update_consumed ignores them as well: the plant stopped, the current is unknown).
pub const MAX_GAP_US: u64 = 2_000_000;

/// Failsafe level; once reached a level stays for the flight (as ArduPilot's state, which only
/// a reset of the remaining capacity clears).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// Nothing wrong.
    #[default]
    None,
    /// BATT_LOW_VOLT or BATT_LOW_MAH crossed.
    Low,
    /// BATT_CRT_VOLT or BATT_CRT_MAH crossed.
    Critical,
}

impl Level {
    /// As ArduPilot's STATUSTEXT words it.
    pub fn word(self) -> &'static str {
        match self {
            Level::None => "ok",
            Level::Low => "low",
            Level::Critical => "critical",
        }
    }
}

/// What a `BATT_FS_LOW_ACT` / `BATT_FS_CRT_ACT` value asks for (ArduCopter's numbering).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// 0: announce only.
    None,
    /// 1 LAND, and 4 SmartRTL or LAND (SmartRTL is not built: LAND, as ArduCopter when it
    /// cannot enter SmartRTL).
    Land,
    /// 2 RTL, 3 SmartRTL or RTL: RTL, or LAND where RTL cannot be entered (no position or home).
    Rtl,
}

impl Action {
    /// From the parameter's value.
    pub fn of(value: f64) -> Action {
        match value as u8 {
            0 => Action::None,
            2 | 3 => Action::Rtl,
            _ => Action::Land,
        }
    }

    /// ArduCopter's failsafe priorities, most urgent first: LAND, RTL, none.
    fn urgency(self) -> u8 {
        match self {
            Action::Land => 2,
            Action::Rtl => 1,
            Action::None => 0,
        }
    }
}

/// The `BATT_*` parameters the monitor uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// BATT_CAPACITY, mAh (0: unknown, no remaining %).
    pub capacity_mah: f64,
    /// BATT_LOW_VOLT, V (0: off).
    pub low_volt: f64,
    /// BATT_CRT_VOLT, V (0: off).
    pub crt_volt: f64,
    /// BATT_LOW_MAH, mAh remaining (0: off).
    pub low_mah: f64,
    /// BATT_CRT_MAH, mAh remaining (0: off).
    pub crt_mah: f64,
    /// BATT_LOW_TIMER, s (0: the voltage checks never trigger, as ArduPilot).
    pub low_timer_s: f64,
    /// BATT_FS_LOW_ACT.
    pub low_action: Action,
    /// BATT_FS_CRT_ACT.
    pub crt_action: Action,
}

impl Settings {
    /// From the parameter table.
    pub fn of(p: &Params) -> Settings {
        Settings {
            capacity_mah: p.get(Id::BattCapacity),
            low_volt: p.get(Id::BattLowVolt),
            crt_volt: p.get(Id::BattCrtVolt),
            low_mah: p.get(Id::BattLowMah),
            crt_mah: p.get(Id::BattCrtMah),
            low_timer_s: p.get(Id::BattLowTimer),
            low_action: Action::of(p.get(Id::BattFsLowAct)),
            crt_action: Action::of(p.get(Id::BattFsCrtAct)),
        }
    }

    /// The action of a level.
    pub fn action(&self, level: Level) -> Action {
        match level {
            Level::None => Action::None,
            Level::Low => self.low_action,
            Level::Critical => self.crt_action,
        }
    }
}

/// What the monitor reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Pack voltage, V (the last 10 Hz read).
    pub voltage: f64,
    /// Current, A (the last 10 Hz read).
    pub current: f64,
    /// Charge used since boot, mAh.
    pub consumed_mah: f64,
    /// Energy used since boot, Wh.
    pub consumed_wh: f64,
    /// (BATT_CAPACITY − consumed) / BATT_CAPACITY, 0..100 %; None without a capacity.
    pub remaining_pct: Option<u8>,
    /// The failsafe level reached.
    pub level: Level,
}

/// The battery monitor.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Monitor {
    last_sample: Option<(Micros, Power)>,
    window_start: Option<Micros>,
    sum_v: f64,
    sum_i: f64,
    count: u32,
    /// The published read (None before the first sample).
    read: Option<Power>,
    consumed_mah: f64,
    consumed_wh: f64,
    low_since: Option<Micros>,
    crt_since: Option<Micros>,
    level: Level,
    /// The most urgent action handled so far (ArduPilot's _highest_failsafe_priority).
    handled: Option<Action>,
}

impl Monitor {
    /// One sample from the plant at `now`.
    pub fn sample(&mut self, now: Micros, p: Power) {
        if !(p.voltage.is_finite() && p.current.is_finite()) {
            return;
        }
        if let Some((t, prev)) = self.last_sample {
            let dt_us = now.0.saturating_sub(t.0);
            if dt_us < MAX_GAP_US {
                // Trapezoids: exact for a current that ramps between samples.
                let h = dt_us as f64 / 3.6e9;
                let i = 0.5 * (prev.current + p.current);
                self.consumed_mah += i * h * 1000.0;
                self.consumed_wh += 0.5 * (prev.current * prev.voltage + p.current * p.voltage) * h;
            }
        }
        self.last_sample = Some((now, p));
        self.sum_v += p.voltage;
        self.sum_i += p.current;
        self.count += 1;
        let start = *self.window_start.get_or_insert(now);
        if self.read.is_none() || now.0.saturating_sub(start.0) >= READ_US {
            let n = f64::from(self.count);
            self.read = Some(Power {
                voltage: self.sum_v / n,
                current: self.sum_i / n,
            });
            self.window_start = Some(now);
            (self.sum_v, self.sum_i, self.count) = (0.0, 0.0, 0);
        }
    }

    /// The reading now (None before the plant reported a battery).
    pub fn reading(&self, s: &Settings) -> Option<Reading> {
        let r = self.read?;
        Some(Reading {
            voltage: r.voltage,
            current: r.current,
            consumed_mah: self.consumed_mah,
            consumed_wh: self.consumed_wh,
            remaining_pct: (s.capacity_mah > 0.0).then(|| {
                (100.0 * (s.capacity_mah - self.consumed_mah) / s.capacity_mah).clamp(0.0, 100.0)
                    as u8
            }),
            level: self.level,
        })
    }

    /// The level reached.
    pub fn level(&self) -> Level {
        self.level
    }

    /// Re-judge the failsafe at `now`; Some(level) when a higher level is reached (announce
    /// it once). Judged only while armed, as ArduPilot's check_failsafes.
    pub fn judge(&mut self, now: Micros, armed: bool, s: &Settings) -> Option<Level> {
        let r = self.read?;
        if !armed {
            return None;
        }
        let remaining = s.capacity_mah - self.consumed_mah;
        let v = r.voltage;
        let below = |limit: f64| v > 0.0 && limit > 0.0 && v < limit;
        let held = |since: &mut Option<Micros>, now_below: bool| {
            if !now_below {
                *since = None;
                return false;
            }
            let t = *since.get_or_insert(now);
            s.low_timer_s > 0.0 && now.secs_since(t) > s.low_timer_s
        };
        let crt_v = held(&mut self.crt_since, below(s.crt_volt));
        let low_v = held(&mut self.low_since, below(s.low_volt));
        let crt_mah = s.crt_mah > 0.0 && remaining < s.crt_mah;
        let low_mah = s.low_mah > 0.0 && remaining < s.low_mah;
        let level = if crt_v || crt_mah {
            Level::Critical
        } else if low_v || low_mah {
            Level::Low
        } else {
            Level::None
        };
        if level > self.level {
            self.level = level;
            Some(level)
        } else {
            None
        }
    }

    /// Whether a level's action is handled: the first one always, a later one only when at
    /// least as urgent (ArduCopter's priority list: LAND, then RTL, then "none").
    pub fn handle(&mut self, a: Action) -> bool {
        let take = match self.handled {
            None => true,
            Some(h) => a != Action::None && a.urgency() >= h.urgency(),
        };
        if take {
            self.handled = Some(a);
        }
        take
    }

    /// ArduPilot's STATUSTEXT for a level reached.
    pub fn text(&self, level: Level) -> String {
        format!(
            "Battery 1 is {} {:.2}V used {:.0} mAh",
            level.word(),
            self.read.map_or(0.0, |r| r.voltage),
            self.consumed_mah
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> Settings {
        Settings::of(&Params::default())
    }

    #[test]
    fn rtl_actions_come_home_and_a_later_land_still_overrides_them() {
        // BATT_FS_*_ACT as ArduCopter: 2 and 3 RTL, 1 and 4 LAND (no SmartRTL).
        let of = |v| Action::of(v);
        assert_eq!(
            [of(0.0), of(1.0), of(2.0), of(3.0), of(4.0)],
            [
                Action::None,
                Action::Land,
                Action::Rtl,
                Action::Rtl,
                Action::Land
            ]
        );
        // Low → RTL, then critical → LAND: taken, it is more urgent.
        let mut m = Monitor::default();
        assert!(m.handle(Action::Rtl));
        assert!(m.handle(Action::Land));
        // LAND first: a later RTL is not taken (it would lift a landing vehicle).
        let mut m = Monitor::default();
        assert!(m.handle(Action::Land));
        assert!(!m.handle(Action::Rtl));
        assert!(!m.handle(Action::None));
    }

    #[test]
    fn reads_are_10_hz_means_and_mah_integrates_the_current() {
        let mut m = Monitor::default();
        let s = settings();
        assert!(m.reading(&s).is_none());
        // 10 A for one hour at 400 Hz: 10 000 mAh, 120 Wh at 12 V.
        let mut t = 0;
        for _ in 0..=(3600 * 400) {
            m.sample(
                Micros(t),
                Power {
                    voltage: 12.0,
                    current: 10.0,
                },
            );
            t += 2500;
        }
        let r = m.reading(&s).unwrap();
        assert!(
            (r.consumed_mah - 10_000.0).abs() < 1e-6,
            "{}",
            r.consumed_mah
        );
        assert!((r.consumed_wh - 120.0).abs() < 1e-6, "{}", r.consumed_wh);
        assert_eq!(r.remaining_pct, Some(0));
        let no_capacity = Settings {
            capacity_mah: 0.0,
            ..s
        };
        assert_eq!(m.reading(&no_capacity).unwrap().remaining_pct, None);
    }

    #[test]
    fn a_sample_gap_is_not_integrated() {
        let mut m = Monitor::default();
        let p = Power {
            voltage: 12.0,
            current: 36.0,
        };
        m.sample(Micros(0), p);
        m.sample(Micros(3_000_000), p);
        assert_eq!(m.reading(&settings()).unwrap().consumed_mah, 0.0);
        m.sample(Micros(3_100_000), p);
        assert!((m.reading(&settings()).unwrap().consumed_mah - 1.0).abs() < 1e-9);
    }

    #[test]
    fn low_voltage_needs_the_timer_and_never_fires_disarmed() {
        let mut m = Monitor::default();
        let s = settings();
        let low = Power {
            voltage: 10.4,
            current: 5.0,
        };
        let mut t = 0;
        let mut fired = None;
        while t < 12_000_000 {
            m.sample(Micros(t), low);
            assert_eq!(m.judge(Micros(t), false, &s), None);
            t += 2500;
        }
        let start = t;
        while t < start + 12_000_000 {
            m.sample(Micros(t), low);
            if let Some(l) = m.judge(Micros(t), true, &s) {
                fired.get_or_insert((t - start, l));
            }
            t += 2500;
        }
        let (after, level) = fired.expect("low fired");
        assert_eq!(level, Level::Low);
        // BATT_LOW_TIMER 10 s, judged every sample here.
        assert!((10_000_000..10_010_000).contains(&after), "{after}");
    }
}
