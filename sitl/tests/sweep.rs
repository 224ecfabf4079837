//! `sitl sweep` as a user runs it (docs/sweeps.md): the merged shards are the unsharded run byte
//! for byte, a case rerun alone reproduces its line, batch systems' variables pick the shard,
//! bad input is refused naming the key or value, a diverging case is a failed line and the
//! sweep goes on, and the shipped CI sweep runs.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{json, s, scratch, sitl, sitl_ok};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A sweep file in `dir` over the shipped 2 s roll step (`body` after the scenario line).
fn spec(dir: &Path, name: &str, body: &str) -> PathBuf {
    let scenario = repo().join("scenarios/roll-step.toml");
    let path = dir.join(name);
    let text = format!("scenario = \"{}\"\n{body}", scenario.display());
    std::fs::write(&path, text).unwrap();
    path
}

/// 12 Latin-hypercube points × 2 seeds over motor lag, inertia and wind.
const SMALL: &str = "sampling = \"latin_hypercube\"\npoints = 12\nseed = 3\n\
    [seeds]\nfirst = 1\ncount = 2\n\
    [[axis]]\nname = \"airframe.tau_m\"\nrange = [0.15, 0.40]\n\
    [[axis]]\nname = \"airframe.inertia_scale\"\nrange = [0.7, 1.3]\n\
    [[axis]]\nname = \"wind.speed_m_s\"\nrange = [0.0, 12.0]\n";

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

fn run(spec: &Path, out: &Path, extra: &[&str]) -> String {
    let mut args = vec!["sweep", s(spec), "--out", s(out)];
    args.extend_from_slice(extra);
    sitl_ok(&args)
}

#[test]
fn merged_shards_are_the_unsharded_run_byte_for_byte() {
    let dir = scratch("sweep-shards");
    let spec = spec(&dir, "small.toml", SMALL);
    let whole = dir.join("whole");
    run(&spec, &whole, &["--jobs", "2"]);
    let cases = read(&whole.join("cases.jsonl"));
    assert_eq!(cases.lines().count(), 24);
    let summary = json(&whole.join("summary.json"));
    assert_eq!(summary["cases"], 24);
    assert_eq!(summary["complete"], true);
    for n in [1, 2, 7] {
        let shards: Vec<PathBuf> = (0..n).map(|k| dir.join(format!("n{n}-k{k}"))).collect();
        for (k, out) in shards.iter().enumerate() {
            // One thread per shard: the lines must not depend on the thread count either.
            run(&spec, out, &["--shard", &format!("{k}/{n}"), "--jobs", "1"]);
        }
        let merged = dir.join(format!("merged-{n}"));
        let mut args = vec!["sweep", "merge"];
        args.extend(shards.iter().map(|p| s(p)));
        args.extend(["--out", s(&merged)]);
        sitl_ok(&args);
        for file in ["cases.jsonl", "summary.json"] {
            assert!(
                read(&merged.join(file)) == read(&whole.join(file)),
                "{n} shards: merged {file} differs from the unsharded run's"
            );
        }
    }
    // A merge with a shard left out is refused, naming the first missing case.
    let out = sitl(&[
        "sweep",
        "merge",
        s(&dir.join("n2-k0")),
        "--out",
        s(&dir.join("partial")),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("first: case 12"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_case_rerun_alone_reproduces_its_line_bit_for_bit() {
    let dir = scratch("sweep-rerun");
    let spec = spec(&dir, "small.toml", SMALL);
    let out = dir.join("out");
    run(&spec, &out, &[]);
    let cases = read(&out.join("cases.jsonl"));
    for case in [0usize, 7, 23] {
        let alone = sitl_ok(&["sweep", s(&spec), "--case", &case.to_string()]);
        assert_eq!(
            alone.trim_end(),
            cases.lines().nth(case).unwrap(),
            "case {case}"
        );
    }
    // The summary's worst cases carry the command that reruns each.
    let summary = json(&out.join("summary.json"));
    let worst = &summary["worst"][0];
    let rerun = worst["rerun"].as_str().unwrap();
    assert_eq!(
        rerun,
        format!("sitl sweep {} --case {}", s(&spec), worst["case"])
    );
    let e = sitl(&["sweep", s(&spec), "--case", "24"]);
    assert!(String::from_utf8_lossy(&e.stderr).contains("--case 24 is out of range"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_shard_comes_from_the_batch_systems_variables() {
    let dir = scratch("sweep-env");
    let spec = spec(&dir, "small.toml", SMALL);
    let flag = dir.join("flag");
    run(&spec, &flag, &["--shard", "1/3"]);
    let want = read(&flag.join("cases.jsonl"));
    assert_eq!(want.lines().count(), 8);
    let envs: [&[(&str, &str)]; 3] = [
        &[("SWEEP_SHARD", "1/3")],
        &[("JOB_COMPLETION_INDEX", "1"), ("SWEEP_SHARDS", "3")],
        &[
            ("SLURM_ARRAY_TASK_ID", "2"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ],
    ];
    for (i, vars) in envs.iter().enumerate() {
        let out = dir.join(format!("env{i}"));
        let status = Command::new(env!("CARGO_BIN_EXE_sitl"))
            .args(["sweep", s(&spec), "--out", s(&out)])
            .envs(vars.iter().copied())
            .output()
            .unwrap();
        assert!(status.status.success(), "{vars:?}");
        assert_eq!(read(&out.join("cases.jsonl")), want, "{vars:?}");
    }
    // The flag beats the environment.
    let out = dir.join("both");
    let status = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .args(["sweep", s(&spec), "--out", s(&out), "--shard", "1/3"])
        .env("SWEEP_SHARD", "0/3")
        .output()
        .unwrap();
    assert!(status.status.success());
    assert_eq!(read(&out.join("cases.jsonl")), want);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn refused(spec: &Path, extra: &[&str]) -> String {
    let mut args = vec!["sweep", s(spec), "--out", "/nonexistent/never-written"];
    args.extend_from_slice(extra);
    let out = sitl(&args);
    assert!(!out.status.success(), "{} was accepted", spec.display());
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn bad_input_is_refused_naming_the_key_or_value() {
    let dir = scratch("sweep-bad");
    let axis = "[[axis]]\nname = \"airframe.tau_m\"\nvalues = [0.2]\n";
    let unknown = spec(&dir, "unknown.toml", &format!("pointz = 3\n{axis}"));
    let e = refused(&unknown, &[]);
    assert!(e.contains("unknown.toml:2:") && e.contains("pointz"), "{e}");
    let e = refused(
        &spec(
            &dir,
            "axis-key.toml",
            "[[axis]]\nname = \"airframe.tau_m\"\nrnage = [1, 2]\n",
        ),
        &[],
    );
    assert!(e.contains("rnage"), "{e}");
    let empty = spec(
        &dir,
        "empty.toml",
        "[[axis]]\nname = \"airframe.tau_m\"\nrange = [0.4, 0.15]\nsteps = 3\n",
    );
    let e = refused(&empty, &[]);
    assert!(
        e.contains("axis `airframe.tau_m`") && e.contains("range [0.4, 0.15] is empty"),
        "{e}"
    );
    let e = refused(
        &spec(
            &dir,
            "no-values.toml",
            "[[axis]]\nname = \"wind.speed_m_s\"\nvalues = []\n",
        ),
        &[],
    );
    assert!(
        e.contains("axis `wind.speed_m_s`: values = [] is empty"),
        "{e}"
    );
    // roll-step.toml schedules no fault: its fault 0 cannot be varied.
    let fault = spec(
        &dir,
        "fault.toml",
        "[[axis]]\nname = \"faults.0.scale\"\nvalues = [0.5]\n",
    );
    let e = refused(&fault, &[]);
    assert!(
        e.contains("axis `faults.0.scale` cannot be varied") && e.contains("no fault 0"),
        "{e}"
    );
    let e = refused(
        &spec(
            &dir,
            "param.toml",
            "[[axis]]\nname = \"params.ATC_RLL_KQ\"\nvalues = [1]\n",
        ),
        &[],
    );
    assert!(e.contains("no parameter ATC_RLL_KQ"), "{e}");
    let e = refused(
        &spec(
            &dir,
            "name.toml",
            "[[axis]]\nname = \"airframe.colour\"\nvalues = [1]\n",
        ),
        &[],
    );
    assert!(e.contains("unknown axis `airframe.colour`"), "{e}");
    let e = refused(
        &spec(
            &dir,
            "value.toml",
            "[[axis]]\nname = \"airframe.tau_m\"\nvalues = [0.2, -1]\n",
        ),
        &[],
    );
    assert!(
        e.contains("axis `airframe.tau_m`: value -1 is outside"),
        "{e}"
    );
    let ok = spec(&dir, "ok.toml", axis);
    for shard in ["7/7", "0/0"] {
        let e = refused(&ok, &["--shard", shard]);
        assert!(
            e.contains(&format!(
                "--shard: {}",
                if shard == "7/7" { "shard 7/7" } else { "0/0" }
            )),
            "{e}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_diverging_case_is_a_failed_line_with_its_inputs_and_the_sweep_goes_on() {
    let dir = scratch("sweep-diverge");
    // A thousandth of the mass with a hundred times the thrust: the plant's state leaves the
    // numbers within a third of a second. Beside it, the nominal airframe.
    let spec = spec(
        &dir,
        "diverge.toml",
        "[[axis]]\nname = \"airframe.mass_scale\"\nvalues = [1.0, 0.001]\n\
         [[axis]]\nname = \"airframe.k_thrust_scale\"\nvalues = [1.0, 100.0]\n",
    );
    let out = dir.join("out");
    run(&spec, &out, &[]);
    let lines: Vec<serde_json::Value> = read(&out.join("cases.jsonl"))
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4, "every case has its line");
    assert_eq!(lines[0]["passed"], true, "the nominal case flies");
    let diverged = &lines[3];
    assert_eq!(diverged["passed"], false);
    assert!(
        diverged["error"]
            .as_str()
            .unwrap()
            .starts_with("diverged: non-finite state"),
        "{diverged}"
    );
    assert_eq!(diverged["inputs"]["airframe.mass_scale"], 0.001);
    let summary = json(&out.join("summary.json"));
    assert_eq!(summary["errors"], 1);
    assert_eq!(
        summary["worst"][0]["case"], 3,
        "the diverged case is the worst"
    );
    let junit = read(&out.join("junit.xml"));
    assert!(junit.contains("errors=\"1\"") && junit.contains("diverged: non-finite state"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_shipped_ci_sweep_runs_and_meets_its_pass_rate() {
    let dir = scratch("sweep-quick");
    let out = dir.join("quick");
    let stdout = Command::new(env!("CARGO_BIN_EXE_sitl"))
        .current_dir(repo())
        .args(["sweep", "sweeps/quick.toml", "--out", s(&out)])
        .output()
        .unwrap();
    assert!(
        stdout.status.success(),
        "{}",
        String::from_utf8_lossy(&stdout.stderr)
    );
    let summary = json(&out.join("summary.json"));
    let cases = summary["cases"].as_u64().unwrap();
    assert!((100..=300).contains(&cases), "{cases} cases");
    assert_eq!(summary["run"], cases);
    assert!(summary["bounds"].as_array().unwrap().len() >= 3);
    for plot in ["pass-rate.svg", "pass-map.svg", "axes-roll-rise_s.svg"] {
        let svg = read(&out.join("plots").join(plot));
        assert!(
            svg.starts_with("<svg") && svg.contains("airframe.tau_m"),
            "{plot}"
        );
    }
    let junit = read(&out.join("junit.xml"));
    assert_eq!(junit.matches("<testcase ").count() as u64, cases);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn tuning_over_a_population_is_no_worse_over_it_than_the_nominal_gains() {
    let dir = scratch("sweep-tune");
    let spec = spec(
        &dir,
        "population.toml",
        "sampling = \"latin_hypercube\"\npoints = 6\nseed = 2\n\
         [[axis]]\nname = \"airframe.tau_m\"\nrange = [0.15, 0.40]\n\
         [[axis]]\nname = \"airframe.inertia_scale\"\nrange = [0.7, 1.3]\n\
         [[axis]]\nname = \"wind.speed_m_s\"\nrange = [0.0, 8.0]\n",
    );
    let report = dir.join("tune.json");
    let stdout = sitl_ok(&[
        "tune",
        "--sweep",
        s(&spec),
        "--axes",
        "roll",
        "--max-evals",
        "30",
        "--json",
        s(&report),
    ]);
    let json = json(&report);
    let mean = |set: &str| json[set]["judged"][0]["population_mean"].as_f64().unwrap();
    let nominal_cost = |set: &str| json[set]["judged"][0]["nominal_cost"].as_f64().unwrap();
    assert_eq!(json["cases"], 6);
    assert!(
        mean("robust") <= mean("nominal"),
        "robust {} vs nominal {}",
        mean("robust"),
        mean("nominal")
    );
    // The trade-off: the nominal tuning is the best on its one airframe.
    assert!(nominal_cost("nominal") <= nominal_cost("robust") * 1.001);
    for label in ["roll   nominal", "roll   robust", "population mean"] {
        assert!(stdout.contains(label), "{label}: {stdout}");
    }
    // An axis the evaluation run does not have is refused, naming it.
    let start = spec_with_start(&dir);
    let out = sitl(&[
        "tune",
        "--sweep",
        s(&start),
        "--axes",
        "roll",
        "--max-evals",
        "5",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("axis `initial.roll_deg` does not apply"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

fn spec_with_start(dir: &Path) -> PathBuf {
    spec(
        dir,
        "start.toml",
        "[[axis]]\nname = \"initial.roll_deg\"\nvalues = [0, 10]\n",
    )
}
