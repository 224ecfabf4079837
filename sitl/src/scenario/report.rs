//! What one run produced, and its metrics JSON and text summary.

use serde::Serialize;

use super::announce::Announcement;
use super::expect::{Bound, Check, Verdict};
use super::figures::{Figures, Lookup};
use super::trajectory::Trajectory;

/// Everything one scenario run produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The scenario's name.
    pub name: String,
    /// The seed it ran with.
    pub seed: u64,
    /// Length of the run, s.
    pub duration_s: f64,
    /// The scenario's description (for a truth scenario, why it flies on truth).
    pub description: String,
    /// The estimator's attitude was the one fed back; `false`: the scenario flies on the
    /// plant's truth (`EST_TRUTH = 1`).
    pub estimator_in_loop: bool,
    /// The recorded run.
    pub trajectory: Trajectory,
    /// Its figures.
    pub figures: Figures,
    /// Its `[expect]` bounds held against the figures.
    pub verdict: Verdict,
    /// What the vehicle announced, in time order.
    pub announcements: Vec<Announcement>,
}

/// A check as it appears in the JSON.
#[derive(Serialize)]
struct CheckJson {
    metric: String,
    value: Option<f64>,
    /// `ok`, `violated`, `unreached` (applies, never reached) or `not_measured`.
    status: &'static str,
    #[serde(flatten)]
    bound: Bound,
}

impl From<&Check> for CheckJson {
    fn from(c: &Check) -> Self {
        let (value, status) = match c.found {
            Lookup::Value(v) if c.passed() => (Some(v), "ok"),
            Lookup::Value(v) => (Some(v), "violated"),
            Lookup::Unreached => (None, "unreached"),
            Lookup::Absent => (None, "not_measured"),
        };
        CheckJson {
            metric: c.key.to_string(),
            value,
            status,
            bound: c.bound,
        }
    }
}

#[derive(Serialize)]
struct OutcomeJson<'a> {
    scenario: &'a str,
    /// `sensors`, or `truth` for a scenario that flies on the plant's true state.
    flies_on: &'static str,
    description: &'a str,
    seed: u64,
    duration_s: f64,
    passed: bool,
    expected_to_fail: bool,
    #[serde(flatten)]
    figures: &'a Figures,
    checks: Vec<CheckJson>,
    announcements: &'a [Announcement],
}

impl Outcome {
    /// What the controller flew on: `"sensors"`, or `"truth"` (`EST_TRUTH = 1`).
    pub fn flies_on(&self) -> &'static str {
        if self.estimator_in_loop {
            "sensors"
        } else {
            "truth"
        }
    }

    /// The title of the run's plot: name, seed and, for a truth scenario, that it is one.
    pub fn title(&self) -> String {
        let truth = if self.estimator_in_loop {
            ""
        } else {
            " \u{2014} flies on truth (EST_TRUTH = 1), not on its sensors"
        };
        format!("{} (seed {}){truth}", self.name, self.seed)
    }

    /// The metrics JSON: the run's identity (with `flies_on`: `sensors` or `truth`), its
    /// figures (`axes`, `tilt`, `altitude`, `estimator`, `mixer`, `vehicle`) and every
    /// `[expect]` check with its status.
    pub fn to_json(&self) -> String {
        let json = OutcomeJson {
            scenario: &self.name,
            flies_on: self.flies_on(),
            description: &self.description,
            seed: self.seed,
            duration_s: self.duration_s,
            passed: self.verdict.passed(),
            expected_to_fail: self.verdict.expected_to_fail,
            figures: &self.figures,
            checks: self.verdict.checks.iter().map(CheckJson::from).collect(),
            announcements: &self.announcements,
        };
        let mut text = serde_json::to_string_pretty(&json).expect("figures serialise to JSON");
        text.push('\n');
        text
    }

    /// A few lines for the terminal: every check, then the verdict.
    pub fn summary(&self) -> String {
        let truth = if self.estimator_in_loop {
            ""
        } else {
            ", flies on truth"
        };
        let mut out = format!(
            "scenario {} (seed {}, {} s{truth})\n",
            self.name, self.seed, self.duration_s
        );
        for a in &self.announcements {
            out.push_str(&format!("  said at {:.2} s: {}\n", a.t_s, a.text));
        }
        for check in &self.verdict.checks {
            out.push_str(&format!("  {check}\n"));
        }
        let verdict = match (self.verdict.passed(), self.verdict.expected_to_fail) {
            (true, false) => "passed".to_string(),
            (true, true) => "passed (violates its bounds, as expected)".to_string(),
            (false, _) => format!(
                "FAILED: {}",
                self.verdict.failure_reason().unwrap_or_default()
            ),
        };
        out.push_str(&format!("{verdict}\n"));
        out
    }
}
