//! The shipped `scenarios/` folder flown by the runner: the bounds of docs/design.md §7, from the scenarios'
//! own `[expect]` tables.

use std::path::{Path, PathBuf};

use sitl::scenario::expect::Check;
use sitl::scenario::runner::run;
use sitl::scenario::schema::Scenario;
use sitl::scenario::suite::scenario_files;

fn folder() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios")
}

fn fly(path: &Path) -> sitl::scenario::report::Outcome {
    let scenario = Scenario::load(path).unwrap_or_else(|e| panic!("{e}"));
    run(&scenario, scenario.seed).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn every_shipped_scenario_meets_its_expectations() {
    let files = scenario_files(&folder()).expect("scenarios/ is readable");
    assert!(files.len() >= 12, "scenarios/ holds {} files", files.len());
    let mut failures = Vec::new();
    for file in &files {
        let outcome = fly(file);
        assert!(
            !outcome.verdict.checks.is_empty(),
            "{}: no [expect] bound",
            outcome.name
        );
        if let Some(reason) = outcome.verdict.failure_reason() {
            failures.push(format!("{}: {reason}", outcome.name));
        }
    }
    assert!(
        failures.is_empty(),
        "scenarios failing their bounds:\n{}",
        failures.join("\n")
    );
}

#[test]
fn the_classical_pid_violates_the_modified_pid_bounds() {
    let outcome = fly(&folder().join("classical-pid.toml"));
    assert!(outcome.verdict.expected_to_fail);
    let violated: Vec<String> = outcome.verdict.violations().map(Check::to_string).collect();
    assert!(
        !violated.is_empty(),
        "the classical PID met the bounds: {:?}",
        outcome.figures
    );
    // The same bounds flown by the modified PID hold: the law, not the bounds, is at fault.
    let modified = fly(&folder().join("roll-step-feedback.toml"));
    assert!(
        modified.verdict.passed(),
        "{:?}",
        modified.verdict.failure_reason()
    );
}

#[test]
fn flight_mode_scenarios_fly_on_sensors_and_their_truth_twins_say_why() {
    // Every scenario of a flight mode flies on the vehicle's own sensors.
    for name in [
        "hover-wind",
        "hover-noisy",
        "alt-hold-steps",
        "takeoff",
        "motor-70pct",
        "push",
        "roll-step-noisy",
        "gps-glitch",
        "gps-loss",
        "loiter-wind",
        "rtl-100m",
        "square-mission",
        "fence-circle",
    ] {
        let s = Scenario::load(&folder().join(format!("{name}.toml"))).unwrap();
        assert!(!s.flies_on_truth(), "{name} flies on truth");
    }
    // The bounds only truth can meet live in `*-truth` twins, whose descriptions say why
    // (the loader refuses them otherwise) and whose reports say "truth".
    let files = scenario_files(&folder()).unwrap();
    let twins: Vec<&PathBuf> = files
        .iter()
        .filter(|f| f.to_string_lossy().ends_with("-truth.toml"))
        .collect();
    assert!(twins.len() >= 4, "{twins:?}");
    for twin in twins {
        let s = Scenario::load(twin).unwrap_or_else(|e| panic!("{e}"));
        assert!(s.flies_on_truth(), "{}", s.name);
        assert!(s.description.contains("because"), "{}", s.description);
    }
    let outcome = fly(&folder().join("roll-step.toml"));
    assert_eq!(outcome.flies_on(), "truth");
    assert!(outcome.to_json().contains("\"flies_on\": \"truth\""));
    assert!(outcome.title().contains("flies on truth"));
}
