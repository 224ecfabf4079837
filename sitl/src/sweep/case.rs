//! One case of a sweep: the base scenario with one sample point's values and one seed, flown
//! and judged, as one JSON line.
//!
//! A case's inputs are a function of the spec and its index alone, and its line is written
//! with the shortest round-trip form of every float, so a case run alone, in any shard, on any
//! machine, gives the same bytes. A run that panics or diverges (a non-finite state) is a
//! failed line with its inputs and the reason; the sweep goes on.

use std::panic::{AssertUnwindSafe, catch_unwind};

use serde::{Deserialize, Serialize};

use super::sample::Sampler;
use super::spec::{Knob, Spec, Value};
use crate::airframe::Airframe;
use crate::environment::Turbulence;
use crate::faults::Fault;
use crate::scenario::expect::{Bound, Check, Verdict};
use crate::scenario::figures::Lookup;
use crate::scenario::report::Outcome;
use crate::scenario::runner::run_on;
use crate::scenario::schema::{Param, Scenario};

/// What one case is: its index, the point's values and the seed.
#[derive(Debug, Clone, PartialEq)]
pub struct Inputs {
    /// The case's index in the sweep (`point × seeds + replica`).
    pub case: u64,
    /// The flight seed.
    pub seed: u64,
    /// The value of each axis, in axis order.
    pub values: Vec<Value>,
}

/// The inputs of case `case` (< `spec.cases()`).
pub fn inputs(spec: &Spec, sampler: &Sampler, case: u64) -> Inputs {
    Inputs {
        case,
        seed: spec.first_seed.wrapping_add(case % spec.seeds),
        values: sampler.point(case / spec.seeds),
    }
}

/// One case as written to `cases.jsonl`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Line {
    /// The case's index.
    pub case: u64,
    /// Cases in the whole sweep.
    pub of: u64,
    /// The sweep file, as given on the command line (the rerun command names it).
    pub spec: String,
    /// The flight seed.
    pub seed: u64,
    /// The axes' values, in axis order.
    #[serde(with = "ordered")]
    pub inputs: Vec<(String, Value)>,
    /// Whether the run passed the scenario's `[expect]` table.
    pub passed: bool,
    /// Why the case could not be flown to its end (a refused value, a panic, divergence).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// The largest excess over a bound, as a share of the bound (> 0: violated; < 0: the
    /// closest margin); null when a bounded figure was not reached, or on an error.
    pub excess: Option<f64>,
    /// Each bound's status by figure: `ok`, `violated`, `unreached`, `not_measured`.
    #[serde(with = "ordered")]
    pub checks: Vec<(String, String)>,
    /// Every figure of the run by path (null: applies but never reached).
    #[serde(with = "ordered")]
    pub metrics: Vec<(String, Option<f64>)>,
}

impl Line {
    /// The line's text, without the newline.
    pub fn to_text(&self) -> String {
        serde_json::to_string(self).expect("a case line serialises")
    }

    /// The command that reruns this case alone and prints its line.
    pub fn rerun(&self) -> String {
        format!("sitl sweep {} --case {}", self.spec, self.case)
    }
}

/// A map written as a JSON object in the order of its entries (serde_json's own map sorts).
pub(crate) mod ordered {
    use serde::de::{Deserialize, Deserializer, MapAccess, Visitor};
    use serde::ser::{Serialize, SerializeMap, Serializer};
    use std::marker::PhantomData;

    pub fn serialize<S: Serializer, T: Serialize>(
        entries: &[(String, T)],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        let mut map = s.serialize_map(Some(entries.len()))?;
        for (k, v) in entries {
            map.serialize_entry(k, v)?;
        }
        map.end()
    }

    struct Entries<T>(PhantomData<T>);

    impl<'de, T: Deserialize<'de>> Visitor<'de> for Entries<T> {
        type Value = Vec<(String, T)>;

        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a JSON object")
        }

        fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Self::Value, A::Error> {
            let mut out = Vec::new();
            while let Some(entry) = map.next_entry()? {
                out.push(entry);
            }
            Ok(out)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>, T: Deserialize<'de>>(
        d: D,
    ) -> Result<Vec<(String, T)>, D::Error> {
        d.deserialize_map(Entries(PhantomData))
    }
}

/// The base scenario and airframe with one case's values put in.
pub fn apply(spec: &Spec, inputs: &Inputs) -> (Scenario, Airframe) {
    let mut scenario = spec.scenario.clone();
    let mut airframe = spec.airframe.clone();
    for (axis, value) in spec.axes.iter().zip(&inputs.values) {
        let v = match value {
            Value::Number(v) => *v,
            Value::Text(_) => f64::NAN,
        };
        let plant = &mut scenario.plant;
        match &axis.knob {
            Knob::TauM => airframe.motor.tau = v,
            Knob::InertiaScale => airframe.inertia *= v,
            Knob::MassScale => airframe.mass *= v,
            Knob::KThrustScale => airframe.rotor.k_thrust *= v,
            Knob::WindSpeed => plant.wind.speed = v,
            Knob::WindFrom => plant.wind.from_deg = v,
            Knob::Turbulence => {
                plant.wind.turbulence = match value {
                    Value::Text(t) if t == "light" => Turbulence::Light,
                    Value::Text(t) if t == "moderate" => Turbulence::Moderate,
                    Value::Text(t) if t == "severe" => Turbulence::Severe,
                    _ => Turbulence::Off,
                }
            }
            Knob::Initial(i) => plant.initial.attitude_deg[*i] = v,
            Knob::FaultScale(i) => {
                if let Some(Fault::Motor { scale, .. }) = plant.faults.get_mut(*i) {
                    *scale = v;
                }
            }
            Knob::FaultAt(i) => {
                if let Some(f) = plant.faults.get_mut(*i) {
                    match f {
                        Fault::Motor { at_s, .. }
                        | Fault::Sensor { at_s, .. }
                        | Fault::GpsGlitch { at_s, .. }
                        | Fault::GpsSats { at_s, .. }
                        | Fault::TruthOffset { at_s, .. } => *at_s = v,
                    }
                }
            }
            Knob::Param(name) => scenario.params.extend(Param::list([(name.as_str(), v)])),
        }
    }
    (scenario, airframe)
}

/// How far a check is past its bound, as a share of the bound; `None` when there is no value.
fn excess(check: &Check) -> Option<f64> {
    let Lookup::Value(v) = check.found else {
        return None;
    };
    let Bound { min, max } = check.bound;
    let share = |over: f64, bound: f64| over / if bound == 0.0 { 1.0 } else { bound.abs() };
    let above = max.map(|hi| share(v - hi, hi));
    let below = min.map(|lo| share(lo - v, lo));
    match (above, below) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    }
}

fn status(check: &Check) -> &'static str {
    match check.found {
        Lookup::Value(_) if check.passed() => "ok",
        Lookup::Value(_) => "violated",
        Lookup::Unreached => "unreached",
        Lookup::Absent => "not_measured",
    }
}

/// Every figure of the run by dotted path (the mission's per-leg table left out).
fn metrics(outcome: &Outcome) -> Vec<(String, Option<f64>)> {
    fn walk(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, Option<f64>)>) {
        match v {
            serde_json::Value::Object(map) => {
                for (k, v) in map {
                    let path = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&path, v, out);
                }
            }
            serde_json::Value::Number(n) => out.push((prefix.to_owned(), n.as_f64())),
            serde_json::Value::Null => out.push((prefix.to_owned(), None)),
            _ => {}
        }
    }
    let mut out = Vec::new();
    let mut json = serde_json::to_value(&outcome.figures).expect("figures serialise");
    if let Some(map) = json.as_object_mut() {
        map.remove("legs");
    }
    walk("", &json, &mut out);
    out
}

/// Why a finished run cannot be trusted: a non-finite state or figure.
fn diverged(outcome: &Outcome) -> Option<String> {
    let bad = outcome.trajectory.samples.iter().find(|s| {
        let state = s.attitude_deg.iter().chain(&s.position_ned_m);
        !state.chain(&s.pwm_us).all(|x| x.is_finite())
    });
    bad.map(|s| format!("diverged: non-finite state at t = {} s", s.t))
}

/// The text of a panic's payload.
fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// `fly`'s outcome, or why it cannot be trusted: its error, a panic, a diverged state.
fn guarded(fly: impl FnOnce() -> Result<Outcome, String>) -> Result<Outcome, String> {
    match catch_unwind(AssertUnwindSafe(fly)) {
        Ok(Ok(outcome)) => match diverged(&outcome) {
            None => Ok(outcome),
            Some(reason) => Err(reason),
        },
        Ok(Err(reason)) => Err(reason),
        Err(payload) => Err(format!("panicked: {}", panic_text(payload.as_ref()))),
    }
}

/// Flies case `inputs` of `spec` and gives its line; `spec_arg` is the sweep file as the
/// command line gave it.
pub fn run_case(spec: &Spec, spec_arg: &str, inputs: &Inputs) -> Line {
    let outcome = guarded(|| {
        let (scenario, airframe) = apply(spec, inputs);
        run_on(&scenario, &airframe, inputs.seed).map_err(|e| e.to_string())
    });
    let mut line = Line {
        case: inputs.case,
        of: spec.cases(),
        spec: spec_arg.to_owned(),
        seed: inputs.seed,
        inputs: spec
            .axes
            .iter()
            .map(|a| a.name.clone())
            .zip(inputs.values.iter().cloned())
            .collect(),
        passed: false,
        error: None,
        excess: None,
        checks: Vec::new(),
        metrics: Vec::new(),
    };
    match outcome {
        Err(reason) => line.error = Some(reason),
        Ok(outcome) => judge(&mut line, &outcome.verdict, metrics(&outcome)),
    }
    line
}

fn judge(line: &mut Line, verdict: &Verdict, metrics: Vec<(String, Option<f64>)>) {
    line.passed = verdict.passed();
    line.checks = verdict
        .checks
        .iter()
        .map(|c| (c.key.to_string(), status(c).to_owned()))
        .collect();
    let excesses: Option<Vec<f64>> = verdict.checks.iter().map(excess).collect();
    line.excess = excesses.and_then(|e| e.into_iter().reduce(f64::max));
    line.metrics = metrics;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panicking_run_is_an_error_with_the_panics_message() {
        let quiet = std::panic::take_hook();
        std::panic::set_hook(Box::new(|_| {}));
        let text = guarded(|| panic!("the plant fell over at {} s", 1.5));
        let str_payload = guarded(|| std::panic::panic_any("a bare message"));
        std::panic::set_hook(quiet);
        assert_eq!(text.unwrap_err(), "panicked: the plant fell over at 1.5 s");
        assert_eq!(str_payload.unwrap_err(), "panicked: a bare message");
        assert_eq!(guarded(|| Err("refused".into())).unwrap_err(), "refused");
    }
}
