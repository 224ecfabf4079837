//! The paper's whole loop end to end with the real `sitl` binary (docs/paper-tools.md): bench data →
//! calibrate → tune on the calibrated airframe → fly the shipped step scenarios with it →
//! validate the calibrated model against a bench flight of the true airframe, plots written.

mod common;

use std::path::Path;

use common::{bench_flight, json, s, scratch, sitl_ok};

fn shipped(name: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    p.to_str().unwrap().to_owned()
}

#[test]
fn bench_data_calibrate_tune_fly_validate() {
    let dir = scratch("paper-loop");
    let f = |name: &str| dir.join(name);
    // §III: what a bench measures, with 2 % noise, and the constants identified from it.
    sitl_ok(&[
        "bench-data",
        "--noise",
        "0.02",
        "--seed",
        "3",
        "--static",
        s(&f("static.csv")),
        "--step",
        s(&f("step.csv")),
    ]);
    sitl_ok(&[
        "calibrate",
        s(&f("static.csv")),
        "--step",
        s(&f("step.csv")),
        "--out",
        s(&f("calibrated.toml")),
        "--params",
        s(&f("motor.param")),
        "--plot",
        s(&f("calibrate.svg")),
    ]);
    let airframe = f("calibrated.toml");

    // The airframe calibrate writes flies the shipped step scenario with its parameters.
    sitl_ok(&[
        "scenario",
        &shipped("roll-step.toml"),
        "--airframe",
        s(&airframe),
        "--params",
        s(&f("motor.param")),
    ]);

    // §V: tune on the calibrated airframe from its parameters, from a poor start.
    sitl_ok(&[
        "tune",
        "--airframe",
        s(&airframe),
        "--start",
        s(&f("motor.param")),
        "--scale",
        "0.3",
        "--out",
        s(&f("tuned.param")),
        "--json",
        s(&f("tune.json")),
        "--plot",
        s(&f("tune.svg")),
    ]);
    let tuned = std::fs::read_to_string(f("tuned.param")).unwrap();
    assert!(
        tuned.contains("MOT_TAU") && tuned.contains("ATC_RLL_KD2"),
        "{tuned}"
    );
    for a in json(&f("tune.json"))["axes"].as_array().unwrap() {
        assert!(a["after"]["cost"].as_f64() < a["before"]["cost"].as_f64());
    }

    // Fly the shipped feedback-only step scenarios with the tuned gains: their bounds hold.
    for scenario in [
        "roll-step-feedback.toml",
        "pitch-step-feedback.toml",
        "yaw-step-feedback.toml",
    ] {
        let plot = f(&scenario.replace(".toml", ".svg"));
        sitl_ok(&[
            "scenario",
            &shipped(scenario),
            "--airframe",
            s(&airframe),
            "--params",
            s(&f("tuned.param")),
            "--plot",
            s(&plot),
        ]);
    }

    // §VI: a bench flight of the true airframe with the tuned gains, replayed on the
    // calibrated model.
    sitl_ok(&[
        "scenario",
        s(&bench_flight(&dir)),
        "--params",
        s(&f("tuned.param")),
        "--csv",
        s(&f("bench.csv")),
    ]);
    sitl_ok(&[
        "validate",
        s(&f("bench.csv")),
        "--bench",
        "--airframe",
        s(&airframe),
        "--json",
        s(&f("validate.json")),
        "--plot",
        s(&f("validate.svg")),
    ]);
    let axes = &json(&f("validate.json"))["validation"]["axes"];
    for axis in ["roll", "pitch"] {
        assert!(axes[axis]["r2"].as_f64().unwrap() >= 0.99, "{axis}: {axes}");
    }
    for svg in [
        "calibrate.svg",
        "tune.svg",
        "roll-step-feedback.svg",
        "validate.svg",
    ] {
        let text = std::fs::read_to_string(f(svg)).unwrap();
        assert!(text.starts_with("<svg"), "{svg}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
