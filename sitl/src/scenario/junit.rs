//! The JUnit XML report of a folder of scenarios (or of a sweep's cases), for CI systems to
//! show and gate on.
//!
//! One `<testcase>` per scenario: a violated bound is a `<failure>` (message: the first
//! violation; body: every check), a scenario that could not run is an `<error>`.

use std::fmt::Write as _;

use super::expect::Check;
use super::suite::Case;
use crate::chart::escape;

/// How one test case ended.
#[derive(Debug, Clone, PartialEq)]
pub enum TestOutcome {
    /// It passed.
    Passed,
    /// A bound was violated: the first violation, and every check.
    Failure {
        /// One line.
        message: String,
        /// The detail.
        body: String,
    },
    /// It could not be run.
    Error(String),
}

/// One `<testcase>`.
#[derive(Debug, Clone, PartialEq)]
pub struct TestCase {
    /// Its name.
    pub name: String,
    /// The file it comes from.
    pub file: String,
    /// Wall-clock time, s.
    pub time_s: f64,
    /// `<property>` name and value pairs.
    pub properties: Vec<(String, String)>,
    /// How it ended.
    pub outcome: TestOutcome,
}

/// The JUnit XML document for `cases`, as suite `suite`.
pub fn junit_cases(suite: &str, cases: &[TestCase]) -> String {
    let failures = cases
        .iter()
        .filter(|c| matches!(c.outcome, TestOutcome::Failure { .. }))
        .count();
    let errors = cases
        .iter()
        .filter(|c| matches!(c.outcome, TestOutcome::Error(_)))
        .count();
    let time: f64 = cases.iter().map(|c| c.time_s).sum();
    let suite = escape(suite);
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let w = &mut out;
    let counts = format!(
        r#"tests="{}" failures="{failures}" errors="{errors}" time="{time:.3}""#,
        cases.len()
    );
    // Writing to a String cannot fail: the results are discarded on purpose.
    let _ = writeln!(w, r#"<testsuites name="{suite}" {counts}>"#);
    let _ = writeln!(w, r#"  <testsuite name="{suite}" {counts}>"#);
    for case in cases {
        let _ = write!(
            w,
            r#"    <testcase classname="{suite}" name="{}" file="{}" time="{:.3}""#,
            escape(&case.name),
            escape(&case.file),
            case.time_s
        );
        let _ = write!(w, ">\n      <properties>");
        for (name, value) in &case.properties {
            let _ = write!(
                w,
                "<property name=\"{}\" value=\"{}\"/>",
                escape(name),
                escape(value)
            );
        }
        let _ = write!(w, "</properties>");
        match &case.outcome {
            TestOutcome::Passed => {}
            TestOutcome::Failure { message, body } => {
                let _ = write!(
                    w,
                    "\n      <failure message=\"{}\" type=\"bound\">{}</failure>",
                    escape(message),
                    escape(body)
                );
            }
            TestOutcome::Error(e) => {
                let _ = write!(
                    w,
                    "\n      <error message=\"{}\" type=\"scenario\">{}</error>",
                    escape(e),
                    escape(e)
                );
            }
        }
        let _ = writeln!(w, "\n    </testcase>");
    }
    out.push_str("  </testsuite>\n</testsuites>\n");
    out
}

/// The JUnit XML document for a folder's `cases`, as suite `suite`.
pub fn junit(suite: &str, cases: &[Case]) -> String {
    let cases: Vec<TestCase> = cases
        .iter()
        .map(|case| {
            let outcome = match &case.result {
                Ok(v) if v.passed() => TestOutcome::Passed,
                Ok(v) => {
                    let reason = v.failure_reason().unwrap_or_default();
                    let body: Vec<String> = v.checks.iter().map(Check::to_string).collect();
                    TestOutcome::Failure {
                        message: reason.split("; ").next().unwrap_or_default().to_owned(),
                        body: body.join("\n"),
                    }
                }
                Err(e) => TestOutcome::Error(e.clone()),
            };
            // A truth scenario says so in a property (its name stays the file's, so CI
            // history follows it): its bounds are the controller's alone, not the vehicle's on
            // its sensors.
            let flies_on = if case.truth { "truth" } else { "sensors" };
            TestCase {
                name: case.name.clone(),
                file: case.file.display().to_string(),
                time_s: case.wall_s,
                properties: vec![("flies_on".into(), flies_on.into())],
                outcome,
            }
        })
        .collect();
    junit_cases(suite, &cases)
}
