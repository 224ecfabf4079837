//! `sitl tune` as a user runs it (docs/paper-tools.md): from a poor start the cost goes down, the
//! result meets the feedback-only controller bounds (docs/design.md §7), and the seed makes it
//! reproducible.

mod common;

use std::path::Path;

use autopilot_core::Params;
use common::{json, s, scratch, sitl, sitl_ok};

fn tune(dir: &Path, tag: &str, seed: &str) -> (String, serde_json::Value, String) {
    let (params, json_path, plot) = (
        dir.join(format!("{tag}.param")),
        dir.join(format!("{tag}.json")),
        dir.join(format!("{tag}.svg")),
    );
    let stdout = sitl_ok(&[
        "tune",
        "--scale",
        "0.3",
        "--seed",
        seed,
        "--out",
        s(&params),
        "--json",
        s(&json_path),
        "--plot",
        s(&plot),
    ]);
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("after (tuned)"));
    (
        std::fs::read_to_string(&params).unwrap(),
        json(&json_path),
        stdout,
    )
}

/// The feedback-only controller bounds of docs/design.md §7 (10° step, feed-forward off).
fn bounds(axis: &str) -> Vec<(&'static str, f64)> {
    if axis == "yaw" {
        vec![("overshoot_pct", 5.0), ("settling_s", 1.7)]
    } else {
        vec![
            ("rise_s", 0.12),
            ("overshoot_pct", 10.0),
            ("settling_s", 0.7),
            ("steady_error_deg", 0.05),
        ]
    }
}

#[test]
fn from_a_poor_start_the_cost_goes_down_and_the_bounds_are_met_reproducibly() {
    let dir = scratch("tune-poor-start");
    let (params, json, stdout) = tune(&dir, "a", "4");
    assert!(stdout.contains("evaluations/s"), "{stdout}");
    let axes = json["axes"].as_array().unwrap();
    assert_eq!(axes.len(), 3);
    for a in axes {
        let axis = a["axis"].as_str().unwrap();
        let (before, after) = (&a["before"], &a["after"]);
        let (cb, ca) = (
            before["cost"].as_f64().unwrap(),
            after["cost"].as_f64().unwrap(),
        );
        assert!(ca < cb, "{axis}: cost {cb} -> {ca}");
        assert!(after["margins"]["stable"].as_bool().unwrap(), "{axis}");
        let ms = after["margins"]["peak_sensitivity"].as_f64().unwrap();
        assert!(ms <= 2.0, "{axis}: Ms {ms}");
        for (metric, max) in bounds(axis) {
            let v = after["step"][metric]
                .as_f64()
                .unwrap_or_else(|| panic!("{axis}.{metric} reached"));
            assert!(v <= max, "{axis}.{metric} = {v} > {max}");
        }
        assert!(a["evaluations"].as_u64().unwrap() <= 300);
    }
    assert!(json["benchmark"]["evaluations_per_s"].as_f64().unwrap() > 0.0);

    // The file is what the autopilot reads: every tuned gain, each accepted.
    let mut p = Params::default();
    assert!(autopilot_core::mav::params::apply_file(&mut p, &params).is_empty());
    for axis in ["RLL", "PIT", "YAW"] {
        for gain in ["KP", "KI", "KD", "KD2"] {
            let name = format!("ATC_{axis}_{gain}");
            assert!(
                params.lines().any(|l| l.starts_with(&format!("{name} "))),
                "{name} in {params}"
            );
        }
    }

    let (again, _, _) = tune(&dir, "b", "4");
    assert_eq!(params, again, "the same seed gives the same gains");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bad_start_file_names_its_line() {
    let dir = scratch("tune-bad-start");
    let start = dir.join("start.param");
    std::fs::write(&start, "ATC_RLL_KP 100\nATC_RLL_KI lots\n").unwrap();
    let out = sitl(&["tune", "--start", s(&start), "--axes", "roll"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("start.param:2:") && err.contains("is not a number"),
        "{err}"
    );
    let out = sitl(&["tune", "--axes", "roll,spin"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("`spin` is not an axis"));
    std::fs::remove_dir_all(&dir).unwrap();
}
