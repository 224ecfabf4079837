//! Control-quality metrics computed from sampled signals.
//!
//! Every function here is pure: it takes the sample times, the commanded target and the
//! measured response (in the unit the caller chose: degrees for angles, metres for altitude)
//! and returns numbers. The runner feeds them the **true** attitude from the plant, never the
//! estimate, so a metric says what the airframe did, not what the autopilot believed.
//!
//! Threshold crossings are interpolated linearly between samples: at 400 Hz a sample is 2.5 ms
//! apart, which would otherwise be a 2 % error on a 0.12 s rise time.
//!
//! Definitions (for a step of the target from `a` to `b = a + A` at time `t0`, measured over the
//! window `[t0, t_end]`, where `t_end` is the next scheduled event or the end of the run):
//! - **rise** `rise_s`: `t90 − t10`, where `tX` is the first time in the window at which the
//!   normalised response `(y − a) / A` reaches `X` %; `None` if 90 % is never reached.
//! - **overshoot** `overshoot_pct`: `100 · max((y − a) / A − 1)` over the window, floored at 0.
//! - **settling** `settling_s`: `ts − t0`, where `ts` is the earliest time after which
//!   `|y − b| ≤ 0.02 · |A|` holds to the end of the window; `None` if the last sample is outside.
//! - **steady error** `steady_error_deg`: `|mean(b − y)|` over the last 20 % of the window (the
//!   mean, not the mean of the magnitude, so sensor noise averages out and a bias does not).
//! - **disturbance peak** `peak_deviation_deg`: `max |y − target|` over the window opened by a
//!   disturbance at `td`; **recovery** `recovery_s`: the time from `td` after which
//!   `|y − target| ≤ 0.2` holds to the end of the window (0 if it never left the band);
//!   **residual** `residual_deg`: `|mean(y − target)|` over the last 20 % of that window.
//! - **RMS error** `rms_error_deg`: `sqrt(mean((target − y)²))` over every sample of the run.

/// The settling band as a fraction of the step size (the usual 2 % criterion).
pub const SETTLING_BAND: f64 = 0.02;

/// The band, in degrees around the target, that a disturbance response must return into.
pub const RECOVERY_BAND_DEG: f64 = 0.2;

/// The share of a step window, at its end, over which the steady error is averaged.
pub const STEADY_SHARE: f64 = 0.2;

/// A sampled signal against its target over the whole run.
#[derive(Debug, Clone, Copy)]
pub struct Trace<'a> {
    /// Sample times, increasing, in seconds.
    pub t: &'a [f64],
    /// The commanded target at each sample.
    pub target: &'a [f64],
    /// The measured response at each sample.
    pub response: &'a [f64],
}

/// A step of the target from `from` to `to` at `t0`, measured until `t_end`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// When the target stepped, s.
    pub t0: f64,
    /// Target before the step.
    pub from: f64,
    /// Target after the step.
    pub to: f64,
    /// End of the measurement window (the next event, or the end of the run), s.
    pub t_end: f64,
}

/// The figures of one step response; see the module documentation for the definitions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMetrics {
    /// 10-90 % rise time, s.
    pub rise_s: Option<f64>,
    /// Peak overshoot, % of the step.
    pub overshoot_pct: f64,
    /// 2 % settling time, s.
    pub settling_s: Option<f64>,
    /// Mean error over the end of the window, same unit as the signal.
    pub steady_error: f64,
}

/// The figures of one disturbance response; see the module documentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DisturbanceMetrics {
    /// Largest deviation from the target in the window, same unit as the signal.
    pub peak_deviation: f64,
    /// Time to come back inside ±[`RECOVERY_BAND_DEG`] for good, s.
    pub recovery_s: Option<f64>,
    /// Mean error over the end of the window, same unit as the signal.
    pub residual: f64,
}

impl Trace<'_> {
    /// The indices of the samples with `t0 ≤ t ≤ t_end`.
    fn window(&self, t0: f64, t_end: f64) -> std::ops::Range<usize> {
        let start = self.t.partition_point(|&t| t < t0);
        let end = self.t.partition_point(|&t| t <= t_end);
        start..end.max(start)
    }

    /// The step-response figures of `step`.
    pub fn step_metrics(&self, step: &Step) -> StepMetrics {
        let w = self.window(step.t0, step.t_end);
        let t = &self.t[w.clone()];
        let y = &self.response[w];
        let amplitude = step.to - step.from;
        let normalised: Vec<f64> = y.iter().map(|v| (v - step.from) / amplitude).collect();
        let t10 = first_crossing(t, &normalised, 0.1);
        let t90 = first_crossing(t, &normalised, 0.9);
        let rise_s = t10.zip(t90).map(|(a, b)| b - a);
        let peak = normalised.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let overshoot_pct = (100.0 * (peak - 1.0)).max(0.0);
        let error: Vec<f64> = y.iter().map(|v| v - step.to).collect();
        let settling_s = enters_for_good(t, &error, SETTLING_BAND * amplitude.abs())
            .map(|ts| (ts - step.t0).max(0.0));
        let steady_error = tail_error(t, &error, step.t0, step.t_end);
        StepMetrics {
            rise_s,
            overshoot_pct,
            settling_s,
            steady_error,
        }
    }

    /// The disturbance-response figures for a disturbance at `td`, measured until `t_end`.
    pub fn disturbance_metrics(&self, td: f64, t_end: f64) -> DisturbanceMetrics {
        let w = self.window(td, t_end);
        let t = &self.t[w.clone()];
        let error: Vec<f64> = self.response[w.clone()]
            .iter()
            .zip(&self.target[w])
            .map(|(y, r)| y - r)
            .collect();
        let peak_deviation = error.iter().fold(0.0_f64, |m, e| m.max(e.abs()));
        let recovery_s = enters_for_good(t, &error, RECOVERY_BAND_DEG).map(|ts| (ts - td).max(0.0));
        DisturbanceMetrics {
            peak_deviation,
            recovery_s,
            residual: tail_error(t, &error, td, t_end),
        }
    }

    /// The root-mean-square of `target − response` over every sample.
    pub fn rms_error(&self) -> f64 {
        let squares: Vec<f64> = self
            .target
            .iter()
            .zip(self.response)
            .map(|(r, y)| (r - y) * (r - y))
            .collect();
        mean(&squares).map_or(0.0, f64::sqrt)
    }

    /// The largest `|response − target|` over every sample.
    pub fn max_deviation(&self) -> f64 {
        self.target
            .iter()
            .zip(self.response)
            .fold(0.0_f64, |m, (r, y)| m.max((y - r).abs()))
    }
}

/// `|mean(e)|` over the last [`STEADY_SHARE`] of the window `[t0, t_end]` (NaN if empty).
fn tail_error(t: &[f64], e: &[f64], t0: f64, t_end: f64) -> f64 {
    let from = t_end - STEADY_SHARE * (t_end - t0);
    let tail: Vec<f64> = t
        .iter()
        .zip(e)
        .filter(|(ti, _)| **ti >= from)
        .map(|(_, e)| *e)
        .collect();
    mean(&tail).map_or(f64::NAN, f64::abs)
}

/// RMS, largest value and 95th percentile of the magnitudes of an error signal: how an
/// estimate compares with the truth over a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// `sqrt(mean(e²))`.
    pub rms: f64,
    /// `max |e|`.
    pub max: f64,
    /// The 95th percentile of `|e|`, interpolated linearly between order statistics (rank
    /// `0.95 · (n − 1)`, as numpy's default): 95 % of the samples are at or below it.
    pub p95: f64,
}

/// The [`ErrorStats`] of `errors` (any sign; non-finite samples are skipped, as frames in
/// which there was nothing to compare); `None` when no sample is left.
pub fn error_stats(errors: impl IntoIterator<Item = f64>) -> Option<ErrorStats> {
    let mut magnitudes: Vec<f64> = errors
        .into_iter()
        .filter(|e| e.is_finite())
        .map(f64::abs)
        .collect();
    if magnitudes.is_empty() {
        return None;
    }
    magnitudes.sort_by(f64::total_cmp);
    let n = magnitudes.len();
    let squares: f64 = magnitudes.iter().map(|e| e * e).sum();
    let rank = 0.95 * (n - 1) as f64;
    let below = rank.floor() as usize;
    let above = (below + 1).min(n - 1);
    let share = rank - below as f64;
    Some(ErrorStats {
        rms: (squares / n as f64).sqrt(),
        max: magnitudes[n - 1],
        p95: magnitudes[below] + share * (magnitudes[above] - magnitudes[below]),
    })
}

/// The arithmetic mean, `None` for no samples.
pub fn mean(values: &[f64]) -> Option<f64> {
    (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
}

/// The first time at which `y` reaches `level` from below, interpolated between samples.
fn first_crossing(t: &[f64], y: &[f64], level: f64) -> Option<f64> {
    if y.first().is_some_and(|&v| v >= level) {
        return t.first().copied();
    }
    (1..y.len())
        .find(|&i| y[i] >= level)
        .map(|i| interpolate(t[i - 1], y[i - 1], t[i], y[i], level))
}

/// The earliest time after which `|e| ≤ band` holds to the last sample, interpolated at the
/// last exit; `None` if the last sample is outside the band (or there are no samples).
pub fn enters_for_good(t: &[f64], e: &[f64], band: f64) -> Option<f64> {
    let inside = |v: f64| v.abs() <= band;
    if !inside(*e.last()?) {
        return None;
    }
    match (0..e.len()).rev().find(|&i| !inside(e[i])) {
        None => Some(t[0]),
        Some(i) => {
            // The signal crosses the edge of the band on the side it was outside.
            let edge = band.copysign(e[i]);
            Some(interpolate(t[i], e[i], t[i + 1], e[i + 1], edge))
        }
    }
}

/// The time at which the line through `(t0, y0)` and `(t1, y1)` takes the value `level`.
fn interpolate(t0: f64, y0: f64, t1: f64, y1: f64, level: f64) -> f64 {
    if y1 == y0 {
        t1
    } else {
        t0 + (t1 - t0) * (level - y0) / (y1 - y0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 1.0 / 400.0;

    fn times(duration: f64) -> Vec<f64> {
        (0..=(duration / DT).round() as usize)
            .map(|i| i as f64 * DT)
            .collect()
    }

    /// A step of `amplitude` at `t0` whose response after `t0` is `shape(t − t0)` (normalised).
    fn step_trace(
        t: &[f64],
        t0: f64,
        amplitude: f64,
        shape: impl Fn(f64) -> f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let target = t
            .iter()
            .map(|&ti| if ti >= t0 { amplitude } else { 0.0 })
            .collect();
        let response = t
            .iter()
            .map(|&ti| {
                if ti >= t0 {
                    amplitude * shape(ti - t0)
                } else {
                    0.0
                }
            })
            .collect();
        (target, response)
    }

    /// The step metrics of a step of `amplitude` at `t0` whose response after `t0` is
    /// `amplitude · shape(t − t0)`, sampled at 400 Hz until `t_end`.
    fn step_of(t0: f64, amplitude: f64, t_end: f64, shape: impl Fn(f64) -> f64) -> StepMetrics {
        let t = times(t_end);
        let (target, response) = step_trace(&t, t0, amplitude, shape);
        let trace = Trace {
            t: &t,
            target: &target,
            response: &response,
        };
        trace.step_metrics(&Step {
            t0,
            from: 0.0,
            to: amplitude,
            t_end,
        })
    }

    #[test]
    fn first_order_step_has_the_textbook_rise_and_settling() {
        let tau = 0.05;
        let m = step_of(0.2, 10.0, 1.0, |s| 1.0 - (-s / tau).exp());
        // 10-90 % of 1 − e^(−t/τ) is τ·ln 9; the 2 % band is entered at τ·ln 50.
        let rise = m.rise_s.unwrap();
        assert!((rise - tau * 9f64.ln()).abs() < 2e-4, "rise {rise}");
        let settling = m.settling_s.unwrap();
        assert!(
            (settling - tau * 50f64.ln()).abs() < 2e-4,
            "settling {settling}"
        );
        assert_eq!(m.overshoot_pct, 0.0);
        assert!(m.steady_error < 1e-4, "steady error {}", m.steady_error);
    }

    #[test]
    fn second_order_step_overshoots_as_the_damping_predicts() {
        let (zeta, wn) = (0.5_f64, 30.0_f64);
        let wd = wn * (1.0 - zeta * zeta).sqrt();
        let shape = |s: f64| {
            1.0 - (-zeta * wn * s).exp()
                * ((wd * s).cos() + zeta / (1.0 - zeta * zeta).sqrt() * (wd * s).sin())
        };
        // A negative step: the definitions are in terms of the normalised response.
        let m = step_of(0.1, -10.0, 2.0, shape);
        // Peak overshoot of a second-order system: exp(−πζ/√(1−ζ²)) = 16.3 % for ζ = 0.5.
        let expected = 100.0 * (-std::f64::consts::PI * zeta / (1.0 - zeta * zeta).sqrt()).exp();
        assert!(
            (m.overshoot_pct - expected).abs() < 0.05,
            "overshoot {}",
            m.overshoot_pct
        );
        // The 2 % envelope bound e^(−ζωn·t)/√(1−ζ²) ≤ 0.02 gives an upper bound on settling.
        let envelope = -(0.02 * (1.0 - zeta * zeta).sqrt()).ln() / (zeta * wn);
        let settling = m.settling_s.unwrap();
        assert!(
            settling <= envelope && settling > 0.5 * envelope,
            "settling {settling}"
        );
    }

    #[test]
    fn a_response_that_never_settles_has_no_settling_time() {
        let m = step_of(0.0, 10.0, 1.0, |s| 1.0 + 0.1 * (40.0 * s).sin());
        assert_eq!(m.settling_s, None);
        assert!((m.overshoot_pct - 10.0).abs() < 0.01);
    }

    #[test]
    fn a_response_short_of_the_target_has_no_rise_and_a_steady_error() {
        let m = step_of(0.0, 10.0, 1.0, |s| 0.8 * (1.0 - (-s / 0.02).exp()));
        assert_eq!(m.rise_s, None);
        assert_eq!(m.settling_s, None);
        assert!((m.steady_error - 2.0).abs() < 1e-6);
    }

    #[test]
    fn a_triangular_disturbance_has_a_known_peak_and_recovery() {
        // Deviation ramps to 1° at 0.05 s after onset, back to 0 at 0.15 s: it re-enters the
        // ±0.2° band at 0.15 − 0.1·0.2 = 0.13 s after onset.
        let td = 0.5;
        let t = times(1.0);
        let target = vec![3.0; t.len()];
        let response: Vec<f64> = t
            .iter()
            .map(|&ti| {
                let s = ti - td;
                let d = if !(0.0..=0.15).contains(&s) {
                    0.0
                } else if s < 0.05 {
                    s / 0.05
                } else {
                    (0.15 - s) / 0.1
                };
                3.0 - d
            })
            .collect();
        let trace = Trace {
            t: &t,
            target: &target,
            response: &response,
        };
        let m = trace.disturbance_metrics(td, 1.0);
        assert!((m.peak_deviation - 1.0).abs() < 1e-9);
        assert!((m.recovery_s.unwrap() - 0.13).abs() < 1e-9);
        assert_eq!(m.residual, 0.0);
    }

    #[test]
    fn rms_and_max_deviation_of_a_constant_offset() {
        let t = times(0.5);
        let target = vec![1.0; t.len()];
        let response = vec![1.5; t.len()];
        let trace = Trace {
            t: &t,
            target: &target,
            response: &response,
        };
        assert!((trace.rms_error() - 0.5).abs() < 1e-12);
        assert!((trace.max_deviation() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn error_stats_of_a_constant_offset_and_of_a_ramp() {
        // A constant 0.7 m offset, either sign: every statistic is the offset.
        let e = error_stats([0.7, -0.7, 0.7, -0.7]).unwrap();
        assert_eq!((e.rms, e.max, e.p95), (0.7, 0.7, 0.7));
        // 0, 1, …, 100: RMS √(Σk²/101) = √3350, max 100, p95 at rank 95.
        let ramp = error_stats((0..=100).map(f64::from)).unwrap();
        assert!((ramp.rms - 3350f64.sqrt()).abs() < 1e-9, "{}", ramp.rms);
        assert_eq!(ramp.max, 100.0);
        assert!((ramp.p95 - 95.0).abs() < 1e-9, "{}", ramp.p95);
        // Between order statistics: 0, 10 → rank 0.95 → 9.5.
        assert!((error_stats([10.0, 0.0]).unwrap().p95 - 9.5).abs() < 1e-12);
        // Frames without a comparison (NaN) are skipped; none at all gives nothing.
        assert_eq!(error_stats([f64::NAN, 2.0]).unwrap().max, 2.0);
        assert_eq!(error_stats([f64::NAN]), None);
        assert_eq!(error_stats([]), None);
    }

    #[test]
    fn a_signal_inside_the_band_throughout_enters_at_the_start() {
        let t = [0.0, 0.1, 0.2];
        assert_eq!(enters_for_good(&t, &[0.1, -0.1, 0.0], 0.2), Some(0.0));
        assert_eq!(enters_for_good(&t, &[0.1, -0.1, 0.3], 0.2), None);
        assert_eq!(enters_for_good(&t, &[], 0.2), None);
    }
}
