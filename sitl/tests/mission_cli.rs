//! `sitl mission` as a user runs it: check a mission file, convert it to the other format.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn sitl(args: &[&std::ffi::OsStr]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_sitl"))
        .arg("mission")
        .args(args)
        .output()
        .expect("run sitl")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

fn example(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../examples/missions")
        .join(name)
}

fn scratch(test: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("sitl-mission-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn check_prints_the_items_and_a_bad_file_is_refused_with_its_line_or_json_path() {
    let out = sitl(&["check".as_ref(), example("square.waypoints").as_os_str()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let printed = text(&out.stdout);
    assert!(printed.contains("mission: 8 items"), "{printed}");
    assert!(printed.contains("NAV_TAKEOFF"), "{printed}");
    assert!(
        printed.contains("ok: every list would be accepted"),
        "{printed}"
    );

    let dir = scratch("check");
    let bad = dir.join("bad.waypoints");
    std::fs::write(
        &bad,
        "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.36\t149.16\t584\t1\n\
         1\t0\t3\t16\t0\t0\t0\t0\t-35.36\t149.16\t10\t1\n\
         3\t0\t3\t16\t0\t0\t0\t0\t-35.36\t149.16\t10\t1\n",
    )
    .unwrap();
    let out = sitl(&["check".as_ref(), bad.as_os_str()]);
    assert!(!out.status.success());
    let err = text(&out.stderr);
    assert!(
        err.contains(&format!(
            "{}: line 4: item 3 where item 2 was expected",
            bad.display()
        )),
        "{err}"
    );
    let plan = dir.join("bad.plan");
    std::fs::write(
        &plan,
        r#"{"fileType": "Plan", "mission": {"items": "none"}}"#,
    )
    .unwrap();
    let out = sitl(&["check".as_ref(), plan.as_os_str()]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains(&format!("{}: mission.", plan.display())),
        "{}",
        text(&out.stderr)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn convert_writes_the_other_format_and_it_reads_back_the_same() {
    let dir = scratch("convert");
    let plan = dir.join("square.plan");
    let back = dir.join("square.waypoints");
    let out = sitl(&[
        "convert".as_ref(),
        example("square.waypoints").as_os_str(),
        plan.as_os_str(),
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let out = sitl(&["convert".as_ref(), plan.as_os_str(), back.as_os_str()]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let read = |p: &Path| {
        let text = std::fs::read_to_string(p).unwrap();
        autopilot_core::mission::read_file("x", &text).unwrap()
    };
    assert!(
        std::fs::read_to_string(&plan)
            .unwrap()
            .contains("\"fileType\"")
    );
    assert_eq!(
        read(&back).mission,
        read(&example("square.waypoints")).mission
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
