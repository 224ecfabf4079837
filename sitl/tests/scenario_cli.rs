//! `sitl scenario` as a user runs it: the real binary on files in a scratch folder.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A scratch folder of its own per test, removed at the end.
struct Scratch(PathBuf);

impl Scratch {
    fn new(test: &str) -> Scratch {
        let dir = std::env::temp_dir().join(format!("sitl-scenario-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch folder");
        Scratch(dir)
    }

    fn file(&self, name: &str, text: &str) -> PathBuf {
        let path = self.0.join(name);
        std::fs::write(&path, text).expect("write scratch file");
        path
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn sitl(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sitl"))
        .arg("scenario")
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("run sitl")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name)
}

/// A short 10° roll step at hover with ideal sensors on the true attitude, and `expect`
/// appended.
fn roll_step(expect: &str) -> String {
    format!(
        "description = \"A roll step on truth because the test judges the controller alone\"\n\
         duration_s = 1.0\n\
         [plant]\nsensor_noise = false\n\
         [plant.initial]\nposition_ned = [0.0, 0.0, -10.0]\nmotors_at_hover = true\n\
         [controller]\nattitude = \"truth\"\n\
         [[target]]\nkind = \"step\"\naxis = \"roll\"\nat_s = 0.2\nvalue = 10.0\n{expect}"
    )
}

#[test]
fn a_bad_scenario_is_refused_naming_the_file_and_the_line() {
    let scratch = Scratch::new("bad");
    let bad = scratch.file(
        "bad.toml",
        "duration_s = 1.0\nseed = 3\n\n[controller]\nfeed_forwrd = false\n",
    );
    let out = sitl(&[bad.as_os_str()]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains(&format!("{}:5:", bad.display())), "{err}");
    assert!(err.contains("feed_forwrd"), "{err}");
}

#[test]
fn an_unknown_parameter_is_refused_naming_its_line() {
    let scratch = Scratch::new("param");
    let bad = scratch.file(
        "param.toml",
        "duration_s = 1.0\n[params]\nATC_RLL_KP = 0.5\nNO_SUCH_PARAM = 1\n",
    );
    let out = sitl(&[bad.as_os_str()]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains(&format!("{}:4:", bad.display())), "{err}");
    assert!(err.contains("NO_SUCH_PARAM"), "{err}");
}

#[test]
fn the_same_scenario_twice_gives_identical_json_and_csv_and_the_seed_matters() {
    let scratch = Scratch::new("twice");
    // Sensor noise on and the estimator in the loop: every random draw is in play.
    let scenario = shipped("roll-step-noisy.toml");
    let run = |tag: &str, seed: &str| {
        let (json, csv) = (
            scratch.path(&format!("{tag}.json")),
            scratch.path(&format!("{tag}.csv")),
        );
        let mut args = vec![scenario.as_os_str(), "--json".as_ref(), json.as_os_str()];
        args.extend([
            "--csv".as_ref(),
            csv.as_os_str(),
            "--seed".as_ref(),
            seed.as_ref(),
        ]);
        let out = sitl(&args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        (std::fs::read(json).unwrap(), std::fs::read(csv).unwrap())
    };
    let first = run("a", "1");
    let second = run("b", "1");
    assert!(
        first.0 == second.0,
        "metrics JSON differs between two identical runs"
    );
    assert!(
        first.1 == second.1,
        "trajectory CSV differs between two identical runs"
    );
    let other_seed = run("c", "2");
    assert!(
        first.1 != other_seed.1,
        "a different seed gave the same noisy run"
    );
}

#[test]
fn a_run_writes_metrics_json_a_trajectory_csv_and_an_svg_plot() {
    let scratch = Scratch::new("outputs");
    let scenario = scratch.file(
        "step.toml",
        &roll_step("[expect.axes.roll]\nrise_s = { max = 0.2 }\n"),
    );
    let (json, csv, svg) = (
        scratch.path("m.json"),
        scratch.path("t.csv"),
        scratch.path("p.svg"),
    );
    let out = sitl(&[
        scenario.as_os_str(),
        "--json".as_ref(),
        json.as_os_str(),
        "--csv".as_ref(),
        csv.as_os_str(),
        "--plot".as_ref(),
        svg.as_os_str(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains("axes.roll.rise_s"),
        "{}",
        text(&out.stdout)
    );

    let metrics: serde_json::Value = serde_json::from_slice(&std::fs::read(json).unwrap()).unwrap();
    for axis in ["roll", "pitch", "yaw"] {
        assert!(metrics["axes"][axis]["rms_error_deg"].is_f64(), "{metrics}");
    }
    let rise = metrics["axes"]["roll"]["rise_s"].as_f64().unwrap();
    assert!(rise > 0.0 && rise < 0.2, "rise {rise}");
    assert_eq!(metrics["passed"], true);
    assert_eq!(metrics["checks"][0]["metric"], "axes.roll.rise_s");
    assert_eq!(metrics["flies_on"], "truth", "{metrics}");

    // One row per 400 Hz control frame over 1 s, every row as wide as the header.
    let csv = text(&std::fs::read(csv).unwrap());
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert!(header.contains(&"roll_target_deg") && header.contains(&"pwm4_us"));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 400);
    assert!(rows.iter().all(|r| r.split(',').count() == header.len()));

    let svg = text(&std::fs::read(svg).unwrap());
    let doc = roxmltree::Document::parse(&svg).expect("the plot is well-formed XML");
    let lines = doc
        .descendants()
        .filter(|n| n.has_tag_name("polyline"))
        .count();
    // Target, truth and estimate in the three attitude panels and in altitude; in the
    // estimator-error panel the attitude and height errors (no GPS: no horizontal estimate
    // and no velocity line).
    assert_eq!(lines, 3 * 4 + 2, "lines of the five panels");
    let labels: Vec<&str> = doc.descendants().filter_map(|n| n.text()).collect();
    assert!(
        labels
            .iter()
            .any(|l| l.starts_with("step (seed 0)") && l.contains("flies on truth")),
        "the title says the run flies on truth: {labels:?}"
    );
    for label in [
        "Roll (deg)",
        "Pitch (deg)",
        "Yaw (deg)",
        "Altitude (m)",
        "Estimator error (deg, m, m/s)",
        "time (s)",
        "target",
    ] {
        assert!(labels.contains(&label), "no {label:?} in the plot");
    }
}

#[test]
fn a_folder_run_writes_junit_listing_the_failing_scenario_and_exits_non_zero() {
    let scratch = Scratch::new("folder");
    scratch.file(
        "good.toml",
        &roll_step("[expect.axes.roll]\nrise_s = { max = 0.2 }\n"),
    );
    scratch.file(
        "strict.toml",
        &roll_step("[expect.axes.roll]\nrise_s = { max = 0.01 }\n"),
    );
    scratch.file("broken.toml", "duration_s = \"long\"\n");
    let junit = scratch.path("report.xml");
    let out = sitl(&[scratch.0.as_os_str(), "--junit".as_ref(), junit.as_os_str()]);
    assert!(!out.status.success());
    let summary = text(&out.stdout);
    assert!(
        summary.contains("axes.roll.rise_s"),
        "the summary names the bound: {summary}"
    );
    assert!(
        summary.contains("3 scenarios: 1 passed, 2 failed"),
        "{summary}"
    );

    let xml = text(&std::fs::read(junit).unwrap());
    let doc = roxmltree::Document::parse(&xml).expect("well-formed JUnit XML");
    let suite = doc
        .descendants()
        .find(|n| n.has_tag_name("testsuite"))
        .unwrap();
    assert_eq!(suite.attribute("tests"), Some("3"));
    assert_eq!(suite.attribute("failures"), Some("1"));
    assert_eq!(suite.attribute("errors"), Some("1"));
    let case = |name: &str| {
        doc.descendants()
            .find(|n| n.has_tag_name("testcase") && n.attribute("name") == Some(name))
            .unwrap_or_else(|| panic!("no testcase {name}"))
    };
    let good = case("good");
    assert!(
        !good
            .children()
            .any(|n| n.has_tag_name("failure") || n.has_tag_name("error")),
        "{xml}"
    );
    // The roll step flies on truth, and the report says so.
    let flies_on = good
        .descendants()
        .find(|n| n.has_tag_name("property") && n.attribute("name") == Some("flies_on"))
        .and_then(|n| n.attribute("value"));
    assert_eq!(flies_on, Some("truth"), "{xml}");
    let failure = case("strict")
        .children()
        .find(|n| n.has_tag_name("failure"))
        .unwrap();
    assert!(
        failure
            .attribute("message")
            .unwrap()
            .contains("axes.roll.rise_s"),
        "{xml}"
    );
    let error = case("broken")
        .children()
        .find(|n| n.has_tag_name("error"))
        .unwrap();
    assert!(
        error
            .attribute("message")
            .unwrap()
            .contains("broken.toml:1:"),
        "{xml}"
    );
}

#[test]
fn a_truth_scenario_that_does_not_say_why_is_refused_naming_the_file_and_the_line() {
    let scratch = Scratch::new("truth");
    let bad = scratch.file(
        "truth.toml",
        "description = \"roll step on truth\"\nduration_s = 1.0\n\n[controller]\nattitude = \"truth\"\n",
    );
    let out = sitl(&[bad.as_os_str()]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(err.contains(&format!("{}:5:", bad.display())), "{err}");
    assert!(err.contains("EST_TRUTH = 1"), "{err}");
    assert!(err.contains("must say so and why"), "{err}");
}

/// A 3 s hover at 10 m on the vehicle's own sensors (the airframe's noise), and `expect`.
fn hover_on_sensors(expect: &str) -> String {
    format!(
        "description = \"hover on sensors\"\nduration_s = 3.0\nmode = \"alt_hold\"\n\
         [plant.initial]\nposition_ned = [0.0, 0.0, -10.0]\nmotors_at_hover = true\n\
         [controller]\nattitude = \"estimator\"\n{expect}"
    )
}

#[test]
fn the_estimators_errors_are_reported_and_bounded_by_expect() {
    let scratch = Scratch::new("estimator");
    let (json, csv) = (scratch.path("m.json"), scratch.path("t.csv"));
    let loose = scratch.file(
        "loose.toml",
        &hover_on_sensors(
            "[expect.estimator]\nattitude_error_rms_deg = { max = 5.0 }\n\
             vertical_error_p95_m = { max = 5.0 }\n",
        ),
    );
    let out = sitl(&[
        loose.as_os_str(),
        "--json".as_ref(),
        json.as_os_str(),
        "--csv".as_ref(),
        csv.as_os_str(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let metrics: serde_json::Value = serde_json::from_slice(&std::fs::read(json).unwrap()).unwrap();
    assert_eq!(metrics["flies_on"], "sensors", "{metrics}");
    let estimator = &metrics["estimator"];
    let figure = |key: &str| {
        estimator[key]
            .as_f64()
            .unwrap_or_else(|| panic!("no {key}: {metrics}"))
    };
    let (rms, max, p95) = (
        figure("vertical_error_rms_m"),
        figure("vertical_error_max_m"),
        figure("vertical_error_p95_m"),
    );
    assert!(rms > 0.0 && p95 <= max && rms <= max, "{estimator}");
    assert!(figure("attitude_error_rms_deg") > 0.0, "{estimator}");
    // No GPS in this run: no horizontal estimate, so no horizontal figures.
    assert!(
        estimator.get("horizontal_error_p95_m").is_none(),
        "{estimator}"
    );

    // The CSV has the estimate beside the truth, and the error is their difference.
    let csv = text(&std::fs::read(csv).unwrap());
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (truth, estimate, error) = (
        col("altitude_m"),
        col("altitude_est_m"),
        col("vertical_error_m"),
    );
    let mut worst: f64 = 0.0;
    for row in lines {
        let f: Vec<f64> = row.split(',').map(|v| v.parse().unwrap()).collect();
        assert!((f[estimate] - f[truth] - f[error]).abs() < 1e-9, "{row}");
        worst = worst.max(f[error].abs());
    }
    assert_eq!(worst, max, "the JSON's max is the CSV's largest error");

    // A bound tighter than what the run gave fails the scenario, naming the figure.
    let strict = scratch.file(
        "strict.toml",
        &hover_on_sensors(&format!(
            "[expect.estimator]\nvertical_error_rms_m = {{ max = {} }}\n",
            rms / 2.0
        )),
    );
    let out = sitl(&[strict.as_os_str()]);
    assert!(!out.status.success());
    let said = text(&out.stdout) + &text(&out.stderr);
    assert!(
        said.contains("estimator.vertical_error_rms_m") && said.contains("FAILED"),
        "{said}"
    );
}

#[test]
fn a_mission_file_that_cannot_be_read_is_refused_naming_the_scenario_and_the_missions_line() {
    let dir = Scratch::new("bad-mission");
    dir.file(
        "m.waypoints",
        "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584\t1\n\
         1\t0\t3\t16\t0\t0\t0\t0\tnorth\t149.165230\t10\t1\n",
    );
    let scenario = dir.file(
        "s.toml",
        "duration_s = 20\nmode = \"alt_hold\"\n# the square\nmission = \"m.waypoints\"\n\
         [[command]]\nat_s = 12\nmode = \"auto\"\n",
    );
    let out = sitl(&[scenario.as_os_str()]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    let want = format!(
        "{}:4: mission: {}: line 3: field 9 \"north\" is not a number",
        scenario.display(),
        dir.path("m.waypoints").display()
    );
    assert!(err.contains(&want), "{err}");
}

#[test]
fn the_square_mission_flies_every_leg_and_draws_its_track() {
    let dir = Scratch::new("square");
    let (json, track) = (dir.path("m.json"), dir.path("track.svg"));
    let out = sitl(&[
        shipped("square-mission.toml").as_os_str(),
        "--json".as_ref(),
        json.as_os_str(),
        "--track".as_ref(),
        track.as_os_str(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let summary = text(&out.stdout);
    assert!(summary.contains("Reached command #5"), "{summary}");
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let legs = m["legs"].as_array().expect("legs");
    assert_eq!(legs.len(), 4, "{legs:?}");
    for leg in legs {
        assert_eq!(leg["reached"], true, "{leg}");
        let length = leg["length_m"].as_f64().unwrap();
        assert!(length > 45.0, "{leg}");
        assert!(leg["xtrack_max_m"].as_f64().unwrap() < 2.0, "{leg}");
    }
    assert!(m["position"]["xtrack_rms_m"].as_f64().unwrap() <= 1.0);
    assert_eq!(m["vehicle"]["armed_at_end"], 0.0);
    let svg = std::fs::read_to_string(&track).unwrap();
    // The four waypoints with their radii, and the legend's sample circle.
    assert_eq!(svg.matches("<circle").count(), 5, "{svg}");
}

#[test]
fn commands_change_mode_and_send_position_targets_and_a_refusal_is_announced() {
    let dir = Scratch::new("commands");
    let scenario = dir.file(
        "goto.toml",
        "duration_s = 40\nmode = \"guided\"\nposition_from_s = 30\n\
         [plant.initial]\nposition_ned = [0.0, 0.0, -10.0]\nmotors_at_hover = true\n\
         # Before the GPS has a fix: refused.\n\
         [[command]]\nat_s = 0.5\nmode = \"loiter\"\n\
         [[command]]\nat_s = 12\nposition_ned = [20.0, 10.0, -12.0]\n\
         [expect.position]\nhold_error_rms_m = { max = 1.5 }\n",
    );
    let json = dir.path("m.json");
    let csv = dir.path("run.csv");
    let out = sitl(&[
        scenario.as_os_str(),
        "--json".as_ref(),
        json.as_os_str(),
        "--csv".as_ref(),
        csv.as_os_str(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stdout));
    let summary = text(&out.stdout);
    assert!(
        summary.contains("said at 0.50 s: Mode change to LOITER failed: requires position"),
        "{summary}"
    );
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    assert_eq!(m["vehicle"]["commands_refused"], 1.0);
    assert_eq!(m["vehicle"]["mode_at_end"], 4.0, "still GUIDED");
    // The last frame: the truth near the target, which the CSV carries in the plant's frame.
    let csv = std::fs::read_to_string(&csv).unwrap();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let last: Vec<f64> = csv
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    let col = |name: &str| last[header.iter().position(|h| *h == name).unwrap()];
    assert!(
        (col("target_north_m") - 20.0).abs() < 0.01,
        "target {}",
        col("target_north_m")
    );
    assert!((col("target_east_m") - 10.0).abs() < 0.01);
    let off = (col("north_m") - 20.0).hypot(col("east_m") - 10.0);
    assert!(off < 1.5, "{off} m from the target");
    assert!(
        (col("altitude_m") - 12.0).abs() < 0.5,
        "altitude {}",
        col("altitude_m")
    );
}
