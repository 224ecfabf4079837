//! The JUnit XML report of a folder of scenarios, for CI systems to show and gate on.
//!
//! One `<testcase>` per scenario: a violated bound is a `<failure>` (message: the first
//! violation; body: every check), a scenario that could not run is an `<error>`.

use std::fmt::Write as _;

use super::expect::Check;
use super::suite::Case;
use crate::chart::escape;

/// The JUnit XML document for `cases`, as suite `suite`.
pub fn junit(suite: &str, cases: &[Case]) -> String {
    let failures = cases
        .iter()
        .filter(|c| c.result.as_ref().is_ok_and(|v| !v.passed()))
        .count();
    let errors = cases.iter().filter(|c| c.result.is_err()).count();
    let time: f64 = cases.iter().map(|c| c.wall_s).sum();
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
            escape(&case.file.display().to_string()),
            case.wall_s
        );
        // A truth scenario says so in a property (its name stays the file's, so CI history
        // follows it): its bounds are the controller's alone, not the vehicle's on its sensors.
        let flies_on = if case.truth { "truth" } else { "sensors" };
        let _ = write!(
            w,
            ">\n      <properties><property name=\"flies_on\" value=\"{flies_on}\"/></properties>"
        );
        match &case.result {
            Ok(v) if v.passed() => {}
            Ok(v) => {
                let reason = v.failure_reason().unwrap_or_default();
                let first = reason.split("; ").next().unwrap_or_default();
                let body: Vec<String> = v.checks.iter().map(Check::to_string).collect();
                let _ = write!(
                    w,
                    "\n      <failure message=\"{}\" type=\"bound\">{}</failure>",
                    escape(first),
                    escape(&body.join("\n"))
                );
            }
            Err(e) => {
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
