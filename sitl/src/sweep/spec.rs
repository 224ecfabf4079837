//! The sweep file (`SPEC.toml`): a base scenario, the axes it is varied along, how the axes
//! are sampled, and the seeds each sample is flown with.
//!
//! The format is documented for users in `docs/sweeps.md`. Every table refuses keys it does not
//! know; a bad file is refused naming the file, the line, the axis and the value.

use std::path::{Path, PathBuf};

use autopilot_core::Params;
use serde::Deserialize;
use toml::Spanned;

use crate::airframe::Airframe;
use crate::faults::Fault;
use crate::scenario::schema::{Scenario, ScenarioError, line_column};

/// The most cases one sweep may hold (a bound on memory: every line is kept for the summary).
pub const MAX_CASES: u64 = 10_000_000;

/// Why a sweep file was refused.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The file could not be read.
    #[error("{file}: cannot read sweep: {error}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The I/O error.
        error: std::io::Error,
    },
    /// The base scenario was refused.
    #[error("{file}: scenario: {error}")]
    Scenario {
        /// The sweep file.
        file: PathBuf,
        /// The scenario's own error (its file and line).
        error: Box<ScenarioError>,
    },
    /// The base scenario's airframe was refused.
    #[error("{file}: scenario airframe: {error}")]
    Airframe {
        /// The sweep file.
        file: PathBuf,
        /// The airframe's own error.
        error: crate::airframe::AirframeError,
    },
    /// The file is not a valid sweep: bad TOML, an unknown key, a bad axis or value.
    #[error("{file}:{line}:{column}: {reason}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// What is wrong, naming the key or value.
        reason: String,
    },
}

/// How the axes are sampled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Sampling {
    /// Every combination of the axes' values (a range gives `steps` evenly spaced values).
    #[default]
    Grid,
    /// `points` samples, each axis cut into `points` strata hit once each (seeded).
    LatinHypercube,
    /// `points` independent uniform samples (seeded).
    Random,
}

impl Sampling {
    /// The name in a sweep file.
    pub fn name(self) -> &'static str {
        match self {
            Sampling::Grid => "grid",
            Sampling::LatinHypercube => "latin_hypercube",
            Sampling::Random => "random",
        }
    }
}

/// One value of an axis: a number, or a name (turbulence).
#[derive(Debug, Clone, PartialEq, Deserialize, serde::Serialize)]
#[serde(untagged)]
pub enum Value {
    /// A number in the axis' unit.
    Number(f64),
    /// A name.
    Text(String),
}

impl std::fmt::Display for Value {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Value::Number(v) => write!(f, "{v}"),
            Value::Text(t) => write!(f, "\"{t}\""),
        }
    }
}

/// What an axis varies in a case (see `docs/sweeps.md` for the names).
#[derive(Debug, Clone, PartialEq)]
pub enum Knob {
    /// `airframe.tau_m`: the motor time constant, s (the plant's; the controller keeps its
    /// MOT_TAU).
    TauM,
    /// `airframe.inertia_scale`: the plant's three principal inertias times this.
    InertiaScale,
    /// `airframe.mass_scale`: the plant's mass times this.
    MassScale,
    /// `airframe.k_thrust_scale`: the rotors' thrust constant kT times this.
    KThrustScale,
    /// `wind.speed_m_s`: the mean wind, m/s.
    WindSpeed,
    /// `wind.from_deg`: where the mean wind blows from, degrees from north.
    WindFrom,
    /// `wind.turbulence`: off, light, moderate, severe.
    Turbulence,
    /// `initial.roll_deg`, `initial.pitch_deg`, `initial.yaw_deg`: the start attitude.
    Initial(usize),
    /// `faults.N.scale`: the effectiveness of the scenario's motor fault N (0-based).
    FaultScale(usize),
    /// `faults.N.at_s`: the onset of the scenario's fault N (0-based).
    FaultAt(usize),
    /// `params.NAME`: an autopilot parameter (a gain, a limit).
    Param(String),
}

/// The names of the fixed knobs, for the error that lists them.
const KNOBS: &str = "airframe.tau_m, airframe.inertia_scale, airframe.mass_scale, \
    airframe.k_thrust_scale, wind.speed_m_s, wind.from_deg, wind.turbulence, initial.roll_deg, \
    initial.pitch_deg, initial.yaw_deg, faults.N.scale, faults.N.at_s, params.NAME";

/// The turbulence names, as the scenario file writes them.
pub const TURBULENCE: [&str; 4] = ["off", "light", "moderate", "severe"];

impl Knob {
    /// The knob an axis name stands for, checked against the base scenario; `Err` says why
    /// the name is unknown or cannot be varied in that scenario.
    fn parse(name: &str, scenario: &Scenario) -> Result<Knob, String> {
        let fixed = match name {
            "airframe.tau_m" => Some(Knob::TauM),
            "airframe.inertia_scale" => Some(Knob::InertiaScale),
            "airframe.mass_scale" => Some(Knob::MassScale),
            "airframe.k_thrust_scale" => Some(Knob::KThrustScale),
            "wind.speed_m_s" => Some(Knob::WindSpeed),
            "wind.from_deg" => Some(Knob::WindFrom),
            "wind.turbulence" => Some(Knob::Turbulence),
            "initial.roll_deg" => Some(Knob::Initial(0)),
            "initial.pitch_deg" => Some(Knob::Initial(1)),
            "initial.yaw_deg" => Some(Knob::Initial(2)),
            _ => None,
        };
        if let Some(k) = fixed {
            if scenario.plant.bench
                && matches!(k, Knob::WindSpeed | Knob::WindFrom | Knob::Turbulence)
            {
                return Err(format!(
                    "axis `{name}` cannot be varied: scenario {} is on the test bench, where \
                     the frame feels no wind",
                    scenario.name
                ));
            }
            return Ok(k);
        }
        if let Some(param) = name.strip_prefix("params.") {
            return match Params::lookup(param) {
                Some(_) => Ok(Knob::Param(param.to_owned())),
                None => Err(format!(
                    "axis `{name}`: the autopilot has no parameter {param}"
                )),
            };
        }
        if let Some(rest) = name.strip_prefix("faults.") {
            let (index, field) = rest.split_once('.').unwrap_or((rest, ""));
            let Ok(i) = index.parse::<usize>() else {
                return Err(format!(
                    "axis `{name}`: faults.N needs a fault index N (0-based)"
                ));
            };
            let Some(fault) = scenario.plant.faults.get(i) else {
                return Err(format!(
                    "axis `{name}` cannot be varied: scenario {} has {} fault(s) in \
                     [[plant.faults]], no fault {i}",
                    scenario.name,
                    scenario.plant.faults.len()
                ));
            };
            return match (field, fault) {
                ("scale", Fault::Motor { .. }) => Ok(Knob::FaultScale(i)),
                ("scale", _) => Err(format!(
                    "axis `{name}` cannot be varied: fault {i} of scenario {} is not a motor \
                     fault (only those have a scale)",
                    scenario.name
                )),
                ("at_s", _) => Ok(Knob::FaultAt(i)),
                _ => Err(format!(
                    "axis `{name}`: a fault axis is faults.N.scale or faults.N.at_s"
                )),
            };
        }
        Err(format!("unknown axis `{name}`: the axes are {KNOBS}"))
    }

    /// Checks one value of the knob: its kind and its range.
    fn check(&self, value: &Value) -> Result<(), String> {
        let range = |lo: f64, hi: f64, unit: &str| match value {
            Value::Number(v) if v.is_finite() && (lo..=hi).contains(v) => Ok(()),
            Value::Number(v) => Err(format!("{v} is outside {lo}..={hi} {unit}")),
            Value::Text(t) => Err(format!("\"{t}\" is not a number")),
        };
        match self {
            Knob::TauM => range(0.001, 5.0, "s"),
            Knob::InertiaScale | Knob::MassScale | Knob::KThrustScale => {
                range(1e-3, 100.0, "(a factor)")
            }
            Knob::WindSpeed => range(0.0, 60.0, "m/s"),
            Knob::WindFrom => range(-360.0, 360.0, "degrees"),
            Knob::Initial(_) => range(-180.0, 180.0, "degrees"),
            Knob::FaultScale(_) => range(0.0, 1.0, "(0 failed, 1 healthy)"),
            Knob::FaultAt(_) => range(0.0, 1e6, "s"),
            Knob::Param(name) => {
                let (_, def) = Params::lookup(name).expect("checked when parsed");
                range(def.min, def.max, "(the parameter's range)")
            }
            Knob::Turbulence => match value {
                Value::Text(t) if TURBULENCE.contains(&t.as_str()) => Ok(()),
                other => Err(format!(
                    "{other} is not a turbulence: one of {}",
                    TURBULENCE.join(", ")
                )),
            },
        }
    }
}

/// The values an axis takes.
#[derive(Debug, Clone, PartialEq)]
pub enum Domain {
    /// Every number in `[lo, hi]`; a grid takes `steps` evenly spaced ones.
    Range {
        /// The smallest.
        lo: f64,
        /// The largest.
        hi: f64,
        /// Grid sampling: how many values, ends included.
        steps: usize,
    },
    /// These values, in order.
    List(Vec<Value>),
}

/// One axis of the sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// Its name, as written (`airframe.tau_m`).
    pub name: String,
    /// What it varies.
    pub knob: Knob,
    /// The values it takes.
    pub domain: Domain,
}

impl Axis {
    /// How many values a grid takes from it.
    pub fn grid_len(&self) -> usize {
        match &self.domain {
            Domain::Range { steps, .. } => *steps,
            Domain::List(v) => v.len(),
        }
    }
}

/// `[seeds]`: every sample point is flown with `count` seeds, `first`, `first + 1`, ….
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSeeds {
    first: Option<u64>,
    count: u64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAxis {
    name: String,
    range: Option<Vec<f64>>,
    steps: Option<usize>,
    values: Option<Vec<Value>>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpec {
    #[serde(default)]
    description: String,
    scenario: Spanned<PathBuf>,
    #[serde(default)]
    sampling: Sampling,
    points: Option<Spanned<u64>>,
    #[serde(default)]
    seed: u64,
    seeds: Option<Spanned<RawSeeds>>,
    min_pass_rate: Option<Spanned<f64>>,
    #[serde(default)]
    axis: Vec<Spanned<RawAxis>>,
}

/// A sweep, loaded and checked.
#[derive(Debug, Clone)]
pub struct Spec {
    /// The file it came from, as given.
    pub file: PathBuf,
    /// Free text for reports.
    pub description: String,
    /// The base scenario (its folder resolves its airframe and mission).
    pub scenario: Scenario,
    /// The scenario's airframe, read once.
    pub airframe: Airframe,
    /// How the axes are sampled.
    pub sampling: Sampling,
    /// Sample points: the grid's product, or `points`.
    pub points: u64,
    /// The sampling seed (Latin hypercube, random).
    pub seed: u64,
    /// The first flight seed of each point.
    pub first_seed: u64,
    /// Flight seeds per point.
    pub seeds: u64,
    /// The pass rate below which the command fails (a CI gate), if any.
    pub min_pass_rate: Option<f64>,
    /// The axes, in file order.
    pub axes: Vec<Axis>,
}

impl Spec {
    /// Every case of the sweep: points × seeds.
    pub fn cases(&self) -> u64 {
        self.points * self.seeds
    }

    /// Reads and checks the sweep in `file`.
    pub fn load(file: &Path) -> Result<Spec, SpecError> {
        let text = std::fs::read_to_string(file).map_err(|error| SpecError::Io {
            file: file.to_path_buf(),
            error,
        })?;
        Spec::parse(file, &text)
    }

    /// Checks the sweep text `text`, read from `file` (which resolves the scenario's path).
    pub fn parse(file: &Path, text: &str) -> Result<Spec, SpecError> {
        let invalid = |offset: usize, reason: String| {
            let (line, column) = line_column(text, offset);
            SpecError::Invalid {
                file: file.to_path_buf(),
                line,
                column,
                reason,
            }
        };
        let raw: RawSpec = toml::from_str(text).map_err(|e| {
            invalid(
                e.span().map_or(0, |s| s.start),
                e.message().trim().to_string(),
            )
        })?;
        let folder = file.parent().unwrap_or(Path::new(""));
        let scenario = Scenario::load(&folder.join(raw.scenario.get_ref())).map_err(|error| {
            SpecError::Scenario {
                file: file.to_path_buf(),
                error: Box::new(error),
            }
        })?;
        let airframe = match &scenario.airframe {
            None => Airframe::default_quad(),
            Some(path) => Airframe::load(path).map_err(|error| SpecError::Airframe {
                file: file.to_path_buf(),
                error,
            })?,
        };
        let mut axes: Vec<Axis> = Vec::new();
        for a in &raw.axis {
            let at = a.span().start;
            let axis = axis(a.get_ref(), raw.sampling, &scenario).map_err(|r| invalid(at, r))?;
            if axes.iter().any(|b| b.name == axis.name) {
                return Err(invalid(at, format!("axis `{}` is given twice", axis.name)));
            }
            axes.push(axis);
        }
        let points = match (raw.sampling, &raw.points) {
            (Sampling::Grid, None) => axes.iter().map(|a| a.grid_len() as u64).product(),
            (Sampling::Grid, Some(p)) => {
                return Err(invalid(
                    p.span().start,
                    "points is for latin_hypercube and random sampling: a grid has every \
                     combination of its axes' values"
                        .into(),
                ));
            }
            (s, None) => {
                return Err(invalid(
                    0,
                    format!("{} sampling needs points = N", s.name()),
                ));
            }
            (_, Some(p)) if *p.get_ref() == 0 => {
                return Err(invalid(
                    p.span().start,
                    "points must be at least 1, got 0".into(),
                ));
            }
            (_, Some(p)) => *p.get_ref(),
        };
        let (first_seed, seeds) = match &raw.seeds {
            None => (scenario.seed, 1),
            Some(s) if s.get_ref().count == 0 => {
                return Err(invalid(
                    s.span().start,
                    "[seeds] count must be at least 1, got 0".into(),
                ));
            }
            Some(s) => (
                s.get_ref().first.unwrap_or(scenario.seed),
                s.get_ref().count,
            ),
        };
        let total = points.checked_mul(seeds).filter(|&n| n <= MAX_CASES);
        if total.is_none() {
            return Err(invalid(
                0,
                format!("{points} points × {seeds} seeds is more than {MAX_CASES} cases"),
            ));
        }
        let min_pass_rate = match &raw.min_pass_rate {
            None => None,
            Some(r) if (0.0..=1.0).contains(r.get_ref()) => Some(*r.get_ref()),
            Some(r) => {
                return Err(invalid(
                    r.span().start,
                    format!("min_pass_rate must be in 0..=1, got {}", r.get_ref()),
                ));
            }
        };
        Ok(Spec {
            file: file.to_path_buf(),
            description: raw.description,
            scenario,
            airframe,
            sampling: raw.sampling,
            points,
            seed: raw.seed,
            first_seed,
            seeds,
            min_pass_rate,
            axes,
        })
    }
}

/// One `[[axis]]` table checked: its name against the scenario, its values against the knob.
fn axis(raw: &RawAxis, sampling: Sampling, scenario: &Scenario) -> Result<Axis, String> {
    let name = &raw.name;
    let knob = Knob::parse(name, scenario)?;
    let bad = |what: String| format!("axis `{name}`: {what}");
    let domain = match (&raw.range, &raw.values) {
        (Some(_), Some(_)) | (None, None) => {
            return Err(bad(
                "give exactly one of range = [MIN, MAX] and values = [...]".into(),
            ));
        }
        (None, Some(values)) => {
            if values.is_empty() {
                return Err(bad("values = [] is empty".into()));
            }
            if raw.steps.is_some() {
                return Err(bad("steps goes with a range, not with values".into()));
            }
            for v in values {
                knob.check(v).map_err(|e| bad(format!("value {e}")))?;
            }
            Domain::List(values.clone())
        }
        (Some(range), None) => {
            let &[lo, hi] = range.as_slice() else {
                return Err(bad(format!(
                    "range needs two numbers [MIN, MAX], got {}",
                    range.len()
                )));
            };
            if lo.partial_cmp(&hi) != Some(std::cmp::Ordering::Less) {
                return Err(bad(format!(
                    "range [{lo}, {hi}] is empty: MIN must be below MAX (one value: values = [{lo}])"
                )));
            }
            for v in [lo, hi] {
                knob.check(&Value::Number(v))
                    .map_err(|e| bad(format!("range end {e}")))?;
            }
            let steps = match (sampling, raw.steps) {
                (Sampling::Grid, None) => {
                    return Err(bad(
                        "a range on a grid needs steps = N (values, ends included)".into(),
                    ));
                }
                (Sampling::Grid, Some(n)) if n < 2 => {
                    return Err(bad(format!(
                        "steps = {n}: a range on a grid needs at least 2"
                    )));
                }
                (Sampling::Grid, Some(n)) => n,
                (_, Some(_)) => {
                    return Err(bad(format!(
                        "steps is for grid sampling; {} draws from the whole range",
                        sampling.name()
                    )));
                }
                (_, None) => 0,
            };
            Domain::Range { lo, hi, steps }
        }
    };
    Ok(Axis {
        name: name.clone(),
        knob,
        domain,
    })
}
