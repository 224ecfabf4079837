//! `sitl bench-data` → `sitl calibrate` as a user runs them (docs/paper-tools.md).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use sitl::Airframe;

fn sitl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(args)
        .output()
        .expect("run sitl")
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("kestrel-cal-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn noisy_bench_data_recovers_the_airframe_within_three_percent() {
    let dir = scratch("recover");
    let (sweep, steps) = (dir.join("static.csv"), dir.join("step.csv"));
    let out = sitl(&[
        "bench-data",
        "--noise",
        "0.02",
        "--seed",
        "11",
        "--static",
        s(&sweep),
        "--step",
        s(&steps),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (airframe, params, json, plot) = (
        dir.join("identified.toml"),
        dir.join("motor.param"),
        dir.join("fit.json"),
        dir.join("fit.svg"),
    );
    let out = sitl(&[
        "calibrate",
        s(&sweep),
        "--step",
        s(&steps),
        "--out",
        s(&airframe),
        "--params",
        s(&params),
        "--json",
        s(&json),
        "--plot",
        s(&plot),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let truth = Airframe::default_quad();
    let fit: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let expect = [
        ("b", truth.rotor.k_thrust),
        ("d", truth.rotor.k_torque),
        ("a_omega", truth.motor.omega_sq_slope),
        ("b_omega", truth.motor.omega_sq_offset),
        ("tau_m", truth.motor.tau),
    ];
    for (key, want) in expect {
        let got = fit[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{key} in the JSON"));
        assert!((got / want - 1.0).abs() < 0.03, "{key}: {got} vs {want}");
    }
    for key in ["a_e", "b_e"] {
        assert!(fit[key].as_f64().is_some(), "{key} in the JSON");
    }
    let taus = fit["taus"].as_array().unwrap();
    assert_eq!(taus.len(), 10, "ten duty-cycle ranges, as in the paper");
    assert!(
        taus.iter().all(|r| r["steps"] == 6),
        "each range stepped up and down, three times"
    );

    // The airframe it writes loads, and hovers where the true one does.
    let identified = Airframe::load(&airframe).unwrap();
    assert!((identified.hover_pwm() - truth.hover_pwm()).abs() < 10.0);
    assert_eq!(identified.name, "paper-quad-calibrated");
    let text = std::fs::read_to_string(&airframe).unwrap();
    assert!(
        text.contains("identified by sitl calibrate: eq. (18)"),
        "sources cite the method"
    );
    let params = std::fs::read_to_string(&params).unwrap();
    for name in [
        "MOT_KT",
        "MOT_KQ",
        "MOT_TAU",
        "MOT_OMSQ_SLOPE",
        "MOT_OMSQ_OFFSET",
    ] {
        assert!(
            params.lines().any(|l| l.starts_with(name)),
            "{name} in {params}"
        );
    }
    let svg = std::fs::read_to_string(&plot).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("residuals") && svg.contains("eq. (21)"));
    std::fs::remove_dir_all(&dir).unwrap();
}

fn calibrate_error(sweep: &str, steps: &str) -> String {
    let dir = scratch("errors");
    let (a, b) = (dir.join("static.csv"), dir.join("step.csv"));
    std::fs::write(&a, sweep).unwrap();
    std::fs::write(&b, steps).unwrap();
    let out = sitl(&[
        "calibrate",
        s(&a),
        "--step",
        s(&b),
        "--out",
        s(&dir.join("x.toml")),
    ]);
    assert!(!out.status.success());
    assert!(!dir.join("x.toml").exists(), "nothing written on error");
    std::fs::remove_dir_all(&dir).unwrap();
    String::from_utf8_lossy(&out.stderr).into_owned()
}

const GOOD_STEPS: &str = "t_s,pwm_us,rpm\n0,1100,2000\n0.01,1200,2000\n0.02,1200,2500\n0.03,1200,2800\n0.04,1200,2900\n0.05,1200,2950\n";

#[test]
fn bad_bench_files_name_the_file_and_line() {
    let sweep = "pwm_us,rpm,thrust_g\n1100,2300,60\n";
    let err = calibrate_error(sweep, GOOD_STEPS);
    assert!(
        err.contains("static.csv:1: missing column `torque_nmm`"),
        "{err}"
    );

    let few = "pwm_us,rpm,thrust_g,torque_nmm\n1000,0,0,0\n1100,2300,60,1\n1200,3000,110,2\n";
    let err = calibrate_error(few, GOOD_STEPS);
    assert!(
        err.contains("static.csv:4: too few points: 2 with the motor running"),
        "{err}"
    );

    let sweep =
        "pwm_us,rpm,thrust_g,torque_nmm\n1100,2300,60,1\n1200,3000,110,2\n1300,3500,160,3\n";
    let backwards = "t_s,pwm_us,rpm\n0,1100,2000\n0.02,1200,2000\n0.01,1200,2500\n";
    let err = calibrate_error(sweep, backwards);
    assert!(
        err.contains("step.csv:4: `t_s` must increase: 0.01 after 0.02"),
        "{err}"
    );
}
