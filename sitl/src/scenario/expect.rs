//! A scenario's `[expect]` table: bounds on figures, and whether the run is meant to fail them.
//!
//! ```toml
//! [expect.axes.roll]
//! rise_s = { max = 0.12 }
//! overshoot_pct = { max = 2.0 }
//! [expect.tilt]
//! level_s = { max = 1.5 }
//! ```
//! `fails = true` turns the table around: the scenario passes only if at least one bound is
//! violated (a controller that is known not to meet them, kept to show it).

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use super::figures::{
    AltitudeMetric, Axis, AxisMetric, EstimatorMetric, Figures, Key, Lookup, MixerMetric,
    PositionMetric, TiltMetric, VehicleMetric,
};

/// Limits on one figure; at least one of `min` and `max`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, try_from = "RawBound")]
pub struct Bound {
    /// The smallest acceptable value.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    /// The largest acceptable value.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBound {
    min: Option<f64>,
    max: Option<f64>,
}

impl TryFrom<RawBound> for Bound {
    type Error = String;

    fn try_from(raw: RawBound) -> Result<Self, String> {
        match (raw.min, raw.max) {
            (None, None) => Err("a bound needs min or max".into()),
            (Some(lo), Some(hi)) if lo > hi => Err(format!("min {lo} is above max {hi}")),
            (min, max) => Ok(Bound { min, max }),
        }
    }
}

impl fmt::Display for Bound {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.min, self.max) {
            (Some(lo), Some(hi)) => write!(f, "in [{lo}, {hi}]"),
            (Some(lo), None) => write!(f, "≥ {lo}"),
            (None, Some(hi)) => write!(f, "≤ {hi}"),
            (None, None) => write!(f, "anything"),
        }
    }
}

/// The `[expect]` table of a scenario; paths mirror the metrics JSON.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Expect {
    /// The run is meant to violate at least one bound.
    #[serde(default)]
    pub fails: bool,
    /// Bounds per axis.
    #[serde(default)]
    pub axes: BTreeMap<Axis, BTreeMap<AxisMetric, Bound>>,
    /// Bounds on roll and pitch together.
    #[serde(default)]
    pub tilt: BTreeMap<TiltMetric, Bound>,
    /// Bounds on altitude holding.
    #[serde(default)]
    pub altitude: BTreeMap<AltitudeMetric, Bound>,
    /// Bounds on the estimator.
    #[serde(default)]
    pub estimator: BTreeMap<EstimatorMetric, Bound>,
    /// Bounds on the mixer.
    #[serde(default)]
    pub mixer: BTreeMap<MixerMetric, Bound>,
    /// Bounds on the vehicle as a whole (its mode at the end: a failsafe).
    #[serde(default)]
    pub vehicle: BTreeMap<VehicleMetric, Bound>,
    /// Bounds on horizontal position: the held point, the landing point, the mission.
    #[serde(default)]
    pub position: BTreeMap<PositionMetric, Bound>,
}

/// One bound held against the figure it names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Check {
    /// The figure.
    pub key: Key,
    /// The bound.
    pub bound: Bound,
    /// What the run gave.
    pub found: Lookup,
}

impl Check {
    /// Whether the figure is there and within the bound.
    pub fn passed(&self) -> bool {
        match self.found {
            Lookup::Value(v) => {
                self.bound.min.is_none_or(|lo| v >= lo) && self.bound.max.is_none_or(|hi| v <= hi)
            }
            Lookup::Absent | Lookup::Unreached => false,
        }
    }
}

impl fmt::Display for Check {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let verdict = if self.passed() { "ok" } else { "FAILED" };
        match self.found {
            Lookup::Value(v) => write!(f, "{} = {v:.4} (want {}) {verdict}", self.key, self.bound),
            Lookup::Unreached => write!(
                f,
                "{} never reached (want {}) {verdict}",
                self.key, self.bound
            ),
            Lookup::Absent => write!(
                f,
                "{} not measured in this run (want {}) {verdict}",
                self.key, self.bound
            ),
        }
    }
}

/// Every bound of an `[expect]` table held against a run's figures.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// One check per bound, in path order.
    pub checks: Vec<Check>,
    /// The table's `fails`: the run is meant to violate a bound.
    pub expected_to_fail: bool,
}

impl Verdict {
    /// The checks that did not pass.
    pub fn violations(&self) -> impl Iterator<Item = &Check> {
        self.checks.iter().filter(|c| !c.passed())
    }

    /// Whether the scenario passes: every bound holds, or, when it is meant to fail, one does not.
    pub fn passed(&self) -> bool {
        let violated = self.violations().next().is_some();
        violated == self.expected_to_fail
    }

    /// One line saying why the scenario failed, `None` when it passed.
    pub fn failure_reason(&self) -> Option<String> {
        if self.passed() {
            None
        } else if self.expected_to_fail {
            Some("expected to violate a bound (fails = true) but met them all".into())
        } else {
            let lines: Vec<String> = self.violations().map(Check::to_string).collect();
            Some(lines.join("; "))
        }
    }
}

impl Expect {
    /// Every bound, keyed by the figure it names, in path order.
    pub fn bounds(&self) -> Vec<(Key, Bound)> {
        let mut out = Vec::new();
        for (axis, metrics) in &self.axes {
            out.extend(metrics.iter().map(|(m, b)| (Key::Axis(*axis, *m), *b)));
        }
        out.extend(self.tilt.iter().map(|(m, b)| (Key::Tilt(*m), *b)));
        out.extend(self.altitude.iter().map(|(m, b)| (Key::Altitude(*m), *b)));
        out.extend(self.estimator.iter().map(|(m, b)| (Key::Estimator(*m), *b)));
        out.extend(self.mixer.iter().map(|(m, b)| (Key::Mixer(*m), *b)));
        out.extend(self.vehicle.iter().map(|(m, b)| (Key::Vehicle(*m), *b)));
        out.extend(self.position.iter().map(|(m, b)| (Key::Position(*m), *b)));
        out
    }

    /// Holds every bound against `figures`.
    pub fn judge(&self, figures: &Figures) -> Verdict {
        let checks = self
            .bounds()
            .into_iter()
            .map(|(key, bound)| Check {
                key,
                bound,
                found: figures.get(key),
            })
            .collect();
        Verdict {
            checks,
            expected_to_fail: self.fails,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn figures(rise: Option<f64>) -> Figures {
        let mut f = Figures::default();
        f.axes
            .entry(Axis::Roll)
            .or_default()
            .insert(AxisMetric::RiseS, rise);
        f
    }

    fn expect(text: &str) -> Expect {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn a_bound_passes_inside_and_names_the_figure_outside() {
        let e = expect("[axes.roll]\nrise_s = { max = 0.12 }\n");
        assert!(e.judge(&figures(Some(0.1))).passed());
        let v = e.judge(&figures(Some(0.13)));
        assert!(!v.passed());
        let reason = v.failure_reason().unwrap();
        assert!(
            reason.contains("axes.roll.rise_s = 0.1300 (want ≤ 0.12) FAILED"),
            "{reason}"
        );
    }

    #[test]
    fn an_unreached_or_unmeasured_figure_fails_its_bound() {
        let e = expect("[axes.roll]\nrise_s = { min = 0.01 }\n[tilt]\nlevel_s = { max = 1.5 }\n");
        let v = e.judge(&figures(None));
        let reasons: Vec<String> = v.violations().map(Check::to_string).collect();
        assert_eq!(reasons.len(), 2);
        assert!(reasons[0].contains("never reached"));
        assert!(reasons[1].contains("tilt.level_s not measured"));
    }

    #[test]
    fn fails_true_passes_only_when_a_bound_is_violated() {
        let e = expect("fails = true\n[axes.roll]\nrise_s = { max = 0.12 }\n");
        assert!(e.judge(&figures(Some(0.2))).passed());
        let v = e.judge(&figures(Some(0.1)));
        assert!(!v.passed());
        assert!(v.failure_reason().unwrap().contains("fails = true"));
    }

    #[test]
    fn estimator_and_vehicle_bounds_judge_their_figures() {
        let e = expect(
            "[estimator]\nhorizontal_error_p95_m = { max = 1.5 }\n\
             [vehicle]\nmode_at_end = { min = 9, max = 9 }\n",
        );
        let mut f = Figures::default();
        f.estimator
            .insert(EstimatorMetric::HorizontalErrorP95M, Some(1.6));
        f.vehicle.insert(VehicleMetric::ModeAtEnd, Some(9.0));
        let v = e.judge(&f);
        let reasons: Vec<String> = v.violations().map(Check::to_string).collect();
        assert_eq!(
            reasons,
            ["estimator.horizontal_error_p95_m = 1.6000 (want ≤ 1.5) FAILED"]
        );
        // A filter that never had a horizontal position fails a bound on it.
        f.estimator.clear();
        let v = e.judge(&f);
        assert!(v.failure_reason().unwrap().contains("not measured"));
    }

    #[test]
    fn unknown_metrics_and_empty_bounds_are_refused() {
        let unknown = toml::from_str::<Expect>("[axes.roll]\nrise_time = { max = 1 }\n");
        assert!(unknown.unwrap_err().to_string().contains("rise_time"));
        let empty = toml::from_str::<Expect>("[axes.roll]\nrise_s = {}\n");
        assert!(empty.unwrap_err().to_string().contains("min or max"));
        let inverted = toml::from_str::<Expect>("[mixer]\nsaturation_s = { min = 2, max = 1 }\n");
        assert!(inverted.unwrap_err().to_string().contains("above max"));
    }
}
